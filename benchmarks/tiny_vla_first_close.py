"""Where the hand is when it first closes on the first item: a policy against the expert.

A ``pick`` failure after the arm came down (docs/eval.md, "Reaching the first item") is a
close in the wrong place: too high, off to one side, or turned against the object. This
probe runs the closed loop (``hint eval``, one episode per seed; or the scripted expert
on the same scenes with ``expert`` as POLICY) and records, every control step, the plan's
first arm and its object. At the first step whose commanded gripper is below half open
with the hand within 40 mm of the object in x-y, it reports:

- ``z_mm``: the grasp point's measured height above the table (the expert closes as it
  arrives at its grasp height: 29 mm for sorting's items, 40 mm for peg's blocks);
- ``offset_mm``: the hand's x-y offset from the object's centre in the object's frame
  (x: across the fingers, which close along the object's x axis; y: along them);
- ``yaw_err_deg``: the hand's yaw against the nearest one that grips the object: modulo
  90 degrees for a square footprint (peg's blocks: either pair of faces), 180 for an
  elongated one (across its narrow axis), none for a round one (any yaw grips it);
- ``object_yaw_deg``: the object's own yaw then (what the hand's should follow);
- ``lifted``: whether the object rose 2 cm after that close.

    MUJOCO_GL=egl PYTHONPATH=src .venv/bin/python benchmarks/tiny_vla_first_close.py \\
        checkpoints/candidates/tiny_vla_peg_hint_both_layouts --task peg --seeds 10000-10009
    ... benchmarks/tiny_vla_first_close.py expert --task peg --seeds 10000-10009
    ... benchmarks/tiny_vla_first_close.py expert --task sorting --expert-round-grip
"""

from __future__ import annotations

import argparse
import json
import tempfile

import numpy as np

NEAR_M = 0.04
CLOSING = 0.5  # commanded opening below which the gripper counts as closing


def grip_yaw_error(hand_yaw: float, obj_yaw: float, grip_faces: int) -> float | None:
    """Degrees between the hand's world yaw and the nearest yaw that grips the object
    (None: a round one, any yaw grips it). The fingers close along the tool's y axis, so
    an elongated object (``grip_faces`` 2, held across its x axis) is gripped at its yaw
    +-90 degrees (the scripted expert's ``_grasp_yaw``); a square one (4) at any multiple
    of 90 degrees from it."""
    if grip_faces == 0:
        return None
    period = np.pi / 2 if grip_faces == 4 else np.pi
    gripping = obj_yaw + (np.pi / 2 if grip_faces != 4 else 0.0)
    err = (hand_yaw - gripping) % period
    return round(float(np.degrees(min(err, period - err))), 1)


def first_close(log: list[dict]) -> dict:
    """The close summary of one episode's per-step log (see the module docstring)."""
    grip = np.array([r["cmd_grip"] for r in log])
    hand = np.array([r["hand"] for r in log])
    obj = np.array([r["obj"] for r in log])
    d = np.linalg.norm(hand[:, :2] - obj[:, :2], axis=1)
    idx = np.flatnonzero((grip < CLOSING) & (d < NEAR_M))
    if not idx.size:
        return {"closed": False, "min_xy_mm": round(float(d.min()) * 1000, 1)}
    i = int(idx[0])
    c, s = np.cos(log[i]["obj_yaw"]), np.sin(log[i]["obj_yaw"])
    off = hand[i, :2] - obj[i, :2]
    local = (c * off[0] + s * off[1], -s * off[0] + c * off[1])
    yaw_err = grip_yaw_error(log[i]["hand_yaw"], log[i]["obj_yaw"], log[i]["grip_faces"])
    return {
        "closed": True,
        "step": i,
        "z_mm": round(float(hand[i, 2]) * 1000, 1),
        "offset_mm": [round(float(v) * 1000, 1) for v in local],
        "yaw_err_deg": yaw_err,
        "object_yaw_deg": round(float(np.degrees(log[i]["obj_yaw"])), 1),
        "lifted": bool(obj[i:, 2].max() > obj[i, 2] + 0.02),
    }


def step_row(scene, variant, ee_action: np.ndarray) -> dict:
    """What ``first_close`` needs of one control step (before the action is applied)."""
    first = variant.plan[0]
    k = [a.side for a in scene.robot.arms].index(first.arm) * 5
    hand, _ = scene.ee_pose(first.arm)
    ee = scene.ee_state()
    pos, R = scene.entity_pose(first.object)
    return {
        "hand": hand.copy(),
        "hand_yaw": float(ee[k + 3]) + scene.heading(first.arm),
        "cmd_grip": float(ee_action[k + 4]),
        "obj": pos.copy(),
        "obj_yaw": float(np.arctan2(R[1, 0], R[0, 0])),
        "grip_faces": scene.entities[first.object].attrs.get("grip_faces", 2),
    }


