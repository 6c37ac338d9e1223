"""Evaluate a router checkpoint on a LeRobotDataset (whole episodes, gated)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hint.data.schema import open_dataset
from hint.patterns.dataset import RouterFrames, load_router_frames
from hint.patterns.gate import TransitionGate
from hint.patterns.metrics import plot_timelines, routing_report, write_report
from hint.patterns.router import PatternRouter
from hint.patterns.train import predict


def evaluate_router(
    model: PatternRouter,
    frames: RouterFrames,
    episodes: list[int],
    gate: TransitionGate | None = None,
    k: int | None = None,
    device: str = "cpu",
    progress: bool = True,
    timeline: str | Path | None = None,
) -> dict:
    """Routing report over ``episodes`` of ``frames``; optionally a timeline PNG."""
    vocab = model.config.vocab
    if not episodes:
        raise ValueError("no episodes to evaluate (is the validation split empty?)")
    rows = np.concatenate([frames.episode_rows(e) for e in episodes])
    model.to(device)
    pred, prog = predict(model, frames, rows, device, progress=progress)
    gate = gate or TransitionGate(vocab=vocab)
    gate.vocab = vocab
    if timeline is not None:
        Path(timeline).parent.mkdir(parents=True, exist_ok=True)
        plot_timelines(frames.labels[rows], pred, prog, frames.episode[rows], vocab, gate, timeline)
    return routing_report(
        frames.labels[rows],
        pred,
        prog,
        frames.targets[rows],
        frames.mask[rows],
        frames.episode[rows],
        vocab,
        gate,
        k,
    )


def held_out_episodes(meta: dict, dataset: str | Path) -> tuple[list[int], str | None]:
    """The episodes of ``dataset`` a checkpoint held out from training, and a warning when
    it cannot tell (trained on another folder)."""
    here = Path(dataset).resolve()
    sets = meta.get("datasets") or []
    for s in sets:
        if Path(s["root"]).resolve() == here:
            return [int(e) for e in s["val_episodes"]], None
    if len(sets) > 1:  # jointly trained, and not on this folder
        roots = ", ".join(s["root"] for s in sets)
        raise ValueError(
            f"the checkpoint was trained on {roots}, not on '{dataset}': it holds out no "
            "episodes of it; evaluate one of those folders or use --split all"
        )
    episodes = [int(e) for e in meta.get("val_episodes", [])]
    if not episodes:
        raise ValueError("the checkpoint records no validation episodes; use --split all")
    trained_on = meta.get("dataset")
    if trained_on and Path(trained_on).resolve() != here:
        return episodes, (
            f"the checkpoint was trained on '{trained_on}', not '{dataset}': its validation "
            "episode ids may not be held out here"
        )
    return episodes, None


def evaluate_checkpoint(
    checkpoint: str | Path,
    dataset: str | Path,
    out_dir: str | Path,
    split: str = "val",
    k: int | None = None,
    gate: TransitionGate | None = None,
    device: str = "cpu",
    workers: int = 0,
    progress: bool = True,
) -> dict:
    """Load, evaluate on the checkpoint's validation episodes (or all), write the report."""
    model = PatternRouter.from_pretrained(checkpoint)
    ds = open_dataset(dataset)
    notes = []
    if split == "val":
        episodes, note = held_out_episodes(model.config.metadata, dataset)
        if note:
            notes.append(note)
            print(f"warning: {note}")
    elif split == "all":
        episodes = None
    else:
        raise ValueError(f"split must be 'val' or 'all', got {split!r}")
    frames = load_router_frames(
        ds,
        model.config.vocab,
        model.config.image_size,
        episodes=episodes,
        workers=workers,
        progress=progress,
    )
    episodes = frames.episodes
    report = evaluate_router(
        model, frames, episodes, gate, k, device, progress, Path(out_dir) / "timeline.png"
    )
    report = {
        "checkpoint": str(checkpoint),
        "dataset": str(dataset),
        "split": split,
        "notes": notes,
        **report,
    }
    write_report(report, out_dir)
    return report
