"""Semantic pre-training of tiny_vla's vision encoder on labelled HINT-Bench frames.

Why: pi0.5 and Wall-OSS arrive knowing what an apple looks like and that it is a
fruit; tiny_vla starts from random weights and, from 50 sorting demonstrations, it
never learns the item -> group binding that easy sorting asks for (docs/tiny_vla.md,
"The base takes the nearest basket"). This stage gives its vision encoder (the patch
stem, the patch and camera embeddings and the vision layers) that prior the way a
VLM's pre-training does: from labelled images, not from demonstrations. Every patch
token predicts which entity it shows (a soft label: each entity's share of the
patch's pixels) and that entity's group (fruit / vegetable / other object /
background). Base and HINT variants then start from the same encoder
(``hint train-policy --vision-init``), so the backbone-matched protocol holds.

Frames: the scripted expert on ID scenes of the task, from a seed range of their own
(``PRETRAIN_SEED0``: no training, takeover or evaluation seed), every ``every``-th
control step, with MuJoCo's segmentation (the entity under every pixel). OOD
categories are never shown, so the OOD splits stay unseen.

Files (``OUT``): ``frames.npz`` (images, class maps, episode of each frame),
``vision.safetensors`` (the encoder's tensors, named as in ``TinyVLA``),
``vision_config.json`` (sizes, cameras, vocabulary, held-out accuracy), ``loss.png``.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from hint.data.schema import image_key
from hint.policies.tiny_vla.configuration_tiny_vla import TinyVLAConfig

_POLICY_DEFAULT = {f.name: f.default for f in fields(TinyVLAConfig)}
PRETRAIN_SEED0 = 50_000  # pre-training scenes: seeds 50000, 50001, ...
BACKGROUND = "background"  # robot, table, walls: the segmentation's -1
GROUP_NONE = "object"  # an entity without a "group" attribute (baskets, letters, pegs)
# the encoder's parameters, by TinyVLA attribute name: what --vision-init loads
ENCODER_PREFIXES = ("stem.", "patch_pos", "camera_embed", "vision.", "vision_norm.")


@dataclass(frozen=True)
class PretrainConfig:
    task: str = "sorting"
    episodes: int = 40
    every: int = 3  # keep every n-th control step of an expert run
    max_steps: int | None = None  # cut each expert run here (None: until it is done)
    image_size: int = _POLICY_DEFAULT["image_size"]
    # encoder sizes: must equal the policy's (default: TinyVLAConfig's, the recipe's)
    patch_size: int = _POLICY_DEFAULT["patch_size"]
    stem_channels: int = _POLICY_DEFAULT["stem_channels"]
    dim_model: int = _POLICY_DEFAULT["dim_model"]
    n_heads: int = _POLICY_DEFAULT["n_heads"]
    dim_feedforward: int = _POLICY_DEFAULT["dim_feedforward"]
    n_vision_layers: int = _POLICY_DEFAULT["n_vision_layers"]
    steps: int = 2000
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    group_weight: float = 1.0  # the group head's loss weight (the entity head's is 1)
    # a patch counts as showing an entity when at least this share of it is not background
    # (the foreground loss and the accuracy report)
    min_share: float = 0.05
    holdout: float = 0.1  # share of episodes held out for the accuracy report
    seed: int = 0

    def __post_init__(self) -> None:
        if self.episodes < 2:
            raise ValueError(f"episodes must be >= 2 (one is held out), got {self.episodes}")
        if self.every < 1 or self.steps < 1 or self.batch_size < 1:
            raise ValueError("every, steps and batch_size must be >= 1")
        if self.image_size % self.patch_size or self.patch_size % 2:
            raise ValueError(
                f"patch_size {self.patch_size} must be even and divide image_size "
                f"{self.image_size} (the policy's stem)"
            )
        if not 0 < self.holdout < 1:
            raise ValueError(f"holdout must be in (0, 1), got {self.holdout}")

    @property
    def grid(self) -> int:
        return self.image_size // self.patch_size


# ------------------------------------------------------------------ labels (pure)


def patch_shares(class_map: np.ndarray, grid: int, n_classes: int) -> np.ndarray:
    """(..., S, S) int class map -> (..., grid * grid, n_classes) float32: each class's
    share of every patch's pixels (rows sum to 1), patches row-major as the stem's tokens."""
    *lead, s, s2 = class_map.shape
    if s != s2 or s % grid:
        raise ValueError(f"class map {s}x{s2} does not split into a {grid}x{grid} grid")
    p = s // grid
    # count (map, patch, class) triples: a one-hot (..., S, S, C) array would take ~11 GB
    # for 3000 frames of 3 views at 96 px
    patch = (np.arange(s)[:, None] // p) * grid + np.arange(s)[None, :] // p  # (S, S)
    maps = class_map.reshape(-1, s, s)
    out = np.empty((len(maps), grid * grid, n_classes), np.float32)
    for i in range(0, len(maps), 256):  # bounded temporaries
        block = maps[i : i + 256].astype(np.int64)
        flat = (np.arange(len(block))[:, None, None] * (grid * grid) + patch) * n_classes + block
        counts = np.bincount(flat.ravel(), minlength=len(block) * grid * grid * n_classes)
        out[i : i + 256] = counts.reshape(len(block), grid * grid, n_classes) / (p * p)
    return out.reshape(*lead, grid * grid, n_classes)


def entity_classes(seg: np.ndarray, names: list[str], vocab: list[str]) -> np.ndarray:
    """A scene's entity-index map (-1: none) -> class map over ``[BACKGROUND, *vocab]``."""
    lut = np.array([0, *(vocab.index(n) + 1 for n in names)], dtype=np.int16)
    return lut[seg + 1]


