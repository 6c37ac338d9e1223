"""`hint bench ...`: collect demonstrations, render scenes, check the experts."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _common(p: argparse.ArgumentParser) -> None:
    from hint.bench.tasks import TASKS

    p.add_argument("--task", required=True, choices=sorted(TASKS), help="HINT-Bench task")
    p.add_argument(
        "--split", default="id", choices=["id", "ood"], help="variant split (default: id)"
    )
    p.add_argument("--setting", default=None, help="task setting, e.g. sorting: easy | mixed")
    p.add_argument("--image-size", type=int, default=224, help="camera images are SIZE x SIZE")


def cmd_collect(args) -> int:
    from hint.bench.action_noise import ActionNoise
    from hint.bench.collect import CollectConfig, collect
    from hint.bench.takeover import Takeover

    xy, z, yaw = args.action_noise
    if args.takeover_policy is None and args.takeover_switches != 1:
        raise SystemExit("hint bench collect: --takeover-switches needs --takeover-policy CKPT")
    try:
        takeover = Takeover(
            args.takeover_policy,
            tuple(args.takeover_steps),
            switches=args.takeover_switches,
            expert_steps=tuple(args.takeover_expert_steps),
        )
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"hint bench collect: {e}") from None
    episodes = args.episodes
    if episodes is None:
        episodes = len(args.seeds) if args.seeds else 10
    try:
        cfg = CollectConfig(
            task=args.task,
            split=args.split,
            setting=args.setting,
            episodes=episodes,
            seed=args.seed,
            seeds=tuple(args.seeds) if args.seeds is not None else None,
            image_size=args.image_size,
            action_space=args.action_space,
            noise=ActionNoise(
                xy,
                z,
                yaw,
                args.action_noise_tau,
                contact_tau=args.action_noise_contact_tau,
                free_move_xy=args.action_noise_free_move_xy,
            ),
            takeover=takeover,
            expert=_expert_config(args),
        )
    except ValueError as e:
        raise SystemExit(f"hint bench collect: {e}") from None
    if args.workers < 1:
        raise SystemExit(f"hint bench collect: --workers must be >= 1, got {args.workers}")
    summary = collect(args.out, cfg, workers=args.workers)
    print(
        f"{summary['episodes']} episodes in {summary['root']} "
        f"({summary['failed_this_run']} failed expert runs skipped; see meta/hint_episodes.jsonl)"
    )
    return 0


def cmd_render(args) -> int:
    from hint.bench.render import render_views, save_render

    strip, info = render_views(
        args.task, args.split, args.seed, args.setting, args.image_size, args.step, args.mask
    )
    caption = f"{args.task}/{args.split} seed {args.seed}: {info['instruction']}"
    path = save_render(args.out, strip, caption if args.caption else None)
    print(f"wrote {path} (global | left_wrist | right_wrist); target: {info['target']}")
    return 0


def cmd_check_expert(args) -> int:
    from hint.bench.experts_check import check_expert

    try:
        config = _expert_config(args)
    except ValueError as e:
        raise SystemExit(f"hint bench check-expert: {e}") from None
    report = check_expert(
        args.task,
        args.split,
        args.setting,
        range(args.seed, args.seed + args.seeds),
        config=config,
    )
    line = (
        f"{args.task}/{args.split}/{report['setting']}: expert succeeded on "
        f"{report['successes']}/{report['episodes']} seeds ({100 * report['success_rate']:.1f}%)"
    )
    print(line)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(report, indent=1))
    return 0


def _expert_config(args):
    """The ExpertConfig of `_expert_options`' flags (collect, check-expert)."""
    from hint.bench.expert import ExpertConfig

    return ExpertConfig(
        align_s=args.expert_align_s,
        square_grip=args.expert_square_grip,
        round_grip=args.expert_round_grip,
    )


