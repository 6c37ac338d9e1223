"""``hint eval``: run HINT-Bench episodes through the closed loop and write the report."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

EPILOG = """\
examples:
  hint eval --task sorting --setting mixed --split id --episodes 5 --out runs/eval
  hint eval --task sorting --setting mixed --episodes 5 --no-hint --out runs/eval   # same seeds
  hint eval --task spelling --split ood --episodes 10 --ablation no_highlight --out runs/eval
  hint eval --task peg --policy outputs/train/act/checkpoints/last/pretrained_model --workers 2 \\
      --out runs/eval
  hint eval --rereport runs/eval/results.json --out runs/eval2

Every episode is written to OUT/trials/... as soon as it ends; a rerun skips
finished episodes and retries crashed ones. Each record holds a digest of the
policy and router checkpoints: a run into an OUT whose episodes of the same
cell and method came from other weights (retrained into the same folder) stops
with an error instead of mixing two models, and so does a report. The report
(OUT/report.md, results.json, plots, videos) covers every trial in OUT, so base
and HINT runs into the same folder are compared side by side.
"""


def add_eval_parser(sub) -> None:
    from hint.runtime.agent import ABLATIONS
    from hint.types import PROMPTS

    p = sub.add_parser(
        "eval",
        help="run HINT-Bench episodes with a policy (with or without HINT) and write the report",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--task", choices=("sorting", "spelling", "peg"), default="sorting")
    p.add_argument("--split", choices=("id", "ood"), default="id")
    p.add_argument("--setting", default=None, help="sorting: easy | mixed (default: easy)")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=0, help="first episode seed (then +1 each)")
    p.add_argument(
        "--policy",
        default="expert",
        help="'expert' (privileged scripted expert: checks the loop, not intent-following), "
        "a LeRobot checkpoint folder (…/pretrained_model), or 'module:factory'",
    )
    p.add_argument("--no-hint", action="store_true", help="the policy alone (the base row)")
    p.add_argument(
        "--ablation",
        action="append",
        default=[],
        choices=ABLATIONS,
        help="HINT ablation (repeatable): " + ", ".join(ABLATIONS),
    )
    p.add_argument(
        "--router", default="oracle", help="'oracle' (simulator ground truth) or a router folder"
    )
    p.add_argument(
        "--plan-patterns",
        action="store_true",
        help="a learned --router chooses only among the pattern families the task's plan can "
        "pass through (no dexterous contact for sorting and spelling); its trials are "
        "reported as their own method, hint@plan-patterns",
    )
    p.add_argument(
        "--prompt",
        choices=PROMPTS,
        default="episode",
        help="what the policy reads: episode (default), the episode's instruction; subtask, "
        "the Task Manager's prompt for the active subtask (the paper's fine-grained subtask "
        "prompts, for a policy trained with `hint train-policy --prompt subtask`); phase, "
        "the prompt of the commitment's role ('pick up the banana', then 'put the banana in "
        "the blue basket'; `hint train-policy --prompt phase`). With "
        "--no-hint the base then runs under the router and Task Manager too, with no "
        "highlight and no prior; its trials are their own method, e.g. base@subtask-prompts "
        "or base@phase-prompts",
    )
    p.add_argument("--planner", choices=("grammar", "oracle"), default="grammar")
    p.add_argument(
        "--perception",
        choices=("oracle", "models"),
        default="oracle",
        help="oracle: simulator segmentation (privileged); models: Grounding DINO + SAM2 "
        "(needs their weights: --grounder / --tracker)",
    )
    p.add_argument("--grounder", default=None, help="Grounding DINO folder or hub id")
    p.add_argument("--tracker", default=None, help="SAM2 folder or hub id")
    p.add_argument("--async-reasoning", action="store_true", help="ground off the control loop")
    p.add_argument(
        "--action-space",
        choices=("joint", "ee"),
        default=None,
        help="what the policy outputs (default: the checkpoint's config says, else joint)",
    )
    p.add_argument(
        "--temporal-ensemble",
        type=float,
        default=None,
        metavar="M",
        help="relative-action tiny_vla only: re-plan every step and execute the mean of every "
        "live chunk's prediction for the step, weighted exp(-M*i) from the oldest (ACT's "
        "temporal ensembling; 0: plain mean). The method is named e.g. 'base@ens0.1'. "
        "Default: execute 5 actions of each chunk, then re-plan",
    )
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--workers", type=int, default=1, help="episodes in parallel processes")
    p.add_argument("--no-video", action="store_true", help="skip the per-episode mp4s")
    p.add_argument(
        "--rerun",
        action="store_true",
        help="also write OUT/rerun/*.rrd recordings (pip install rerun-sdk, or the [rerun] extra)",
    )
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", required=True, help="report folder")
    p.add_argument("--rereport", default=None, help="re-write the report of a results.json")
    p.set_defaults(func=cmd_eval)


def _meta(args, wall_s: float) -> dict:
    from hint.machine import machine_info, machine_line

    return {
        "command": "hint " + " ".join(sys.argv[1:]),
        "machine": machine_line(machine_info(args.device)),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "wall_s": round(wall_s, 1),
    }


def policy_action_space(policy: str) -> str:
    """'ee' or 'joint' from a checkpoint folder's config.json (``action_space``), else joint."""
    config = Path(policy) / "config.json"
    if config.is_file():
        value = json.loads(config.read_text()).get("action_space")
        if value in ("joint", "ee"):
            return value
    return "joint"