# ------------------------------------------------------------------ frames


def _collect_episode(
    task: str, seed: int, setting: str, image_size: int, every: int, max_steps: int | None
):
    from hint.bench.env import HintBenchEnv
    from hint.bench.expert import ScriptedExpert
    from hint.bench.scene import VIEWS

    env = HintBenchEnv(
        task=task, split="id", setting=setting, image_size=image_size, ground_truth=True
    )
    try:
        env.reset(seed=seed)
        obs = env.observe()
        vocab = env.task_spec.entity_vocabulary()
        names = env.variant.entity_names()
        groups = {
            p.entity.name: p.entity.attrs.get("group", GROUP_NONE) for p in env.variant.placements
        }
        expert = ScriptedExpert(env.scene, env.variant, dt=env.dt)
        images, classes = [], []
        for t in range(max_steps or env.max_steps):
            st = expert.step()
            if t % every == 0:
                images.append(np.stack([obs["pixels"][str(v)] for v in VIEWS]))
                seg = env.last_segmentation
                classes.append(np.stack([entity_classes(seg[v], names, vocab) for v in VIEWS]))
            obs, _, _, truncated, _ = env.step(st.action)
            if st.done or truncated:
                break
        return np.stack(images), np.stack(classes), groups, [str(v) for v in VIEWS]
    finally:
        env.close()


def _collect_star(args):
    return _collect_episode(*args)


def collect_frames(cfg: PretrainConfig, out: Path, workers: int = 1, progress: bool = True):
    """Run the expert on ``cfg.episodes`` ID scenes (settings alternating) and save
    ``out/frames.npz``; returns its path. Reused when it exists with the same settings."""
    from tqdm import tqdm

    from hint.bench.tasks import TASKS

    path = out / "frames.npz"
    key = {k: getattr(cfg, k) for k in ("task", "episodes", "every", "max_steps", "image_size")}
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            saved = json.loads(str(z["meta"]))["collect"]
        # a setting added after the file was written has its default there
        defaults = {k: getattr(PretrainConfig(), k) for k in key}
        if {**defaults, **saved} == key:
            return path
        raise FileExistsError(
            f"'{path}' was collected with other settings; delete it or pick another --out"
        )
    settings = TASKS[cfg.task].settings
    jobs = [
        (
            cfg.task,
            PRETRAIN_SEED0 + i,
            settings[i % len(settings)],
            cfg.image_size,
            cfg.every,
            cfg.max_steps,
        )
        for i in range(cfg.episodes)
    ]
    if workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))
        results = pool.map(_collect_star, jobs)
    else:
        pool, results = None, map(_collect_star, jobs)
    images, classes, episode, groups, views = [], [], [], {}, None
    try:
        for i, (img, cls, grp, ep_views) in enumerate(
            tqdm(results, total=len(jobs), desc="pretrain frames", disable=not progress)
        ):
            images.append(img)
            classes.append(cls)
            episode.append(np.full(len(img), i, np.int32))
            groups.update(grp)
            views = ep_views
    finally:
        if pool is not None:
            pool.shutdown()
    vocab = TASKS[cfg.task].entity_vocabulary()
    group_names = [BACKGROUND, *sorted(set(groups.values()) | {GROUP_NONE})]
    # class index (0: background, 1 + vocab index) -> group index (entities never shown in
    # these scenes, e.g. the OOD categories: "object")
    group_of = [0] + [group_names.index(groups.get(n, GROUP_NONE)) for n in vocab]
    meta = {
        "collect": key,
        "classes": [BACKGROUND, *vocab],
        "groups": group_names,
        "group_of_class": group_of,
        "views": views,
        "seeds": [j[1] for j in jobs],
    }
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "frames.tmp.npz"
    np.savez_compressed(
        tmp,
        images=np.concatenate(images),
        classes=np.concatenate(classes),
        episode=np.concatenate(episode),
        meta=np.array(json.dumps(meta)),
    )
    tmp.rename(path)
    return path


