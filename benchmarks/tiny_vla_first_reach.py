"""Which item a policy reaches for first, closed loop, on HINT-Bench sorting.

For each seed: reset, run the policy (no HINT, as the base row does) for ``--steps``
control steps and track the gripper of the arm the reference plan starts with. Among the
items on that arm's side, the one the gripper came nearest to is its choice. Reported:
how often that is the plan's first item (and the first item of the old outermost-|x|
order, for comparison), and how often the gripper came within ``--reach`` of it. This is
the probe behind docs/bench.md "the reference order":

    MUJOCO_GL=egl .venv/bin/python benchmarks/tiny_vla_first_reach.py checkpoints/tiny_vla_sorting_base
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def first_choice(gripper_xy: np.ndarray, items: dict[str, np.ndarray]) -> tuple[str, dict]:
    """The item the gripper path (T, 2) came nearest to, and each item's closest approach."""
    closest = {n: float(np.linalg.norm(gripper_xy - p, axis=1).min()) for n, p in items.items()}
    return min(closest, key=closest.get), closest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "policy", help="a pretrained_model folder (e.g. checkpoints/tiny_vla_sorting_base)"
    )
    ap.add_argument("--seeds", default="10000-10011", help="first-last seed (10000-10011)")
    ap.add_argument("--setting", default="easy", choices=["easy", "mixed"])
    ap.add_argument("--steps", type=int, default=40, help="control steps from reset (40)")
    ap.add_argument("--reach", type=float, default=0.025, help="reached within, m (0.025)")
    ap.add_argument("--image-size", type=int, default=96)
    args = ap.parse_args()
    lo, hi = (int(s) for s in args.seeds.split("-"))

    from hint.bench.env import HintBenchEnv
    from hint.bench.ik import EE_DIM_PER_ARM
    from hint.data.schema import EE_POSE_KEY
    from hint.runtime.policy import LeRobotPolicy, PolicyInput

    policy = LeRobotPolicy.from_pretrained(args.policy)
    env = HintBenchEnv("sorting", "id", args.setting, action_space="ee", image_size=args.image_size)
    rows = []
    try:
        for seed in range(lo, hi + 1):
            obs, _ = env.reset(seed=seed)
            v = env.variant
            pos = {p.entity.name: np.asarray(p.pos[:2]) for p in v.placements}
            first = v.plan[0]
            side = {s.object: pos[s.object] for s in v.plan if s.arm == first.arm}
            old_first = max(side, key=lambda n: abs(side[n][0]))
            col = 0 if first.arm == "left" else EE_DIM_PER_ARM
            policy.reset()
            path = []
            for _ in range(args.steps):
                inp = PolicyInput(
                    dict(obs["pixels"]),
                    obs["agent_pos"],
                    v.instruction,
                    extras={EE_POSE_KEY: obs["ee_pose"]},
                )
                obs, *_ = env.step(policy.act(inp))
                path.append(np.asarray(obs["ee_pose"][col : col + 2]))
            choice, closest = first_choice(np.stack(path), side)
            rows.append(
                {
                    "seed": seed,
                    "items_on_side": len(side),
                    "choice": choice,
                    "plan_first": first.object,
                    "old_order_first": old_first,
                    "closest_to_plan_first_m": round(closest[first.object], 4),
                }
            )
            print(json.dumps(rows[-1]))
    finally:
        env.close()
    multi = [r for r in rows if r["items_on_side"] > 1]
    reached = sum(r["closest_to_plan_first_m"] < args.reach for r in rows)
    print(
        f"{len(multi)} scenes with two or more items on the first arm's side: nearest to the "
        f"plan's first item in {sum(r['choice'] == r['plan_first'] for r in multi)}, to the old "
        f"order's in {sum(r['choice'] == r['old_order_first'] for r in multi)}. Within "
        f"{args.reach * 100:.1f} cm of the plan's first item: {reached}/{len(rows)}; median "
        f"closest approach "
        f"{np.median([r['closest_to_plan_first_m'] for r in rows]) * 100:.1f} cm."
    )


if __name__ == "__main__":
    main()
