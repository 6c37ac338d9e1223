"""Does a trained tiny_vla know where its current target is? Open loop, per camera view.

A run trained with ``--target-loss`` has a readout head that predicts the current
target's box centre in every view (``hint.box.<view>``) from the action queries. This
probe samples frames from a frame cache (the run's own, or another run's cache of data
the policy never saw: ``--cache OTHER_RUN/cache/K``) and reports, per view and per
ground-truth pattern, the median distance in pixels (at the policy's image size) between
the predicted and the true centre. A policy whose head is far off does not localise the
target, whatever its actions do. A run trained with ``--keypoint-target-loss`` also gets
the same table for keypoint 0 of its keypoint CNN, the map that loss supervises.

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/tiny_vla_target_error.py \
        OUT/runs/sorting_base --cache OUT/runs/sorting_base/cache/0
"""

from __future__ import annotations

import numpy as np
import torch

from hint.patterns.vocabulary import BIMANUAL
from tiny_vla_action_error import pattern_labels
from tiny_vla_grasp_error import OpenLoop, sample_frames, sampling_probe


def head_centres(
    probe: OpenLoop, idx: np.ndarray, batch: int = 24
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The target head's and the true target centres, (n, V, 2) in [-1, 1] (NaN: no
    target), and keypoint 0 of every view (None unless trained with --keypoint-target-loss)."""
    head = probe.policy.model.target_head
    if head is None:
        raise SystemExit("this run was trained without --target-loss: it has no target head")
    out = probe.outputs(idx, batch)
    true = out["target_xy"]
    with torch.inference_mode():
        guess = head(torch.from_numpy(out["queries"]).mean(1)).numpy()
    kp0 = out.get("keypoint0") if probe.policy.config.keypoint_target_weight > 0 else None
    return guess.reshape(true.shape), true, kp0


def print_table(title: str, guess: np.ndarray, true: np.ndarray, labels, views, half) -> None:
    """Median px error per ground-truth pattern and view (the mean predictor's in brackets)."""
    err = np.linalg.norm(guess - true, axis=-1) * half  # (n, V), NaN where no target
    # the mean predictor: how far the true centres lie from their own median
    spread = np.linalg.norm(true - np.nanmedian(true, axis=0), axis=-1) * half
    print(title)
    print("| pattern | frames | " + " | ".join(views) + " |")
    print("|---|---:|" + "---:|" * len(views))
    names = {p.id: p.name for p in BIMANUAL.patterns}
    groups = [(f"{p} {names.get(int(p), '?')}", labels == p) for p in np.unique(labels)]
    for name, m in [*groups, ("all", np.ones(len(labels), bool))]:
        cells = []
        for v in range(len(views)):
            e, s = err[m, v], spread[m, v]
            ok = ~np.isnan(e)
            cells.append(f"{np.median(e[ok]):.1f} ({np.median(s[ok]):.1f})" if ok.any() else "-")
        print(f"| {name} | {m.sum()} | " + " | ".join(cells) + " |")


def main() -> None:
    args, probe = sampling_probe(__doc__, 600)
    if probe.frames.target_xy is None:
        raise SystemExit(f"{probe.cache} holds no target boxes (collect with hint bench collect)")
    labels = pattern_labels(probe.cache)
    idx = sample_frames(np.arange(len(labels)), args)
    guess, true, kp0 = head_centres(probe, idx)
    half = probe.policy.config.image_size / 2  # [-1, 1] -> pixels
    views = [c.removeprefix("observation.images.") for c in probe.policy.model.cameras]
    print(
        f"{args.run} on {probe.cache} ({len(idx)} frames; median px at "
        f"{probe.policy.config.image_size} px; in brackets: distance to the median centre)"
    )
    print_table("target head", guess, true, labels[idx], views, half)
    if kp0 is not None:
        print_table("keypoint 0 (--keypoint-target-loss)", kp0, true, labels[idx], views, half)


if __name__ == "__main__":
    main()
