"""How well a trained tiny_vla fits its own demonstrations, by manipulation pattern.

Open loop on the run's training frames (its frame cache), for a random sample of frames:
the error of the moving arm's 1st and 5th chunk action against the demonstration, split
into x-y and height (z), grouped by the ground-truth pattern of the frame (the dataset's
``hint.pattern``). The 5th action is the last one hint's runtime executes before
re-planning. ``ee`` runs only:

    .venv/bin/python benchmarks/tiny_vla_action_error.py OUT/runs/sorting_base

The moving arm is the one whose demonstrated target moves more over the 5 actions.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hint.bench.ik import EE_DIM_PER_ARM
from hint.data.schema import PATTERN_KEY, open_dataset
from hint.patterns.vocabulary import BIMANUAL
from tiny_vla_grasp_error import sample_frames, sampling_probe

STEPS = 5


def pattern_labels(cache: Path) -> np.ndarray:
    """``hint.pattern`` per frame of the dataset the cache was decoded from."""
    root = json.loads((cache / "cache.json").read_text())["dataset"]
    hf = open_dataset(root).hf_dataset.with_format("numpy")
    return np.asarray(hf[PATTERN_KEY]).astype(int).reshape(-1)


def arm_errors(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(n, chunk, A) predicted and demonstrated chunks -> (n, 4) moving-arm errors in
    metres: x-y and |z| at action 1, then at action STEPS."""
    n, arms = len(pred), pred.shape[-1] // EE_DIM_PER_ARM
    p = pred[:, :STEPS].reshape(n, STEPS, arms, EE_DIM_PER_ARM)
    t = true[:, :STEPS].reshape(n, STEPS, arms, EE_DIM_PER_ARM)
    moving = np.linalg.norm(t[:, -1, :, :3] - t[:, 0, :, :3], axis=-1).argmax(1)
    d = (p - t)[np.arange(n), :, moving]  # (n, STEPS, EE_DIM_PER_ARM)
    xy, z = np.linalg.norm(d[..., :2], axis=-1), np.abs(d[..., 2])
    return np.stack([xy[:, 0], z[:, 0], xy[:, -1], z[:, -1]], axis=1)


def main() -> None:
    args, probe = sampling_probe(__doc__, 1200)
    labels = pattern_labels(probe.cache)
    ends = np.asarray(probe.frames.episode_end)
    if len(labels) != len(ends):
        raise SystemExit(f"{probe.cache} has {len(ends)} frames, its dataset {len(labels)}")
    # frames with STEPS demonstrated actions left in their episode (no padded targets)
    pool = np.flatnonzero(np.arange(len(ends)) + STEPS <= ends)
    idx = sample_frames(pool, args)
    pred, true = probe.predict(idx)
    err = arm_errors(pred, true) * 1000
    print(f"{args.run} ({len(idx)} training frames; moving arm, median mm)")
    print("| pattern | frames | x-y, action 1 | z, action 1 | x-y, action 5 | z, action 5 |")
    print("|---|---:|---:|---:|---:|---:|")
    names = {p.id: p.name for p in BIMANUAL.patterns}
    for p in np.unique(labels[idx]):
        m = labels[idx] == p
        cols = " | ".join(f"{v:.1f}" for v in np.median(err[m], axis=0))
        print(f"| {p} {names.get(int(p), '?')} | {m.sum()} | {cols} |")
    cols = " | ".join(f"{v:.1f}" for v in np.median(err, axis=0))
    print(f"| all | {len(idx)} | {cols} |")


if __name__ == "__main__":
    main()
