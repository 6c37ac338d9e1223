"""Where a policy first descends on easy sorting, against where its first item lies.

Closed loop through ``hint eval`` (router, oracle perception; HINT unless ``--no-hint``),
one episode per seed, ``--steps`` control steps. Every IK solve's end-effector target is
recorded (one per control step: the commanded pose); the lowest commanded point of the
plan's first arm is where it went down for the first item. Reported per seed and as the
slope of the descent point on the item's position, per axis (1: follows the item, 0:
ignores it). This is the probe behind docs/tiny_vla.md "The reach ignores x":

    MUJOCO_GL=egl PYTHONPATH=src .venv/bin/python benchmarks/tiny_vla_descent_point.py \
        checkpoints/tiny_vla_sorting_hint --seeds 10000-10019
"""

from __future__ import annotations

import argparse
import json
import tempfile

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("policy", help="a pretrained_model folder")
    ap.add_argument("--seeds", default="10000-10019", help="first-last seed (10000-10019)")
    ap.add_argument("--steps", type=int, default=40, help="control steps per episode (40)")
    ap.add_argument("--no-hint", action="store_true", help="the base row (no highlight/prior)")
    ap.add_argument("--router", default="checkpoints/router")
    args = ap.parse_args()
    lo, hi = (int(s) for s in args.seeds.split("-"))

    from hint.bench import ik
    from hint.bench.tasks import SortingTask
    from hint.cli import main as hint_main

    commanded: list[dict[str, np.ndarray]] = []
    solve = ik.EndEffectorIK.solve

    def recording_solve(self, targets):
        commanded.append({s: np.asarray(t[0], float).copy() for s, t in targets.items()})
        return solve(self, targets)

    ik.EndEffectorIK.solve = recording_solve
    task, rows = SortingTask(), []
    with tempfile.TemporaryDirectory() as out:
        for seed in range(lo, hi + 1):
            commanded.clear()
            argv = ["eval", "--task", "sorting", "--split", "id", "--setting", "easy"]
            argv += ["--episodes", "1", "--seed", str(seed), "--policy", args.policy]
            argv += ["--router", args.router, "--image-size", "96", "--max-steps", str(args.steps)]
            argv += ["--workers", "1", "--no-video", "--out", out]
            hint_main(argv + (["--no-hint"] if args.no_hint else []))
            v = task.sample(seed, "id", "easy")
            first = v.plan[0]
            item = {p.entity.name: np.asarray(p.pos[:2]) for p in v.placements}[first.object]
            path = np.stack([c[first.arm] for c in commanded])
            low = int(np.argmin(path[:, 2]))
            rows.append(
                {
                    "seed": seed,
                    "arm": first.arm,
                    "item_xy": item.round(3).tolist(),
                    "descent_xy": path[low, :2].round(3).tolist(),
                    "descent_z": round(float(path[low, 2]), 3),
                    "step": low,
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    item = np.array([r["item_xy"] for r in rows])
    down = np.array([r["descent_xy"] for r in rows])
    for k, axis in enumerate("xy"):
        slope = np.polyfit(item[:, k], down[:, k], 1)[0]
        err = np.median(np.abs(down[:, k] - item[:, k])) * 1000
        print(
            f"{axis}: slope {slope:.2f}, items spread {item[:, k].std() * 1000:.0f} mm (std), "
            f"descents {down[:, k].std() * 1000:.0f} mm, median |descent - item| {err:.0f} mm"
        )


if __name__ == "__main__":
    main()
