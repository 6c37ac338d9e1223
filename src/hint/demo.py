"""``hint demo``: the whole HINT loop on mixed sorting with the reference checkpoints.

Five HINT-Bench mixed-sorting episodes (the instruction sets which basket each
group goes to, so the visual fruit->blue habit is wrong in about half of them)
run through the closed loop: the reference Pattern Router decides when the
pattern changes, the planner commits to the next item and basket, perception
boxes it (oracle by default: simulator segmentation; Grounding DINO + SAM2 with
``--perception models``), and the reference tiny_vla policy acts on the
highlighted views with the attention prior. ``--no-hint`` runs the base policy,
trained on the same demonstrations, on the same seeds; both write into the
same folder, so the report compares them side by side.

The reference checkpoints (``checkpoints/`` in the repository) come from
``hint bench reproduce`` (docs/results.md, checkpoints/README.md).
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

REPO_CHECKPOINTS = Path(__file__).resolve().parents[2] / "checkpoints"
ROUTER = "router"
POLICY = {True: "tiny_vla_sorting_hint", False: "tiny_vla_sorting_base"}
DEMO_SEED = 20_000  # neither a training nor an experiment seed
DEMO_MAX_STEPS = 300  # control steps per episode at 10 Hz; the expert needs about 250


def find_checkpoints(path: str | Path | None = None) -> Path:
    """The reference checkpoint folder: ``path``, $HINT_CHECKPOINTS, or the repository's."""
    root = Path(path or os.environ.get("HINT_CHECKPOINTS") or REPO_CHECKPOINTS)
    need = [
        root / ROUTER / "model.safetensors",
        *(root / p / "config.json" for p in POLICY.values()),
    ]
    missing = [str(p) for p in need if not p.is_file()]
    if missing:
        raise FileNotFoundError(
            f"reference checkpoints not found in '{root}' (missing {', '.join(missing)}). Run "
            "`hint demo` from a clone of the repository, pass --checkpoints DIR, or produce "
            "them with `hint bench reproduce --task sorting` (checkpoints/README.md)"
        )
    return root


def outcome_table(records) -> str:
    """IS / Sub.SR / Full SR per method and cell, as aligned text for the terminal."""
    from hint.eval.report import aggregate

    tables = aggregate(records)

    def cell(d):
        if d["rate"] is None:
            return "--"
        lo, hi = d["ci95"]
        return f"{100 * d['rate']:5.1f} [{100 * lo:4.1f}, {100 * hi:5.1f}]"

    header = ["method", "cell", "trials", "IS % [95% CI]", "Sub.SR %", "Full SR %"]
    rows = [header]
    for g in tables["cells_table"]:
        o = g["outcomes"]
        rows.append(
            [
                g["method"],
                g["cell"],
                str(o["trials"]),
                cell(o["IS"]),
                cell(o["SubSR"]),
                cell(o["FullSR"]),
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows)


def run_demo(
    out: str | Path = "outputs/demo",
    hint: bool = True,
    episodes: int = 5,
    seed: int = DEMO_SEED,
    checkpoints: str | Path | None = None,
    perception: str = "oracle",
    grounder: str | None = None,
    tracker: str | None = None,
    workers: int = 2,
    max_steps: int = DEMO_MAX_STEPS,
    video: bool = True,
    echo=print,
) -> list:
    """Run the episodes, write the report, print the table; returns this run's records."""
    from hint.bench.reproduce import EXPERIMENT
    from hint.eval.cli import load_trials
    from hint.eval.report import write_report
    from hint.eval.runner import EvalConfig, run_eval, weight_digests
    from hint.machine import machine_info, machine_line

    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    root = find_checkpoints(checkpoints)
    out = Path(out)
    cfg = EvalConfig(
        task="sorting",
        split="id",
        setting="mixed",
        episodes=episodes,
        seed=seed,
        policy=str(root / POLICY[hint]),
        hint=hint,
        router=str(root / ROUTER),
        # as the recipe evaluated the reference pair (its HINT rows' `--plan-patterns`)
        plan_patterns=hint and EXPERIMENT.plan_patterns,
        perception=perception,
        grounder_path=grounder,
        tracker_path=tracker,
        action_space="ee",
        image_size=96,
        max_steps=max_steps,
        video=video,
    )
    what = "HINT (highlight + attention prior)" if hint else "the base policy alone"
    echo(
        f"hint demo: {episodes} mixed-sorting episodes (seeds {seed}-{seed + episodes - 1}) "
        f"with {what}, {perception} perception, {workers} worker(s) -> {out}"
    )
    t0 = time.perf_counter()
    records = run_eval(cfg, out, workers=workers)
    wall = time.perf_counter() - t0
    meta = {
        "command": "hint demo" + ("" if hint else " --no-hint"),
        "machine": machine_line(machine_info()),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "wall_s": round(wall, 1),
        "checkpoints": str(root),
    }
    everything = load_trials(out)  # this run and any earlier one in the folder (base / hint)
    # an earlier run of the other method counts only if it used today's checkpoints
    other = dataclasses.replace(
        cfg,
        policy=str(root / POLICY[not hint]),
        hint=not hint,
        plan_patterns=not hint and EXPERIMENT.plan_patterns,
    )
    want = weight_digests(other)  # hashes the checkpoint files: once, not per record
    stale = [r for r in everything if r.method == other.method and r.weights not in ({}, want)]
    if stale:
        everything = [r for r in everything if not any(r is x for x in stale)]
        flag = "--no-hint " if other.method == "base" else ""
        echo(
            f"left out of the report: {len(stale)} {other.method} trial(s) run with other "
            f"checkpoints than {root}; they stay in {out / 'trials'} (move their "
            f"{other.method} folder away and run `hint demo {flag}--out {out}` to compare)"
        )
    report = write_report(everything, out, meta)
    echo("")
    echo(outcome_table(everything))
    echo("")
    crashed = [r for r in records if r.error]
    if crashed:
        echo(f"{len(crashed)} episode(s) crashed; their errors are in {report}")
    echo(f"episodes took {wall:.0f} s. Report: {report}")
    if video:
        echo(f"videos: {out / 'videos'}  (three views, highlight, box and routed frame)")
    if hint:
        echo(f"compare with the base policy on the same seeds: hint demo --no-hint --out {out}")
    return records
