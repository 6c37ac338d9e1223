"""Router training/evaluation samples from a LeRobotDataset.

Video decoding dominates the cost of router training, so every frame is
decoded once, resized to router resolution with the shared
:func:`~hint.patterns.router.resize_images`, and kept as uint8 (optionally
cached on disk). A sample is the current frame of all views plus the last
``history`` frames of state and effort (repeating frame 0 at episode start).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from hint.data.schema import EpisodeArrays, check_columns, image_key, read_episodes
from hint.patterns.labels import progress_targets
from hint.patterns.router import resize_images
from hint.patterns.vocabulary import Vocabulary
from hint.types import View


@dataclass
class RouterFrames:
    """All frames of a dataset at router resolution, in dataset row order."""

    images: np.ndarray  # (N, V, 3, h, w) uint8
    state: np.ndarray  # (N, S) float32
    effort: np.ndarray  # (N, E) float32
    labels: np.ndarray  # (N,) int64, 1-based
    targets: np.ndarray  # (N, 4) float32 progress targets
    mask: np.ndarray  # (N, 4) bool, supervised progress heads
    episode: np.ndarray  # (N,) episode index
    frame: np.ndarray  # (N,) frame index within the episode

    def __len__(self) -> int:
        return len(self.labels)

    def episode_rows(self, episode: int) -> np.ndarray:
        rows = np.flatnonzero(self.episode == episode)
        return rows[np.argsort(self.frame[rows])]

    @property
    def episodes(self) -> list[int]:
        return [int(e) for e in np.unique(self.episode)]

    def save(self, path: Path, meta: dict) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **{k: getattr(self, k) for k in self.__dataclass_fields__})
        path.with_suffix(".json").write_text(json.dumps(meta))

    @classmethod
    def load(cls, path: Path, meta: dict) -> RouterFrames | None:
        meta_path = path.with_suffix(".json")
        if not (path.is_file() and meta_path.is_file()):
            return None
        if json.loads(meta_path.read_text()) != meta:
            return None  # dataset or resolution changed: rebuild
        with np.load(path) as z:
            return cls(**{k: z[k] for k in cls.__dataclass_fields__})


class _DecodeFrames(Dataset):
    """Decodes and resizes the camera frames of given dataset rows."""

    def __init__(self, dataset, views, size) -> None:
        self.dataset, self.keys, self.size = dataset, [image_key(v) for v in views], size

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> torch.Tensor:
        item = self.dataset[i]
        return resize_images(torch.stack([item[k] for k in self.keys]), self.size)


def load_router_frames(
    dataset,
    vocab: Vocabulary,
    image_size: tuple[int, int] = (120, 160),
    cache: str | Path | None = None,
    workers: int = 0,
    progress: bool = True,
) -> RouterFrames:
    """Decode every frame once (or reuse ``cache``) and attach labels/progress."""
    views: tuple[View, ...] = vocab.views
    check_columns(dataset.features, views)
    episodes: list[EpisodeArrays] = read_episodes(dataset, vocab)
    meta = {
        "root": str(Path(dataset.root).resolve()),
        "frames": int(dataset.num_frames),
        "size": list(image_size),
        "views": [str(v) for v in views],
        "labels_sha1": hashlib.sha1(
            b"".join(e.labels.astype(np.int64).tobytes() for e in episodes)
        ).hexdigest(),
    }
    if cache is not None:
        cached = RouterFrames.load(Path(cache), meta)
        if cached is not None:
            return cached

    n = dataset.num_frames
    images = np.empty((n, len(views), 3, *image_size), dtype=np.uint8)
    loader = DataLoader(
        _DecodeFrames(dataset, views, image_size), batch_size=16, num_workers=workers
    )
    row = 0
    for batch in tqdm(loader, desc="decoding frames", disable=not progress, unit="batch"):
        images[row : row + len(batch)] = batch.numpy()
        row += len(batch)

    state = np.empty((n, episodes[0].state.shape[1]), np.float32)
    effort = np.empty((n, episodes[0].effort.shape[1]), np.float32)
    labels = np.empty(n, np.int64)
    targets = np.empty((n, 4), np.float32)
    mask = np.empty((n, 4), bool)
    episode = np.empty(n, np.int64)
    frame = np.empty(n, np.int64)
    for ep in episodes:
        rows = slice(ep.start, ep.start + len(ep))
        state[rows], effort[rows], labels[rows] = ep.state, ep.effort, ep.labels
        targets[rows], mask[rows] = progress_targets(ep.labels, vocab)
        episode[rows] = ep.episode_index
        frame[rows] = np.arange(len(ep))
    frames = RouterFrames(images, state, effort, labels, targets, mask, episode, frame)
    if cache is not None:
        frames.save(Path(cache), meta)
    return frames


def history_rows(frames: RouterFrames, history: int) -> np.ndarray:
    """(N, history) dataset rows of each frame's history window, oldest first."""
    offsets = np.arange(-history + 1, 1)
    rows = np.arange(len(frames))[:, None] + offsets[None, :]
    # Clamp to the episode's first row (frames of one episode are contiguous).
    first = np.arange(len(frames)) - frames.frame
    return np.maximum(rows, first[:, None])


class RouterSamples(Dataset):
    """Torch dataset of router samples for the given rows of ``frames``."""

    def __init__(self, frames: RouterFrames, rows: np.ndarray, history: int) -> None:
        self.frames, self.rows = frames, np.asarray(rows)
        self.hist = history_rows(frames, history)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        r = int(self.rows[i])
        f, h = self.frames, self.hist[r]
        return {
            "images": torch.from_numpy(f.images[r]),
            "state": torch.from_numpy(f.state[h]),
            "effort": torch.from_numpy(f.effort[h]),
            "label": torch.tensor(f.labels[r] - 1),  # 0-based class index
            "targets": torch.from_numpy(f.targets[r]),
            "mask": torch.from_numpy(f.mask[r]),
            "row": torch.tensor(r),
        }
