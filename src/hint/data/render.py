"""Offline renderer: a LeRobotDataset with HINT ground truth -> a policy-training copy.

For every frame, the views routed by the ground-truth pattern (``hint.pattern``
through the vocabulary) get the target highlight from ``hint.mask.<view>``, and
every view gets a prior column ``hint.prior.<view>`` (float32, grid*grid; zeros
on non-routed views). These are the functions the online loop calls
(``hint.injection.highlight.highlight`` and ``hint.injection.prior.view_priors``),
so what a policy is trained on is what it is shown at deployment (the paper's
train-test symmetry). Every other column is copied as is.

The input is only read. The output is written episode by episode and finalised
every ``FINALIZE_EVERY_S`` (and at the end); after each finalize the output's files
are recorded (``meta/hint_render_checkpoint.json``; ``hint.data.checkpoint``), so a
run interrupted in any way, a kill included, loses at most the work since then: the
next run removes what was written after the checkpoint and resumes after its last
episode (the job's options are kept in ``meta/hint_render_job.json``). At the end the
frame and episode counts are checked against the input. (Parts merged with LeRobot's
``aggregate_datasets`` were tried first: its pandas round trip turns the NaN of
``hint.box.<view>`` into nulls that the dataset then cannot load.)
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from hint.data import checkpoint
from hint.data.schema import (
    PATTERN_KEY,
    DatasetSchemaError,
    episode_items,
    image_key,
    mask_key,
    open_dataset,
    to_hwc_uint8,
    unpack_mask,
)
from hint.injection.adapters.base import PRIOR_PREFIX
from hint.injection.highlight import HighlightStyle
from hint.injection.prior import view_priors
from hint.patterns.vocabulary import BIMANUAL, Vocabulary

MARKER = "hint_render.json"  # in meta/ of a finished output
_DEFAULT_COLUMNS = {"index", "episode_index", "frame_index", "timestamp", "task_index"}


def prior_key(view) -> str:
    return PRIOR_PREFIX + str(view)


@dataclass(frozen=True)
class RenderOptions:
    highlight: bool = True
    prior: bool = True
    grid: int = 16
    letterbox: int | None = None  # policy input size for letterboxed priors (pi0.5 pads)
    style: HighlightStyle = field(default_factory=HighlightStyle)

    def __post_init__(self) -> None:
        if not (self.highlight or self.prior):
            raise ValueError("nothing to render: enable highlight and/or prior")
        if self.grid < 1:
            raise ValueError("grid must be >= 1")

    def key(self) -> dict:
        d = asdict(self)
        d["style"] = self.style.to_dict()
        return json.loads(json.dumps(d))  # tuples -> lists, as read back from JSON


def same_job(recorded: dict, job: dict) -> bool:
    """Whether a recorded render job is ``job``: a prior-only render's style draws nothing,
    and a style recorded before ``contour_reference`` existed is read as it was meant."""

    def norm(j: dict) -> dict:
        j = json.loads(json.dumps(j))
        o = j.get("options", {})
        if not o.get("highlight", True):
            o.pop("style", None)
        elif "style" in o:
            o["style"] = HighlightStyle.from_dict(o["style"]).to_dict()
        return j

    return norm(recorded) == norm(job)


def _views(features: dict, vocab: Vocabulary) -> list[str]:
    views = [str(v) for v in vocab.views if image_key(v) in features]
    missing = [mask_key(v) for v in views if mask_key(v) not in features]
    if PATTERN_KEY not in features:
        missing.insert(0, PATTERN_KEY)
    if missing or not views:
        raise DatasetSchemaError(
            f"render needs HINT ground truth: missing {missing or ['observation.images.<view>']}. "
            "HINT-Bench (`hint bench collect`) writes these columns."
        )
    return views


def output_features(features: dict, views: list[str], opts: RenderOptions) -> dict:
    out = {}
    for key, ft in features.items():
        if key in _DEFAULT_COLUMNS:
            continue
        out[key] = {"dtype": ft["dtype"], "shape": tuple(ft["shape"]), "names": ft.get("names")}
    if opts.prior:
        for v in views:
            if prior_key(v) in out:
                raise DatasetSchemaError(
                    f"input already has '{prior_key(v)}'; render from the source"
                )
            out[prior_key(v)] = {"dtype": "float32", "shape": (opts.grid**2,), "names": None}
    return out


def render_frame(item: dict, features: dict, views: list[str], opts: RenderOptions, vocab):
    """One LeRobot item (as ``dataset[i]`` or ``episode_items`` returns it) -> a frame dict
    for ``add_frame``."""
    label = int(np.asarray(item[PATTERN_KEY]).reshape(-1)[0])
    routed = [str(v) for v in vocab.routed_views(label)]
    frame, masks = {}, {}
    for key, ft in features.items():
        if key in _DEFAULT_COLUMNS or key.startswith(PRIOR_PREFIX):
            continue
        value = item[key]
        if ft["dtype"] in ("video", "image"):
            frame[key] = to_hwc_uint8(value)
        else:
            frame[key] = np.asarray(value).astype(ft["dtype"]).reshape(ft["shape"])
    for v in views:
        h, w = features[image_key(v)]["shape"][:2]
        masks[v] = unpack_mask(item[mask_key(v)], h, w)
        if opts.highlight and v in routed:
            frame[image_key(v)] = opts.style.apply(frame[image_key(v)], masks[v])
    if opts.prior:
        size = None if opts.letterbox is None else (opts.letterbox, opts.letterbox)
        for v, p in view_priors(masks, routed, grid=opts.grid, letterbox=size).items():
            frame[prior_key(v)] = p
    frame["task"] = item["task"]
    return frame


JOB_FILE = "hint_render_job.json"  # in meta/ while a render is in progress
# in meta/ while a render is in progress: the output as it was at the last finalize
CHECKPOINT_FILE = "hint_render_checkpoint.json"
# how often the output is finalised (hint.data.checkpoint says why not after every episode)
FINALIZE_EVERY_S = checkpoint.FINALIZE_EVERY_S


def _write_checkpoint(root: Path, episodes: int) -> None:
    checkpoint.write_checkpoint(root, CHECKPOINT_FILE, episodes)


def _roll_back(root: Path) -> int:
    """Return an unfinished output to its last checkpoint; returns the episodes it holds."""
    done = checkpoint.roll_back(root, CHECKPOINT_FILE, keep=(f"meta/{JOB_FILE}",))
    if done is None:  # killed before its first finalize: nothing in it is kept
        shutil.rmtree(root)
        return 0
    return done


def _open_output(src, out_root: Path, feats, job):
    """The output dataset, resumed after its last finalised episode or created."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    repo_id = f"local/{out_root.name}"
    if (out_root / "meta" / "info.json").is_file():
        return LeRobotDataset.resume(repo_id, root=out_root)
    out = LeRobotDataset.create(
        repo_id,
        fps=src.fps,
        features=feats,
        root=out_root,
        robot_type=src.meta.robot_type,
        use_videos=any(ft["dtype"] == "video" for ft in feats.values()),
    )
    (out_root / "meta" / JOB_FILE).write_text(json.dumps(job))
    return out


