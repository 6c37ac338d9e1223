"""HINT-Bench speed on CPU: observation rendering, env steps, demonstration collection.

Measures, at 224x224 by default:
- one 3-view observation: RGB + segmentation render of global/left_wrist/right_wrist;
- one env step at 10 Hz (50 physics steps at 500 Hz + judge), joint actions, with
  and without rendering the observation;
- collecting one 4-item sorting episode with `hint bench collect` (expert, rendering,
  masks, LeRobotDataset writing and video encoding), frames/s and seconds.

Writes the table into benchmarks/README.md between the BENCH markers.

    .venv/bin/python benchmarks/bench_speed.py [--image-size 224] [--repeats 100]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from readme_table import cpu_name, write_section

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    from hint.bench.collect import CollectConfig, collect
    from hint.bench.env import HintBenchEnv
    from hint.bench.expert import ScriptedExpert
    from hint.bench.scene import VIEWS

    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--image-size", type=int, default=224)
    ap.add_argument("--repeats", type=int, default=100)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()

    env = HintBenchEnv(task="sorting", image_size=args.image_size, ground_truth=True)
    env.reset(seed=0)
    expert = ScriptedExpert(env.scene, env.variant, dt=env.dt)
    for _ in range(30):  # arms mid-motion, objects in view
        env.step(expert.step().action)
    sc = env.scene
    sc.render(VIEWS, segmentation=True)  # warm-up (GL context)

    def timed(fn, n):
        ms = []
        for _ in range(n):
            t = time.perf_counter()
            fn()
            ms.append((time.perf_counter() - t) * 1e3)
        return float(np.median(ms)), float(np.percentile(ms, 95))

    rows = {}
    rows["3-view observation: RGB + segmentation"] = timed(
        lambda: sc.render(VIEWS, segmentation=True), args.repeats
    )
    rows["3-view observation: RGB only"] = timed(
        lambda: sc.render(VIEWS, segmentation=False), args.repeats
    )
    action = expert.step().action

    def physics_step():
        sc.apply_joint_action(action)
        sc.step_physics(env.substeps)
        env.judge.update()

    rows["env step physics + judge (50 x 2 ms)"] = timed(physics_step, args.repeats)
    env.ground_truth = False
    rows["env.step (physics + RGB observation)"] = timed(lambda: env.step(action), args.repeats)
    env.close()

    tmp = Path(tempfile.mkdtemp())
    try:
        t = time.perf_counter()
        cfg = CollectConfig(
            task="sorting",
            split="id",
            setting="easy",
            episodes=1,
            seed=0,
            image_size=args.image_size,
        )
        collect(tmp / "ds", cfg, progress=False)
        secs = time.perf_counter() - t
        import json

        frames = json.loads(
            (tmp / "ds" / "meta" / "hint_episodes.jsonl").read_text().splitlines()[0]
        )["frames"]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    load = os.getloadavg()[0]
    lines = [
        f"Machine: {cpu_name()}, {os.cpu_count()} cores, MUJOCO_GL={os.environ['MUJOCO_GL']}, "
        f"{args.image_size} px, load average {load:.1f} at the end, {time.strftime('%Y-%m-%d')}.",
        "",
        "| what | median ms | p95 ms | vs goal |",
        "|---|---|---|---|",
    ]
    for name, (med, p95) in rows.items():
        goal = f"{med / 60:.2f}x of 60 ms" if name.startswith("3-view observation: RGB +") else ""
        lines.append(f"| {name} | {med:.1f} | {p95:.1f} | {goal} |")
    lines += [
        "",
        f"Collecting one 4-item sorting episode ({frames} frames, expert + render + masks + "
        f"LeRobotDataset with video encoding): {secs:.1f} s, {frames / secs:.1f} frames/s "
        f"({secs / 60:.2f}x of the 60 s goal).",
    ]
    table = "\n".join(lines)
    print(table)
    if not args.no_write:
        write_section(
            "BENCH",
            table,
            intro="## HINT-Bench speed (CPU)\n\n`.venv/bin/python benchmarks/bench_speed.py`. Goals on "
            "the 2-core CPU: a 3-view observation (render + segmentation) <= 60 ms, one 4-item "
            "sorting episode collected in <= 60 s.\n\n",
        )


if __name__ == "__main__":
    main()