def run_expert(
    task: str, split: str, setting: str | None, seed: int, steps: int, config=None
) -> list[dict]:
    from hint.bench.expert import ScriptedExpert
    from hint.bench.robot import ALOHA_VIPERX
    from hint.bench.scene import Scene
    from hint.bench.tasks import TASKS

    variant = TASKS[task]().sample(seed, split, setting)
    scene = Scene(ALOHA_VIPERX, variant.placements)
    scene.step_physics(50)  # as HintBenchEnv.reset
    expert, log = ScriptedExpert(scene, variant, config=config), []
    try:
        for _ in range(steps):
            st = expert.step()
            log.append(step_row(scene, variant, st.ee_action))
            scene.apply_joint_action(st.action)
            scene.step_physics(50)
            if st.done:
                break
    finally:
        scene.close()
    return log


def add_closed_loop_args(ap: argparse.ArgumentParser, task: str, steps: int) -> None:
    """The closed-loop probes' shared options (the scenes, the episode length, the row)."""
    ap.add_argument("--task", default=task, help=f"({task})")
    ap.add_argument("--split", default="id", help="(id)")
    ap.add_argument("--setting", default=None, help="the task's setting (its default)")
    ap.add_argument("--seeds", default="10000-10009", help="first-last seed (10000-10009)")
    ap.add_argument("--steps", type=int, default=steps, help=f"control steps per episode ({steps})")
    ap.add_argument("--no-hint", action="store_true", help="the base row (no highlight/prior)")
    ap.add_argument("--router", default="checkpoints/router")


def eval_argv(args: argparse.Namespace, seed: int, out: str) -> list[str]:
    """``hint eval`` of one episode on one seed with those options, no video."""
    argv = ["eval", "--task", args.task, "--split", args.split, "--episodes", "1"]
    argv += ["--setting", args.setting] if args.setting else []
    argv += ["--seed", str(seed), "--policy", args.policy, "--router", args.router]
    argv += ["--image-size", "96", "--max-steps", str(args.steps), "--workers", "1"]
    return argv + ["--no-video", "--out", out] + (["--no-hint"] if args.no_hint else [])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("policy", help="a pretrained_model folder (an ee policy), or 'expert'")
    add_closed_loop_args(ap, task="peg", steps=150)
    ap.add_argument("--expert-square-grip", action="store_true", help="expert: as collect's")
    ap.add_argument("--expert-round-grip", action="store_true", help="expert: as collect's")
    args = ap.parse_args()
    lo, hi = (int(s) for s in args.seeds.split("-"))

    from hint.bench import env as bench_env
    from hint.cli import main as hint_main

    log: list[dict] = []
    step = bench_env.HintBenchEnv.step

    def recording_step(self, action):
        log.append(step_row(self.scene, self.variant, np.asarray(action, float)))
        return step(self, action)

    bench_env.HintBenchEnv.step = recording_step
    rows = []
    with tempfile.TemporaryDirectory() as out:
        for seed in range(lo, hi + 1):
            log.clear()
            if args.policy == "expert":
                from hint.bench.expert import ExpertConfig

                cfg = ExpertConfig(
                    square_grip=args.expert_square_grip, round_grip=args.expert_round_grip
                )
                log += run_expert(args.task, args.split, args.setting, seed, args.steps, cfg)
            else:
                if hint_main([*eval_argv(args, seed, out), "--action-space", "ee"]):
                    raise SystemExit(f"hint eval failed for seed {seed}")
            rows.append({"seed": seed, **first_close(log)})
            print(json.dumps(rows[-1]), flush=True)
    closed = [r for r in rows if r["closed"]]
    print(
        f"closed near the object: {len(closed)}/{len(rows)}, lifted it: "
        f"{sum(r['lifted'] for r in closed)}/{len(rows)}"
    )
    if closed:
        yaws = [r["yaw_err_deg"] for r in closed if r["yaw_err_deg"] is not None]
        off = np.abs(np.array([r["offset_mm"] for r in closed]))
        print(
            f"median at the close: height {np.median([r['z_mm'] for r in closed]):.1f} mm, "
            f"|offset| across {np.median(off[:, 0]):.1f} / along {np.median(off[:, 1]):.1f} mm, "
            f"yaw error {np.median(yaws):.1f} deg (over the {len(yaws)} not round)"
            if yaws
            else "no yaw error (round objects)"
        )


if __name__ == "__main__":
    main()
