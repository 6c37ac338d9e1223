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
    """Whole episodes at router resolution; each episode's rows are contiguous."""

    images: np.ndarray  # (N, V, 3, h, w) uint8 (memory-mapped when cached; or StackedImages)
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


_LOW_DIM = ("state", "effort", "labels", "targets", "mask", "episode", "frame")


def _load_cache(cache: Path, meta: dict) -> RouterFrames | None:
    files = [cache / "meta.json", cache / "images.npy", cache / "arrays.npz"]
    if not all(f.is_file() for f in files):
        return None
    if json.loads(files[0].read_text()) != meta:
        return None  # dataset, labels, episodes or resolution changed: rebuild
    with np.load(files[2]) as z:
        arrays = {k: z[k] for k in _LOW_DIM}
    return RouterFrames(images=np.load(files[1], mmap_mode="r"), **arrays)


class _DecodeFrames(Dataset):
    """Decodes and resizes the camera frames of the given dataset rows."""

    def __init__(self, dataset, rows: np.ndarray, views, size) -> None:
        self.dataset, self.rows = dataset, rows
        self.keys, self.size = [image_key(v) for v in views], size

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> torch.Tensor:
        item = self.dataset[int(self.rows[i])]
        return resize_images(torch.stack([item[k] for k in self.keys]), self.size)


def load_router_frames(
    dataset,
    vocab: Vocabulary,
    image_size: tuple[int, int] = (120, 160),
    cache: str | Path | None = None,
    episodes: list[int] | None = None,
    workers: int = 0,
    progress: bool = True,
) -> RouterFrames:
    """Decode the frames of ``episodes`` (default: all) once, attach labels/progress.

    With ``cache`` (a folder) the images go to a memory-mapped ``images.npy``
    there instead of RAM, and a later call with the same dataset, labels,
    episodes and resolution reuses them without decoding.
    """
    views: tuple[View, ...] = vocab.views
    check_columns(dataset.features, views)
    all_eps: list[EpisodeArrays] = read_episodes(dataset, vocab)
    if episodes is not None:
        known = {e.episode_index for e in all_eps}
        unknown = sorted(set(episodes) - known)
        if unknown:
            raise ValueError(
                f"episodes {unknown[:10]} are not in the dataset ({len(known)} episodes)"
            )
        wanted = set(episodes)
        all_eps = [e for e in all_eps if e.episode_index in wanted]
    if not all_eps:
        raise ValueError("no episodes selected")
    meta = {
        "root": str(Path(dataset.root).resolve()),
        "frames": int(dataset.num_frames),
        "episodes": [e.episode_index for e in all_eps],
        "size": list(image_size),
        "views": [str(v) for v in views],
        "labels_sha1": hashlib.sha1(
            b"".join(e.labels.astype(np.int64).tobytes() for e in all_eps)
        ).hexdigest(),
    }
    cache = Path(cache) if cache is not None else None
    if cache is not None and (cached := _load_cache(cache, meta)) is not None:
        return cached

    dataset_rows = np.concatenate([np.arange(e.start, e.start + len(e)) for e in all_eps])
    n = len(dataset_rows)
    shape = (n, len(views), 3, *image_size)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        (cache / "meta.json").unlink(missing_ok=True)  # invalid until fully written
        images = np.lib.format.open_memmap(cache / "images.npy", "w+", np.uint8, shape)
    else:
        images = np.empty(shape, dtype=np.uint8)
    loader = DataLoader(
        _DecodeFrames(dataset, dataset_rows, views, image_size),
        batch_size=16,
        num_workers=workers,
    )
    pos = 0
    for batch in tqdm(loader, desc="decoding frames", disable=not progress, unit="batch"):
        images[pos : pos + len(batch)] = batch.numpy()
        pos += len(batch)

    parts = {k: [] for k in _LOW_DIM}
    for ep in all_eps:
        targets, mask = progress_targets(ep.labels, vocab)
        for key, value in (
            ("state", ep.state),
            ("effort", ep.effort),
            ("labels", ep.labels),
            ("targets", targets),
            ("mask", mask),
            ("episode", np.full(len(ep), ep.episode_index, np.int64)),
            ("frame", np.arange(len(ep), dtype=np.int64)),
        ):
            parts[key].append(value)
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    if cache is not None:
        images.flush()
        np.savez(cache / "arrays.npz", **arrays)
        (cache / "meta.json").write_text(json.dumps(meta))
        images = np.load(cache / "images.npy", mmap_mode="r")
    return RouterFrames(images=images, **arrays)


class StackedImages:
    """Several sets' (N_i, V, 3, h, w) image arrays read as one, row by row; the memory
    maps stay on disk (three tasks' frames at router resolution are ~8 GB)."""

    def __init__(self, parts: list[np.ndarray]) -> None:
        if not parts:
            raise ValueError("no image arrays to stack")
        tails = {tuple(p.shape[1:]) for p in parts}
        if len(tails) > 1:
            raise ValueError(f"image arrays differ in view count or size: {sorted(tails)}")
        self.parts = parts
        self.starts = np.cumsum([0] + [len(p) for p in parts])
        self.shape = (int(self.starts[-1]), *parts[0].shape[1:])
        self.dtype = parts[0].dtype

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, row) -> np.ndarray:
        if not isinstance(row, (int, np.integer)):
            raise TypeError(f"StackedImages is read one row at a time, got {type(row).__name__}")
        r = int(row) + (self.shape[0] if row < 0 else 0)
        if not 0 <= r < self.shape[0]:
            raise IndexError(f"row {row} out of range for {self.shape[0]} frames")
        i = int(np.searchsorted(self.starts, r, side="right")) - 1
        return self.parts[i][r - self.starts[i]]


def concat_frames(parts: list[RouterFrames]) -> tuple[RouterFrames, list[int]]:
    """The frames of several data sets as one, and each set's episode-id offset: set i's
    episode e becomes ``offsets[i] + e``, so episodes of different sets never share an id
    (the split and the history windows are per episode)."""
    if len(parts) == 1:
        return parts[0], [0]
    offsets, next_id = [], 0
    for f in parts:
        offsets.append(next_id)
        next_id += int(f.episode.max()) + 1 if len(f) else 0
    arrays = {k: np.concatenate([getattr(f, k) for f in parts]) for k in _LOW_DIM}
    arrays["episode"] = np.concatenate(
        [f.episode + off for f, off in zip(parts, offsets, strict=True)]
    )
    return RouterFrames(images=StackedImages([f.images for f in parts]), **arrays), offsets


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
            "images": torch.from_numpy(np.array(f.images[r])),  # copy out of the memmap
            "state": torch.from_numpy(f.state[h]),
            "effort": torch.from_numpy(f.effort[h]),
            "label": torch.tensor(f.labels[r] - 1),  # 0-based class index
            "targets": torch.from_numpy(f.targets[r]),
            "mask": torch.from_numpy(f.mask[r]),
            "row": torch.tensor(r),
        }
