"""HINT-Bench datasets for tiny_vla: which variant a dataset can train, and a
decoded, memory-mapped frame cache at the policy resolution.

Variants and the data each needs (``hint data render`` records its options in
``meta/hint_render.json``, so a dataset says what it holds):

- ``base``: raw images, no prior (the dataset ``hint bench collect`` wrote, or a
  ``--prior``-only render: its images are untouched);
- ``highlight``: highlighted images (``hint data render --highlight``, or both);
- ``attention``: raw images + ``hint.prior.<view>`` columns (``--prior`` only);
- ``hint``: highlighted images + prior columns (``hint data render``, both).

Decoding video frames through ``LeRobotDataset.__getitem__`` is the slow part of
reading a dataset on a CPU, so it is done once: every frame's views are resized
(area) to the policy resolution and written as uint8 into ``images.npy``
(``np.lib.format.open_memmap``), next to the state, action, episode ends, task
ids and priors. Training then samples batches from memory-mapped arrays.
"""

from __future__ import annotations

import functools
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from hint.data.schema import (
    BOX_PREFIX,
    EE_FIELDS,
    EE_POSE_KEY,
    IMAGE_PREFIX,
    MASK_PREFIX,
    PATTERN_KEY,
    STATE_KEY,
    SUBTASK_KEY,
    TARGET_KEY,
    TARGET_XY_KEY,
    DatasetSchemaError,
    episode_items,
    open_dataset,
)
from hint.injection.adapters.base import PRIOR_PREFIX
from hint.patterns.vocabulary import BIMANUAL, FREE_MOVE_LABEL
from hint.types import PLAN_PROMPTS

VARIANTS = ("base", "highlight", "attention", "hint")
HIGHLIGHTED = {"base": False, "highlight": True, "attention": False, "hint": True}
WITH_PRIOR = {"base": False, "highlight": False, "attention": True, "hint": True}
RENDER_MARKER = "hint_render.json"  # hint.data.render.MARKER (not imported: no cv2 at import)
CACHE_VERSION = 1
HIGHLIGHT_MASKS = "highlight_mask.npy"
HIGHLIGHT_MASK_KEY = "hint.highlight_mask"  # a batch key, not a dataset column


def prompt_files(kind: str) -> tuple[str, str]:
    """(prompt list, per-frame index into it) file names of a plan-prompt kind
    (``--prompt subtask`` / ``phase``) in a frame cache, written by ``add_plan_prompts``."""
    if kind not in PLAN_PROMPTS:
        raise ValueError(f"no plan prompts of kind {kind!r} ({' or '.join(PLAN_PROMPTS)})")
    return f"{kind}_prompts.json", f"{kind}_prompt_index.npy"


def check_variant(variant: str) -> str:
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    return variant


@dataclass(frozen=True)
class DatasetInfo:
    root: Path
    cameras: tuple[str, ...]  # observation.images.* feature keys, dataset order
    highlighted: bool
    prior_grid: int | None  # side of the hint.prior.* grid, None without prior columns
    letterbox: int | None
    action_space: str
    frames: int
    episodes: int
    # on-policy recovery episodes (`hint bench collect --takeover-policy`): each dataset
    # episode starts where a learned policy handed over. None: unknown (a render whose
    # source dataset, which holds the collect log, is gone)
    takeover: bool | None = False
    # the highlight's style as rendered (HighlightStyle.to_dict()), None if not highlighted
    highlight_style: dict | None = None


def _collected_with_takeover(root: Path, job: dict) -> bool | None:
    """Whether ``root`` (or, for a render, its source) was collected with a takeover policy."""
    from hint.bench.collect import read_episode_log

    log = read_episode_log(root)
    if not log and job:  # renders keep the source's path, not its log
        source = Path(job.get("source", ""))
        if not (source / "meta" / "info.json").is_file():
            return None
        log = read_episode_log(source)
    return any((r.get("takeover") or {}).get("policy") for r in log)


