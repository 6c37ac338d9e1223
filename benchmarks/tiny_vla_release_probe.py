"""Why grasped objects end up elsewhere: a policy's let-go's against its slips.

docs/results.md's "Where grasped objects went" counts releases *elsewhere* (dropped,
slipped, let go beside the goal) without saying which. This probe runs the closed loop
(``hint eval``, one episode per seed) and, every control step, records each arm's
commanded and measured gripper opening, its hand, and every movable object. For each
pick-release cycle the judge reports (hint.bench.scoring) it prints one row:

- ``kind``: ``opened`` when the commanded opening rose above half in the 3 steps
  before the judge saw both fingers leave the object (the policy let go), ``slipped`` when
  the command stayed closed (the object left a closed hand), ``held`` when never released;
- ``place``: where it came to rest (its own goal, another receptacle, or None: elsewhere);
- ``goal_mm``: the object's x-y distance then from its own goal's footprint (0: over it);
- ``height_mm``: the object's centre above the table at the release;
- ``held_s``: seconds from grasp to release; ``grip``: the measured opening at the release
  (a closed hand on nothing reads near 0; on an object, its width);
- at the grasp: ``offset_mm``, the hand's x-y offset from the object's centre in the
  object's frame (x: across an elongated one, y: along it), and ``yaw_err_deg``, the
  hand's yaw against the nearest yaw that grips it (tiny_vla_first_close.grip_yaw_error;
  None for a round object);

then a summary by kind and by object. Cheap (the closed loop's own cost):

    MUJOCO_GL=egl PYTHONPATH=src .venv/bin/python benchmarks/tiny_vla_release_probe.py \\
        checkpoints/tiny_vla_sorting_hint --setting easy --seeds 10000-10019
"""

from __future__ import annotations

import argparse
import collections
import json
import tempfile

import numpy as np

from tiny_vla_first_close import add_closed_loop_args, eval_argv, grip_yaw_error

OPEN = 0.5  # commanded opening above which the policy counts as letting go
CONTROL_HZ = 10  # HINT-Bench control steps per second (docs/bench.md)


def footprint_distance(xy: np.ndarray, centre: np.ndarray, half: float) -> float:
    """x-y distance from a point to a square footprint (0 inside)."""
    d = np.maximum(np.abs(np.asarray(xy) - np.asarray(centre)) - half, 0.0)
    return float(np.linalg.norm(d))


def classify(log: list[dict], cycle: dict, window: int = 3) -> str:
    """``opened`` / ``slipped`` / ``held`` for one judge cycle over the per-step log."""
    t = cycle.get("t_release")
    if t is None:
        return "held"
    lo = max(0, t - window)
    cmds = [log[i]["cmd_grip"][cycle["arm"]] for i in range(lo, min(t + 1, len(log)))]
    return "opened" if cmds and max(cmds) > OPEN else "slipped"


def grasp_geometry(step: dict, obj: str, arm: str) -> dict:
    """The hand against the object at one step: x-y offset in the object's frame and yaw
    error against the nearest gripping yaw (tiny_vla_first_close.grip_yaw_error)."""
    yaw = step["obj_yaw"][obj]
    c, s = np.cos(yaw), np.sin(yaw)
    off = step["hand"][arm][:2] - step["obj"][obj][:2]
    local = (c * off[0] + s * off[1], -s * off[0] + c * off[1])
    err = grip_yaw_error(step["hand_yaw"][arm], yaw, step["grip_faces"][obj])
    return {"offset_mm": [round(float(v) * 1000, 1) for v in local], "yaw_err_deg": err}


def release_rows(log: list[dict], cycles: list[dict], plan: list[dict], goals: dict) -> list:
    """One row per cycle (see the module docstring)."""
    goal_of = {p["object"]: p["goal"] for p in plan}
    rows = []
    for c in cycles:
        kind = classify(log, c)
        t = c.get("t_release")
        i = min(t if t is not None else len(log) - 1, len(log) - 1)
        pos = log[i]["obj"][c["object"]]
        goal = goal_of.get(c["object"])
        row = {
            "object": c["object"],
            "arm": c["arm"],
            "kind": kind,
            "place": c.get("place"),
            "own_goal": goal,
            "held_s": round(((t if t is not None else len(log)) - c["t_grasp"]) / CONTROL_HZ, 1),
            "height_mm": round(float(pos[2]) * 1000, 1),
            "grip": round(float(log[i]["grip"][c["arm"]]), 3),
        }
        g = max(0, min(c["t_grasp"] - 1, len(log) - 1))  # the step that closed on it
        row |= grasp_geometry(log[g], c["object"], c["arm"])
        if goal in goals:
            centre, half = goals[goal]
            row["goal_mm"] = round(footprint_distance(pos[:2], centre, half) * 1000, 1)
        rows.append(row)
    return rows