def _expert_options(p) -> None:
    p.add_argument(
        "--expert-align-s",
        type=float,
        default=0.0,
        metavar="S",
        help="the expert reaches each object with the wrist pointing along the arm and, "
        "above it, spends S seconds turning it to the grasp yaw (a pre_contact move, seen "
        "by the wrist camera) before it descends; 0 turns it during the reach, where the "
        "object's orientation is a few pixels of the overhead view (default: 0)",
    )
    p.add_argument(
        "--expert-square-grip",
        action="store_true",
        help="the expert takes a square block (peg's holed blocks, spelling's letter cubes, "
        "sorting's grapes and bell pepper) across whichever pair of faces lies nearest the "
        "arm's direction, a wrist turn of at most 45 degrees, instead of always across the "
        "block's x axis (up to 90 degrees, in either direction near the middle of the "
        "blocks' turn range)",
    )
    p.add_argument(
        "--expert-round-grip",
        action="store_true",
        help="the expert takes a round item (sorting's apple, orange, pear, broccoli, ...) "
        "with the wrist as it approaches, pointing along the arm, instead of turning it to "
        "grip across the item's x axis, a yaw set by how the item happens to lie, which its "
        "picture does not show",
    )


def add_bench_parser(sub) -> None:
    bench = sub.add_parser("bench", help="HINT-Bench: MuJoCo tasks, experts, demonstrations")
    bsub = bench.add_subparsers(dest="bench_command", required=True, metavar="SUBCOMMAND")

    col = bsub.add_parser(
        "collect",
        help="write scripted-expert demonstrations as a LeRobotDataset v3",
        description="Runs the task's scripted expert on consecutive seeds and writes every "
        "successful episode (three views, observation.state/effort, action, task and the "
        "ground-truth columns hint.pattern, hint.subtask, hint.target, hint.box.<view>, "
        "hint.mask.<view>). Each episode is finalized before the next starts; rerunning "
        "the same command resumes.",
    )
    _common(col)
    col.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="episodes to write (default: 10, or every seed of --seeds)",
    )
    col.add_argument("--out", required=True, help="dataset folder (created, or resumed)")
    col.add_argument(
        "--workers",
        type=int,
        default=1,
        help="simulate this many seeds at once in worker processes; the episodes are the "
        "same as with 1 (default: 1)",
    )
    which = col.add_mutually_exclusive_group()  # consecutive seeds, or a given list
    which.add_argument("--seed", type=int, default=0, help="first variant seed (default: 0)")
    which.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        metavar="SEED",
        help="try exactly these variant seeds, once each and in this order, instead of "
        "consecutive ones from --seed (e.g. scenes picked by their layout; a seed the expert "
        "fails is skipped, not replaced)",
    )
    col.add_argument(
        "--action-space",
        default="joint",
        choices=["joint", "ee"],
        help="what `action` stores: the expert's 14 joint targets (default) or its 10-d "
        "end-effector command (per arm x, y, z, yaw, gripper; the env's ee action space)",
    )
    col.add_argument(
        "--action-noise",
        nargs=3,
        type=float,
        default=(0.0, 0.0, 0.0),
        metavar=("XY", "Z", "YAW"),
        help="recovery demonstrations: execute the expert's ee command plus correlated noise "
        "of these stds (m, m, rad; e.g. 0.012 0.003 0.06) while `action` records the clean "
        "command, so the data show how to get back to the path (needs --action-space ee; "
        "default: off)",
    )
    col.add_argument(
        "--action-noise-tau",
        type=float,
        default=0.5,
        metavar="S",
        help="correlation time of that noise in seconds (default: 0.5)",
    )
    col.add_argument(
        "--action-noise-contact-tau",
        type=float,
        default=0.0,
        metavar="S",
        help="while descending, closing and inserting, draw no new noise and let the offset "
        "decay with this time constant, so grasps start off the path and their labels "
        "re-centre the hand before it closes (e.g. 0.3; default 0: execute 0.3x the noise "
        "there instead)",
    )
    col.add_argument(
        "--action-noise-free-move-xy",
        type=float,
        default=0.0,
        metavar="XY",
        help="x-y std of that noise while the arm moves freely to its next object "
        "(free_move), e.g. 0.03: reaches then end centimetres off and their labels steer "
        "back; the carry and the release keep --action-noise XY (default 0: XY everywhere)",
    )
    _expert_options(col)
    col.add_argument(
        "--takeover-policy",
        default=None,
        metavar="CKPT",
        help="on-policy recovery data (DAgger-style): this LeRobot ee-action policy "
        "(a pretrained_model folder) drives each episode first, with raw images and the "
        "episode instruction; then the expert takes over from the state it reached and "
        "only the expert's frames are recorded (default: off)",
    )
    col.add_argument(
        "--takeover-steps",
        nargs=2,
        type=int,
        default=(10, 150),
        metavar=("LO", "HI"),
        help="the takeover policy drives a uniformly drawn LO..HI control steps per drive, "
        "the same for the same seed (default: 10 150)",
    )
    col.add_argument(
        "--takeover-switches",
        type=int,
        default=1,
        metavar="N",
        help="policy drives per episode: drive, expert records --takeover-expert-steps, "
        "drive again from there, ...; after the N-th drive the expert finishes the task. "
        "Each expert segment is written as its own dataset episode, so --episodes counts "
        "rollouts (default: 1)",
    )
    col.add_argument(
        "--takeover-expert-steps",
        nargs=2,
        type=int,
        default=(20, 60),
        metavar=("LO", "HI"),
        help="with --takeover-switches > 1: expert steps recorded between two drives, "
        "uniformly drawn (default: 20 60)",
    )
    col.set_defaults(func=cmd_collect)

    ren = bsub.add_parser(
        "render",
        help="save the three camera views of one variant as a PNG",
        description="Resets the task with --seed and writes global | left_wrist | right_wrist "
        "side by side; --mask outlines the expert's current target, --step runs the expert "
        "that many control steps first.",
    )
    _common(ren)
    ren.add_argument("--seed", type=int, default=0)
    ren.add_argument("--out", required=True, help="PNG path")
    ren.add_argument("--mask", action="store_true", help="outline the ground-truth target mask")
    ren.add_argument("--step", type=int, default=0, help="expert steps before rendering")
    ren.add_argument("--caption", action="store_true", help="print the instruction above the views")
    ren.set_defaults(func=cmd_render)

    chk = bsub.add_parser(
        "check-expert",
        help="measure the scripted expert's success rate over seeds",
        description="Runs the expert without rendering on --seeds consecutive seeds and "
        "reports how many episodes ended with full-task success (scored from simulator state).",
    )
    _common(chk)
    chk.add_argument("--seeds", type=int, default=50, help="number of seeds (default: 50)")
    chk.add_argument("--seed", type=int, default=0, help="first seed (default: 0)")
    chk.add_argument("--out", help="write the per-seed report as JSON here")
    _expert_options(chk)
    chk.set_defaults(func=cmd_check_expert)

    rep = bsub.add_parser(
        "reproduce",
        help="the HINT-Bench experiment (base vs +HINT tiny_vla), in resumable stages",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Collects the demonstrations, renders them, trains the base and HINT "
        "tiny_vla policies and the Pattern Router, evaluates every cell (sorting easy / mixed "
        "/ OOD, spelling ID / OOD with the OOD ablation, peg ID / OOD) and writes "
        "docs/results.md. Each stage is a list of ordinary `hint` commands; finished ones are "
        "recorded in OUT/log/done/ and skipped, interrupted ones resume, so the stages can be "
        "run in separate sessions.",
        epilog="examples:\n"
        "  hint bench reproduce --out runs/repro --dry-run   # list the commands\n"
        "  hint bench reproduce --out runs/repro --stage collect render --jobs 2\n"
        "  hint bench reproduce --out runs/repro --stage train --jobs 2\n"
        "  hint bench reproduce --out runs/repro --stage router eval --jobs 2\n"
        "  hint bench reproduce --out runs/repro --stage eval --max-trials 6\n"
        "  hint bench reproduce --out runs/repro --stage export report\n"
        "  # one task alone, with a router of its own (the recipe's trains on all three)\n"
        "  hint bench reproduce --out runs/sorting --task sorting --router-data sorting:easy "
        "--jobs 2\n"
        "  # the same recipe with another router: everything else is taken from runs/repro\n"
        "  hint bench reproduce --out runs/router2 --reuse runs/repro --router-max-steps 360 "
        "--jobs 2\n",
    )
    rep.add_argument("--out", required=True, help="experiment folder (data/, runs/, eval/, log/)")
    rep.add_argument(
        "--stage",
        nargs="+",
        action="extend",  # `--stage collect --stage render` runs both, not just the last
        default=None,
        help="stages to run, in order (default: all): collect render train router eval export "
        "report",
    )
    rep.add_argument(
        "--task",
        nargs="+",
        action="extend",
        default=None,
        help="tasks (default: sorting spelling peg); the router stage runs when every "
        "task of --router-data is among them",
    )
    rep.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="parallel single-threaded collect/render/train commands; eval workers (default 1)",
    )
    rep.add_argument(
        "--results",
        default="docs/results.md",
        help="where --stage report writes (default: docs/results.md)",
    )
    rep.add_argument(
        "--snapshots",
        default="docs/results",
        help="where --stage report keeps each evaluated task's snapshot (its tables, sets, "
        "runs and commands as JSON) and reads the other tasks from (default: docs/results/); "
        "'none': report only what OUT holds",
    )
    rep.add_argument(
        "--checkpoints",
        default="checkpoints",
        help="where --stage export copies the reference router and sorting policies "
        "(default: checkpoints/)",
    )
    from hint.bench.reproduce import (  # stdlib-only module: cheap at parse time
        EXPERIMENT,
        router_set_label,
    )
    from hint.types import PROMPTS  # the eval parser imports it (and numpy) anyway

    rep.add_argument(
        "--steps",
        type=int,
        default=None,
        help=f"override the training steps (default {EXPERIMENT.train_steps})",
    )
    rep.add_argument(
        "--color-jitter",
        type=float,
        default=EXPERIMENT.color_jitter,
        metavar="J",
        help="train every variant with this colour augmentation (`hint train-policy "
        f"--color-jitter`; default {EXPERIMENT.color_jitter:g}, 0: off). Changes the train "
        "commands: use a new --out, or the finished runs count as done with another command",
    )
    rep.add_argument(
        "--hue-jitter",
        type=float,
        default=EXPERIMENT.hue_jitter,
        metavar="DEG",
        help=f"likewise `--hue-jitter` (default {EXPERIMENT.hue_jitter:g}, 0: off)",
    )
    rep.add_argument(
        "--jitter-prob",
        type=float,
        default=EXPERIMENT.jitter_prob,
        metavar="P",
        help="likewise `--jitter-prob`: the share of training samples jittered "
        f"(default {EXPERIMENT.jitter_prob:g}: all)",
    )
    rep.add_argument(
        "--symmetric-gripper",
        action="store_true",
        help="likewise `--symmetric-gripper`: every variant scores its yaw actions modulo "
        "half a turn (default: off). Changes the train commands: use a new --out",
    )
    rep.add_argument(
        "--random-shift",
        type=int,
        default=EXPERIMENT.random_shift,
        metavar="PX",
        help="likewise `--random-shift`: every training view shifted by up to PX pixels "
        f"(default {EXPERIMENT.random_shift}: off). Changes the train commands: use a new --out",
    )
    rep.add_argument(
        "--keep-highlight",
        action=argparse.BooleanOptionalAction,
        default=EXPERIMENT.keep_highlight,
        help="likewise `--keep-highlight` for the highlighted variants (hint, highlight): "
        "the jitter leaves the highlight in its true colours (default: "
        f"{'on' if EXPERIMENT.keep_highlight else 'off'}; needs a colour or hue jitter)",
    )
    recipe_sets = " ".join(router_set_label(t, st) for t, st in EXPERIMENT.router_data)
    rep.add_argument(
        "--router-data",
        nargs="+",
        default=None,
        metavar="TASK[:SETTING]",
        help="the tasks' plain expert sets the one Pattern Router trains on, e.g. "
        f"`sorting:easy spelling peg` (the paper's: all three; default {recipe_sets}). The "
        "router command then needs every one of these tasks in --task. Changes the router "
        "command: use a new --out",
    )
    rep.add_argument(
        "--router-max-steps",
        type=_steps_or_full,
        default=EXPERIMENT.router_max_steps,
        metavar="N|full",
        help="stop the router's training after N steps, its schedule shortened to them "
        "(default `full`: the whole epoch, about 1260 steps on the three tasks' sets). "
        "Changes the router command: use a new --out",
    )
    rep.add_argument(
        "--plan-patterns",
        action=argparse.BooleanOptionalAction,
        default=EXPERIMENT.plan_patterns,
        help="`hint eval --plan-patterns` on every HINT row: the router chooses only among "
        "the pattern families of the task's plan (default: "
        f"{'on' if EXPERIMENT.plan_patterns else 'off'}). Changes the eval commands: use a "
        "new --out (or --reuse the old one)",
    )
    rep.add_argument(
        "--prompt",
        choices=PROMPTS,
        default=EXPERIMENT.prompt,
        help="what every policy trains on and reads in the closed loop (default: "
        f"{EXPERIMENT.prompt}): episode, the episode's instruction; subtask, the paper's "
        "fine-grained subtask prompts from the Task Manager; phase, the prompt of the "
        "subtask's phase, pick then place (with either, the base rows run under "
        "the router too, without highlight or prior). Changes the train and eval commands: "
        "use a new --out",
    )
    rep.add_argument(
        "--data-setting",
        nargs="+",
        default=None,
        metavar="TASK:SETTING",
        help="draw every demonstration set of TASK from SETTING instead of the recipe's "
        "(spelling and peg: both_layouts, ID words, letters and colours over both the ID "
        "and the OOD layout), e.g. `spelling:standard` for the ID layout alone; the "
        "evaluated cells keep theirs. Changes the data sets: use a new --out",
    )
    rep.add_argument(
        "--expert-align-s",
        type=float,
        default=0.0,
        metavar="S",
        help="`hint bench collect --expert-align-s S` for every demonstration set: the expert "
        "turns the wrist to the grasp yaw above each object, seen by the wrist camera, "
        "instead of during the reach (default 0: during the reach). Changes the data sets: "
        "use a new --out",
    )
    rep.add_argument(
        "--expert-square-grip",
        action=argparse.BooleanOptionalAction,
        default=EXPERIMENT.expert_square_grip,
        help="`hint bench collect --expert-square-grip` for every demonstration set (square "
        "blocks, letter cubes and near-square items taken across the faces nearest the arm's "
        f"direction; default: {'on' if EXPERIMENT.expert_square_grip else 'off'}). Changes "
        "the data sets: use a new --out",
    )
    rep.add_argument(
        "--expert-round-grip",
        action="store_true",
        help="`hint bench collect --expert-round-grip` for every demonstration set (round "
        "items taken at the approach yaw). Changes the data sets: use a new --out",
    )
    rep.add_argument(
        "--max-trials",
        type=int,
        default=None,
        help="evaluate at most N trials per cell now (the first seeds; a later run without "
        "it completes the cells and reuses the finished episodes)",
    )
    rep.add_argument(
        "--reuse",
        metavar="EARLIER_OUT",
        default=None,
        help="take over the collect / render / train / router commands that finished in "
        "this earlier experiment folder with the same command line (its folders are "
        "hard-linked into --out, their log notes where they ran): e.g. a new --router-data "
        "reuses all the data and policies and reruns only the router and the evaluation",
    )
    rep.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    rep.set_defaults(func=cmd_reproduce)