def inspect_dataset(root: str | Path) -> DatasetInfo:
    """What a HINT-Bench dataset (raw or rendered) holds, from its metadata only."""
    from hint.bench.collect import action_space_of

    root = Path(root)
    info_file = root / "meta" / "info.json"
    if not info_file.is_file():
        raise DatasetSchemaError(f"'{root}' is not a LeRobotDataset v3 folder (no meta/info.json)")
    info = json.loads(info_file.read_text())
    feats = info["features"]
    cameras = tuple(
        k
        for k, f in feats.items()
        if k.startswith(IMAGE_PREFIX) and f["dtype"] in ("video", "image")
    )
    if not cameras or STATE_KEY not in feats or "action" not in feats:
        raise DatasetSchemaError(
            f"'{root}' needs camera images, {STATE_KEY} and action (a `hint bench collect` dataset)"
        )
    marker = root / "meta" / RENDER_MARKER
    job = json.loads(marker.read_text())["job"] if marker.is_file() else {}
    opts = job.get("options", {})
    priors = [PRIOR_PREFIX + c.removeprefix(IMAGE_PREFIX) for c in cameras]
    have = [p for p in priors if p in feats]
    grid = None
    if have:
        if len(have) != len(priors):
            raise DatasetSchemaError(f"'{root}' has prior columns for some views only: {have}")
        sizes = {int(np.prod(feats[p]["shape"])) for p in have}
        side = round(float(np.sqrt(next(iter(sizes)))))
        if len(sizes) != 1 or side * side not in sizes:
            raise DatasetSchemaError(f"'{root}': prior columns are not one square grid ({sizes})")
        grid = side
    return DatasetInfo(
        root=root,
        cameras=cameras,
        highlighted=bool(opts.get("highlight", False)),
        prior_grid=grid,
        letterbox=opts.get("letterbox"),
        action_space=action_space_of(feats),
        frames=int(info["total_frames"]),
        episodes=int(info["total_episodes"]),
        takeover=_collected_with_takeover(root, job),
        highlight_style=_rendered_style(opts),
    )


def _rendered_style(opts: dict) -> dict | None:
    if not opts.get("highlight", False):
        return None
    from hint.injection.highlight import HighlightStyle

    return HighlightStyle.from_dict(opts.get("style", {})).to_dict()


def check_dataset_for(info: DatasetInfo, variant: str, grid: int) -> None:
    """Raise with the command to run when ``info`` cannot train ``variant`` at ``grid``."""
    check_variant(variant)
    src = info.root
    if HIGHLIGHTED[variant] and not info.highlighted:
        raise DatasetSchemaError(
            f"variant '{variant}' trains on highlighted images, '{src}' has raw ones; render "
            f"them: hint data render --in {src} --out OUT"
            + (f" --grid {grid}" if WITH_PRIOR[variant] else " --highlight")
        )
    if not HIGHLIGHTED[variant] and info.highlighted:
        raise DatasetSchemaError(
            f"variant '{variant}' trains on raw images, '{src}' is highlighted; use the source "
            "dataset"
            + (f" rendered with --prior only (--grid {grid})" if WITH_PRIOR[variant] else "")
        )
    if WITH_PRIOR[variant]:
        if info.prior_grid is None:
            raise DatasetSchemaError(
                f"variant '{variant}' needs hint.prior.<view> columns, '{src}' has none; "
                f"render them: hint data render --in SOURCE --out OUT --grid {grid}"
                + ("" if HIGHLIGHTED[variant] else " --prior")
            )
        if info.prior_grid != grid:
            raise DatasetSchemaError(
                f"'{src}' has {info.prior_grid}x{info.prior_grid} priors but tiny_vla's patch "
                f"grid is {grid}x{grid} (image_size / patch_size); render with --grid {grid}"
            )
        if info.letterbox is not None:
            raise DatasetSchemaError(
                f"'{src}' has letterboxed priors (--letterbox); tiny_vla stretches its views, "
                "render without --letterbox"
            )


def resize_uint8(images: torch.Tensor, size: int) -> np.ndarray:
    """(B, 3, H, W) float in [0, 1] -> uint8 (B, 3, size, size), area resampling."""
    if images.shape[-2:] != (size, size):
        images = F.interpolate(images, size=(size, size), mode="area")
    return images.mul(255.0).round_().clamp_(0, 255).to(torch.uint8).numpy()


