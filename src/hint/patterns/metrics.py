"""Routing metrics (pure functions) and the router evaluation report.

- Pattern SR per label: fraction of that label's frames predicted correctly
  (recall), plus their mean and the overall frame accuracy.
- Confusion matrix: rows = true label, columns = predicted label.
- Progress MAE: of phi on the active family's head; also over every supervised
  head (adds the family just left, target 1).
- Switch SR: a true boundary (label change to L at frame t) counts as switched
  when the gated transition to L fires within frames [t-k, t+k]. k defaults to
  the gate's persistence: by design the gate may wait that long for a stable
  candidate, and the paper counts a switch as "detected", not "detected at
  once". The report also gives the mean delay and what accepted each event.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hint.patterns.gate import TransitionGate, run_gate
from hint.patterns.labels import boundaries
from hint.patterns.vocabulary import Vocabulary
from hint.types import Transition


def confusion_matrix(true: np.ndarray, pred: np.ndarray, num_labels: int) -> np.ndarray:
    """(L, L) counts; labels are 1-based."""
    m = np.zeros((num_labels, num_labels), dtype=np.int64)
    np.add.at(m, (np.asarray(true) - 1, np.asarray(pred) - 1), 1)
    return m


def pattern_sr(confusion: np.ndarray) -> dict[int, float | None]:
    """Per-label recall; None for labels without frames."""
    support = confusion.sum(1)
    return {
        i + 1: (float(confusion[i, i] / support[i]) if support[i] else None)
        for i in range(len(confusion))
    }


def progress_mae(pred: np.ndarray, targets: np.ndarray, mask: np.ndarray) -> float:
    return float(np.abs(pred - targets)[mask].mean()) if mask.any() else float("nan")


def _active_mask(labels: np.ndarray, vocab: Vocabulary) -> np.ndarray:
    mask = np.zeros((len(labels), 4), dtype=bool)
    mask[np.arange(len(labels)), vocab.family_index(labels)] = True
    return mask


def switch_events(true_labels: np.ndarray, transitions: Sequence[Transition], k: int) -> list[dict]:
    """One record per true boundary: did a gated transition to its label fire within ±k?

    Matching is one-to-one (each event serves at most one boundary, nearest
    first), so one event cannot be credited to two nearby boundaries. Each
    record carries ``event`` = the index of the matched transition or None.
    """
    bounds = boundaries(true_labels)
    pairs = sorted(
        (abs(e.frame - t), b, i)
        for b, (t, _, to) in enumerate(bounds)
        for i, e in enumerate(transitions)
        if e.to_label == to and abs(e.frame - t) <= k
    )
    match: dict[int, int] = {}
    used: set[int] = set()
    for _, b, i in pairs:
        if b not in match and i not in used:
            match[b] = i
            used.add(i)
    out = []
    for b, (t, frm, to) in enumerate(bounds):
        i = match.get(b)
        delay = transitions[i].frame - t if i is not None else None
        out.append(
            {
                "frame": t,
                "from": frm,
                "to": to,
                "switched": i is not None,
                "delay": delay,
                "event": i,
            }
        )
    return out


def routing_report(
    true: np.ndarray,
    pred: np.ndarray,
    pred_progress: np.ndarray,
    targets: np.ndarray,
    mask: np.ndarray,
    episodes: np.ndarray,
    vocab: Vocabulary,
    gate: TransitionGate | None = None,
    k: int | None = None,
) -> dict:
    """Every routing metric for predictions over whole episodes (rows in frame order)."""
    gate = gate or TransitionGate(vocab=vocab)
    k = gate.persistence if k is None else k
    conf = confusion_matrix(true, pred, vocab.num_labels)
    per_label = pattern_sr(conf)
    switches: list[dict] = []
    spurious = 0
    reasons: dict[str, int] = {}
    for ep in np.unique(episodes):
        rows = np.flatnonzero(episodes == ep)
        _, events = run_gate(pred[rows], pred_progress[rows], gate)
        for e in events:
            reasons[str(e.reason)] = reasons.get(str(e.reason), 0) + 1
        ep_switches = switch_events(true[rows], events, k)
        for s in ep_switches:
            s["episode"] = int(ep)
        switches += ep_switches
        spurious += len(events) - sum(s["switched"] for s in ep_switches)
    n_switch = len(switches)
    n_ok = sum(s["switched"] for s in switches)
    delays = [s["delay"] for s in switches if s["switched"]]
    valid = [v for v in per_label.values() if v is not None]
    return {
        "frames": len(true),
        "episodes": len(np.unique(episodes)),
        "frame_accuracy": float((true == pred).mean()) if len(true) else float("nan"),
        "pattern_sr": {vocab.pattern(i).name: v for i, v in per_label.items()},
        "mean_pattern_sr": float(np.mean(valid)) if valid else float("nan"),
        "confusion": conf.tolist(),
        "labels": [p.name for p in vocab.patterns],
        # phi of the active family, and all supervised heads (phi + "just left" = 1)
        "progress_mae": progress_mae(pred_progress, targets, _active_mask(true, vocab)),
        "progress_mae_supervised": progress_mae(pred_progress, targets, mask),
        "switch": {
            "k": k,
            "boundaries": n_switch,
            "switched": int(n_ok),
            "switch_sr": float(n_ok / n_switch) if n_switch else float("nan"),
            "mean_abs_delay": float(np.mean(np.abs(delays))) if delays else float("nan"),
            "spurious_transitions": int(spurious),
            "accepted_by": reasons,
            "gate": {"hi": gate.hi, "lo": gate.lo, "persistence": gate.persistence},
        },
    }


def plot_confusion(report: dict, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conf = np.asarray(report["confusion"], dtype=np.float64)
    norm = conf / np.maximum(conf.sum(1, keepdims=True), 1)
    names = report["labels"]
    fig, ax = plt.subplots(figsize=(1.2 * len(names) + 2, 1.0 * len(names) + 1.5))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(names)):
        for j in range(len(names)):
            color = "white" if norm[i, j] > 0.6 else "black"
            ax.text(
                j,
                i,
                f"{int(conf[i, j])}\n{norm[i, j]:.0%}",
                ha="center",
                va="center",
                fontsize=8,
                color=color,
            )
    ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    sw = report["switch"]
    ax.set_title(
        f"frame acc {report['frame_accuracy']:.1%} · Switch SR {sw['switch_sr']:.1%} (±{sw['k']})",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_timelines(
    true: np.ndarray,
    pred: np.ndarray,
    pred_progress: np.ndarray,
    episodes: np.ndarray,
    vocab: Vocabulary,
    gate: TransitionGate,
    path: str | Path,
    max_episodes: int = 6,
) -> None:
    """Per episode: ground-truth, raw router and gated pattern as colour bands."""
    rows = []
    for ep in [int(e) for e in np.unique(episodes)][:max_episodes]:
        idx = np.flatnonzero(episodes == ep)
        gated, events = run_gate(pred[idx], pred_progress[idx], gate)
        rows.append(
            {
                "title": f"episode {ep}",
                "bands": {"true": true[idx], "raw": pred[idx], "gated": gated},
                "transitions": [e.frame for e in events],
            }
        )
    plot_pattern_rows(rows, vocab, path)


def plot_pattern_rows(rows: Sequence[dict], vocab: Vocabulary, path: str | Path) -> None:
    """One panel per row: named label bands (e.g. true / raw / gated) over frames.

    Each row is ``{"title", "bands": {name: labels}, "transitions": [frame],
    "marks": [(frame, text)]}``; ``transitions`` (accepted gate events) are
    black ticks on the last band, ``marks`` (e.g. commitment changes) dashed
    red lines across the panel with their text above it. Frames without a
    label (0, or past the end of a shorter band) are drawn grey.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    if not rows:
        raise ValueError("plot_pattern_rows: no rows to plot")
    colors = plt.get_cmap("tab10").colors[: vocab.num_labels]
    cmap = ListedColormap([*colors, (0.85, 0.85, 0.85)])  # last: no data
    height = sum(0.45 * len(r["bands"]) + 1.0 for r in rows) + 0.5
    fig, axes = plt.subplots(len(rows), 1, figsize=(10, height), squeeze=False)
    for ax, row in zip(axes[:, 0], rows, strict=True):
        names = list(row["bands"])
        n = max(len(v) for v in row["bands"].values())
        bands = np.full((len(names), max(n, 1)), vocab.num_labels, dtype=np.int64)  # grey
        for i, name in enumerate(names):
            v = np.asarray(row["bands"][name], dtype=np.int64)
            bands[i, : len(v)] = np.where(v >= 1, v - 1, vocab.num_labels)  # 0: no label, grey
        ax.imshow(
            bands,
            aspect="auto",
            cmap=cmap,
            vmin=-0.5,
            vmax=vocab.num_labels + 0.5,
            interpolation="nearest",
        )
        last = 1 / len(names)
        for f in row.get("transitions", ()):
            ax.axvline(f - 0.5, ymin=0, ymax=last, color="black", lw=1)  # accepted
        for f, text in row.get("marks", ()):
            ax.axvline(f - 0.5, color="crimson", lw=0.9, ls="--")
            ax.text(
                f, -0.6, text, fontsize=6, color="crimson", rotation=0, va="bottom", clip_on=False
            )
        ax.set_yticks(range(len(names)), names, fontsize=8)
        ax.set_title(
            row.get("title", ""), fontsize=8, loc="left", pad=16 if row.get("marks") else 4
        )
    axes[-1, 0].set_xlabel("frame")
    handles = [Patch(color=c, label=p.name) for c, p in zip(colors, vocab.patterns, strict=True)]
    fig.legend(handles=handles, loc="lower center", ncol=min(6, len(handles)), fontsize=7)
    fig.tight_layout(rect=(0, 0.45 / height, 1, 1))  # bottom 0.45 in: the legend
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(report: dict, out_dir: str | Path) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(report, indent=2))
    plot_confusion(report, out_dir / "confusion.png")
    return out_dir / "metrics.json"