def _steps_or_full(text: str) -> int | None:
    """``--router-max-steps``: a step count, or ``full`` for no cap."""
    if text == "full":
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a number of steps or `full`") from None


def cmd_reproduce(args) -> int:
    import dataclasses

    from hint.bench.reproduce import (
        EXPERIMENT,
        STAGES,
        ReproduceArgs,
        parse_router_data,
        reproduce,
        router_set_names,
        with_data_settings,
    )

    stages = tuple(args.stage or STAGES)
    bad = [s for s in stages if s not in STAGES]
    if bad:
        raise ValueError(f"unknown stage(s) {bad}; choose from {' '.join(STAGES)}")
    tasks = tuple(args.task or [p.task for p in EXPERIMENT.tasks])
    for t in tasks:
        EXPERIMENT.plan(t)  # a clear error for an unknown task
    exp = dataclasses.replace(
        EXPERIMENT,
        color_jitter=args.color_jitter,
        hue_jitter=args.hue_jitter,
        jitter_prob=args.jitter_prob,
        random_shift=args.random_shift,
        symmetric_gripper=args.symmetric_gripper,
        keep_highlight=args.keep_highlight,
        expert_align_s=args.expert_align_s,
        expert_square_grip=args.expert_square_grip,
        expert_round_grip=args.expert_round_grip,
        router_max_steps=args.router_max_steps,
        plan_patterns=args.plan_patterns,
        prompt=args.prompt,
    )
    if args.data_setting:
        exp = with_data_settings(exp, args.data_setting)
    if args.router_data:
        exp = dataclasses.replace(exp, router_data=parse_router_data(args.router_data))
        router_set_names(exp)  # a clear error for a task or setting without such a set
    reproduce(
        ReproduceArgs(
            out=Path(args.out),
            stages=stages,
            tasks=tasks,
            jobs=args.jobs,
            results=Path(args.results),
            snapshots=None if args.snapshots == "none" else Path(args.snapshots),
            checkpoints=Path(args.checkpoints),
            steps=args.steps,
            max_trials=args.max_trials,
            dry_run=args.dry_run,
            reuse=Path(args.reuse) if args.reuse else None,
        ),
        exp,
    )
    return 0