class FrameCache:
    """The memory-mapped arrays of one dataset at one resolution (see module doc)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        meta = json.loads((self.folder / "cache.json").read_text())
        self.meta = meta
        self.cameras = tuple(meta["cameras"])
        self.tasks = list(meta["tasks"])
        load = lambda n: np.load(self.folder / f"{n}.npy", mmap_mode="r")  # noqa: E731
        self.images = load("images")  # (N, V, 3, S, S) uint8
        self.state = load("state")  # (N, S)
        self.action = load("action")  # (N, A)
        self.episode_end = load("episode_end")  # (N,) exclusive end of the frame's episode
        self.task_index = load("task_index")  # (N,)
        self.prior = load("prior") if meta["prior"] else None  # (N, V, G*G)
        # (N, V, 2) in [-1, 1], NaN without a target; absent when the dataset has no boxes
        xy = self.folder / "target_xy.npy"
        self.target_xy = np.load(xy, mmap_mode="r") if xy.is_file() else None
        ee = self.folder / "ee_pose.npy"  # (N, A) measured end effector; absent without it
        self.ee_pose = np.load(ee, mmap_mode="r") if ee.is_file() else None
        pattern = self.folder / "pattern.npy"  # (N,) hint.pattern; absent without labels
        self.pattern = np.load(pattern, mmap_mode="r") if pattern.is_file() else None
        # (N, V, ceil(S*S/8)) packed bool: where the render drew the highlight (empty on
        # views it did not route); written on demand by ``add_highlight_masks``
        masks = self.folder / HIGHLIGHT_MASKS
        self.highlight_mask = np.load(masks, mmap_mode="r") if masks.is_file() else None
        # the plan prompt per frame (``--prompt subtask`` / ``phase``): kind -> (texts,
        # per-frame index), for the kinds ``add_plan_prompts`` wrote
        self.plan_prompts: dict[str, tuple[list[str], np.ndarray]] = {}
        for kind in PLAN_PROMPTS:
            texts, index = (self.folder / n for n in prompt_files(kind))
            if texts.is_file():
                self.plan_prompts[kind] = (
                    json.loads(texts.read_text()),
                    np.load(index, mmap_mode="r"),
                )

    @functools.cached_property
    def episode_start(self) -> np.ndarray:
        """(N,) the first frame of each frame's episode."""
        return episode_first_frames(self.episode_end)

    @property
    def subtask_prompts(self) -> list[str] | None:
        """The subtask prompts (``--prompt subtask``), None until written."""
        return self.plan_prompts["subtask"][0] if "subtask" in self.plan_prompts else None

    def __len__(self) -> int:
        return int(self.state.shape[0])

    def batch(
        self,
        idx: np.ndarray,
        chunk: int,
        with_prior: bool,
        with_masks: bool = False,
        prompt: str = "episode",
        prompt_shift: np.ndarray | None = None,
    ) -> tuple[dict, dict]:
        """(LeRobot-style batch before the preprocessor, priors by camera or {});
        ``with_masks``: also the drawn highlight's (B, V, S, S) bool masks under
        ``HIGHLIGHT_MASK_KEY``; ``prompt``: "task" holds the episode's instruction or
        ("subtask") the prompt of the subtask the frame belongs to or ("phase") of that
        subtask's phase; ``prompt_shift`` (plan prompts only): per drawn frame, in ``idx``'s
        order, read the plan prompt of the frame that many steps later (earlier when
        negative), kept inside the frame's episode (``shifted_frames``)."""
        idx = np.asarray(idx, dtype=np.int64)
        order = np.argsort(idx, kind="stable")
        idx = idx[order]  # sorted: sequential memmap reads
        imgs = torch.from_numpy(np.ascontiguousarray(self.images[idx])).float().div_(255.0)
        batch = {c: imgs[:, i] for i, c in enumerate(self.cameras)}
        batch[STATE_KEY] = torch.from_numpy(np.ascontiguousarray(self.state[idx]))
        if self.ee_pose is not None:
            batch[EE_POSE_KEY] = torch.from_numpy(np.ascontiguousarray(self.ee_pose[idx]))
        steps = idx[:, None] + np.arange(chunk)[None]
        end = np.asarray(self.episode_end[idx])[:, None]
        pad = steps >= end  # past the episode's last frame: repeat it, masked in the loss
        steps = np.minimum(steps, end - 1)
        batch["action"] = torch.from_numpy(np.ascontiguousarray(self.action[steps]))
        batch["action_is_pad"] = torch.from_numpy(pad)
        if prompt != "episode":
            if prompt not in self.plan_prompts:
                raise DatasetSchemaError(
                    f"the cache at {self.folder} has no {prompt} prompts (add_plan_prompts)"
                )
            texts, index = self.plan_prompts[prompt]
            src = idx
            if prompt_shift is not None:
                shift = np.asarray(prompt_shift, dtype=np.int64)[order]
                src = shifted_frames(idx, shift, self.episode_start, self.episode_end)
            batch["task"] = [texts[int(k)] for k in index[src]]
        elif prompt_shift is not None:
            raise ValueError("a prompt shift needs plan prompts (--prompt subtask / phase)")
        else:
            batch["task"] = [self.tasks[int(t)] for t in self.task_index[idx]]
        if self.target_xy is not None:
            batch[TARGET_XY_KEY] = torch.from_numpy(np.ascontiguousarray(self.target_xy[idx]))
        if with_masks:
            if self.highlight_mask is None:
                raise DatasetSchemaError(
                    f"the cache at {self.folder} has no highlight masks (add_highlight_masks)"
                )
            size = self.images.shape[-1]
            packed = np.ascontiguousarray(self.highlight_mask[idx])
            bits = np.unpackbits(packed, axis=-1, count=size * size)
            batch[HIGHLIGHT_MASK_KEY] = torch.from_numpy(
                bits.reshape(len(idx), -1, size, size).astype(bool)
            )
        priors = {}
        if with_prior:
            if self.prior is None:
                raise DatasetSchemaError(f"the cache at {self.folder} was built without priors")
            p = torch.from_numpy(np.ascontiguousarray(self.prior[idx]))
            priors = {c: p[:, i] for i, c in enumerate(self.cameras)}
        return batch, priors


