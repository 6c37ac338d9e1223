"""`hint router demo`: the pattern layer end to end on a synthetic LeRobotDataset.

1. write a synthetic bimanual dataset (LeRobot's own writer, videos),
2. auto-annotate it and report agreement with its ground-truth labels,
3. train a full-size Pattern Router for a few epochs (a short, higher-lr
   schedule so it fits a laptop; `hint router train` defaults to the paper's),
4. evaluate Pattern SR, progress MAE and gated Switch SR on held-out episodes.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from hint.data.schema import open_dataset, read_episodes
from hint.data.synthetic import SynthConfig, write_synthetic_dataset
from hint.patterns.annotate import agreement, annotate_dataset
from hint.patterns.dataset import load_router_frames
from hint.patterns.evaluate import evaluate_router
from hint.patterns.metrics import write_report
from hint.patterns.router import PatternRouter, RouterConfig
from hint.patterns.train import TrainConfig, train_router


def run_demo(out: Path, episodes: int = 16, epochs: int = 3, device: str = "cpu") -> dict:
    if episodes < 5:
        raise ValueError("the demo needs at least 5 episodes (20% are held out for evaluation)")
    t0 = time.time()
    out.mkdir(parents=True, exist_ok=True)
    root = write_synthetic_dataset(out / "dataset", SynthConfig(episodes=episodes), overwrite=True)
    ds = open_dataset(root)
    print(f"[1/4] dataset: {ds.num_episodes} episodes, {ds.num_frames} frames -> {root}")

    eps = read_episodes(ds)
    proposed, _ = annotate_dataset(eps, ds.fps)
    agree = agreement(proposed, [e.labels for e in eps])
    (out / "annotation_agreement.json").write_text(json.dumps(agree, indent=2))
    print(
        f"[2/4] auto-annotation vs ground truth: frame accuracy {agree['frame_accuracy']:.1%}, "
        f"mean boundary error {agree['mean_boundary_error_frames']:.2f} frames"
    )

    cfg = TrainConfig(
        epochs=epochs,
        warmup_epochs=1,
        lr=1e-3,
        min_lr=1e-5,
        batch_size=32,
        val_fraction=0.2,
        device=device,
    )
    result = train_router(ds, out / "router", RouterConfig(), cfg)
    print(f"[3/4] router trained ({result.history[-1]['step']} steps) -> {result.checkpoint}")

    model = PatternRouter.from_pretrained(result.checkpoint)
    frames = load_router_frames(
        ds, model.config.vocab, cache=out / "router" / "cache", progress=False
    )
    report = evaluate_router(
        model, frames, result.val_episodes, device=device, timeline=out / "eval" / "timeline.png"
    )
    write_report(report, out / "eval")
    sw = report["switch"]
    print(
        f"[4/4] held-out episodes {result.val_episodes}: frame accuracy "
        f"{report['frame_accuracy']:.1%}, mean Pattern SR {report['mean_pattern_sr']:.1%}, "
        f"progress MAE {report['progress_mae']:.3f}, Switch SR {sw['switched']}/"
        f"{sw['boundaries']} ({sw['switch_sr']:.1%}, ±{sw['k']})"
    )
    print(
        f"done in {time.time() - t0:.0f} s. Look at {out / 'eval' / 'timeline.png'}, "
        f"{out / 'eval' / 'confusion.png'}, "
        f"{out / 'router' / 'loss.png'} and {out / 'eval' / 'metrics.json'}"
    )
    return report
