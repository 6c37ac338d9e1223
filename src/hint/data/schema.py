"""HINT's columns in a LeRobotDataset v3, and checked access to them.

Columns the pattern layer reads::

    observation.images.{global,left_wrist,right_wrist}   video or image, HxWx3
    observation.state                                    float32 (S,)
    observation.effort                                   float32 (E,)
    hint.pattern                                         int64 (1,), labels 1..6

HINT-Bench also writes ``observation.ee_pose`` float32 (10,): the measured end
effector in the ``ee`` action layout (per arm x, y, z, yaw, gripper), which a policy
acting in ``ee`` space can express its actions relative to.

Ground-truth columns HINT-Bench writes (``hint bench collect``)::

    hint.subtask                 int64 (1,)    index of the plan step in progress
    hint.target                  int64 (1,)    active target entity id (-1: none);
                                               names in meta/hint_entities.json
    hint.box.<view>              float32 (4,)  target box x1,y1,x2,y2 in pixels of
                                               that view, NaN when not visible
    hint.mask.<view>             uint8 (ceil(H*W/8),)  target mask, lossless:
                                               ``np.packbits`` of the row-major
                                               bool HxW mask (H, W of the view's
                                               image column); see pack_mask/unpack_mask
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hint.patterns.vocabulary import BIMANUAL, Vocabulary
from hint.types import View

IMAGE_PREFIX = "observation.images."
STATE_KEY = "observation.state"
EFFORT_KEY = "observation.effort"
EE_POSE_KEY = "observation.ee_pose"
EE_FIELDS = ("x", "y", "z", "yaw", "gripper")  # per arm: ee actions and observation.ee_pose
PATTERN_KEY = "hint.pattern"
SUBTASK_KEY = "hint.subtask"
TARGET_KEY = "hint.target"
BOX_PREFIX = "hint.box."
# training batches only (not a dataset column): the hint.box.<view> centres, (B, V, 2) in
# [-1, 1], NaN where a view has no target (tiny_vla's auxiliary target loss)
TARGET_XY_KEY = "hint.target_xy"
# training batches only (tiny_vla --waypoint-loss): per arm, where the gripper next opens or
# closes (the demonstrated commanded x, y, z) minus the measured end effector, scaled
WAYPOINT_KEY = "hint.waypoint"
MASK_PREFIX = "hint.mask."
ENTITIES_FILE = "hint_entities.json"  # in meta/: {"<id>": "<entity name>", ...}


class DatasetSchemaError(ValueError):
    """The dataset lacks a column HINT needs, or a column has the wrong shape/values."""


def image_key(view: View | str) -> str:
    return IMAGE_PREFIX + str(view)


def box_key(view: View | str) -> str:
    return BOX_PREFIX + str(view)


def mask_key(view: View | str) -> str:
    return MASK_PREFIX + str(view)


def packed_mask_size(height: int, width: int) -> int:
    return (height * width + 7) // 8


def pack_mask(mask: np.ndarray) -> np.ndarray:
    """bool HxW -> uint8 (ceil(H*W/8),), lossless (``np.packbits``, big bit order)."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"pack_mask expects a 2-D HxW mask, got shape {mask.shape}")
    return np.packbits(mask.astype(bool).reshape(-1))


def unpack_mask(packed, height: int, width: int) -> np.ndarray:
    """Inverse of pack_mask; accepts numpy or torch values of any integer dtype."""
    flat = np.asarray(packed).reshape(-1)
    if flat.size != packed_mask_size(height, width):
        raise ValueError(
            f"packed mask has {flat.size} bytes; a {height}x{width} mask needs "
            f"{packed_mask_size(height, width)}"
        )
    bits = np.unpackbits(flat.astype(np.uint8), count=height * width)
    return bits.reshape(height, width).astype(bool)


def ground_truth_features(
    image_size: tuple[int, int] = (224, 224), views: Sequence[View] = BIMANUAL.views
) -> dict[str, dict]:
    """LeRobot ``features`` for HINT-Bench's ground-truth columns (see module doc)."""
    h, w = image_size
    features: dict[str, dict] = {
        SUBTASK_KEY: {"dtype": "int64", "shape": (1,), "names": None},
        TARGET_KEY: {"dtype": "int64", "shape": (1,), "names": None},
    }
    for v in views:
        features[box_key(v)] = {
            "dtype": "float32",
            "shape": (4,),
            "names": ["x1", "y1", "x2", "y2"],
        }
        features[mask_key(v)] = {
            "dtype": "uint8",
            "shape": (packed_mask_size(h, w),),
            "names": None,
        }
    return features


