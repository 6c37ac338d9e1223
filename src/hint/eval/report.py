"""Evaluation report: trial records -> results.json, report.md and PNG plots.

    write_report(records, out_dir, meta)   # after a run
    rereport("old/results.json", out_dir)  # the same report again, from the file
                                           # (video links follow: relative to out_dir)

Tables (paper, supplement "Metrics, Results, and Statistical Reporting"):
IS / Sub.SR / Full SR per method and task/split cell with Wilson intervals,
the event table "credited/opportunities (rate)", first-cause failures,
routing (Pattern SR, Switch SR, spurious transitions, what accepted them),
perception counters, latency. Everything is computed from the records, so a
results file re-reports without re-running.

A crashed episode (``error`` set) counts as a failed trial in Full SR and as
zero credit on its 2 * len(plan) decisions and len(plan) subtasks (the
denominators the judge would have used), and is listed with its error.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from hint.eval.latency import (
    comparison_markdown,
    latency_summary,
    paper_comparison,
    step_latency_table,
    step_table_markdown,
)
from hint.eval.metrics import (
    CONTACT_TASKS,
    FAILURE_CAUSES,
    EventCount,
    first_cause,
    format_ci,
    plan_length,
    records_switch_sr,
    release_counts,
    resolve_entities,
    trial_pattern_sr,
    wilson_interval,
)
from hint.eval.reach import (
    BROUGHT_MM,
    DEFAULT_GRASP_MM,
    DESCENT_MARGIN_MM,
    NEAR_MM,
    place_funnel,
    reach_funnel,
)
from hint.eval.records import TrialRecord
from hint.patterns.vocabulary import Vocabulary, get_vocabulary

TASK_ORDER = ("sorting", "spelling", "peg")
SPLIT_ORDER = ("id", "ood")
PERCEPTION_CALLS = ("grounded", "tracked", "regrounded", "held")
VLM_TIMEOUT_KEY = "vlm_timeout"  # perception["failures"] key the runtime uses for VLM timeouts
RESULTS_VERSION = 1


# ---------------------------------------------------------------- grouping


def cell_of(r: TrialRecord) -> str:
    """The table column a trial belongs to: task/split, plus the sorting setting."""
    return "/".join(x for x in (r.task, r.split, r.setting) if x)


def _cell_key(cell: str) -> tuple:
    task, split, *rest = [*cell.split("/"), ""]
    return (
        TASK_ORDER.index(task) if task in TASK_ORDER else len(TASK_ORDER),
        task,
        SPLIT_ORDER.index(split) if split in SPLIT_ORDER else len(SPLIT_ORDER),
        *rest,
    )


def _method_key(m: str) -> tuple:
    return (0 if m == "base" else 1 if m == "hint" else 2, m)


def ordered(records: Sequence[TrialRecord]) -> tuple[list[str], list[str]]:
    """(methods, cells) in report order: base, hint, hint ablations; sorting, spelling, peg."""
    methods = sorted({r.method for r in records}, key=_method_key)
    cells = sorted({cell_of(r) for r in records}, key=_cell_key)
    return methods, cells


def _group(records: Sequence[TrialRecord]) -> dict[tuple[str, str], list[TrialRecord]]:
    out: dict[tuple[str, str], list[TrialRecord]] = {}
    for r in records:
        out.setdefault((r.method, cell_of(r)), []).append(r)
    return out


# ---------------------------------------------------------------- aggregation


def outcome_counts(trials: Sequence[TrialRecord]) -> dict:
    """Pooled IS / Sub.SR event counts and Full SR for one (method, cell); crashes count as 0."""
    is_ev, sub_ev = EventCount(0, 0), EventCount(0, 0)
    wins = unknown = 0
    for r in trials:
        if r.error is not None:
            m = plan_length(r)  # the runner may not know the plan of an episode that crashed
            if m is None:
                unknown += 1
                continue
            is_ev += EventCount(0, 2 * m)
            sub_ev += EventCount(0, m)
            continue
        is_ev += EventCount.of(r.decisions)
        sub_ev += EventCount.of(r.credits)
        wins += bool(r.full_success)
    n = len(trials)
    out = {
        "trials": n,
        "crashed": sum(r.error is not None for r in trials),
        "crashed_without_plan": unknown,  # not in IS / Sub.SR denominators (plan unknown)
    }
    for name, ev in (("IS", is_ev), ("SubSR", sub_ev), ("FullSR", EventCount(wins, n))):
        lo, hi = (
            wilson_interval(ev.credited, ev.opportunities) if ev.opportunities else (None, None)
        )
        out[name] = {
            "credited": ev.credited,
            "opportunities": ev.opportunities,
            "rate": ev.rate if ev.opportunities else None,
            "ci95": [lo, hi],
        }
    return out


def failure_counts(trials: Sequence[TrialRecord], vocab: Vocabulary | None = None) -> dict:
    """First cause per trial, counted; ``contact`` is None where the task has no contact stage."""
    kw = {"vocab": vocab} if vocab is not None else {}
    counts = Counter(first_cause(r, **kw) for r in trials if r.error is None)
    task = trials[0].task
    out = {"trials": len(trials), "success": counts["success"]}
    for c in FAILURE_CAUSES:
        out[c] = counts[c] if (c != "contact" or task in CONTACT_TASKS) else None
    out["crashed"] = sum(r.error is not None for r in trials)
    return out


def routing_counts(trials: Sequence[TrialRecord], vocab: Vocabulary, k: int) -> dict | None:
    """Pattern SR (raw router and gate output) and Switch SR; None without routing streams."""
    ok = [r for r in trials if r.error is None and (r.pattern_raw or r.transitions)]
    if not ok:
        return None
    with_truth = [r for r in ok if r.pattern_true]
    for r in with_truth:
        for name in ("pattern_raw", "pattern_gated"):
            n = len(getattr(r, name))
            if n and n != len(r.pattern_true):
                raise ValueError(
                    f"{r.method} {cell_of(r)} seed {r.seed}: {name} has {n} steps but "
                    f"pattern_true has {len(r.pattern_true)}"
                )
    raw = trial_pattern_sr(
        [r.pattern_true for r in with_truth], [r.pattern_raw for r in with_truth], vocab
    )
    gated = trial_pattern_sr(
        [r.pattern_true for r in with_truth], [r.pattern_gated for r in with_truth], vocab
    )
    switch = records_switch_sr(ok, k)
    return {
        "trials": len(ok),
        "with_ground_truth": len(with_truth),
        "pattern_source": sorted({r.pattern_source for r in with_truth if r.pattern_source}),
        "raw": raw,
        "gated": gated,
        "switch": switch,
    }


def perception_counts(trials: Sequence[TrialRecord]) -> dict | None:
    reports = [r.perception for r in trials if r.perception]
    if not reports:
        return None
    calls: Counter[str] = Counter()
    failures: Counter[str] = Counter()
    for p in reports:
        calls.update(p.get("calls", {}))
        failures.update(p.get("failures", {}))
    return {
        "trials": len(reports),
        "privileged": any(p.get("privileged") for p in reports),
        "calls": dict(calls),
        "failures": dict(failures),
        "vlm_timeouts": failures.get(VLM_TIMEOUT_KEY, 0),
    }


def _refuse_mixed_weights(method: str, cell: str, trials: Sequence[TrialRecord]) -> None:
    """One row of one cell is one model: its trials must share their weight digests."""
    seeds: dict[tuple, list[int]] = {}
    for r in trials:
        if r.weights:  # crashed before loading, or written before digests were recorded
            seeds.setdefault(tuple(sorted(r.weights.items())), []).append(r.seed)
    if len(seeds) > 1:
        kinds = "; ".join(
            f"{', '.join(f'{k} {v}' for k, v in w)} (seeds {', '.join(map(str, sorted(s)))})"
            for w, s in seeds.items()
        )
        raise ValueError(
            f"{cell} {method}: the trials come from different weights ({kinds}); pooling them "
            "would mix two models in one result. Move one model's trial files out of the "
            "folder (OUT/trials/<cell>/<method>/) and report again"
        )


def aggregate(records: Sequence[TrialRecord], meta: Mapping | None = None) -> dict:
    """Every table of the report as plain data (what results.json stores under "tables")."""
    meta = dict(meta or {})
    vocab = get_vocabulary(meta.get("vocabulary", "bimanual"))
    k = int(meta.get("switch_k", 5))
    # judge commitments by scene entity: planners commit phrases ("blue basket"), plans
    # name entities ("blue_basket"); the records themselves are left as they are
    records = [replace(r, commitments=[dict(c) for c in r.commitments]) for r in records]
    unresolved = [r for r in records if r.commitments and not resolve_entities(r)]
    methods, cells = ordered(records)
    groups = _group(records)
    for (m, c), trials in groups.items():
        _refuse_mixed_weights(m, c, trials)
    table = []
    for m in methods:
        for c in cells:
            trials = groups.get((m, c))
            if not trials:
                continue
            table.append(
                {
                    "method": m,
                    "cell": c,
                    "outcomes": outcome_counts(trials),
                    "failures": failure_counts(trials, vocab),
                    "routing": routing_counts(trials, vocab, k),
                    "perception": perception_counts(trials),
                    "reach": reach_funnel(trials),
                    "place": place_funnel(trials),
                    "releases": release_counts(trials),
                }
            )
    latency = {}
    for m in methods:
        steps = [t for r in records if r.method == m for t in r.timings]
        if steps:
            latency[m] = {
                "summary": latency_summary(steps),
                "paper_comparison": paper_comparison(steps),
            }
    step_rows = step_latency_table(
        {m: [t for r in records if r.method == m for t in r.timings] for m in latency}
    )
    return {
        "methods": methods,
        "cells": cells,
        "cells_table": table,
        "latency": latency,
        "step_latency": step_rows,
        "unresolved_commitments": [
            {"method": r.method, "cell": cell_of(r), "seed": r.seed} for r in unresolved
        ],
        "crashed": [
            {"method": r.method, "cell": cell_of(r), "seed": r.seed, "error": r.error}
            for r in records
            if r.error is not None
        ],
    }


# ---------------------------------------------------------------- files


def _json_safe(x):
    """NaN/inf -> None (strict JSON), tuples -> lists, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def load_results(path: str | Path) -> tuple[dict, list[TrialRecord]]:
    """(meta, records) from a results.json written by ``write_report``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no results file at {path}")
    data = json.loads(path.read_text())
    if not isinstance(data, dict) or "records" not in data:
        raise ValueError(f"{path} is not a hint results file (no 'records' key)")
    records = []
    for i, d in enumerate(data["records"]):
        try:
            records.append(TrialRecord.from_dict(d))
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: record {i}: {e}") from e
    return dict(data.get("meta", {})), records


def write_report(
    records: Sequence[TrialRecord],
    out_dir: str | Path,
    meta: Mapping | None = None,
    plots: bool = True,
    video_root: str | Path | None = None,
) -> Path:
    """Write results.json, report.md and the PNG plots into ``out_dir``; returns report.md.

    ``video_root``: the folder the records' ``video`` paths are relative to, when it
    is not ``out_dir`` (a re-report elsewhere); the report's links are adjusted.
    """
    records = list(records)
    if not records:
        raise ValueError("write_report: no trial records")
    for i, r in enumerate(records):
        if not isinstance(r, TrialRecord):
            raise TypeError(f"write_report: record {i} is a {type(r).__name__}, not a TrialRecord")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = dict(meta or {})
    tables = aggregate(records, meta)
    results = {
        "version": RESULTS_VERSION,
        "meta": meta,
        "records": [r.as_dict() for r in records],
        "tables": tables,
    }
    # default=str: meta may hold paths or enums; the records are plain already
    text = json.dumps(_json_safe(results), indent=1, allow_nan=False, default=str)
    (out_dir / "results.json").write_text(text)
    figures: dict[str, list[str]] = {}
    if plots:
        from hint.eval import plots as P

        vocab = get_vocabulary(meta.get("vocabulary", "bimanual"))
        figures = P.write_plots(records, tables, out_dir, vocab)
    links = {}
    if video_root is not None:
        for r in records:
            if r.video:
                links[r.video] = os.path.relpath(Path(video_root) / r.video, out_dir)
    path = out_dir / "report.md"
    path.write_text(render_markdown(records, tables, meta, figures, links))
    return path


def rereport(
    results_json: str | Path, out_dir: str | Path | None = None, plots: bool = True
) -> Path:
    """Re-report a results.json (default: into its own folder, so video links still resolve)."""
    meta, records = load_results(results_json)
    root = Path(results_json).parent
    out_dir = root if out_dir is None else Path(out_dir)
    return write_report(records, out_dir, meta, plots=plots, video_root=root)


# ---------------------------------------------------------------- markdown


def _pct_ci(d: dict) -> str:
    if not d["opportunities"]:
        return "--"
    return format_ci(d["credited"], d["opportunities"])


def _ev(d: dict) -> str:
    return str(EventCount(d["credited"], d["opportunities"]))


def _table(header: Sequence[str], rows: Sequence[Sequence], align: str | None = None) -> str:
    align = align or "l" + "r" * (len(header) - 1)
    sep = ["---:" if a == "r" else "---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(sep) + " |"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _rate(x: float | None) -> str:
    return "--" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def outcome_tables_markdown(tables: dict) -> list[str]:
    """The IS / Sub.SR / Full SR table, the event table and the first-cause table (lines)."""
    methods, cells = tables["methods"], tables["cells"]
    by = {(row["method"], row["cell"]): row for row in tables["cells_table"]}
    n_crash = len(tables["crashed"])
    out = []
    # main table: rows = method, columns = cell x metric
    out += ["## IS / Sub.SR / Full SR (%, 95% Wilson CI)", ""]
    header = ["method"] + [f"{c} {m}" for c in cells for m in ("IS", "Sub.SR", "Full SR")]
    rows = []
    for m in methods:
        row = [m]
        for c in cells:
            g = by.get((m, c))
            if g is None:
                row += ["--"] * 3
                continue
            o = g["outcomes"]
            row += [_pct_ci(o["IS"]), _pct_ci(o["SubSR"]), _pct_ci(o["FullSR"])]
        rows.append(row)
    out += [_table(header, rows), ""]

    out += ["## Event table (credited/opportunities (rate))", ""]
    header = ["method", "metric", *cells]
    rows = []
    for m in methods:
        for key, name in (("IS", "IS"), ("SubSR", "Sub.SR"), ("FullSR", "Full SR")):
            row = [m, name]
            for c in cells:
                g = by.get((m, c))
                row.append(_ev(g["outcomes"][key]) if g else "--")
            rows.append(row)
    out += [_table(header, rows, "ll" + "r" * len(cells)), ""]

    out += [
        "## First-cause outcomes",
        "",
        "Each trial is assigned its earliest irreversible error (rules: docs/eval.md); "
        "categories are mutually exclusive and sum to the trials. `--`: the task has no "
        "contact-rich insertion stage.",
        "",
    ]
    crash_col = n_crash > 0
    header = ["method", "cell", "Success", "Reason", "Pick", "Place", "Contact"] + (
        ["Crashed"] if crash_col else []
    )
    rows = []
    for g in tables["cells_table"]:
        f = g["failures"]
        row = [g["method"], g["cell"], f"{f['success']}/{f['trials']}"]
        row += ["--" if f[c] is None else f[c] for c in FAILURE_CAUSES]
        rows.append(row + ([f["crashed"]] if crash_col else []))
    out += [_table(header, rows, "ll" + "r" * (len(header) - 2)), ""]

    reach = [g for g in tables["cells_table"] if g.get("reach")]
    if reach:
        out += [
            "## Reaching the first item",
            "",
            "Where the first subtask's pick goes wrong (hint.eval.reach, privileged "
            f"simulator positions): its arm's gripper came within {NEAR_MM:g} mm of the item "
            f"in x-y (above), got down there to within {DESCENT_MARGIN_MM:g} mm of the "
            "height the scripted expert grasps it at (descended: the grasp point at most "
            f"{DEFAULT_GRASP_MM + DESCENT_MARGIN_MM:g} mm above the table for sorting's items "
            "and spelling's letters; peg's blocks and pegs are held higher, hint.eval.reach), "
            "and grasped it.",
            "",
        ]
        header = ["method", "cell", "above", "descended", "grasped", "closest x-y (median mm)"]
        rows = []
        for g in reach:
            f = g["reach"]
            n = f["trials"]
            xy = f["median_min_xy_mm"]
            counts = [f"{f[k]}/{n}" for k in ("above", "descended", "grasped")]
            rows.append([g["method"], g["cell"], *counts, "--" if xy is None else f"{xy:.0f}"])
        out += [_table(header, rows, "ll" + "r" * (len(header) - 2)), ""]

    place = [g for g in tables["cells_table"] if (g.get("place") or {}).get("grasped")]
    if place:
        out += [
            "## Placing the first item",
            "",
            "Where the first subtask's place goes wrong, over the trials that grasped its "
            "item (hint.eval.reach, privileged simulator positions): the item's centre came "
            f"within {BROUGHT_MM:g} mm of its goal's footprint in x-y (brought), came to rest "
            "in the goal (placed); the closest it came to the footprint and where it was at "
            "the end (0: over it).",
            "",
        ]
        header = ["method", "cell", "grasped", "brought", "placed", "closest (median mm)"]
        header.append("at the end (median mm)")
        rows = []
        for g in place:
            f = g["place"]
            n = f["grasped"]
            counts = [f"{n}/{f['trials']}", f"{f['brought']}/{n}", f"{f['placed']}/{n}"]
            mm = [f[k] for k in ("median_goal_min_xy_mm", "median_goal_end_xy_mm")]
            mm = ["--" if v is None else f"{v:.0f}" for v in mm]
            rows.append([g["method"], g["cell"], *counts, *mm])
        out += [_table(header, rows, "ll" + "r" * (len(header) - 2)), ""]

    released = [g for g in tables["cells_table"] if g.get("releases")]
    if released:
        out += [
            "## Where grasped objects went",
            "",
            "Every pick-release cycle of the cell's trials (not only the judged ones; one "
            "object grasped twice counts twice): released into its own plan goal, into "
            "another receptacle, elsewhere (dropped, slipped, let go beside the goal), or "
            "still held at the end. Choice: own goal over the releases into any receptacle, "
            "which goal was chosen apart from whether the object got there (a policy that "
            "cannot tell the receptacles apart scores about one over their number: 50% for "
            "sorting's two). The last two columns split those releases by whether the "
            "object's own goal was the one nearest to where the object started: a policy "
            "that follows the instruction goes to its own goal in both; one that takes the "
            "spatial shortcut, the nearest receptacle, only in the first (`--`: goal "
            "positions not known).",
            "",
        ]
        header = ["method", "cell", "cycles", "own goal", "other receptacle", "elsewhere"]
        header += ["held at the end", "choice (%, 95% Wilson CI)"]
        header += ["own goal nearest: into it", "own goal farther: into it"]
        rows = []
        for g in released:
            f = g["releases"]
            counts = [f[k] for k in ("cycles", "own_goal", "other_receptacle", "elsewhere", "held")]
            choice = f["choice"]
            text = _pct_ci(choice)
            if choice["opportunities"]:
                text += f" ({choice['credited']}/{choice['opportunities']})"
            near = f.get("by_nearest") or {}
            split = [
                f"{near[k]['own_goal']}/{near[k]['releases']}" if near else "--"
                for k in ("nearest", "farther")
            ]
            rows.append([g["method"], g["cell"], *counts, text, *split])
        out += [_table(header, rows, "ll" + "r" * (len(header) - 2)), ""]
    return out


def render_markdown(
    records: Sequence[TrialRecord],
    tables: dict,
    meta: Mapping,
    figures: Mapping[str, list[str]],
    video_links: Mapping[str, str] | None = None,
) -> str:
    out = ["# HINT evaluation report", ""]
    if meta:
        out += [f"- **{k}**: {v}" for k, v in meta.items()]
        out.append("")
    privileged = any((row["perception"] or {}).get("privileged") for row in tables["cells_table"])
    if privileged:
        out += [
            "> **Privileged (oracle) perception**: some runs below used ground-truth grounding/"
            "tracking from the simulator, not a real grounder/tracker. Their numbers bound what "
            "perfect perception gives; they are not perception results.",
            "",
        ]
    n_crash = len(tables["crashed"])
    out += [
        f"{len(records)} trials, {n_crash} crashed. IS / Sub.SR are pooled over the decisions "
        "and subtasks of all trials of a cell (credited/opportunities), Full SR over trials. "
        "Brackets: two-sided 95% Wilson score intervals (for IS / Sub.SR on the pooled counts, "
        "half credits summed; see docs/eval.md). Crashed episodes count as failed trials and as "
        "zero credit.",
        "",
    ]

    no_plan = sum(g["outcomes"]["crashed_without_plan"] for g in tables["cells_table"])
    if no_plan:
        out += [
            f"> {no_plan} crashed trials have no plan (and their variant could not be rebuilt): "
            "they count in Full SR but not in the IS / Sub.SR denominators.",
            "",
        ]
    if tables.get("unresolved_commitments"):
        out += [
            f"> {len(tables['unresolved_commitments'])} trials' commitment phrases could not be "
            "resolved to scene entities (HINT-Bench variant or phrase resolver unavailable); "
            "their targets were compared to the plan by name only.",
            "",
        ]

    out += outcome_tables_markdown(tables)

    routed = [g for g in tables["cells_table"] if g["routing"]]
    if routed:
        out += [
            "## Routing",
            "",
            "Pattern SR: mean per-label recall of the router's argmax (raw) against the "
            "ground-truth pattern, and frame accuracy of the gate output. Switch SR: true "
            "boundaries with an accepted transition to the new label within ±k frames that also "
            "activated the right target (the paper's definition); detected: the transition alone. "
            "Spurious: accepted transitions matched to no boundary.",
            "",
        ]
        header = [
            "method",
            "cell",
            "frames",
            "Pattern SR (raw)",
            "frame acc. raw / gated",
            "Switch SR",
            "detected",
            "mean abs. delay",
            "spurious",
            "accepted by",
        ]
        rows = []
        for g in routed:
            r = g["routing"]
            sw = r["switch"]
            acc = sorted(sw["accepted_by"].items())
            delay = sw["mean_abs_delay"]
            rows.append(
                [
                    g["method"],
                    g["cell"],
                    r["raw"]["frames"],
                    _rate(r["raw"]["mean_pattern_sr"]),
                    f"{_rate(r['raw']['frame_accuracy'])} / {_rate(r['gated']['frame_accuracy'])}",
                    f"{sw['switched']}/{sw['boundaries']} ({_rate(sw['switch_sr'])}), k={sw['k']}",
                    f"{sw['detected']}/{sw['boundaries']}",
                    "--" if delay is None or math.isnan(delay) else f"{delay:.1f}",
                    sw["spurious_transitions"],
                    ", ".join(f"{k} {v}" for k, v in acc) or "--",
                ]
            )
        out += [_table(header, rows, "llrrrrrrrl"), ""]
        no_truth = [g for g in routed if not g["routing"]["with_ground_truth"]]
        if no_truth:
            out += [
                "No ground-truth pattern recorded for: "
                + ", ".join(f"{g['method']} {g['cell']}" for g in no_truth)
                + " (Pattern SR and Switch SR not available there).",
                "",
            ]

    perceived = [g for g in tables["cells_table"] if g["perception"]]
    if perceived:
        out += ["## Perception", ""]
        extra_calls = sorted(
            {k for g in perceived for k in g["perception"]["calls"]} - set(PERCEPTION_CALLS)
        )
        fail_keys = sorted(
            {k for g in perceived for k in g["perception"]["failures"]} - {VLM_TIMEOUT_KEY}
        )
        header = ["method", "cell", "perception", *PERCEPTION_CALLS, *extra_calls]
        header += [f"failures: {k}" for k in fail_keys] + ["VLM timeouts"]
        rows = []
        for g in perceived:
            p = g["perception"]
            row = [g["method"], g["cell"], "privileged (oracle)" if p["privileged"] else "model"]
            row += [p["calls"].get(k, "--") for k in (*PERCEPTION_CALLS, *extra_calls)]
            row += [p["failures"].get(k, 0) for k in fail_keys] + [p["vlm_timeouts"]]
            rows.append(row)
        out += [
            _table(header, rows, "lll" + "r" * (len(header) - 3)),
            "",
            "Counts are summed over trials; `--`: the perception report had no such counter. "
            "After a failure the commitment is held and grounding retried on the next frame.",
            "",
        ]

    if tables["latency"]:
        device = meta.get("device", "this machine")
        out += ["## Latency", "", f"Milliseconds, wall clock, on {device}.", ""]
        for m, lat in tables["latency"].items():
            mods = lat["summary"]["modules"]
            steps = lat["summary"]["steps"]
            out += [
                f"### {m}",
                "",
                "Steps: " + ", ".join(f"{k} {v}" for k, v in steps.items() if v) + ".",
                "",
            ]
            rows = [
                [
                    k,
                    d["n"],
                    f"{d['mean']:.1f}",
                    f"{d['median']:.1f}",
                    f"{d['p99']:.1f}",
                ]
                for k, d in mods.items()
            ]
            out += [
                _table(
                    ["module (steps where it ran)", "steps", "mean", "median (p50)", "p99"], rows
                ),
                "",
            ]
            if any(k in mods for k in ("grounder", "tracker")):
                out += [comparison_markdown(lat["paper_comparison"], device), ""]
        out += [
            "Frame rows: the paper's path sums (reasoning = policy + router + planner + "
            "grounder + overhead, tracking = policy + router + tracker + overhead); "
            "'measured total' is the step's own wall-clock total (a module that ran off its "
            "path, e.g. the tracker on a reasoning frame, is counted there only). "
            "Auxiliary = frame − policy.",
            "",
            "### Control-step latency per step kind",
            "",
            step_table_markdown(tables["step_latency"]),
            "",
        ]

    if tables["crashed"]:
        out += ["## Crashed episodes", "", "Counted as failed trials (Full SR 0, zero credit).", ""]
        for c in tables["crashed"]:
            first, _, rest = str(c["error"]).partition("\n")
            out.append(f"- {c['method']} {c['cell']} seed {c['seed']}: `{first}`")
            if rest.strip():  # the traceback, fenced so markdown keeps its lines
                out += ["", "  ```", *("  " + line for line in rest.rstrip().splitlines()), "  ```"]
        out.append("")

    if figures:
        out += ["## Plots", ""]
        for key, paths in figures.items():
            for p in paths:
                out.append(f"- {key}: [{p}]({p})")
        out.append("")
    videos = [r for r in records if r.video]
    if videos:
        out += ["## Videos", ""]
        links = video_links or {}
        out += [
            f"- {r.method} {cell_of(r)} seed {r.seed}: [{r.video}]({links.get(r.video, r.video)})"
            for r in videos
        ]
        out.append("")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hint.eval RESULTS_JSON [--out DIR] [--no-plots]``: re-report."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m hint.eval", description=main.__doc__)
    ap.add_argument("results", help="a results.json written by write_report / hint eval")
    ap.add_argument("--out", default=None, help="folder for the new report (default: beside it)")
    ap.add_argument("--no-plots", action="store_true", help="tables only")
    args = ap.parse_args(argv)
    path = rereport(args.results, args.out, plots=not args.no_plots)
    print(path)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = [
    "aggregate",
    "cell_of",
    "load_results",
    "main",
    "render_markdown",
    "rereport",
    "write_report",
]
