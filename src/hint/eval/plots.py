"""PNG plots of an evaluation (matplotlib Agg): metric bars with Wilson whiskers,
one pattern timeline per episode, per-module latency boxes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from hint.eval.latency import MODULES
from hint.eval.records import TrialRecord
from hint.patterns.metrics import plot_pattern_rows
from hint.patterns.vocabulary import Vocabulary

METRICS = (("IS", "IS"), ("SubSR", "Sub.SR"), ("FullSR", "Full SR"))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _slug(s: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in s)


def plot_metric_bars(tables: Mapping, path: str | Path) -> None:
    """One panel per task/split cell: IS / Sub.SR / Full SR bars per method, 95% CI whiskers."""
    plt = _plt()
    methods, cells = tables["methods"], tables["cells"]
    by = {(g["method"], g["cell"]): g["outcomes"] for g in tables["cells_table"]}
    ncol = min(3, len(cells))
    nrow = -(-len(cells) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow + 0.6), squeeze=False)
    colors = plt.get_cmap("tab10").colors
    width = 0.8 / max(len(methods), 1)
    for ax, cell in zip(axes.flat, cells, strict=False):
        for mi, m in enumerate(methods):
            o = by.get((m, cell))
            if o is None:
                continue
            x = np.arange(len(METRICS)) + (mi - (len(methods) - 1) / 2) * width
            vals, lo, hi = [], [], []
            for key, _ in METRICS:
                d = o[key]
                r = d["rate"] if d["rate"] is not None else np.nan
                vals.append(100 * r)
                lo.append(100 * (r - d["ci95"][0]) if d["ci95"][0] is not None else 0)
                hi.append(100 * (d["ci95"][1] - r) if d["ci95"][1] is not None else 0)
            ax.bar(x, vals, width * 0.92, color=colors[mi % 10], label=m)
            ax.errorbar(x, vals, yerr=[lo, hi], fmt="none", ecolor="black", capsize=3, lw=1)
        trials = ", ".join(
            f"{m} {by[(m, cell)]['FullSR']['opportunities']}" for m in methods if (m, cell) in by
        )
        ax.set_title(f"{cell}\ntrials: {trials}", fontsize=9)
        ax.set_xticks(range(len(METRICS)), [name for _, name in METRICS], fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel("%", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    for ax in list(axes.flat)[len(cells) :]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(methods), 5), fontsize=8)
    fig.suptitle("IS / Sub.SR / Full SR with 95% Wilson intervals", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 0.97))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def timeline_row(r: TrialRecord) -> dict:
    """A ``plot_pattern_rows`` row for one episode: true / raw / gated, transitions, commitments."""
    bands = {}
    for name, labels in (
        ("true", r.pattern_true),
        ("raw", r.pattern_raw),
        ("gated", r.pattern_gated),
    ):
        if len(labels):
            bands[name] = labels
    marks = []
    for c in r.commitments:
        target = c.get("target")
        marks.append(
            (int(c["frame"]), "done" if target is None else f"{c.get('role', '')[:1]}:{target}")
        )
    return {
        "title": f"{r.method}  {r.task}/{r.split}  seed {r.seed}"
        + ("  (success)" if r.full_success else "  (failed)")
        + "   | black ticks: accepted transitions, red dashes: commitments (o: object, g: goal)",
        "bands": bands,
        "transitions": [int(t["frame"]) for t in r.transitions],
        "marks": marks,
    }


def plot_latency(records: Sequence[TrialRecord], path: str | Path) -> bool:
    """Box per module (steps where it ran) and method, log scale; False when nothing is timed."""
    plt = _plt()
    methods = sorted({r.method for r in records if r.timings})
    if not methods:
        return False
    # modules, then the whole step split by kind (a reasoning step and a tracking step differ)
    series: list[tuple[str, object]] = [
        (k, lambda t, k=k: t.ms.get(k))
        for k in MODULES
        if any(k in t.ms for r in records for t in r.timings)
    ]
    for kind in ("reasoning", "tracking", "base"):
        if any(t.kind == kind for r in records for t in r.timings):
            series.append(
                (
                    f"step ({kind})",
                    lambda t, kind=kind: t.ms.get("total") if t.kind == kind else None,
                )
            )
    keys = [name for name, _ in series]
    fig, ax = plt.subplots(figsize=(max(7, 1.2 * len(keys) * max(1, len(methods) / 2)), 4.2))
    colors = plt.get_cmap("tab10").colors
    width = 0.8 / len(methods)
    for mi, m in enumerate(methods):
        data, pos = [], []
        for ki, (_, get) in enumerate(series):
            v = [
                x for r in records if r.method == m for t in r.timings if (x := get(t)) is not None
            ]
            if v:
                data.append(v)
                pos.append(ki + (mi - (len(methods) - 1) / 2) * width)
        if not data:
            continue
        bp = ax.boxplot(
            data,
            positions=pos,
            widths=width * 0.85,
            patch_artist=True,
            medianprops={"color": "black"},
        )
        for b in bp["boxes"]:
            b.set_facecolor(colors[mi % 10])
            b.set_alpha(0.75)
        for f in bp["fliers"]:
            f.set_markersize(3)
        ax.plot([], [], color=colors[mi % 10], lw=6, label=m)
    ax.set_xticks(range(len(keys)), keys, fontsize=8, rotation=20)
    ax.set_yscale("log")
    ax.set_ylabel("ms per step where the module ran (log)", fontsize=8)
    ax.grid(axis="y", alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("Per-module latency", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def write_plots(
    records: Sequence[TrialRecord], tables: Mapping, out_dir: str | Path, vocab: Vocabulary
) -> dict[str, list[str]]:
    """All plots under ``out_dir/plots``; returns their paths relative to ``out_dir``."""
    out_dir = Path(out_dir)
    plots = out_dir / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    out: dict[str, list[str]] = {"metrics": [], "timelines": [], "latency": []}
    plot_metric_bars(tables, plots / "metrics.png")
    out["metrics"].append("plots/metrics.png")
    for r in records:
        if r.error is not None or not (r.pattern_true or r.pattern_raw or r.pattern_gated):
            continue
        name = f"timeline_{_slug(r.method)}_{_slug(r.task)}-{_slug(r.split)}_seed{r.seed}.png"
        plot_pattern_rows([timeline_row(r)], vocab, plots / name)
        out["timelines"].append(f"plots/{name}")
    if plot_latency(records, plots / "latency.png"):
        out["latency"].append("plots/latency.png")
    return {k: v for k, v in out.items() if v}
