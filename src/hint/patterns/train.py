"""Router training: the recipe of the paper's Table S2, on a LeRobotDataset.

90/10 split by episode (seed 0), AdamW (wd 5e-4), lr 5e-5 -> 3e-7 cosine after
5 warm-up epochs of 50, batch 64, label smoothing 0.05, grad clip 5.0, loss =
weighted CE + 0.5 weighted MSE, frames sampled uniformly (no rebalancing, no
augmentation). "Weighted" means inverse-frequency class weights (computed on
the training split, mean 1 over frames) on both terms; the MSE covers the
supervised progress heads of each frame (see ``labels.progress_targets``: the
active family's phi, and 1.0 for the family just left).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from hint.data.schema import check_columns
from hint.patterns.dataset import (
    RouterFrames,
    RouterSamples,
    concat_frames,
    load_router_frames,
)
from hint.patterns.router import PatternRouter, RouterConfig, to_unit_range


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 50
    warmup_epochs: int = 5
    batch_size: int = 64
    lr: float = 5e-5
    min_lr: float = 3e-7
    weight_decay: float = 5e-4
    label_smoothing: float = 0.05
    grad_clip: float = 5.0
    progress_weight: float = 0.5
    val_fraction: float = 0.1
    seed: int = 0
    class_weighting: str = "inverse_frequency"  # or "none"
    device: str = "cpu"
    workers: int = 0
    max_steps: int | None = None  # stop early (smoke tests); None = full schedule

    def __post_init__(self) -> None:
        if self.class_weighting not in ("inverse_frequency", "none"):
            raise ValueError("class_weighting must be 'inverse_frequency' or 'none'")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError("epochs and batch_size must be >= 1")


def split_episodes(
    episodes: list[int], val_fraction: float = 0.1, seed: int = 0
) -> tuple[list[int], list[int]]:
    """Deterministic split by episode (never by frame): (train, val)."""
    episodes = sorted(int(e) for e in episodes)
    if len(episodes) < 2 or val_fraction == 0.0:
        return episodes, []
    n_val = min(len(episodes) - 1, max(1, round(val_fraction * len(episodes))))
    perm = np.random.default_rng(seed).permutation(len(episodes))
    val = sorted(episodes[i] for i in perm[:n_val])
    return [e for e in episodes if e not in set(val)], val


def class_weights(labels: np.ndarray, num_labels: int, mode: str) -> np.ndarray:
    """Per-class weights (index = label-1); frame-weighted mean is 1."""
    if mode == "none":
        return np.ones(num_labels, np.float32)
    counts = np.bincount(labels - 1, minlength=num_labels).astype(np.float64)
    w = np.where(counts > 0, 1.0 / np.maximum(counts, 1), 0.0)
    w *= counts.sum() / max((w * counts).sum(), 1e-12)
    return w.astype(np.float32)


def lr_at(step: int, total: int, warmup: int, lr: float, min_lr: float) -> float:
    """Linear warm-up to ``lr``, then cosine decay to ``min_lr`` at ``total``."""
    if warmup > 0 and step < warmup:
        return lr * (step + 1) / warmup
    t = (step - warmup) / max(total - warmup, 1)
    return min_lr + 0.5 * (lr - min_lr) * (1.0 + math.cos(math.pi * min(t, 1.0)))


def router_loss(logits, progress, batch, weights: torch.Tensor, cfg: TrainConfig):
    """Weighted CE + progress_weight * weighted, masked MSE; returns (total, ce, mse)."""
    label = batch["label"]
    ce = F.cross_entropy(logits, label, weight=weights, label_smoothing=cfg.label_smoothing)
    w = weights[label].unsqueeze(1) * batch["mask"].float()
    mse = (w * (progress - batch["targets"]) ** 2).sum() / w.sum().clamp_min(1e-8)
    return ce + cfg.progress_weight * mse, ce, mse


def _to_device(batch: dict, device: str) -> dict:
    out = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
    out["images"] = to_unit_range(out["images"])
    return out


@torch.no_grad()
def predict(
    model: PatternRouter,
    frames: RouterFrames,
    rows: np.ndarray,
    device: str = "cpu",
    batch_size: int = 64,
    progress: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Raw predictions for ``rows``: (labels 1-based (n,), progress (n, 4))."""
    model.eval()
    loader = DataLoader(RouterSamples(frames, rows, model.config.history), batch_size=batch_size)
    labels, prog = [], []
    for batch in tqdm(loader, desc="predicting", disable=not progress, unit="batch"):
        b = _to_device(batch, device)
        logits, p = model(b["images"], b["state"], b["effort"])
        labels.append(logits.argmax(-1).cpu().numpy() + 1)
        prog.append(p.cpu().numpy())
    if not labels:
        return np.empty(0, np.int64), np.empty((0, 4), np.float32)
    return np.concatenate(labels), np.concatenate(prog)