def load_trials(out: Path):
    from hint.eval.records import TrialRecord

    files = sorted((out / "trials").rglob("*.json"))
    return [TrialRecord.from_dict(json.loads(f.read_text())) for f in files]


def cmd_eval(args) -> int:
    from hint.eval.report import rereport, write_report
    from hint.eval.runner import EvalConfig, run_eval
    from hint.types import prompt_from_plan

    out = Path(args.out)
    if args.rereport:
        path = rereport(args.rereport, out)
        print(f"report: {path}")
        return 0
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.no_hint and args.ablation:
        raise ValueError("--ablation needs HINT; drop --no-hint")
    routed = not args.no_hint or prompt_from_plan(args.prompt)  # the router runs
    if args.plan_patterns and (not routed or args.router == "oracle"):
        raise ValueError(
            "--plan-patterns restricts a learned router: give --router FOLDER, without "
            "--no-hint (or with --prompt subtask / phase)"
        )
    if _missing_local_path(args.policy):  # else every trial would crash on it
        raise ValueError(
            f"--policy {args.policy}: no such folder; train it first (hint train-policy) or "
            "check the path"
        )
    cfg = EvalConfig(
        task=args.task,
        split=args.split,
        setting=args.setting,
        episodes=args.episodes,
        seed=args.seed,
        policy=args.policy,
        hint=not args.no_hint,
        ablations=tuple(args.ablation),
        router=args.router,
        planner=args.planner,
        perception=args.perception,
        grounder_path=args.grounder,
        tracker_path=args.tracker,
        async_reasoning=args.async_reasoning,
        action_space=args.action_space or policy_action_space(args.policy),
        image_size=args.image_size,
        max_steps=args.max_steps,
        device=args.device,
        video=not args.no_video,
        rerun=args.rerun,
        temporal_ensemble=args.temporal_ensemble,
        plan_patterns=args.plan_patterns,
        prompt=args.prompt,
    )
    if cfg.rerun:  # fail before any episode runs, with the install hint
        from hint.eval.rerun_log import import_rerun

        try:
            import_rerun()
        except ImportError as e:
            raise ValueError(str(e)) from e
    t0 = time.perf_counter()
    records = run_eval(cfg, out, workers=args.workers)
    failed = [r for r in records if r.error]
    done = sum(r.full_success for r in records)
    print(f"{cfg.method}: {done}/{len(records)} full successes ({len(failed)} crashed)")
    report = write_report(load_trials(out), out, _meta(args, time.perf_counter() - t0))
    print(f"report: {report}")
    if cfg.video:
        print(f"videos: {out / 'videos'}")
    if failed:  # kept as failed trials in the report, but the command did not succeed
        first = failed[0].error.splitlines()[0] if failed[0].error else "?"
        print(
            f"hint eval: {len(failed)} of {len(records)} trials crashed (seed {failed[0].seed}: "
            f"{first}); fix the cause and rerun the same command to retry them",
            file=sys.stderr,
        )
        return 1
    return 0


def _missing_local_path(policy: str) -> bool:
    """A policy given as a local path (absolute, ./, or nested folders) that does not exist;
    hub ids (``user/name``) and ``module:function`` specs are left to the loader."""
    if ":" in policy or Path(policy).exists():
        return False
    return Path(policy).is_absolute() or policy.startswith(".") or policy.count("/") > 1