# ------------------------------------------------------------------ model


def encoder_config(cfg: PretrainConfig, views: list[str]):
    """A TinyVLAConfig with the encoder sizes of ``cfg`` (state/action features are
    placeholders: the pre-training model uses only the encoder)."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    s = cfg.image_size
    feats = {image_key(v): PolicyFeature(FeatureType.VISUAL, (3, s, s)) for v in views}
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (1,))
    return TinyVLAConfig(
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (1,))},
        image_size=s,
        patch_size=cfg.patch_size,
        stem_channels=cfg.stem_channels,
        dim_model=cfg.dim_model,
        n_heads=cfg.n_heads,
        dim_feedforward=cfg.dim_feedforward,
        n_vision_layers=cfg.n_vision_layers,
        device="cpu",
    )


class SemanticEncoder(nn.Module):
    """TinyVLA's encoder with two per-token heads: entity logits and group logits."""

    def __init__(self, cfg: PretrainConfig, views: list[str], n_classes: int, n_groups: int):
        super().__init__()
        from hint.policies.tiny_vla.modeling_tiny_vla import TinyVLA

        self.model = TinyVLA(encoder_config(cfg, views))
        self.entity_head = nn.Linear(cfg.dim_model, n_classes)
        self.group_head = nn.Linear(cfg.dim_model, n_groups)

    def forward(self, images: Tensor) -> tuple[Tensor, Tensor]:
        """(B, V, 3, S, S) normalised -> entity (B, V*N, C) and group (B, V*N, G) logits."""
        tokens = self.model.encode_views(images)[0]
        return self.entity_head(tokens), self.group_head(tokens)

    def encoder_state(self) -> dict[str, Tensor]:
        return {
            k: v.detach().contiguous()
            for k, v in self.model.state_dict().items()
            if k.startswith(ENCODER_PREFIXES)
        }


def soft_cross_entropy(logits: Tensor, target: Tensor) -> Tensor:
    """Mean over tokens of -sum_c target_c log softmax(logits)_c."""
    return -(target * logits.log_softmax(-1)).sum(-1).mean()


def foreground_cross_entropy(logits: Tensor, target: Tensor, min_share: float) -> Tensor:
    """Soft cross-entropy among the non-background classes (index >= 1), over the tokens
    whose patch is at least ``min_share`` non-background, against those classes' shares
    renormalised. Items cover a fifth of a 12 px patch in the overhead view, so the plain
    soft cross-entropy is mostly "background" and says little about which item it is."""
    fg = target[..., 1:]
    mass = fg.sum(-1)
    keep = mass >= min_share
    if not keep.any():
        return logits.sum() * 0.0
    want = fg[keep] / mass[keep, None]
    return -(want * logits[..., 1:][keep].log_softmax(-1)).sum(-1).mean()