def ee_action_names(sides) -> list[str]:
    """Names of the ee action / ee pose dims, e.g. ``left_x`` ... ``right_gripper``."""
    return [f"{s}_{f}" for s in sides for f in EE_FIELDS]


def hint_features(
    image_size: tuple[int, int] = (224, 224),
    use_videos: bool = True,
    views: Sequence[View] = BIMANUAL.views,
    state_dim: int = 14,
    effort_dim: int = 14,
    action_dim: int = 14,
    ee_pose_dim: int | None = None,
) -> dict[str, dict]:
    """LeRobot ``features`` spec for a dataset with the HINT columns (and the measured
    end effector when ``ee_pose_dim`` is given)."""
    h, w = image_size
    dtype = "video" if use_videos else "image"
    features: dict[str, dict] = {
        image_key(v): {"dtype": dtype, "shape": (h, w, 3), "names": ["height", "width", "channels"]}
        for v in views
    }
    features[STATE_KEY] = {"dtype": "float32", "shape": (state_dim,), "names": None}
    features[EFFORT_KEY] = {"dtype": "float32", "shape": (effort_dim,), "names": None}
    if ee_pose_dim is not None:
        features[EE_POSE_KEY] = {"dtype": "float32", "shape": (ee_pose_dim,), "names": None}
    features["action"] = {"dtype": "float32", "shape": (action_dim,), "names": None}
    features[PATTERN_KEY] = {"dtype": "int64", "shape": (1,), "names": None}
    return features


def video_backend() -> str:
    """torchcodec when it loads on this machine, else pyav (quietly)."""
    try:
        importlib.import_module("torchcodec.decoders")
        return "torchcodec"
    except Exception:  # missing FFmpeg libs raise OSError/RuntimeError, not ImportError
        return "pyav"


