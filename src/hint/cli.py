"""`hint` command line. Thin: parses arguments, calls library functions, prints
where the results are. Every subcommand listed here works end to end."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def _add_device(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default="cpu", help="torch device: cpu or cuda (default: cpu)")


# ----------------------------------------------------------------------- data
def cmd_data_synth(args) -> int:
    from hint.data.synthetic import SynthConfig, write_synthetic_dataset

    cfg = SynthConfig(episodes=args.episodes, image_size=tuple(args.image_size), seed=args.seed)
    root = write_synthetic_dataset(args.out, cfg, overwrite=args.overwrite)
    print(f"wrote {args.episodes} synthetic episodes to {root}")
    return 0


def cmd_data_render(args) -> int:
    from hint.data.render import RenderOptions, render_dataset
    from hint.injection.highlight import FIXED_CONTOUR_STYLE, HighlightStyle

    both = not (args.highlight or args.prior)  # neither flag: render both
    opts = RenderOptions(
        highlight=args.highlight or both,
        prior=args.prior or both,
        grid=args.grid,
        letterbox=args.letterbox,
        style=FIXED_CONTOUR_STYLE if args.fixed_contour else HighlightStyle(),
    )
    out = render_dataset(args.input, args.out, opts)
    what = " + ".join(n for n, on in (("highlight", opts.highlight), ("prior", opts.prior)) if on)
    print(f"rendered {what} (grid {opts.grid}x{opts.grid}) -> {out}")
    return 0


# --------------------------------------------------------------------- policy
def cmd_train_tiny_vla(args) -> int:
    from hint.policies.tiny_vla.train import TrainConfig, train_tiny_vla

    missing = [f"--{n}" for n in ("dataset", "variant", "out") if getattr(args, n) is None]
    if missing:
        raise ValueError(f"--policy tiny_vla needs {' '.join(missing)}")
    given = {
        "steps": args.steps,
        "batch_size": args.batch,
        "lr": args.lr,
        "save_every": args.save_every,
        "seed": args.seed,
        "action_space": args.action_space,
        "alpha": args.alpha,
        "state_noise": args.state_noise,
        "color_jitter": args.color_jitter,
        "hue_jitter": args.hue_jitter,
        "jitter_prob": args.jitter_prob,
        "random_shift": args.random_shift,
        "recovery_weight": args.recovery_weight,
        "recovery_frames": args.recovery_frames,
        "reach_weight": args.reach_weight,
        "reach_frames": args.reach_frames,
        "target_loss_weight": args.target_loss,
        "waypoint_loss_weight": args.waypoint_loss,
        "keypoints": args.keypoints,
        "vision_init": args.vision_init,
        "vision_lr_scale": args.vision_lr_scale,
        "keypoint_position_bias": True if args.keypoint_position_bias else None,
        "keep_highlight": True if args.keep_highlight else None,
        "target_conditioning": True if args.target_conditioning else None,
        "keypoint_target_weight": args.keypoint_target_loss,
        "target_source": args.target_source,
        "language_norm": True if args.language_norm else None,
        "language_tokens": args.language_tokens,
        "symmetric_gripper": True if args.symmetric_gripper else None,
        "language_film": True if args.language_film else None,
        "action_head": args.action_head,
        "flow_steps": args.flow_steps,
        "prompt": args.prompt,
        "prompt_jitter": args.prompt_jitter,
        "use_state": False if args.no_state else None,
        # offsets are referenced to the latest ee pose, so such a policy re-plans every step
        "relative_actions": True if args.relative_actions else None,
        "n_action_steps": 1 if args.relative_actions else None,
        "vision_layers": None if args.vision_layers is None else tuple(args.vision_layers),
        "policy_layers": None if args.decoder_layers is None else tuple(args.decoder_layers),
    }
    tc = TrainConfig(variant=args.variant, **{k: v for k, v in given.items() if v is not None})
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    m = train_tiny_vla(args.dataset, args.out, tc, cache=args.cache)
    print(
        f"tiny_vla {m['variant']}: {m['steps']} steps (from {m['resumed_from']}), final loss "
        f"{m['final_loss']:.4f}, {m['steps_per_s']} steps/s; policy: {m['checkpoint']} "
        f"(hint eval --policy ...); loss curve and metrics in {args.out}"
    )
    return 0


def cmd_pretrain_vision(args) -> int:
    from hint.policies.tiny_vla.pretrain_vision import PretrainConfig, pretrain_vision

    given = {
        "task": args.task,
        "episodes": args.episodes,
        "every": args.every,
        "image_size": args.image_size,
        "steps": args.steps,
        "batch_size": args.batch,
        "lr": args.lr,
        "seed": args.seed,
    }
    cfg = PretrainConfig(**{k: v for k, v in given.items() if v is not None})
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    r = pretrain_vision(args.out, cfg, workers=args.workers)
    h = r["held_out"]
    print(
        f"vision encoder: {r['frames']['train']} training frames, held out "
        f"{r['frames']['held_out']}: entity per patch {h['entity_patch_accuracy']:.1%} "
        f"(majority {h['entity_majority_baseline']:.1%}), fruit/vegetable per item patch "
        f"{h['item_group_patch_accuracy']:.1%} (majority {h['item_group_majority_baseline']:.1%})"
        f"; {args.out}/vision.safetensors (hint train-policy --policy tiny_vla "
        f"--vision-init {args.out})"
    )
    return 0


def cmd_train_policy(args) -> int:
    from hint.injection.train import InjectionOptions, train_policy

    rest = list(args.lerobot_args)
    if rest[:1] == ["--"]:
        rest = rest[1:]
    if args.policy is not None:
        if args.policy != "tiny_vla":
            raise ValueError(
                f"--policy {args.policy}: hint trains only tiny_vla itself; for LeRobot policies "
                "give lerobot-train's arguments after '--' (--policy.type=...)"
            )
        if rest:
            raise ValueError("--policy tiny_vla takes no lerobot-train arguments after '--'")
        return cmd_train_tiny_vla(args)
    tiny_only = (
        [
            f"--{n.replace('_', '-')}"
            for n in (
                "dataset",
                "variant",
                "out",
                "steps",
                "batch",
                "lr",
                "action_space",
                "cache",
                "state_noise",
                "color_jitter",
                "hue_jitter",
                "jitter_prob",
                "random_shift",
                "recovery_weight",
                "recovery_frames",
                "reach_weight",
                "reach_frames",
                "target_loss",
                "keypoint_target_loss",
                "target_source",
                "waypoint_loss",
                "keypoints",
                "vision_init",
                "vision_lr_scale",
                "action_head",
                "flow_steps",
                "prompt",
                "prompt_jitter",
                "language_tokens",
            )
            if getattr(args, n) is not None
        ]
        + (["--no-state"] if args.no_state else [])
        + (["--relative-actions"] if args.relative_actions else [])
        + (["--keypoint-position-bias"] if args.keypoint_position_bias else [])
        + (["--target-conditioning"] if args.target_conditioning else [])
        + (["--language-norm"] if args.language_norm else [])
        + (["--language-film"] if args.language_film else [])
        + (["--symmetric-gripper"] if args.symmetric_gripper else [])
        + (["--keep-highlight"] if args.keep_highlight else [])
    )
    if tiny_only:
        raise ValueError(f"{' '.join(tiny_only)} need --policy tiny_vla")
    if not rest:
        raise ValueError("give lerobot-train's arguments after '--' (see --help)")
    opts = InjectionOptions(
        vision_layers=None if args.vision_layers is None else tuple(args.vision_layers),
        decoder_layers=None if args.decoder_layers is None else tuple(args.decoder_layers),
        alpha=args.alpha,
    )
    injectors = train_policy(rest, opts)
    for inj in injectors:
        print(f"trained with the HINT prior: {type(inj).__name__}, last step biased {inj.applied}")
    return 0


# --------------------------------------------------------------------- router
def _load_segments_file(path: Path, vocab):
    from hint.patterns.labels import Segment, segments_to_labels

    fmt = '{"vocabulary": "bimanual", "episodes": {"0": [[start, end, label], ...], ...}}'
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read segments file {path}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), dict):
        raise ValueError(f"{path}: expected {fmt}")
    if data.get("vocabulary", vocab.name) != vocab.name:
        raise ValueError(
            f"{path} is labelled with vocabulary '{data['vocabulary']}' but --vocabulary is "
            f"'{vocab.name}'"
        )
    out = {}
    for key, segs in data["episodes"].items():
        if not str(key).isdigit() or not isinstance(segs, list):
            raise ValueError(f"{path}: episode key {key!r} must be an index with a list; {fmt}")
        try:
            out[int(key)] = segments_to_labels([Segment.from_json(x) for x in segs], vocab=vocab)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{path}, episode {key}: {exc}") from None
    return out


def cmd_router_annotate(args) -> int:
    import numpy as np

    from hint.data.schema import PATTERN_KEY, open_dataset, read_episodes
    from hint.patterns.annotate import agreement, annotate_dataset
    from hint.patterns.labels import labels_to_segments
    from hint.patterns.vocabulary import get_vocabulary

    vocab = get_vocabulary(args.vocabulary)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ds = open_dataset(args.dataset)
    has_labels = PATTERN_KEY in ds.features
    episodes = read_episodes(ds, vocab, require_labels=has_labels)
    proposed, cal = annotate_dataset(episodes, ds.fps, vocab)
    for note in cal.notes:
        print(f"note: {note}")
    segments = {
        str(ep.episode_index): [s.to_json() for s in labels_to_segments(p, vocab)]
        for ep, p in zip(episodes, proposed, strict=True)
    }
    (out / "segments.json").write_text(
        json.dumps({"vocabulary": vocab.name, "source": "auto", "episodes": segments})
    )
    print(f"proposed segments for {len(episodes)} episodes -> {out / 'segments.json'}")

    reference = None
    if args.labels:
        manual = _load_segments_file(Path(args.labels), vocab)
        missing = [ep.episode_index for ep in episodes if ep.episode_index not in manual]
        if missing:
            raise ValueError(f"{args.labels} has no segments for episodes {missing[:10]}")
        for ep in episodes:
            if len(manual[ep.episode_index]) != len(ep):
                raise ValueError(
                    f"{args.labels}, episode {ep.episode_index}: segments cover "
                    f"{len(manual[ep.episode_index])} frames, the episode has {len(ep)}"
                )
        reference = [manual[ep.episode_index] for ep in episodes]
    elif has_labels:
        reference = [ep.labels for ep in episodes]
    if reference is not None:
        report = agreement(proposed, reference, vocab)
        report["calibration"] = {"grip": cal.grip, "dexterous": cal.dexterous}
        (out / "agreement.json").write_text(json.dumps(report, indent=2))
        print(
            f"agreement with {'--labels' if args.labels else PATTERN_KEY}: frame accuracy "
            f"{report['frame_accuracy']:.1%}, mean boundary error "
            f"{report['mean_boundary_error_frames']:.2f} frames "
            f"({report['missed_boundaries']} missed, {report['extra_boundaries']} extra) "
            f"-> {out / 'agreement.json'}"
        )
    if args.write_dataset:
        import shutil

        from lerobot.datasets.dataset_tools import add_features, remove_feature

        chosen = reference if args.labels else proposed
        values = np.zeros(ds.num_frames, np.int64)
        for ep, lab in zip(episodes, chosen, strict=True):
            if len(lab) != len(ep):
                raise ValueError(f"episode {ep.episode_index}: {len(lab)} labels, {len(ep)} frames")
            values[ep.start : ep.start + len(ep)] = lab
        info = {"dtype": "int64", "shape": (1,), "names": None}
        target = out / "dataset"
        if target.exists():
            shutil.rmtree(target)
        source, scratch = ds, out / ".unlabelled"
        if has_labels:  # LeRobot adds before it removes: drop the old labels first
            shutil.rmtree(scratch, ignore_errors=True)
            source = remove_feature(ds, PATTERN_KEY, output_dir=scratch, repo_id="local/tmp")
        add_features(
            source,
            {PATTERN_KEY: (values.reshape(-1, 1), info)},
            output_dir=target,
            repo_id=f"local/{target.name}",
        )
        shutil.rmtree(scratch, ignore_errors=True)
        print(
            f"wrote a copy with '{PATTERN_KEY}' from {'--labels' if args.labels else 'auto'} "
            f"segments -> {target}"
        )
    return 0


def cmd_router_train(args) -> int:
    from hint.data.schema import open_dataset
    from hint.patterns.router import RouterConfig
    from hint.patterns.train import TrainConfig, train_router

    rcfg = RouterConfig(  # checked before any data set is opened
        vocabulary=args.vocabulary,
        backbone_weights=args.backbone_weights,
        image_size=tuple(args.image_size),
    )
    datasets = [open_dataset(d) for d in args.dataset]
    tcfg = TrainConfig(
        epochs=args.epochs,
        warmup_epochs=args.warmup_epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        min_lr=args.min_lr,
        device=args.device,
        workers=args.workers,
        max_steps=args.max_steps,
        seed=args.seed,
    )
    result = train_router(datasets, args.out, rcfg, tcfg)
    last = result.history[-1]
    acc = last.get("val_frame_accuracy")
    print(
        f"trained {last['step']} steps; last loss {last.get('loss', float('nan')):.4f}"
        + (f", val frame accuracy {acc:.1%}" if acc is not None else "")
    )
    print(f"checkpoint -> {result.checkpoint}  (log, loss.png in {args.out})")
    return 0


def cmd_router_eval(args) -> int:
    from hint.patterns.evaluate import evaluate_checkpoint
    from hint.patterns.gate import TransitionGate

    gate = TransitionGate(hi=args.hi, lo=args.lo, persistence=args.persistence)
    report = evaluate_checkpoint(
        args.checkpoint,
        args.dataset,
        args.out,
        split=args.split,
        k=args.k,
        gate=gate,
        device=args.device,
        workers=args.workers,
    )
    sw = report["switch"]
    print(
        f"{report['split']} split: {report['episodes']} episodes, {report['frames']} frames | "
        f"frame accuracy {report['frame_accuracy']:.1%} | mean Pattern SR "
        f"{report['mean_pattern_sr']:.1%} | progress MAE {report['progress_mae']:.3f} | "
        f"Switch SR {sw['switched']}/{sw['boundaries']} ({sw['switch_sr']:.1%}, ±{sw['k']} frames)"
    )
    print(f"metrics.json, confusion.png and timeline.png -> {args.out}")
    return 0


def cmd_demo(args) -> int:
    from hint.demo import run_demo

    run_demo(
        args.out,
        hint=not args.no_hint,
        episodes=args.episodes,
        seed=args.seed,
        checkpoints=args.checkpoints,
        perception=args.perception,
        grounder=args.grounder,
        tracker=args.tracker,
        workers=args.workers,
        max_steps=args.max_steps,
        video=not args.no_video,
    )
    return 0


def cmd_router_demo(args) -> int:
    from hint.patterns.demo import run_demo

    run_demo(Path(args.out), episodes=args.episodes, epochs=args.epochs, device=args.device)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from hint import __version__
    from hint.demo import DEMO_MAX_STEPS, DEMO_SEED  # plain constants: a cheap import
    from hint.types import PROMPTS

    p = argparse.ArgumentParser(
        prog="hint",
        description="HINT: make robot action policies follow human intent. "
        "Pattern router (which & when), intent injection (how) and HINT-Bench, on LeRobot "
        "datasets and policies.",
        epilog="typical workflow:\n"
        "  hint bench collect --task sorting --split id --episodes 50 --out BENCH  # demos + GT\n"
        "  hint router annotate --dataset DS --out ann --write-dataset   # labels\n"
        "  hint router train --dataset ann/dataset --out run             # router\n"
        "  hint router eval --checkpoint run/checkpoint --dataset ann/dataset --out run/eval\n"
        "  hint data render --in BENCH --out BENCH_HINT --grid 16        # highlight + prior\n"
        "  hint train-policy -- --policy.type=pi05 --dataset.root=BENCH_HINT ...  # fine-tune\n"
        "  hint train-policy --policy tiny_vla --dataset BENCH_HINT --variant hint --out RUN\n"
        "run 'hint COMMAND --help' for each command's options.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"hint {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = sub.add_parser(
        "demo",
        help="the whole HINT loop: 5 mixed-sorting episodes with the reference checkpoints",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Runs HINT-Bench mixed sorting (the instruction, not the fruit/vegetable "
        "habit, says which basket) through the closed loop with the reference Pattern Router "
        "and tiny_vla policy (checkpoints/), prints IS / Sub.SR / Full SR and writes the "
        "report folder with per-episode videos. --no-hint runs the base policy on the same "
        "seeds into the same folder, so the report compares both.",
        epilog="examples:\n"
        "  hint demo                        # HINT, oracle perception, outputs/demo\n"
        "  hint demo --no-hint              # the base policy on the same seeds\n"
        "  hint demo --perception models --grounder IDEA-Research/grounding-dino-tiny \\\n"
        "      --tracker facebook/sam2.1-hiera-tiny   # real perception (needs the weights)\n",
    )
    demo.add_argument("--out", default="outputs/demo", help="report folder (default outputs/demo)")
    demo.add_argument("--no-hint", action="store_true", help="the base policy, no HINT")
    demo.add_argument("--episodes", type=int, default=5, help="episodes (default 5)")
    demo.add_argument(
        "--seed", type=int, default=DEMO_SEED, help=f"first seed (default {DEMO_SEED})"
    )
    demo.add_argument(
        "--checkpoints",
        default=None,
        help="reference checkpoint folder (default: $HINT_CHECKPOINTS or the repo's checkpoints/)",
    )
    demo.add_argument(
        "--perception",
        default="oracle",
        choices=["oracle", "models"],
        help="oracle: simulator segmentation (privileged, default); models: Grounding DINO + "
        "SAM2 (give --grounder / --tracker folders or hub ids)",
    )
    demo.add_argument("--grounder", default=None, help="Grounding DINO folder or hub id")
    demo.add_argument("--tracker", default=None, help="SAM2 folder or hub id")
    demo.add_argument("--workers", type=int, default=2, help="episodes in parallel (default 2)")
    demo.add_argument(
        "--max-steps",
        type=int,
        default=DEMO_MAX_STEPS,
        help=f"control steps per episode at 10 Hz (default {DEMO_MAX_STEPS}; the expert "
        "needs about 250)",
    )
    demo.add_argument("--no-video", action="store_true", help="skip the per-episode mp4s")
    demo.set_defaults(func=cmd_demo)

    data = sub.add_parser("data", help="dataset tools").add_subparsers(
        dest="data_command", required=True, metavar="SUBCOMMAND"
    )
    synth = data.add_parser(
        "synth",
        help="write a synthetic bimanual LeRobotDataset with HINT columns",
        description="Procedural pick-and-place episodes (state, effort, three camera views, "
        "ground-truth hint.pattern) for smoke tests of the pattern layer.",
    )
    synth.add_argument("--out", required=True, help="dataset folder to create")
    synth.add_argument("--episodes", type=int, default=20)
    synth.add_argument("--image-size", type=int, nargs=2, default=(96, 128), metavar=("H", "W"))
    synth.add_argument("--seed", type=int, default=0)
    synth.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    synth.set_defaults(func=cmd_data_synth)

    from hint.bench.cli import add_bench_parser
    from hint.eval.cli import add_eval_parser

    add_bench_parser(sub)
    add_eval_parser(sub)

    render = data.add_parser(
        "render",
        help="write a training copy with highlighted routed views and patch-prior columns",
        description="Reads a LeRobotDataset with HINT ground truth (hint.pattern, "
        "hint.mask.<view>) and writes a new one: routed views highlighted, and "
        "hint.prior.<view> (float32, grid*grid) per view, with the same functions the "
        "online loop uses. The input is never modified; it is written episode by episode and an "
        "interrupted run resumes after the last finished one. "
        "With neither --highlight nor --prior, both are rendered.",
    )
    render.add_argument("--in", dest="input", required=True, help="input dataset folder")
    render.add_argument("--out", required=True, help="output dataset folder (new)")
    render.add_argument("--highlight", action="store_true", help="highlight routed views")
    render.add_argument("--prior", action="store_true", help="write hint.prior.<view> columns")
    render.add_argument(
        "--grid",
        type=int,
        default=16,
        help="patch grid: 16 for pi0.5 (224/14), 18 for LeRobot's Wall-X (square "
        "cameras -> 252/14), 32 for Wall-OSS at 448 px",
    )
    render.add_argument(
        "--letterbox",
        type=int,
        default=None,
        metavar="SIZE",
        help="priors in the letterboxed SIZExSIZE frame (pi0.5 pads non-square cameras to 224)",
    )
    render.add_argument(
        "--fixed-contour",
        action="store_true",
        help="draw the highlight's 3 px contour on every image size, as renders did before "
        "2026-12-18 (for policies trained on those); by default it thins on images under "
        "224 px (1 px at 96 px), where 3 px would cover a small object",
    )
    render.set_defaults(func=cmd_data_render)

    tp = sub.add_parser(
        "train-policy",
        help="train tiny_vla (--policy tiny_vla), or lerobot-train with the HINT prior (-- ...)",
        description="Two modes.\n"
        "1. `--policy tiny_vla`: HINT's small reference VLA on a HINT-Bench dataset, one "
        "variant per run (base: raw images; highlight: `hint data render --highlight`; "
        "attention: `hint data render --prior --grid 8`; hint: `hint data render --grid 8`). "
        "Rerunning the same command resumes. Example:\n"
        "  hint train-policy --policy tiny_vla --dataset BENCH_HINT --variant hint "
        "--out runs/tiny_hint --steps 3000\n"
        "2. `-- LEROBOT_ARGS`: runs LeRobot's lerobot-train with the same arguments, on a "
        "dataset written by `hint data render`: each training batch's hint.prior.<view> "
        "columns bias the policy's attention (no parameters are added). Example:\n"
        "  hint train-policy -- --policy.type=pi05 --dataset.repo_id=local/ds "
        "--dataset.root=rendered --output_dir=runs/pi05_hint",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    tp.add_argument("--policy", default=None, help="tiny_vla: train hint's reference policy")
    tp.add_argument(
        "--dataset",
        nargs="+",
        default=None,
        help="tiny_vla: the LeRobotDataset folder(s); several are pooled (same views, actions "
        "and render options; normalisation stats are merged)",
    )
    tp.add_argument(
        "--variant",
        default=None,
        choices=["base", "highlight", "attention", "hint"],
        help="tiny_vla: which images / whether the prior is applied",
    )
    tp.add_argument("--out", default=None, help="tiny_vla: run folder (created, or resumed)")
    tp.add_argument("--steps", type=int, default=None, help="tiny_vla: total steps (3000)")
    tp.add_argument("--batch", type=int, default=None, help="tiny_vla: batch size (32)")
    tp.add_argument("--lr", type=float, default=None, help="tiny_vla: peak learning rate (1e-3)")
    tp.add_argument(
        "--save-every", type=int, default=None, help="tiny_vla: checkpoint period (500)"
    )
    tp.add_argument("--seed", type=int, default=None, help="tiny_vla: seed (0)")
    tp.add_argument(
        "--action-space",
        default=None,
        choices=["joint", "ee"],
        help="tiny_vla: require the dataset's action space (`hint bench collect --action-space`)",
    )
    tp.add_argument("--cache", default=None, help="tiny_vla: decoded-frame cache (OUT/cache)")
    tp.add_argument(
        "--state-noise",
        type=float,
        default=None,
        help="tiny_vla: std of Gaussian noise on the normalised proprio input while training "
        "(default 0); makes the policy find objects in the image instead of extrapolating the "
        "demonstrated path from the arm's own position",
    )
    tp.add_argument(
        "--color-jitter",
        type=float,
        default=None,
        metavar="J",
        help="tiny_vla: colour augmentation of the training images: saturation, contrast and "
        "brightness scaled by U(1-J, 1+J), one draw per sample for all its views (default 0: "
        "off); give base and HINT variants the same value",
    )
    tp.add_argument(
        "--hue-jitter",
        type=float,
        default=None,
        metavar="DEG",
        help="tiny_vla: turn the hue of the training images by U(-DEG, DEG) degrees (default 0)",
    )
    tp.add_argument(
        "--jitter-prob",
        type=float,
        default=None,
        metavar="P",
        help="tiny_vla: the share of training samples that get --color-jitter / --hue-jitter; "
        "the rest keep their true colours (default 1: every sample)",
    )
    tp.add_argument(
        "--symmetric-gripper",
        action="store_true",
        help="tiny_vla, ee actions: score each arm's yaw action modulo 180 degrees (the "
        "parallel-jaw gripper grips the same turned half a turn), so demonstrations that turn "
        "the wrist +90 and -90 degrees onto alike-looking items are not averaged to 0",
    )
    tp.add_argument(
        "--random-shift",
        type=int,
        default=None,
        metavar="PX",
        help="tiny_vla: shift every training view by a random whole number of pixels in "
        "[-PX, PX] along each axis (edges repeated; the target labels move with it), so the "
        "encoder cannot fit where things sit in the image (default 0: off; 4 at 96 px); give "
        "base and HINT variants the same value",
    )
    tp.add_argument(
        "--keep-highlight",
        action="store_true",
        help="tiny_vla, highlight/hint variants with --color-jitter / --hue-jitter: jitter "
        "only the scene and draw the highlight again in its true colours, as the closed loop "
        "shows it (without it the rendered highlight is jittered too)",
    )
    tp.add_argument(
        "--recovery-weight",
        type=float,
        default=None,
        metavar="W",
        help="tiny_vla: draw the first --recovery-frames frames of every takeover episode "
        "(`hint bench collect --takeover-policy`: the expert's answer to a state a policy "
        "reached) W times as often as other frames (default 1: uniform); metrics.json "
        "reports their share of the draws",
    )
    tp.add_argument(
        "--recovery-frames",
        type=int,
        default=None,
        metavar="K",
        help="tiny_vla: how many frames after each takeover count as recovery (default 10)",
    )
    tp.add_argument(
        "--reach-weight",
        type=float,
        default=None,
        metavar="W",
        help="tiny_vla: draw the first --reach-frames frames of every free_move run (the "
        "dataset's hint.pattern labels: where the hand sets off for its next target) W times "
        "as often (default 1: uniform; multiplies --recovery-weight); metrics.json reports "
        "their share of the draws",
    )
    tp.add_argument(
        "--reach-frames",
        type=int,
        default=None,
        metavar="K",
        help="tiny_vla: how many frames of each free_move run count as the reach (default 10)",
    )
    tp.add_argument(
        "--target-loss",
        type=float,
        default=None,
        help="tiny_vla: weight of the auxiliary loss that predicts the current target's box "
        "centre per view from the action queries (needs the hint.box.<view> columns of `hint "
        "bench collect`; default 0: off). Trains the encoder to find what the actions reach",
    )
    tp.add_argument(
        "--target-conditioning",
        action="store_true",
        help="tiny_vla, with --target-loss: the action readout also acts on the target head's "
        "own estimate of the target's box centre per view, with a gain read from each action "
        "query (zero at the start), so the actions can use where the policy sees the target. "
        "The centres enter standardised by the training targets' mean and std",
    )
    tp.add_argument(
        "--keypoint-target-loss",
        type=float,
        default=None,
        metavar="W",
        help="tiny_vla, with --keypoints: weight of an auxiliary L1 loss that puts keypoint 0 of "
        "every view on the current target's box centre there (hint.box.<view>; default 0: "
        "off). Makes one map of the keypoint CNN (FiLM-conditioned with --language-film) a "
        "detector of the target, supervised at the CNN's own resolution",
    )
    tp.add_argument(
        "--target-source",
        choices=("head", "keypoint"),
        default=None,
        help="tiny_vla, with --target-conditioning: what the actions read, the target head's "
        "estimate (head, the default) or the supervised keypoint 0 of every view (keypoint, "
        "needs --keypoint-target-loss)",
    )
    tp.add_argument(
        "--language-norm",
        action="store_true",
        help="tiny_vla: centre the instruction embedding on the training prompts' mean and "
        "scale it by their RMS about it, so that what tells two prompts apart (a basket's "
        "colour) is not a small part of a nearly shared MiniLM vector",
    )
    tp.add_argument(
        "--language-tokens",
        type=int,
        default=None,
        metavar="L",
        help="tiny_vla: the instruction enters as L tokens, MiniLM's state of each word piece "
        "(zero-padded), instead of one pooled sentence embedding, so the policy can read a "
        "single word (pooling leaves a sorting instruction and its colour-swapped twin at "
        "cosine 0.996-1.000). HINT-Bench's longest instruction is 28 word pieces: use 32. "
        "A longer training prompt is refused before the first step",
    )
    tp.add_argument(
        "--language-film",
        action="store_true",
        help="tiny_vla, with --keypoints: the instruction scales and shifts each channel of "
        "the keypoint CNN (FiLM, as RT-1; zero at the start), so the keypoints can follow "
        "what the text names, e.g. the basket of the prompt's colour",
    )
    tp.add_argument(
        "--action-head",
        choices=("l1", "flow"),
        default=None,
        help="tiny_vla: how the action queries give the chunk. l1 (default): one chunk "
        "regressed with L1, the median of the demonstrations where they disagree; flow: flow "
        "matching as pi0's action expert, the chunk sampled from noise in --flow-steps Euler "
        "steps, so it follows one demonstrated behaviour instead of their average",
    )
    tp.add_argument(
        "--flow-steps",
        type=int,
        default=None,
        metavar="N",
        help="tiny_vla, --action-head flow: Euler steps from noise to the chunk at inference "
        "(default 10)",
    )
    tp.add_argument(
        "--prompt",
        choices=PROMPTS,
        default=None,
        help="tiny_vla: the text the policy reads. episode (default): the episode's "
        "instruction; subtask: the paper's fine-grained subtask prompts, per frame the "
        "instruction of the subtask it belongs to, as the Task Manager phrases it ('put the "
        "banana in the blue basket'; built from the collect log's scenes, so the datasets "
        "must be `hint bench collect` outputs or their renders); phase: the prompt of the "
        "subtask's phase, 'pick up the banana' until the item is held, then 'put the banana "
        "in the blue basket' (the phase from the frame's hint.target). Evaluate such a "
        "policy with `hint eval --prompt subtask` / `--prompt phase`",
    )
    tp.add_argument(
        "--prompt-jitter",
        type=int,
        default=None,
        metavar="K",
        help="tiny_vla, --prompt subtask / phase: each training sample reads the prompt of a "
        "frame up to K control steps before or after it in its episode (uniform), so the "
        "policy also sees the text switch a little early or late, as the router's switch "
        "comes at run time (default 0: the frame's own prompt)",
    )
    tp.add_argument(
        "--waypoint-loss",
        type=float,
        default=None,
        metavar="W",
        help="tiny_vla, ee actions: weight of the auxiliary loss that predicts, per arm, where "
        "the gripper next opens or closes relative to the hand (from the demonstrated actions; "
        "default 0: off). A dense 'where the hand is going' signal in metres, in every phase",
    )
    tp.add_argument(
        "--keypoints",
        type=int,
        default=None,
        help="tiny_vla: spatial-softmax keypoints per view added to the proprio token (0: off)",
    )
    tp.add_argument(
        "--keypoint-position-bias",
        action="store_true",
        help="tiny_vla, with --keypoints: a learned logit map per view and keypoint added "
        "before the softmax, so a keypoint can single out one of several alike items by where "
        "it lies (without it the softmax lands between them)",
    )
    tp.add_argument(
        "--no-state",
        action="store_true",
        help="tiny_vla: ignore observation.state (actions from images and instruction only)",
    )
    tp.add_argument(
        "--relative-actions",
        action="store_true",
        help="tiny_vla, ee actions: predict each action as an offset from the measured end "
        "effector (observation.ee_pose, which `hint bench collect` writes) and re-plan every "
        "step; the offset is what the wrist camera shows, so grasps need no learned kinematics",
    )
    tp.add_argument(
        "--vision-init",
        default=None,
        metavar="DIR",
        help="tiny_vla: start the vision encoder from `hint pretrain-vision --out DIR` (its "
        "patch features already tell the entities and their groups apart, as a pretrained "
        "VLA's do); give every variant the same DIR. Default: random init",
    )
    tp.add_argument(
        "--vision-lr-scale",
        type=float,
        default=None,
        metavar="S",
        help="tiny_vla: the vision encoder learns at S x --lr (default 1; below 1 keeps more "
        "of a --vision-init encoder)",
    )
    tp.add_argument("--threads", type=int, default=None, help="tiny_vla: torch CPU threads")
    tp.add_argument(
        "--vision-layers",
        type=int,
        nargs="*",
        default=None,
        help="1-based vision-encoder layers (pi05 default: 6 12 14-18 20 24; wall_x: "
        "middle-concentrated for the tower depth; none for act; tiny_vla: 2)",
    )
    tp.add_argument(
        "--decoder-layers",
        type=int,
        nargs="*",
        default=None,
        help="1-based action-decoder layers (pi05 default: 15-18; wall_x: 4 around 0.6 x "
        "depth; act: all decoder layers; tiny_vla: policy-transformer layers 2 3)",
    )
    tp.add_argument("--alpha", type=float, default=1.0, help="bias scale (paper: 1.0)")
    tp.add_argument(
        "lerobot_args", nargs=argparse.REMAINDER, help="-- then lerobot-train's arguments"
    )
    tp.set_defaults(func=cmd_train_policy)

    pv = sub.add_parser(
        "pretrain-vision",
        help="pre-train tiny_vla's vision encoder on labelled HINT-Bench frames",
        description="Gives tiny_vla's vision encoder the visual prior a pretrained VLA brings: "
        "the scripted expert runs on ID scenes from seed 50000 on (no training, takeover or "
        "eval seed), MuJoCo's segmentation labels every pixel with its entity, and every patch "
        "token learns which entity it shows and that entity's group (fruit / vegetable / "
        "other). OOD categories are never shown. Reruns reuse OUT/frames.npz. Then give every "
        "variant the same encoder: hint train-policy --policy tiny_vla --vision-init OUT ...",
    )
    pv.add_argument("--out", required=True, help="folder for frames.npz and vision.safetensors")
    pv.add_argument("--task", default=None, help="HINT-Bench task (default sorting)")
    pv.add_argument("--episodes", type=int, default=None, help="expert scenes (default 40)")
    pv.add_argument("--every", type=int, default=None, help="keep every n-th step (default 3)")
    pv.add_argument("--image-size", type=int, default=None, help="view size (default 96)")
    pv.add_argument("--steps", type=int, default=None, help="training steps (default 2000)")
    pv.add_argument("--batch", type=int, default=None, help="frames per batch (default 32)")
    pv.add_argument("--lr", type=float, default=None, help="peak learning rate (1e-3)")
    pv.add_argument("--seed", type=int, default=None, help="seed (0)")
    pv.add_argument("--workers", type=int, default=1, help="simulation processes (default 1)")
    pv.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    pv.set_defaults(func=cmd_pretrain_vision)

    router = sub.add_parser("router", help="Pattern Router: annotate, train, evaluate")
    rsub = router.add_subparsers(dest="router_command", required=True, metavar="SUBCOMMAND")

    rdemo = rsub.add_parser(
        "demo",
        help="the pattern layer end to end on a synthetic dataset",
        description="Writes a synthetic bimanual LeRobotDataset, auto-annotates it and "
        "reports agreement with its ground truth, trains a full-size router for a few "
        "epochs, and evaluates Pattern SR / Switch SR on held-out episodes.",
    )
    rdemo.add_argument("--out", default="outputs/router_demo", help="output folder")
    rdemo.add_argument("--episodes", type=int, default=16, help="synthetic episodes")
    rdemo.add_argument("--epochs", type=int, default=3, help="router training epochs")
    _add_device(rdemo)
    rdemo.set_defaults(func=cmd_router_demo)

    ann = rsub.add_parser(
        "annotate",
        help="propose pattern segments from gripper/effort/speed signals",
        description="Auto-annotates every episode (grasp force -> holding, effort while "
        "holding -> dexterous contact, last speed minimum before a grasp -> pre-contact), "
        "writes segments.json, an agreement report against manual labels when the dataset "
        "has hint.pattern or --labels is given, and optionally a labelled dataset copy.",
    )
    ann.add_argument("--dataset", required=True, help="LeRobotDataset v3 folder")
    ann.add_argument("--out", required=True, help="output folder")
    ann.add_argument(
        "--labels",
        help="manual segments JSON {'episodes': {'0': [[s, e, label]]}}; "
        "used as the reference, and written with --write-dataset",
    )
    ann.add_argument(
        "--write-dataset",
        action="store_true",
        help="write OUT/dataset: the input plus hint.pattern (auto, or --labels)",
    )
    ann.add_argument("--vocabulary", default="bimanual", choices=["bimanual", "single_arm"])
    ann.set_defaults(func=cmd_router_annotate)

    tr = rsub.add_parser(
        "train",
        help="train a router (paper recipe by default)",
        description="Trains PatternRouter on one or more datasets with observation.images.{global,"
        "left_wrist,right_wrist}, observation.state, observation.effort and hint.pattern. "
        "Defaults are the paper's: 90/10 episode split (seed 0), AdamW wd 5e-4, lr 5e-5 -> "
        "3e-7 cosine, 5 warm-up epochs of 50, batch 64, label smoothing 0.05, clip 5.0.",
    )
    tr.add_argument(
        "--dataset",
        required=True,
        nargs="+",
        help="one or more LeRobotDataset v3 folders of one robot, trained on jointly (the "
        "paper trains one router on all three tasks' annotations); each is split 90/10 by "
        "episode on its own",
    )
    tr.add_argument("--out", required=True, help="run folder (checkpoint/, train_log.json)")
    tr.add_argument("--epochs", type=int, default=50)
    tr.add_argument("--warmup-epochs", type=int, default=5)
    tr.add_argument("--batch-size", type=int, default=64)
    tr.add_argument("--lr", type=float, default=5e-5)
    tr.add_argument("--min-lr", type=float, default=3e-7)
    tr.add_argument("--max-steps", type=int, default=None, help="stop after N steps")
    tr.add_argument(
        "--backbone-weights",
        default=None,
        help="local ResNet-18 ImageNet weights (.pth/.safetensors); freezes stem+layer1-2",
    )
    tr.add_argument("--vocabulary", default="bimanual", choices=["bimanual", "single_arm"])
    tr.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        default=[120, 160],
        metavar=("H", "W"),
        help="the router's input per view, each side >= 16 (default: the paper's 120 160); "
        "frames are resized to it, and a smaller size trains and runs faster on a CPU",
    )
    tr.add_argument("--workers", type=int, default=0, help="data-loading worker processes")
    tr.add_argument("--seed", type=int, default=0)
    _add_device(tr)
    tr.set_defaults(func=cmd_router_train)

    ev = rsub.add_parser(
        "eval",
        help="Pattern SR, confusion matrix, progress MAE and Switch SR",
        description="Evaluates a checkpoint on whole episodes: raw per-frame metrics and, "
        "through the transition gate, Switch SR (a true boundary is switched when the gated "
        "transition to its label fires within ±k frames).",
    )
    ev.add_argument(
        "--checkpoint", required=True, help="folder with config.json + model.safetensors"
    )
    ev.add_argument("--dataset", required=True, help="LeRobotDataset v3 folder")
    ev.add_argument("--out", required=True, help="folder for metrics.json and confusion.png")
    ev.add_argument(
        "--split",
        default="val",
        choices=["val", "all"],
        help="val: the checkpoint's held-out episodes (default); all: every episode",
    )
    ev.add_argument(
        "--k", type=int, default=None, help="Switch SR tolerance in frames (default: --persistence)"
    )
    ev.add_argument("--hi", type=float, default=0.7)
    ev.add_argument("--lo", type=float, default=0.3)
    ev.add_argument("--persistence", type=int, default=5)
    ev.add_argument("--workers", type=int, default=0)
    _add_device(ev)
    ev.set_defaults(func=cmd_router_eval)
    return p


def main(argv: list[str] | None = None) -> int:
    import logging

    # We pick the video backend ourselves (hint.data.schema.video_backend); LeRobot's
    # own fallback warning prints a long FFmpeg traceback when torchcodec cannot load.
    logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
    from hint.machine import quiet_known_warnings

    quiet_known_warnings()
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