def image_stats(images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per view and channel mean / std in [0, 1] units (what LeRobot's MEAN_STD uses)."""
    x = images[:: max(1, len(images) // 500)].astype(np.float32) / 255.0  # (n, V, S, S, 3)
    return x.mean(axis=(0, 2, 3)), x.std(axis=(0, 2, 3)) + 1e-6  # (V, 3)


def to_input(images: np.ndarray, mean: np.ndarray, std: np.ndarray) -> Tensor:
    x = torch.from_numpy(images).float().div_(255.0)  # (B, V, S, S, 3)
    x = (x - torch.from_numpy(mean)[:, None, None]) / torch.from_numpy(std)[:, None, None]
    return x.permute(0, 1, 4, 2, 3).contiguous()


@torch.no_grad()
def predict(model: SemanticEncoder, images, mean, std, batch: int = 64) -> tuple[Tensor, Tensor]:
    """Entity and group logits (N, V*T, C) / (N, V*T, G) of every frame, in eval mode."""
    model.eval()
    outs = [model(to_input(images[i : i + batch], mean, std)) for i in range(0, len(images), batch)]
    model.train()
    return torch.cat([e for e, _ in outs]), torch.cat([g for _, g in outs])


def patch_accuracy(
    logits: Tensor, table: np.ndarray, min_share: float, drop: int | None = None
) -> tuple[float, int]:
    """Held-out "what is in this patch": over the patches at least ``min_share``
    non-background, the best non-background guess against the patch's largest class;
    (accuracy, patches). ``drop``: a class left out of both the truth and the guesses (the
    receptacles' group, to score fruit against vegetable alone)."""
    true = torch.from_numpy(table).flatten(1, 2).clone()
    if drop is not None:
        true[..., drop] = 0.0
        logits = logits.clone()
        logits[..., drop] = -torch.inf
    true, logits = true[..., 1:], logits[..., 1:]
    keep = true.sum(-1) >= min_share
    hit = (logits.argmax(-1) == true.argmax(-1))[keep]
    return float(hit.float().mean()) if len(hit) else 0.0, int(keep.sum())


def majority_accuracy(table: np.ndarray, min_share: float) -> float:
    """The same accuracy for a guess of the most common non-background class everywhere."""
    fg = table[..., 1:].reshape(-1, table.shape[-1] - 1)
    fg = fg[fg.sum(-1) >= min_share].argmax(-1)
    return float(np.bincount(fg).max() / len(fg)) if len(fg) else 0.0


def pretrain_vision(
    out: str | Path, cfg: PretrainConfig | None = None, workers: int = 1, progress: bool = True
) -> dict:
    """Collect (or reuse) the frames, train the encoder, write its files; returns the
    metrics also written to ``OUT/vision_config.json``."""
    from safetensors.torch import save_file
    from tqdm import tqdm

    from hint.policies.tiny_vla.train import lr_factor, plot_losses

    cfg = cfg or PretrainConfig()
    out = Path(out)
    t0 = time.perf_counter()
    frames = collect_frames(cfg, out, workers=workers, progress=progress)
    collect_s = time.perf_counter() - t0
    with np.load(frames, allow_pickle=False) as z:
        images, classes, episode = z["images"], z["classes"], z["episode"]
        meta = json.loads(str(z["meta"]))
    n_classes, n_groups = len(meta["classes"]), len(meta["groups"])
    group_lut = np.array(meta["group_of_class"], dtype=np.int16)
    shares = patch_shares(classes, cfg.grid, n_classes)  # (N, V, T, C)
    group_shares = patch_shares(group_lut[classes], cfg.grid, n_groups)

    rng = np.random.default_rng(cfg.seed)
    eps = np.unique(episode)
    held = rng.choice(eps, max(1, round(cfg.holdout * len(eps))), replace=False)
    test = np.isin(episode, held)
    train_idx = np.flatnonzero(~test)
    mean, std = image_stats(images[train_idx])

    torch.manual_seed(cfg.seed)
    model = SemanticEncoder(cfg, meta["views"], n_classes, n_groups).train()
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, cfg.steps, min(100, cfg.steps // 10), 0.1)
    )
    gen = np.random.default_rng(cfg.seed + 1)
    history = []
    t1 = time.perf_counter()
    for step in tqdm(range(cfg.steps), desc="pretrain vision", disable=not progress):
        idx = np.sort(gen.choice(train_idx, cfg.batch_size, replace=False))
        x = to_input(images[idx], mean, std)
        ent, grp = model(x)
        want_e = torch.from_numpy(shares[idx]).flatten(1, 2)
        want_g = torch.from_numpy(group_shares[idx]).flatten(1, 2)
        loss_e = soft_cross_entropy(ent, want_e) + foreground_cross_entropy(
            ent, want_e, cfg.min_share
        )
        loss_g = soft_cross_entropy(grp, want_g) + foreground_cross_entropy(
            grp, want_g, cfg.min_share
        )
        loss = loss_e + cfg.group_weight * loss_g
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        history.append((step + 1, float(loss), float(loss_e), float(loss_g)))
    train_s = time.perf_counter() - t1
    ent, grp = predict(model, images[test], mean, std)
    scored = {"entity": (ent, shares[test]), "group": (grp, group_shares[test])}
    metrics = {}
    for name, (logits, table) in scored.items():
        acc, n = patch_accuracy(logits, table, cfg.min_share)
        metrics |= {f"{name}_patch_accuracy": acc, f"{name}_patches": n}
        metrics[f"{name}_majority_baseline"] = majority_accuracy(table, cfg.min_share)
    # the question easy sorting asks: fruit or vegetable, over the item patches alone
    drop = meta["groups"].index(GROUP_NONE)
    acc, n = patch_accuracy(grp, group_shares[test], cfg.min_share, drop)
    metrics |= {"item_group_patch_accuracy": acc, "item_group_patches": n}
    items = group_shares[test].copy()
    items[..., drop] = 0.0
    metrics["item_group_majority_baseline"] = majority_accuracy(items, cfg.min_share)

    out.mkdir(parents=True, exist_ok=True)
    save_file(model.encoder_state(), out / "vision.safetensors")
    # encoder and heads together: what a later accuracy check needs
    save_file(
        {k: v.detach().contiguous() for k, v in model.state_dict().items()},
        out / "heads.safetensors",
    )
    plot_losses(
        [(s, total, 0.0, 0.0) for s, total, _, _ in history],
        out / "loss.png",
        f"tiny_vla vision pre-training ({cfg.task}, {len(train_idx)} frames)",
        ylabel="entity + group cross-entropy",
    )
    record = {
        "config": asdict(cfg),
        "views": meta["views"],
        "classes": meta["classes"],
        "groups": meta["groups"],
        "frames": {"train": len(train_idx), "held_out": int(test.sum())},
        "held_out_episodes": sorted(int(e) for e in held),
        "seeds": meta["seeds"],
        "final_loss": {"entity": history[-1][2], "group": history[-1][3]},
        "held_out": metrics,
        "collect_s": round(collect_s, 1),
        "train_s": round(train_s, 1),
        "torch_threads": torch.get_num_threads(),
    }
    (out / "vision_config.json").write_text(json.dumps(record, indent=1))
    return record


# ------------------------------------------------------------------ loading into a policy


def load_encoder(model: nn.Module, path: str | Path) -> list[str]:
    """Copy a pre-trained encoder (``vision.safetensors`` or its folder) into a TinyVLA
    ``model``; returns the names copied. The sizes and camera order must match."""
    from safetensors.torch import load_file

    path = Path(path)
    folder = path if path.is_dir() else path.parent
    file = path / "vision.safetensors" if path.is_dir() else path
    if not file.exists():
        raise FileNotFoundError(
            f"no pre-trained encoder at '{file}' (make one with `hint pretrain-vision`)"
        )
    state = load_file(file)
    conf = folder / "vision_config.json"
    if conf.exists():
        views = json.loads(conf.read_text())["views"]
        want = [image_key(v) for v in views]
        if list(model.cameras) != want:
            raise ValueError(
                f"the encoder at '{folder}' was pre-trained on cameras {want}, the policy "
                f"has {list(model.cameras)} (the camera embedding rows would not match)"
            )
    own = model.state_dict()
    bad = [k for k, v in state.items() if k not in own or own[k].shape != v.shape]
    if bad:
        raise ValueError(
            f"the encoder at '{file}' does not fit this policy: {bad[:4]} differ in name or "
            f"shape (pre-train with the policy's --dim-model / --patch-size / layer counts)"
        )
    missing = [k for k in own if k.startswith(ENCODER_PREFIXES) and k not in state]
    if missing:
        raise ValueError(f"the encoder at '{file}' lacks {missing[:4]}")
    model.load_state_dict(state, strict=False)
    return sorted(state)