class ConcatFrames:
    """Several datasets' frame caches read as one (frames numbered cache after cache).

    Chunks never cross a dataset boundary: each cache pads its own episode ends.
    """

    def __init__(self, caches: list[FrameCache]):
        if not caches:
            raise ValueError("ConcatFrames needs at least one cache")
        cams = {c.cameras for c in caches}
        if len(cams) != 1:
            raise DatasetSchemaError(f"the datasets have different cameras: {sorted(cams)}")
        self.caches = caches
        self.cameras = caches[0].cameras
        self.tasks = sorted({t for c in caches for t in c.tasks})
        self.offsets = np.cumsum([0, *(len(c) for c in caches)])

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def batch(
        self,
        idx: np.ndarray,
        chunk: int,
        with_prior: bool,
        with_masks: bool = False,
        prompt: str = "episode",
        prompt_shift: np.ndarray | None = None,
    ) -> tuple[dict, dict]:
        idx = np.asarray(idx, dtype=np.int64)
        order = np.argsort(idx, kind="stable")
        idx = idx[order]
        shift = None if prompt_shift is None else np.asarray(prompt_shift)[order]
        which = np.searchsorted(self.offsets, idx, side="right") - 1
        parts = [
            self.caches[k].batch(
                idx[which == k] - self.offsets[k],
                chunk,
                with_prior,
                with_masks,
                prompt,
                None if shift is None else shift[which == k],
            )
            for k in np.unique(which)
        ]
        if len(parts) == 1:
            return parts[0]
        batch = {}
        common = set.intersection(*(set(p[0]) for p in parts))
        for key, first in parts[0][0].items():
            if key not in common:  # a column one of the datasets lacks (e.g. ee pose)
                continue
            vals = [p[0][key] for p in parts]
            batch[key] = (
                [t for v in vals for t in v] if isinstance(first, list) else torch.cat(vals)
            )
        priors = {c: torch.cat([p[1][c] for p in parts]) for c in parts[0][1]}
        return batch, priors


def episode_starts(episode_end: np.ndarray) -> np.ndarray:
    """(N,) bool: the frames that start an episode, from the exclusive episode ends per frame."""
    ends = np.asarray(episode_end)
    return np.r_[True, ends[1:] != ends[:-1]] if len(ends) else np.zeros(0, bool)


def run_first_frames(starts: np.ndarray) -> np.ndarray:
    """Each frame's run's first frame, given the (N,) bool frames that start a run."""
    i = np.arange(len(starts))
    return np.maximum.accumulate(np.where(starts, i, 0))


def episode_first_frames(episode_end: np.ndarray) -> np.ndarray:
    """(N,) the index of the first frame of each frame's episode."""
    return run_first_frames(episode_starts(episode_end))


def shifted_frames(
    idx: np.ndarray, shift: np.ndarray, episode_start: np.ndarray, episode_end: np.ndarray
) -> np.ndarray:
    """``idx + shift``, clipped to each frame's own episode (``[start, end)``)."""
    idx = np.asarray(idx, dtype=np.int64)
    lo = np.asarray(episode_start)[idx]
    hi = np.asarray(episode_end)[idx] - 1
    return np.clip(idx + np.asarray(shift, dtype=np.int64), lo, hi)


