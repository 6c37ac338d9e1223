"""Latency accounting in the paper's form, from per-step ``StepTiming`` lists (pure functions).

Paper (supplement "Routing and Latency Accounting"): an aggregate frame time
is the sum of the modules on that execution path::

    reasoning frame = policy + router + grounder (+ planner) (+ overhead)
    tracking frame  = policy + router + tracker             (+ overhead)
    auxiliary cost  = frame - policy

With the RTX 3090 numbers (policy 185, router 14, SAM2 43, DINO 227, Qwen 431
ms): reasoning 426 / 630 ms, tracking 242 ms, auxiliary 241 / 445 / 57 ms.

We report every frame cost twice: ``measured`` (the step's wall-clock
``total``, which also holds whatever no module timer covers) and
``sum_of_modules`` (the path sum above over the keys the step recorded; a
module that did not run counts 0). Module statistics are taken over the steps
where that module ran (its key is present), so the grounder's mean is the
cost of one grounding step, not averaged with the steps that skipped it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from hint.eval.records import STEP_KINDS, TIMING_KEYS, StepTiming

MODULES = tuple(k for k in TIMING_KEYS if k != "total")
REASONING_PATH = ("policy", "router", "planner", "grounder", "overhead")
TRACKING_PATH = ("policy", "router", "tracker", "overhead")
PATHS = {"reasoning": REASONING_PATH, "tracking": TRACKING_PATH, "base": ("policy",)}

# Paper, "Inference time for each module" (RTX 3090, pi0.5); two values: DINO / Qwen grounder.
PAPER_MS: dict[str, tuple[float, ...]] = {
    "policy": (185.0,),
    "router": (14.0,),
    "tracker": (43.0,),
    "grounder": (227.0, 431.0),
    "reasoning frame": (426.0, 630.0),
    "tracking frame": (242.0,),
    "auxiliary (reasoning)": (241.0, 445.0),
    "auxiliary (tracking)": (57.0,),
}
PAPER_DEVICE = "RTX 3090 (paper; grounder Grounding DINO / Qwen)"


def check_timings(timings: Iterable[StepTiming]) -> list[StepTiming]:
    """The list, after checking kinds, keys and values; errors name the step."""
    out = list(timings)
    for i, t in enumerate(out):
        if t.kind not in STEP_KINDS:
            raise ValueError(f"step {i}: kind {t.kind!r} is not one of {STEP_KINDS}")
        unknown = sorted(set(t.ms) - set(TIMING_KEYS))
        if unknown:
            raise ValueError(f"step {i}: unknown timing keys {unknown}; known: {TIMING_KEYS}")
        for k, v in t.ms.items():
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"step {i}: timing {k!r} must be a finite number >= 0, got {v!r}")
    return out


def describe(values: Sequence[float]) -> dict[str, float]:
    """n, mean, median (= p50), p99 of a sample (numpy's linear-interpolated percentiles)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        nan = float("nan")
        return {"n": 0, "mean": nan, "median": nan, "p50": nan, "p99": nan}
    p50, p99 = np.percentile(v, [50, 99])
    return {
        "n": int(v.size),
        "mean": float(v.mean()),
        "median": float(p50),
        "p50": float(p50),
        "p99": float(p99),
    }


def module_stats(timings: Iterable[StepTiming]) -> dict[str, dict[str, float]]:
    """Per timing key (modules and ``total``): statistics over the steps where it ran."""
    ts = check_timings(timings)
    return {
        k: describe([t.ms[k] for t in ts if k in t.ms])
        for k in TIMING_KEYS
        if any(k in t.ms for t in ts)
    }


def path_sum(t: StepTiming, path: Sequence[str]) -> float:
    return float(sum(t.ms.get(k, 0.0) for k in path))


def frame_costs(timings: Iterable[StepTiming]) -> dict[str, dict]:
    """Per step kind present: measured total and path sum, each with its auxiliary part.

    ``measured`` / ``sum_of_modules`` / ``aux_measured`` / ``aux_sum`` are
    ``describe`` dicts (mean, p50, p99, ...); ``aux`` = the frame minus its policy time.
    """
    ts = check_timings(timings)
    out = {}
    for kind in STEP_KINDS:
        steps = [t for t in ts if t.kind == kind]
        if not steps:
            continue
        missing = [i for i, t in enumerate(steps) if "total" not in t.ms]
        if missing:
            raise ValueError(f"{len(missing)} {kind} steps have no 'total' timing")
        path = PATHS[kind]
        totals = [t.ms["total"] for t in steps]
        sums = [path_sum(t, path) for t in steps]
        policy = [t.ms.get("policy", 0.0) for t in steps]
        out[kind] = {
            "path": list(path),
            "measured": describe(totals),
            "sum_of_modules": describe(sums),
            "aux_measured": describe([a - p for a, p in zip(totals, policy, strict=True)]),
            "aux_sum": describe([a - p for a, p in zip(sums, policy, strict=True)]),
        }
    return out


def latency_summary(timings: Iterable[StepTiming]) -> dict:
    """Everything the report shows for one run: module stats, frame costs, step counts."""
    ts = check_timings(timings)
    return {
        "steps": {k: sum(t.kind == k for t in ts) for k in STEP_KINDS},
        "modules": module_stats(ts),
        "frames": frame_costs(ts),
    }


def step_latency_table(runs: Mapping[str, Iterable[StepTiming]]) -> list[dict]:
    """p50/p99 control-step latency (``total``) per run (e.g. "sync", "async") and step kind.

    The issue's comparison: reasoning against tracking frames, synchronous
    against asynchronous reasoning. One row per (run, kind) with steps.
    """
    rows = []
    for name, timings in runs.items():
        ts = check_timings(timings)
        for kind in STEP_KINDS:
            totals = [t.ms["total"] for t in ts if t.kind == kind and "total" in t.ms]
            if totals:
                rows.append({"run": name, "kind": kind, **describe(totals)})
    return rows


def paper_comparison(timings: Iterable[StepTiming]) -> list[dict]:
    """Our mean times next to the paper's, each also as a ratio to its own policy step.

    Rows follow the paper's table plus the auxiliary costs; ``ours_ms`` is NaN
    where the module never ran. Frame rows use the path sum (the paper's
    accounting); ``measured_ms`` adds the wall-clock total for frames.
    """
    ts = check_timings(timings)
    mods = module_stats(ts)
    frames = frame_costs(ts)
    nan = float("nan")

    def mean_of(d: dict | None, key: str = "mean") -> float:
        return d[key] if d else nan

    ours = {
        "policy": (mean_of(mods.get("policy")), nan),
        "router": (mean_of(mods.get("router")), nan),
        "tracker": (mean_of(mods.get("tracker")), nan),
        "grounder": (mean_of(mods.get("grounder")), nan),
    }
    for kind in ("reasoning", "tracking"):
        f = frames.get(kind)
        ours[f"{kind} frame"] = (
            mean_of(f and f["sum_of_modules"]),
            mean_of(f and f["measured"]),
        )
        ours[f"auxiliary ({kind})"] = (
            mean_of(f and f["aux_sum"]),
            mean_of(f and f["aux_measured"]),
        )
    policy = ours["policy"][0]
    paper_policy = PAPER_MS["policy"][0]
    rows = []
    for name, paper in PAPER_MS.items():
        ms, measured = ours[name]
        rows.append(
            {
                "row": name,
                "ours_ms": ms,
                "measured_ms": measured,
                "ours_x_policy": ms / policy if policy and policy > 0 else nan,
                "paper_ms": list(paper),
                "paper_x_policy": [p / paper_policy for p in paper],
            }
        )
    return rows


def _fmt(v: float, spec: str) -> str:
    return "--" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def comparison_markdown(rows: Sequence[dict], device: str = "this machine") -> str:
    """``paper_comparison`` rows as a markdown table."""
    lines = [
        f"| module / frame | ours ms ({device}) | measured total ms | ours × policy | paper ms | paper × policy |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        paper = " / ".join(_fmt(p, ".0f") for p in r["paper_ms"])
        ratio = " / ".join(_fmt(p, ".2f") for p in r["paper_x_policy"])
        lines.append(
            f"| {r['row']} | {_fmt(r['ours_ms'], '.1f')} | {_fmt(r['measured_ms'], '.1f')} "
            f"| {_fmt(r['ours_x_policy'], '.2f')} | {paper} | {ratio} |"
        )
    return "\n".join(lines)


def step_table_markdown(rows: Sequence[dict]) -> str:
    lines = [
        "| run | step kind | steps | mean ms | p50 ms | p99 ms |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['run']} | {r['kind']} | {r['n']} | {_fmt(r['mean'], '.1f')} "
            f"| {_fmt(r['p50'], '.1f')} | {_fmt(r['p99'], '.1f')} |"
        )
    return "\n".join(lines)
