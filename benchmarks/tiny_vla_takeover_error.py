"""How wrong a tiny_vla is at the states it reaches itself, against the expert's own path.

Open loop, like tiny_vla_action_error.py, on two `hint data render --prior` datasets of
the same scenes: a plain collection and a takeover collection (`hint bench collect
--takeover-policy`, whose episodes start where the driving policy left the arms). The
first HEAD frames of each takeover episode are the policy's own states; the rest is
back on the expert's path. Errors are the moving arm's, in mm, at the chunk's 1st and
5th action (the last one hint's runtime executes before re-planning):

    PYTHONPATH=src:benchmarks .venv/bin/python benchmarks/tiny_vla_takeover_error.py \\
        checkpoints/tiny_vla_sorting_base PLAIN.prior TAKEOVER.prior [--episodes 5]

A HINT policy reads the highlighted renders (`hint data render`, no --prior) and gets the
prior: `... checkpoints/tiny_vla_sorting_hint PLAIN.hint TAKEOVER.hint --variant hint`.
With several switches per rollout every expert segment is its own dataset episode, so
"after the switch" is after every switch.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import torch

from hint.policies.tiny_vla.data import WITH_PRIOR, build_cache, inspect_dataset
from tiny_vla_action_error import STEPS, arm_errors
from tiny_vla_grasp_error import OpenLoop


def errors(run: Path, cache: Path, episodes: int, head: int | None) -> np.ndarray:
    """(n, 4) errors on the first ``head`` frames (None: all) of the first ``episodes``."""
    probe = OpenLoop(run, cache)
    ends = np.unique(np.asarray(probe.frames.episode_end))
    starts = np.r_[0, ends[:-1]]
    idx = [
        i
        for s, e in list(zip(starts, ends, strict=True))[:episodes]
        for i in range(s, min(e - STEPS, s + head) if head else e - STEPS)
    ]
    pred, true = probe.predict(np.array(idx))
    return arm_errors(pred, true) * 1000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("policy", type=Path, help="a tiny_vla pretrained_model folder (ee actions)")
    ap.add_argument("plain", type=Path, help="plain collection, rendered with --prior")
    ap.add_argument("takeover", type=Path, help="takeover collection of the same seeds, --prior")
    ap.add_argument("--episodes", type=int, default=5, help="episodes of each (5)")
    ap.add_argument("--head", type=int, default=10, help="frames after the switch (10)")
    ap.add_argument(
        "--variant",
        default="base",
        choices=sorted(WITH_PRIOR),
        help="the policy's training variant: whether it gets the prior (base)",
    )
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp)  # the run layout OpenLoop reads, around the checkpoint
        (run / "checkpoints" / "last").mkdir(parents=True)
        (run / "checkpoints" / "last" / "pretrained_model").symlink_to(args.policy.resolve())
        (run / "train_config.json").write_text(json.dumps({"variant": args.variant}))
        caches = {
            name: build_cache(inspect_dataset(ds), run / f"cache_{name}", 96, progress=False).folder
            for name, ds in (("plain", args.plain), ("takeover", args.takeover))
        }
        rows = [
            ("plain, all frames", "plain", None),
            (f"plain, first {args.head} frames", "plain", args.head),
            ("takeover, all frames", "takeover", None),
            (f"takeover, first {args.head} frames after the switch", "takeover", args.head),
        ]
        print(
            f"{args.policy} ({args.variant}), {args.episodes} episodes each; moving arm, median mm"
        )
        print("| frames | n | x-y a1 | z a1 | x-y a5 | z a5 | x-y a5 p90 |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for label, name, head in rows:
            e = errors(run, caches[name], args.episodes, head)
            med = " | ".join(f"{v:.1f}" for v in np.median(e, axis=0))
            print(f"| {label} | {len(e)} | {med} | {np.percentile(e[:, 2], 90):.1f} |")


if __name__ == "__main__":
    main()