def run_positions(starts: np.ndarray) -> np.ndarray:
    """Each frame's index within its run, given the (N,) bool frames that start a run."""
    return np.arange(len(starts)) - run_first_frames(starts)


def episode_positions(episode_end: np.ndarray) -> np.ndarray:
    """Each frame's index within its episode, from the exclusive episode ends per frame."""
    return run_positions(episode_starts(episode_end))


def recovery_weights(
    episode_end: np.ndarray, takeover: bool, frames: int, weight: float
) -> np.ndarray:
    """Per-frame sampling weights: ``weight`` on the first ``frames`` frames of every episode
    of a takeover set (the expert's first actions from a state a policy reached, the only
    off-path states in the data), 1 everywhere else."""
    w = np.ones(len(episode_end), dtype=np.float64)
    if takeover:
        w[episode_positions(episode_end) < frames] = weight
    return w


def reach_weights(
    pattern: np.ndarray, episode_end: np.ndarray, frames: int, weight: float
) -> np.ndarray:
    """Per-frame sampling weights: ``weight`` on the first ``frames`` frames of every
    ``free_move`` run (label 1; a run ends at a label change or an episode's end), 1
    everywhere else. These frames decide where the hand goes next, from the cameras alone
    (at an episode's start the arm is parked in the same pose every time)."""
    pattern = np.asarray(pattern).reshape(-1)
    starts = episode_starts(episode_end)
    starts[1:] |= pattern[1:] != pattern[:-1]
    w = np.ones(len(pattern), dtype=np.float64)
    w[(pattern == FREE_MOVE_LABEL) & (run_positions(starts) < frames)] = weight
    return w


def waypoint_offsets(
    action: np.ndarray, ee_pose: np.ndarray, episode_end: np.ndarray
) -> np.ndarray:
    """(N, arms, 3): per frame and arm, the commanded x, y, z at the arm's next gripper change
    (the command crossing 0.5, later in the same episode) minus the frame's measured end
    effector; NaN where the arm's gripper does not change again. ee layout (``EE_FIELDS``
    per arm) for both ``action`` and ``ee_pose``."""
    action, ee_pose = np.asarray(action), np.asarray(ee_pose)
    ends = np.asarray(episode_end)
    per = len(EE_FIELDS)
    arms = action.shape[1] // per
    grip = EE_FIELDS.index("gripper")
    out = np.full((len(action), arms, 3), np.nan, dtype=np.float32)
    t = np.arange(len(action))
    for arm in range(arms):
        closed = action[:, per * arm + grip] < 0.5
        changes = np.flatnonzero(np.r_[False, closed[1:] != closed[:-1]] & ~episode_starts(ends))
        k = np.searchsorted(changes, t, side="right")  # each frame's next change after it
        nxt = changes[np.minimum(k, len(changes) - 1)] if len(changes) else t
        ok = (k < len(changes)) & (nxt < ends)  # ... within the frame's own episode
        xyz = slice(per * arm, per * arm + 3)
        out[ok, arm] = action[nxt[ok], xyz] - ee_pose[ok, xyz]
    return out


def check_compatible(infos: list[DatasetInfo]) -> None:
    """Several training datasets must hold the same views, actions, images and priors."""
    first = infos[0]
    for info in infos[1:]:
        fields = ("cameras", "action_space", "highlighted", "highlight_style", "prior_grid")
        for field in (*fields, "letterbox"):
            a, b = getattr(first, field), getattr(info, field)
            if a != b:
                raise DatasetSchemaError(
                    f"datasets '{first.root}' and '{info.root}' differ in {field} ({a} vs {b}); "
                    "train on datasets collected and rendered the same way"
                )