def render_dataset(
    in_root: str | Path,
    out_root: str | Path,
    opts: RenderOptions | None = None,
    vocab: Vocabulary = BIMANUAL,
    progress: bool = True,
) -> Path:
    """Render ``in_root`` into a new dataset at ``out_root`` (resumable; see module doc)."""
    opts = opts or RenderOptions()
    in_root, out_root = Path(in_root).resolve(), Path(out_root).resolve()
    if out_root == in_root or in_root in out_root.parents:
        raise ValueError(f"--out must be outside the input dataset ({in_root})")
    src = open_dataset(in_root)
    views = _views(src.features, vocab)
    feats = output_features(src.features, views, opts)
    job = {"source": str(in_root), "options": opts.key()}

    done_marker = out_root / "meta" / MARKER
    if done_marker.is_file():
        if same_job(json.loads(done_marker.read_text()).get("job", {}), job):
            return out_root  # already rendered with these options
        raise FileExistsError(f"'{out_root}' holds a different render; choose another --out")
    episodes = sorted(
        int(e) for e in np.unique(src.hf_dataset.with_format("numpy")["episode_index"])
    )
    done = 0
    if out_root.exists():
        job_file = out_root / "meta" / JOB_FILE
        if not job_file.is_file():
            raise FileExistsError(f"'{out_root}' already exists; choose another --out")
        if not same_job(json.loads(job_file.read_text()), job):
            raise FileExistsError(
                f"'{out_root}' is an unfinished render with other options; delete it or use them"
            )
        done = _roll_back(out_root)
    ep_index = np.asarray(src.hf_dataset.with_format("numpy")["episode_index"])
    todo = episodes[done:]
    remaining = int(np.isin(ep_index, todo).sum())
    out, since = None, 0.0
    with tqdm(total=remaining, desc="render frames", unit="frame", disable=not progress) as bar:
        for k, ep in enumerate(todo, start=1):
            if out is None:
                out, since = _open_output(src, out_root, feats, job), time.monotonic()
            for item in episode_items(src, np.flatnonzero(ep_index == ep)):
                out.add_frame(render_frame(item, src.features, views, opts, vocab))
                bar.update(1)
            out.save_episode()
            if k == len(todo) or time.monotonic() - since >= FINALIZE_EVERY_S:
                out.finalize()
                out = None
                _write_checkpoint(out_root, done + k)

    result = open_dataset(out_root)
    if (result.num_frames, result.num_episodes) != (src.num_frames, src.num_episodes):
        raise RuntimeError(
            f"rendered {result.num_frames} frames / {result.num_episodes} episodes, the input has "
            f"{src.num_frames} / {src.num_episodes}"
        )
    done_marker.write_text(json.dumps({"job": job, "frames": int(result.num_frames)}))
    (out_root / "meta" / JOB_FILE).unlink(missing_ok=True)
    (out_root / "meta" / CHECKPOINT_FILE).unlink(missing_ok=True)
    return out_root