def open_dataset(root: str | Path, repo_id: str | None = None, episodes: list[int] | None = None):
    """Open a local LeRobotDataset v3 folder (no hub access)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    if not (root / "meta" / "info.json").is_file():
        raise DatasetSchemaError(
            f"'{root}' is not a LeRobotDataset v3 folder (no meta/info.json). Point --dataset "
            "at the folder that contains meta/, data/ and videos/."
        )
    return LeRobotDataset(
        repo_id or f"local/{root.name}", root=root, episodes=episodes, video_backend=video_backend()
    )


def check_columns(
    features: dict, views: Sequence[View], require_labels: bool = True, require_effort: bool = True
) -> None:
    """Raise DatasetSchemaError listing every missing column and what to do."""
    needed = [image_key(v) for v in views] + [STATE_KEY]
    if require_effort:
        needed.append(EFFORT_KEY)
    if require_labels:
        needed.append(PATTERN_KEY)
    missing = [k for k in needed if k not in features]
    if missing:
        hint = ""
        if PATTERN_KEY in missing:
            hint = (
                f" Add '{PATTERN_KEY}' labels with `hint router annotate --write-dataset` "
                "(auto-annotation) or from your manual segments with `--labels segments.json`."
            )
        present = sorted(k for k in features if not k.startswith(("timestamp", "frame_index")))
        raise DatasetSchemaError(f"dataset is missing {missing}; it has {present}.{hint}")


@dataclass
class EpisodeArrays:
    """The low-dimensional columns of one episode (no images)."""

    episode_index: int
    start: int  # dataset row of frame 0
    state: np.ndarray  # (T, S) float32
    effort: np.ndarray | None  # (T, E) float32
    labels: np.ndarray | None  # (T,) int64

    def __len__(self) -> int:
        return len(self.state)


def read_episodes(
    dataset, vocab: Vocabulary = BIMANUAL, require_labels: bool = True, require_effort: bool = True
) -> list[EpisodeArrays]:
    """State, effort and labels per episode, validated (NaN, label ids, empty)."""
    from hint.patterns.labels import validate_episode_labels

    check_columns(dataset.features, [], require_labels, require_effort)
    hf = dataset.hf_dataset.with_format("numpy")
    episode_col = np.asarray(hf["episode_index"])
    frame_col = np.asarray(hf["frame_index"])
    columns = {STATE_KEY: np.asarray(hf[STATE_KEY], dtype=np.float32)}
    if require_effort:
        columns[EFFORT_KEY] = np.asarray(hf[EFFORT_KEY], dtype=np.float32)
    if require_labels:
        columns[PATTERN_KEY] = np.asarray(hf[PATTERN_KEY]).reshape(-1)
    out = []
    for ep in np.unique(episode_col):
        rows = np.flatnonzero(episode_col == ep)
        rows = rows[np.argsort(frame_col[rows])]
        where = f"episode {int(ep)}"
        if np.any(np.diff(rows) != 1) or np.any(frame_col[rows] != np.arange(len(rows))):
            raise DatasetSchemaError(
                f"{where}: rows are not stored contiguously with frame_index 0..T-1; "
                "rewrite the dataset with LeRobot's tools (one save_episode per episode)"
            )
        for key in (STATE_KEY, EFFORT_KEY):
            if key not in columns:
                continue
            values = columns[key][rows]
            bad = np.argwhere(~np.isfinite(values))
            if bad.size:
                raise DatasetSchemaError(
                    f"{where}: '{key}' has NaN/inf at frame {int(frame_col[rows[bad[0, 0]]])} "
                    f"dim {int(bad[0, 1])} ({len(bad)} values); repair or drop that episode"
                )
        labels = None
        if PATTERN_KEY in columns:
            labels = validate_episode_labels(columns[PATTERN_KEY][rows], vocab, where=where)
        out.append(
            EpisodeArrays(
                episode_index=int(ep),
                start=int(rows[0]),
                state=columns[STATE_KEY][rows],
                effort=columns[EFFORT_KEY][rows] if EFFORT_KEY in columns else None,
                labels=labels,
            )
        )
    if not out:
        raise DatasetSchemaError("dataset has no episodes")
    return out


def to_hwc_uint8(img) -> np.ndarray:
    """An image as LeRobot returns it (CHW float in [0, 1], or HWC uint8) -> HWC uint8."""
    arr = np.asarray(img)
    if arr.ndim == 3 and arr.shape[0] == 3 and arr.shape[-1] != 3:  # CHW float in [0, 1]
        arr = arr.transpose(1, 2, 0)
    if arr.dtype != np.uint8:
        arr = np.rint(np.clip(arr, 0.0, 1.0) * 255.0).astype(np.uint8)
    return np.ascontiguousarray(arr)


def episode_items(dataset, rows) -> list[dict]:
    """``[dataset[i] for i in rows]`` for the (contiguous) rows of one episode, with every
    camera as uint8 HxWx3 and each video decoded in one forward pass instead of a seek
    per frame and view.

    ``dataset[i]`` opens and seeks every view's video for every frame; over a long
    episode that is most of a render's or a frame cache's time. The other columns are
    ``dataset.hf_dataset``'s rows as ``dataset[i]`` returns them, plus ``task``."""
    from lerobot.datasets.video_utils import decode_video_frames

    rows = np.asarray(rows, dtype=np.int64)
    if rows.size == 0:
        return []
    if np.any(np.diff(rows) != 1):
        raise DatasetSchemaError(
            "an episode's rows are not stored contiguously; rewrite the dataset with "
            "LeRobot's tools (one save_episode per episode)"
        )
    hf = dataset.hf_dataset
    batch = hf[int(rows[0]) : int(rows[-1]) + 1]
    items = [{k: v[j] for k, v in batch.items()} for j in range(len(rows))]
    episodes = {int(it["episode_index"]) for it in items}
    if len(episodes) != 1:
        raise ValueError(f"rows span episodes {sorted(episodes)}; pass one episode's rows")
    (ep,) = episodes
    meta = dataset.meta.episodes[ep]
    timestamps = [float(it["timestamp"]) for it in items]
    for key in dataset.meta.video_keys:
        start = float(meta[f"videos/{key}/from_timestamp"])
        frames = decode_video_frames(
            dataset.root / dataset.meta.get_video_file_path(ep, key),
            [start + t for t in timestamps],
            dataset.tolerance_s,
            video_backend(),
            return_uint8=True,
        )  # (T, 3, H, W)
        hwc = frames.permute(0, 2, 3, 1).contiguous().numpy()
        for it, img in zip(items, hwc, strict=True):
            it[key] = img
    for key in dataset.meta.camera_keys:
        if key in dataset.meta.video_keys:
            continue
        for it in items:  # image columns come as CHW float in [0, 1]: the same layout
            it[key] = to_hwc_uint8(it[key])
    tasks = dataset.meta.tasks
    for it in items:
        it["task"] = tasks.iloc[int(it["task_index"])].name
    return items