@dataclass
class TrainResult:
    checkpoint: Path
    history: list[dict]
    train_episodes: list[int]
    val_episodes: list[int]


def train_router(
    datasets,
    out_dir: str | Path,
    router_config: RouterConfig | None = None,
    cfg: TrainConfig | None = None,
    frames: RouterFrames | list[RouterFrames] | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train on one LeRobotDataset or a list of them (the paper trains one router on all
    three tasks' annotations); write ``out_dir/checkpoint`` and ``train_log.json``.

    Each set is split 90/10 by episode on its own, so every set has held-out episodes;
    the checkpoint's ``metadata["datasets"]`` lists each set's root and its (own) train
    and validation episode indices. ``frames``: each set's frames already decoded
    (``load_router_frames``), in the same order."""
    cfg = cfg or TrainConfig()
    if not isinstance(datasets, (list, tuple)):
        datasets = [datasets]
    if not datasets:
        raise ValueError("no dataset to train the router on")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise RuntimeError(
            "--device cuda requested but torch sees no CUDA device; use --device cpu"
        )

    router_config = router_config or RouterConfig()
    dims = []
    for ds in datasets:
        check_columns(ds.features, router_config.views)
        dims.append(
            (
                ds.features["observation.state"]["shape"][0],
                ds.features["observation.effort"]["shape"][0],
            )
        )
    if len(set(dims)) > 1:
        listing = ", ".join(f"{ds.root}: {d}" for ds, d in zip(datasets, dims, strict=True))
        raise ValueError(
            "one router reads one robot: the data sets differ in (state, effort) size "
            f"({listing}); train a router per robot"
        )
    state_dim, effort_dim = dims[0]
    router_config = replace(router_config, state_dim=state_dim, effort_dim=effort_dim)
    vocab = router_config.vocab
    if frames is None:
        parts = [
            load_router_frames(
                ds,
                vocab,
                router_config.image_size,
                cache=out_dir / "cache" if len(datasets) == 1 else out_dir / "cache" / str(i),
                workers=cfg.workers,
                progress=progress,
            )
            for i, ds in enumerate(datasets)
        ]
    else:
        parts = [frames] if isinstance(frames, RouterFrames) else list(frames)
        if len(parts) != len(datasets):
            raise ValueError(f"{len(parts)} sets of frames for {len(datasets)} data sets")
    frames, offsets = concat_frames(parts)
    per_set, train_eps, val_eps = [], [], []
    for ds, part, off in zip(datasets, parts, offsets, strict=True):
        tr, va = split_episodes(part.episodes, cfg.val_fraction, cfg.seed)
        per_set.append(
            {
                "root": str(Path(ds.root).resolve()),  # `router eval` compares folders
                "episode_offset": off,
                "frames": len(part),
                "train_episodes": tr,
                "val_episodes": va,
            }
        )
        train_eps += [e + off for e in tr]
        val_eps += [e + off for e in va]
    train_rows = np.flatnonzero(np.isin(frames.episode, train_eps))
    val_rows = np.flatnonzero(np.isin(frames.episode, val_eps))

    router_config = replace(
        router_config,
        metadata={
            **router_config.metadata,
            # one set: its root, as before; the per-set record below holds every set
            "dataset": str(datasets[0].root) if len(datasets) == 1 else None,
            "datasets": per_set,
            "train_episodes": train_eps,
            "val_episodes": val_eps,
            "train_config": asdict(cfg),
        },
    )
    model = PatternRouter(router_config)
    model.set_normalization(frames.state[train_rows], frames.effort[train_rows])
    model.to(cfg.device)
    weights = torch.from_numpy(
        class_weights(frames.labels[train_rows], vocab.num_labels, cfg.class_weighting)
    ).to(cfg.device)

    generator = torch.Generator().manual_seed(cfg.seed)
    loader = DataLoader(
        RouterSamples(frames, train_rows, router_config.history),
        batch_size=cfg.batch_size,
        shuffle=True,
        generator=generator,
        num_workers=cfg.workers,
        drop_last=len(train_rows) > cfg.batch_size,
    )
    steps_per_epoch = max(len(loader), 1)
    total = cfg.epochs * steps_per_epoch
    if cfg.max_steps is not None:
        total = min(total, cfg.max_steps)
    warmup = min(cfg.warmup_epochs * steps_per_epoch, total // 2)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)

    history: list[dict] = []
    step = 0
    t0 = time.time()
    bar = tqdm(total=total, desc="router train", disable=not progress, unit="step")
    for epoch in range(cfg.epochs):
        model.train()
        sums = np.zeros(3)
        n = 0
        for batch in loader:
            if step >= total:
                break
            for group in opt.param_groups:
                group["lr"] = lr_at(step, total, warmup, cfg.lr, cfg.min_lr)
            b = _to_device(batch, cfg.device)
            logits, prog = model(b["images"], b["state"], b["effort"])
            loss, ce, mse = router_loss(logits, prog, b, weights, cfg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            opt.step()
            sums += [loss.item(), ce.item(), mse.item()]
            n += 1
            step += 1
            bar.update(1)
            bar.set_postfix(loss=f"{loss.item():.3f}", epoch=epoch)
        record = {"epoch": epoch, "step": step, "lr": opt.param_groups[0]["lr"]}
        if n:
            record.update(dict(zip(("loss", "ce", "mse"), (sums / n).tolist(), strict=True)))
        if len(val_rows):
            pred, _ = predict(model, frames, val_rows, cfg.device, cfg.batch_size)
            record["val_frame_accuracy"] = float((pred == frames.labels[val_rows]).mean())
        history.append(record)
        if step >= total:
            break
    bar.close()

    checkpoint = model.cpu().save_pretrained(out_dir / "checkpoint")
    log = {
        "history": history,
        "steps": step,
        "wall_s": round(time.time() - t0, 2),
        "train_frames": len(train_rows),
        "val_frames": len(val_rows),
        "class_weights": weights.cpu().tolist(),
        "datasets": [
            {k: d[k] for k in ("root", "frames")}
            | {"episodes": len(d["train_episodes"]) + len(d["val_episodes"])}
            for d in per_set
        ],
    }
    (out_dir / "train_log.json").write_text(json.dumps(log, indent=2))
    _plot_history(history, out_dir / "loss.png")
    return TrainResult(checkpoint, history, train_eps, val_eps)


def _plot_history(history: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [h["epoch"] for h in history if "loss" in h]
    if not epochs:
        return
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for key in ("loss", "ce", "mse"):
        ax.plot(epochs, [h[key] for h in history if "loss" in h], label=key)
    ax.set_xlabel("epoch")
    ax.set_ylabel("training loss")
    if any("val_frame_accuracy" in h for h in history):
        ax2 = ax.twinx()
        ax2.plot(
            [h["epoch"] for h in history if "val_frame_accuracy" in h],
            [h["val_frame_accuracy"] for h in history if "val_frame_accuracy" in h],
            "k--",
            label="val accuracy",
        )
        ax2.set_ylim(0, 1)
        ax2.set_ylabel("val frame accuracy")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