def target_centres(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """(..., 4) xyxy pixel boxes (NaN: no target) -> (..., 2) centres in [-1, 1]."""
    boxes = np.asarray(boxes, np.float32)
    cx = (boxes[..., 0] + boxes[..., 2]) / width - 1.0
    cy = (boxes[..., 1] + boxes[..., 3]) / height - 1.0
    return np.stack([cx, cy], axis=-1).astype(np.float32)


def _image_hw(feature: dict) -> tuple[int, int]:
    """(height, width) of an image feature; LeRobot names the axes, (height, width,
    channels) when it does not."""
    names = feature.get("names") or ("height", "width", "channels")
    dims = dict(zip(names, feature["shape"], strict=True))
    return int(dims["height"]), int(dims["width"])


def _save_target_xy(folder: Path, hf, info: DatasetInfo) -> None:
    """The target's box centre per view (``hint.box.<view>``), when the dataset has them
    (``hf``: its frames, opened here when None)."""
    feats = json.loads((info.root / "meta" / "info.json").read_text())["features"]
    cols = [BOX_PREFIX + c.removeprefix(IMAGE_PREFIX) for c in info.cameras]
    if not all(c in feats for c in cols):
        return
    if hf is None:
        hf = open_dataset(info.root).hf_dataset.with_format("numpy")
    per_view = []
    for cam, col in zip(info.cameras, cols, strict=True):
        h, w = _image_hw(feats[cam])
        per_view.append(target_centres(np.asarray(hf[col], np.float32), w, h))
    np.save(folder / "target_xy.npy", np.stack(per_view, 1))


def _save_column(
    folder: Path, hf, info: DatasetInfo, key: str, name: str, dtype, flat: bool = False
) -> None:
    """Dataset column ``key`` as ``folder/name.npy`` (``flat``: one value per frame, (N,))
    when the dataset has it (``hf``: its frames, opened here when None)."""
    feats = json.loads((info.root / "meta" / "info.json").read_text())["features"]
    if key not in feats:
        return
    if hf is None:
        hf = open_dataset(info.root).hf_dataset.with_format("numpy")
    column = np.asarray(hf[key], dtype)
    np.save(folder / f"{name}.npy", column.reshape(-1) if flat else column)


def _save_ee_pose(folder: Path, hf, info: DatasetInfo) -> None:
    """The measured end effector (``observation.ee_pose``), when the dataset has it."""
    _save_column(folder, hf, info, EE_POSE_KEY, "ee_pose", np.float32)


def _save_pattern(folder: Path, hf, info: DatasetInfo) -> None:
    """The ground-truth pattern label per frame (``hint.pattern``), when the dataset has it."""
    _save_column(folder, hf, info, PATTERN_KEY, "pattern", np.int64, flat=True)


def relative_action_stats(frames, chunk: int, to_offsets) -> dict[str, np.ndarray]:
    """mean / std / min / max of the chunk actions as offsets from each frame's ee pose
    (``to_offsets(actions (N, T, A), ee_pose (N, A))``), pooled over ``frames`` caches:
    the normalisation a relative-action policy trains with."""
    caches = frames.caches if isinstance(frames, ConcatFrames) else [frames]
    parts = []
    for c in caches:
        if c.ee_pose is None:
            raise DatasetSchemaError(
                f"relative actions need '{EE_POSE_KEY}', which the dataset of {c.folder} lacks; "
                "collect it again with `hint bench collect` (it writes the measured ee pose)"
            )
        n = len(c)
        steps = np.minimum(
            np.arange(n)[:, None] + np.arange(chunk)[None], c.episode_end[:, None] - 1
        )
        act = torch.from_numpy(np.asarray(c.action)[steps])
        parts.append(
            to_offsets(act, torch.from_numpy(np.asarray(c.ee_pose))).reshape(-1, act.shape[-1])
        )
    rel = torch.cat(parts).double()
    return {
        "mean": rel.mean(0).float().numpy(),
        "std": rel.std(0).float().numpy(),
        "min": rel.min(0).values.float().numpy(),
        "max": rel.max(0).values.float().numpy(),
    }


def drawn_masks(
    packed: np.ndarray, pattern: np.ndarray, views: list[str], vocab=BIMANUAL
) -> np.ndarray:
    """(N, V, K) packed masks as the dataset stores them -> the same with the views the
    frame's pattern does not route zeroed: where ``hint data render`` drew a highlight."""
    out = np.array(packed, dtype=np.uint8, copy=True)
    labels = np.asarray(pattern).reshape(-1)
    for label in np.unique(labels):
        routed = {str(v) for v in vocab.routed_views(int(label))}
        rows = labels == label
        for k, view in enumerate(views):
            if view not in routed:
                out[rows, k] = 0
    return out


def add_highlight_masks(cache: FrameCache, info: DatasetInfo) -> FrameCache:
    """Write ``HIGHLIGHT_MASKS`` into ``cache`` (from ``info``'s ``hint.mask.<view>`` and
    ``hint.pattern`` columns) unless it is there; returns the cache reopened. The masks are
    at the dataset's resolution, so the cache must be at it too."""
    if cache.highlight_mask is not None:
        return cache
    if not info.highlighted:
        raise DatasetSchemaError(f"'{info.root}' is not highlighted: it has no drawn highlight")
    feats = json.loads((info.root / "meta" / "info.json").read_text())["features"]
    views = [c.removeprefix(IMAGE_PREFIX) for c in info.cameras]
    cols = [MASK_PREFIX + v for v in views]
    missing = [c for c in (*cols, PATTERN_KEY) if c not in feats]
    if missing:
        raise DatasetSchemaError(
            f"'{info.root}' lacks {', '.join(missing)}, which redrawing the highlight needs "
            "(render it from a `hint bench collect` dataset)"
        )
    size = cache.images.shape[-1]
    shapes = {_image_hw(feats[c]) for c in info.cameras}
    if shapes != {(size, size)}:
        raise DatasetSchemaError(
            f"'{info.root}' has {sorted(shapes)} images but the policy trains at {size} px; "
            "redrawing the highlight needs both at one size (collect at --image-size "
            f"{size})"
        )
    hf = open_dataset(info.root).hf_dataset.with_format("numpy")
    packed = np.stack([np.asarray(hf[c], np.uint8).reshape(len(cache), -1) for c in cols], 1)
    masks = drawn_masks(packed, np.asarray(hf[PATTERN_KEY]), views)
    np.save(cache.folder / HIGHLIGHT_MASKS, masks)
    return FrameCache(cache.folder)


def add_plan_prompts(cache: FrameCache, info: DatasetInfo, kind: str = "subtask") -> FrameCache:
    """Write the per-frame plan prompts of ``kind`` into ``cache`` unless they are there;
    returns the cache reopened. Frame f of episode e reads the prompt of subtask
    ``hint.subtask[f]`` of e's plan (hint.bench.prompts), the last one once the plan is
    done (the expert's retreat after the last place: at run time the last commitment's
    prompt stays). ``kind`` "phase": the subtask's pick prompt, or its place prompt where
    the frame's ``hint.target`` is the subtask's goal (and after the plan is done)."""
    if kind in cache.plan_prompts:
        return cache
    from hint.bench.prompts import episode_phase_prompts, episode_subtask_prompts

    texts_file, index_file = prompt_files(kind)
    feats = json.loads((info.root / "meta" / "info.json").read_text())["features"]
    needed = [SUBTASK_KEY] + ([TARGET_KEY] if kind == "phase" else [])
    for key in needed:
        if key not in feats:
            raise DatasetSchemaError(
                f"'{info.root}' has no {key} column, which {kind} prompts need "
                "(a `hint bench collect` dataset or its render)"
            )
    plans = (episode_phase_prompts if kind == "phase" else episode_subtask_prompts)(info.root)
    hf = open_dataset(info.root).hf_dataset.with_format("numpy")
    episode = np.asarray(hf["episode_index"]).reshape(-1).astype(np.int64)
    subtask = np.asarray(hf[SUBTASK_KEY]).reshape(-1).astype(np.int64)
    if len(episode) != len(cache):
        raise DatasetSchemaError(f"the cache at {cache.folder} is not of '{info.root}'")
    if kind == "phase":  # the frame's target entity: the item (pick) or the goal (place)
        target = np.asarray(hf[TARGET_KEY]).reshape(-1).astype(np.int64)
    missing = sorted(set(np.unique(episode).tolist()) - set(plans))
    if missing:
        raise DatasetSchemaError(
            f"'{info.root}': episodes {missing[:5]} are not in its collect log, so their "
            f"plans (and {kind} prompts) are unknown"
        )
    number: dict[str, int] = {}  # prompt -> its index, in first-seen order
    index = np.empty(len(episode), np.int64)
    for i, (e, s) in enumerate(zip(episode.tolist(), subtask.tolist(), strict=True)):
        prompts = plans[e]
        if s < 0 or s > len(prompts):
            raise DatasetSchemaError(
                f"'{info.root}': frame {i} (episode {e}) has {SUBTASK_KEY} {s}, its plan "
                f"has {len(prompts)} subtasks"
            )
        text = prompts[min(s, len(prompts) - 1)]
        if kind == "phase":
            pick, place, goal = text
            placing = s >= len(prompts) or int(target[i]) == goal
            text = place if placing else pick
        index[i] = number.setdefault(text, len(number))
    np.save(cache.folder / index_file, index)
    # written last: its presence says the cache has the prompts
    (cache.folder / texts_file).write_text(json.dumps(list(number), indent=1))
    return FrameCache(cache.folder)


def _cache_key(info: DatasetInfo, size: int) -> dict:
    return {
        "version": CACHE_VERSION,
        "dataset": str(info.root.resolve()),
        "frames": info.frames,
        "episodes": info.episodes,
        "size": size,
        "cameras": list(info.cameras),
        "prior": info.prior_grid is not None,
        # a dataset re-rendered in place in another style has other pixels
        "highlight_style": info.highlight_style,
    }


def _legacy_cache_defaults(info: DatasetInfo) -> dict:
    """What a cache written before a key existed was built from: before renders recorded a
    scaled contour, every highlighted render had the fixed 3 px one."""
    from hint.injection.highlight import FIXED_CONTOUR_STYLE

    return {"highlight_style": FIXED_CONTOUR_STYLE.to_dict() if info.highlighted else None}


def build_cache(
    info: DatasetInfo, folder: str | Path, size: int, progress: bool = True
) -> FrameCache:
    """Decode ``info.root`` once into ``folder`` (reused when it matches)."""
    folder = Path(folder)
    key = _cache_key(info, size)
    done = folder / "cache.json"
    if done.is_file():
        meta = _legacy_cache_defaults(info) | json.loads(done.read_text())
        if {k: meta.get(k) for k in key} == key:
            if not (folder / "target_xy.npy").is_file():  # a cache from before the targets
                _save_target_xy(folder, None, info)
            if not (folder / "ee_pose.npy").is_file():  # ... or before the ee pose
                _save_ee_pose(folder, None, info)
            if not (folder / "pattern.npy").is_file():  # ... or before the pattern labels
                _save_pattern(folder, None, info)
            return FrameCache(folder)
        differs = sorted(k for k in key if meta.get(k) != key[k])
        raise FileExistsError(
            f"'{folder}' caches another dataset, size or render (it differs in "
            f"{', '.join(differs)}); choose another --cache, or delete it to rebuild it"
        )
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ds = open_dataset(info.root)
    hf = ds.hf_dataset.with_format("numpy")
    n, v = len(ds), len(info.cameras)
    ep = np.asarray(hf["episode_index"]).reshape(-1).astype(np.int64)
    bounds = np.flatnonzero(np.diff(ep)) + 1
    ends = np.repeat(np.r_[bounds, n], np.diff(np.r_[0, bounds, n]))
    np.save(folder / "episode_end.npy", ends)
    np.save(folder / "state.npy", np.asarray(hf[STATE_KEY], np.float32))
    np.save(folder / "action.npy", np.asarray(hf["action"], np.float32))
    task_ids = np.asarray(hf["task_index"]).reshape(-1).astype(np.int64)
    tasks_df = ds.meta.tasks  # pandas: index = task string, column task_index
    names = {int(i): str(t) for t, i in zip(tasks_df.index, tasks_df["task_index"], strict=True)}
    order = sorted(names)
    remap = {tid: k for k, tid in enumerate(order)}
    np.save(folder / "task_index.npy", np.array([remap[int(t)] for t in task_ids], np.int64))
    if info.prior_grid is not None:
        cols = [PRIOR_PREFIX + c.removeprefix(IMAGE_PREFIX) for c in info.cameras]
        np.save(folder / "prior.npy", np.stack([np.asarray(hf[c], np.float32) for c in cols], 1))
    _save_target_xy(folder, hf, info)
    _save_ee_pose(folder, hf, info)
    _save_pattern(folder, hf, info)
    images = np.lib.format.open_memmap(
        folder / "images.npy", mode="w+", dtype=np.uint8, shape=(n, v, 3, size, size)
    )
    starts = np.r_[0, bounds]
    with tqdm(total=n, desc="decode frames", unit="frame", disable=not progress) as bar:
        for start, end in zip(starts, np.r_[bounds, n], strict=True):
            # one forward decode per episode and view (uint8 HWC), as dataset[i] would give
            for i, item in enumerate(episode_items(ds, np.arange(start, end)), start=int(start)):
                views = [torch.from_numpy(item[c]).permute(2, 0, 1) for c in info.cameras]
                images[i] = resize_uint8(torch.stack(views).float().div_(255.0), size)
                bar.update(1)
    images.flush()
    del images
    meta = key | {"tasks": [names[t] for t in order], "decode_s": time.perf_counter() - t0}
    done.write_text(json.dumps(meta, indent=1))
    return FrameCache(folder)