def where(row: dict) -> str:
    """own (its goal), other (another receptacle) or elsewhere."""
    if row["place"] is None:
        return "elsewhere"
    return "own" if row["place"] == row["own_goal"] else "other"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("policy", help="a pretrained_model folder (an ee policy)")
    add_closed_loop_args(ap, task="sorting", steps=500)
    ap.add_argument("--extra", nargs=argparse.REMAINDER, default=[], help="more hint eval args")
    args = ap.parse_args()
    lo, hi = (int(s) for s in args.seeds.split("-"))

    from hint.bench import env as bench_env
    from hint.cli import main as hint_main

    log: list[dict] = []
    ends: list = []
    step = bench_env.HintBenchEnv.step

    def recording_step(self, action):
        sc = self.scene
        sides = [a.side for a in sc.robot.arms]
        ee = sc.ee_state()
        act = np.asarray(action, float)
        out = step(self, action)
        movable = [n for n, e in sc.entities.items() if e.movable]
        poses = {n: sc.entity_pose(n) for n in movable}
        log.append(
            {
                "cmd_grip": {s: float(act[5 * k + 4]) for k, s in enumerate(sides)},
                "grip": {s: float(ee[5 * k + 4]) for k, s in enumerate(sides)},
                "hand": {s: sc.ee_pose(s)[0] for s in sides},
                "hand_yaw": {s: float(ee[5 * k + 3]) + sc.heading(s) for k, s in enumerate(sides)},
                "obj": {n: sc.entity_center(n) for n in movable},
                "obj_yaw": {n: float(np.arctan2(R[1, 0], R[0, 0])) for n, (_, R) in poses.items()},
                "grip_faces": {n: sc.entities[n].attrs.get("grip_faces", 2) for n in movable},
            }
        )
        goals = {
            n: (sc.entity_pose(n)[0][:2], e.attrs["half"])
            for n, e in sc.entities.items()
            if "half" in e.attrs and not e.movable
        }
        ends[:] = [self.judge.cycles, self.variant.plan, goals]
        return out

    bench_env.HintBenchEnv.step = recording_step
    rows = []
    with tempfile.TemporaryDirectory() as out:
        for seed in range(lo, hi + 1):
            log.clear()
            if hint_main(eval_argv(args, seed, out) + args.extra):
                raise SystemExit(f"hint eval failed for seed {seed}")
            cycles, plan, goals = ends
            plan = [{"object": p.object, "goal": p.goal} for p in plan]
            cyc = [c.__dict__.copy() for c in cycles]
            for r in release_rows(log, cyc, plan, goals):
                rows.append({"seed": seed, **r})
                print(json.dumps(rows[-1]), flush=True)
    by_kind = collections.Counter((r["kind"], where(r)) for r in rows)
    print("cycles by (kind, where):", dict(sorted(by_kind.items())))
    by_obj = collections.defaultdict(collections.Counter)
    for r in rows:
        by_obj[r["object"].split("_")[0]][r["kind"] if r["place"] is None else "in"] += 1
    for name, c in sorted(by_obj.items()):
        print(f"  {name}: {dict(c)}")
    away = [r for r in rows if r["place"] is None and "goal_mm" in r]
    if away:
        for kind in ("opened", "slipped"):
            d = [r["goal_mm"] for r in away if r["kind"] == kind]
            h = [r["height_mm"] for r in away if r["kind"] == kind]
            if d:
                print(
                    f"elsewhere, {kind}: {len(d)}; median from own goal {np.median(d):.0f} mm, "
                    f"height at release {np.median(h):.0f} mm"
                )


if __name__ == "__main__":
    main()
