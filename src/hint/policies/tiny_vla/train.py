"""Train tiny_vla on a HINT-Bench dataset: ``hint train-policy --policy tiny_vla``.

One run = one variant (``base``, ``highlight``, ``attention``, ``hint``; see
``hint.policies.tiny_vla.data``) on one dataset. All variants share the
architecture, optimiser, schedule, budget and seed; they differ only in the
images the dataset holds and whether the prior is applied (``attention`` and
``hint`` run every ``policy.forward`` inside ``TinyVLAInjector.step`` with the
batch's ``hint.prior.<view>`` columns; no parameters are added).

Optimisation: AdamW, linear warm-up then cosine decay to ``min_lr_ratio * lr``,
gradient clipping, an EMA of the weights (decay ramped up as
``min(decay, (1 + t) / (10 + t))`` so early checkpoints are not dominated by the
random init). The EMA weights are what is saved as the policy.

Frames are drawn uniformly, or with ``recovery_weight`` the first frames after each
takeover (``hint bench collect --takeover-policy``) are drawn more often, and with
``reach_weight`` the first frames of every ``free_move`` run (the weights multiply).

Output folder::

    OUT/train_config.json                  the run's options (a resume must match them)
    OUT/cache/                              decoded frames (unless --cache elsewhere)
    OUT/checkpoints/NNNNNN/pretrained_model  config.json, model.safetensors (EMA),
                                            policy_{pre,post}processor*.{json,safetensors}
    OUT/checkpoints/NNNNNN/training_state/  model.safetensors (raw), optimizer.pt
    OUT/checkpoints/last -> NNNNNN
    OUT/loss.png, OUT/metrics.json

``hint eval --policy OUT/checkpoints/last/pretrained_model`` loads the policy.
Running the same command again resumes from ``checkpoints/last`` (more
``--steps`` extends the run; the schedule follows the new total).
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from hint.data.schema import (
    EE_POSE_KEY,
    PATTERN_KEY,
    TARGET_XY_KEY,
    WAYPOINT_KEY,
    DatasetSchemaError,
)
from hint.policies.tiny_vla.augment import (
    jitter_colors,
    jitter_colors_under_highlight,
    shift_views,
)
from hint.policies.tiny_vla.configuration_tiny_vla import TinyVLAConfig
from hint.policies.tiny_vla.data import (
    HIGHLIGHT_MASK_KEY,
    HIGHLIGHTED,
    WITH_PRIOR,
    ConcatFrames,
    DatasetInfo,
    add_highlight_masks,
    add_plan_prompts,
    build_cache,
    check_compatible,
    check_dataset_for,
    check_variant,
    inspect_dataset,
    reach_weights,
    recovery_weights,
    relative_action_stats,
    waypoint_offsets,
)
from hint.policies.tiny_vla.pretrain_vision import ENCODER_PREFIXES, load_encoder
from hint.policies.tiny_vla.processor_tiny_vla import action_names, to_ee_offsets, yaw_dims
from hint.types import check_prompt

LAST = "last"

# the TinyVLAConfig architecture fields a run sets; their defaults are the config's own
POLICY_FIELDS = (
    "image_size",
    "patch_size",
    "chunk_size",
    "n_action_steps",
    "dim_model",
    "n_heads",
    "dim_feedforward",
    "stem_channels",
    "n_vision_layers",
    "n_policy_layers",
    "use_state",
    "keypoints",
    "keypoint_position_bias",
    "target_loss_weight",
    "waypoint_loss_weight",
    "target_conditioning",
    "keypoint_target_weight",
    "target_source",
    "language_norm",
    "language_tokens",
    "language_film",
    "relative_actions",
    "relative_action_steps",
    "action_head",
    "flow_steps",
    "symmetric_gripper",
    "prompt",
)
_POLICY_DEFAULT = {f.name: f.default for f in fields(TinyVLAConfig)}


@dataclass(frozen=True)
class TrainConfig:
    variant: str = "hint"
    steps: int = 3000
    batch_size: int = 32
    lr: float = _POLICY_DEFAULT["optimizer_lr"]
    min_lr_ratio: float = 0.1
    warmup_steps: int = 100
    weight_decay: float = _POLICY_DEFAULT["optimizer_weight_decay"]
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    save_every: int = 500
    seed: int = 0
    action_space: str | None = None  # None: whatever the dataset stores; else it must match
    overfit: bool = False  # sanity check: train on one fixed batch
    # std of Gaussian noise added to the normalised proprio input in training (0: off).
    # Without it the policy learns to extrapolate the demonstrated path from the arm's own
    # position and never learns to find the object in the image (docs/results.md at
    # commit f4f5df7).
    state_noise: float = 0.0
    # colour augmentation of the camera images (hint.policies.tiny_vla.augment): saturation,
    # contrast and brightness scaled by U(1 - color_jitter, 1 + color_jitter), hue turned
    # by U(-hue_jitter, hue_jitter) degrees, one draw per sample for all its views; 0: off
    color_jitter: float = 0.0
    hue_jitter: float = 0.0
    # the share of samples that get the colour jitter (the rest keep their true colours);
    # 1: every sample, the jittered runs so far
    jitter_prob: float = 1.0
    # shift every training view by up to this many pixels along each axis, its own draw
    # per view (augment.shift_views; the target labels move with it); 0: off
    random_shift: int = 0
    # highlighted variants: jitter the scene under the highlight and draw the highlight
    # again in its true colours (augment.jitter_colors_under_highlight), as the closed loop
    # shows it; False: the rendered image is jittered highlight and all
    keep_highlight: bool = False
    # sample the first `recovery_frames` frames of every takeover-set episode (the expert's
    # answer to a state the policy reached) `recovery_weight` times as often as the others;
    # 1: uniform over frames. They are ~5% of the eighth run's frames, and that run's
    # policies stayed ~5 cm off the expert at their own states (benchmarks/README.md)
    recovery_weight: float = 1.0
    recovery_frames: int = 10
    # sample the first `reach_frames` frames of every free_move run (ground-truth
    # hint.pattern) `reach_weight` times as often; they are ~20% of the eighth run's frames
    # and where its policies learnt the item's x slowest (docs/tiny_vla.md "The reach
    # ignores x")
    reach_weight: float = 1.0
    reach_frames: int = 10
    # start the vision encoder (stem, patch/camera embeddings, vision layers) from
    # `hint pretrain-vision`'s OUT (or its vision.safetensors) instead of random weights,
    # and train it at vision_lr_scale x lr (None: random init, as before)
    vision_init: str | None = None
    vision_lr_scale: float = 1.0
    # policy (POLICY_FIELDS, defaults from TinyVLAConfig)
    image_size: int = _POLICY_DEFAULT["image_size"]
    patch_size: int = _POLICY_DEFAULT["patch_size"]
    chunk_size: int = _POLICY_DEFAULT["chunk_size"]
    n_action_steps: int = _POLICY_DEFAULT["n_action_steps"]
    dim_model: int = _POLICY_DEFAULT["dim_model"]
    n_heads: int = _POLICY_DEFAULT["n_heads"]
    dim_feedforward: int = _POLICY_DEFAULT["dim_feedforward"]
    stem_channels: int = _POLICY_DEFAULT["stem_channels"]
    n_vision_layers: int = _POLICY_DEFAULT["n_vision_layers"]
    n_policy_layers: int = _POLICY_DEFAULT["n_policy_layers"]
    use_state: bool = _POLICY_DEFAULT["use_state"]
    keypoints: int = _POLICY_DEFAULT["keypoints"]
    keypoint_position_bias: bool = _POLICY_DEFAULT["keypoint_position_bias"]
    target_loss_weight: float = _POLICY_DEFAULT["target_loss_weight"]
    waypoint_loss_weight: float = _POLICY_DEFAULT["waypoint_loss_weight"]
    target_conditioning: bool = _POLICY_DEFAULT["target_conditioning"]
    keypoint_target_weight: float = _POLICY_DEFAULT["keypoint_target_weight"]
    target_source: str = _POLICY_DEFAULT["target_source"]
    language_norm: bool = _POLICY_DEFAULT["language_norm"]
    language_tokens: int = _POLICY_DEFAULT["language_tokens"]
    language_film: bool = _POLICY_DEFAULT["language_film"]
    relative_actions: bool = _POLICY_DEFAULT["relative_actions"]
    relative_action_steps: int = _POLICY_DEFAULT["relative_action_steps"]
    action_head: str = _POLICY_DEFAULT["action_head"]
    flow_steps: int = _POLICY_DEFAULT["flow_steps"]
    symmetric_gripper: bool = _POLICY_DEFAULT["symmetric_gripper"]
    # the "task" the policy trains on: the episode's instruction, or the prompt of the
    # subtask each frame belongs to (the paper's fine-grained subtask prompts), or of its
    # phase ("phase": pick, then place)
    prompt: str = _POLICY_DEFAULT["prompt"]
    # plan prompts: each sample reads the prompt of a frame up to this many control steps
    # before or after it in its episode (uniform), so the text switches a little off the
    # demonstration's boundary, as a learnt router's switch does at run time; 0: exact
    prompt_jitter: int = 0
    # injection (attention / hint variants); None: the config's defaults
    vision_layers: tuple[int, ...] | None = None
    policy_layers: tuple[int, ...] | None = None
    alpha: float = 1.0

    def __post_init__(self) -> None:
        check_variant(self.variant)
        if self.steps < 1 or self.batch_size < 1 or self.save_every < 1:
            raise ValueError("steps, batch_size and save_every must be >= 1")
        if self.action_space not in (None, "joint", "ee"):
            raise ValueError(f"action_space must be joint or ee, got {self.action_space!r}")
        if not self.state_noise >= 0:
            raise ValueError(f"state_noise must be >= 0, got {self.state_noise}")
        if not 0 <= self.color_jitter < 1:
            raise ValueError(
                f"color_jitter must be in [0, 1) (a scale of 1 +- it), got {self.color_jitter}"
            )
        if not 0 <= self.hue_jitter <= 180:
            raise ValueError(f"hue_jitter must be 0-180 degrees, got {self.hue_jitter}")
        if not 0 <= self.jitter_prob <= 1:
            raise ValueError(f"jitter_prob must be in [0, 1], got {self.jitter_prob}")
        if not 0 <= self.random_shift <= 16:
            raise ValueError(
                f"random_shift must be 0-16 pixels, got {self.random_shift} (4 at 96 px is "
                "the usual)"
            )
        if self.keep_highlight and not HIGHLIGHTED[self.variant]:
            raise ValueError(
                f"--keep-highlight is for highlighted variants (highlight, hint); variant "
                f"'{self.variant}' shows no highlight"
            )
        if self.keep_highlight and not (self.color_jitter or self.hue_jitter):
            raise ValueError(
                "--keep-highlight changes the colour jitter: give --color-jitter "
                "and/or --hue-jitter"
            )
        if not self.recovery_weight > 0 or self.recovery_frames < 1:
            raise ValueError(
                f"recovery_weight must be > 0 and recovery_frames >= 1, got "
                f"{self.recovery_weight} and {self.recovery_frames}"
            )
        if not self.reach_weight > 0 or self.reach_frames < 1:
            raise ValueError(
                f"reach_weight must be > 0 and reach_frames >= 1, got "
                f"{self.reach_weight} and {self.reach_frames}"
            )
        if self.relative_actions and self.n_action_steps != 1:  # before the slow cache build
            raise ValueError(
                "relative_actions re-plans every step: set n_action_steps 1 (the CLI's "
                f"--relative-actions does), got {self.n_action_steps}"
            )
        if not self.vision_lr_scale >= 0:
            raise ValueError(f"vision_lr_scale must be >= 0, got {self.vision_lr_scale}")
        if self.vision_init is not None and not Path(self.vision_init).exists():
            raise FileNotFoundError(
                f"--vision-init '{self.vision_init}' does not exist (make it with "
                "`hint pretrain-vision --out DIR`)"
            )
        if self.keypoint_position_bias and not self.keypoints:  # also before the cache
            raise ValueError("--keypoint-position-bias needs --keypoints K (K > 0)")
        if self.target_conditioning and not self.target_loss_weight > 0:
            raise ValueError("--target-conditioning needs --target-loss W (W > 0)")
        if self.keypoint_target_weight > 0 and not self.keypoints:  # before the cache
            raise ValueError("--keypoint-target-loss trains keypoint 0: give --keypoints K")
        if self.target_source == "keypoint" and not (
            self.target_conditioning and self.keypoint_target_weight > 0
        ):
            raise ValueError(
                "--target-source keypoint needs --target-conditioning and --keypoint-target-loss W"
            )
        if self.action_head not in ("l1", "flow"):  # before the slow cache build
            raise ValueError(f"--action-head must be l1 or flow, got {self.action_head!r}")
        if self.action_head == "flow" and self.target_conditioning:
            raise ValueError("--target-conditioning works with --action-head l1 only")
        if self.flow_steps < 1:
            raise ValueError(f"--flow-steps must be >= 1, got {self.flow_steps}")
        check_prompt(self.prompt)
        if self.prompt_jitter < 0:
            raise ValueError(f"prompt_jitter must be >= 0 steps, got {self.prompt_jitter}")
        if self.prompt_jitter and self.prompt == "episode":
            raise ValueError(
                "--prompt-jitter moves the plan prompt's switch: give --prompt subtask or phase"
            )

    @property
    def grid(self) -> int:
        return self.image_size // self.patch_size

    def policy_kwargs(self) -> dict:
        out = {n: getattr(self, n) for n in POLICY_FIELDS}
        if self.vision_layers is not None:
            out["vision_inject_layers"] = tuple(self.vision_layers)
        if self.policy_layers is not None:
            out["policy_inject_layers"] = tuple(self.policy_layers)
        return out

    def to_json(self) -> dict:
        return json.loads(json.dumps(asdict(self)))


# ------------------------------------------------------------------ pure schedule math


def noisy_state(state: torch.Tensor, std: float, gen: torch.Generator) -> torch.Tensor:
    """``state`` plus N(0, std^2) per element (normalised units); ``std = 0`` returns it."""
    if std == 0:
        return state
    noise = torch.randn(state.shape, generator=gen, dtype=state.dtype)
    return state + std * noise.to(state.device)


def param_groups(model: torch.nn.Module, lr: float, vision_scale: float) -> list[dict]:
    """AdamW groups: the vision encoder at ``vision_scale * lr``, the rest at ``lr`` (one
    group when the scale is 1, so such runs resume from older optimizer states)."""
    named = list(model.named_parameters())
    if vision_scale == 1.0:
        return [{"params": [p for _, p in named]}]
    vision = [p for n, p in named if n.startswith(ENCODER_PREFIXES)]
    rest = [p for n, p in named if not n.startswith(ENCODER_PREFIXES)]
    return [{"params": rest, "lr": lr}, {"params": vision, "lr": lr * vision_scale}]


def lr_factor(step: int, total: int, warmup: int, min_ratio: float) -> float:
    """Linear warm-up to 1 over ``warmup`` steps, then cosine to ``min_ratio`` at ``total``."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    span = max(1, total - warmup)
    t = min(1.0, (step - warmup) / span)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * t))


def ema_decay_at(step: int, decay: float) -> float:
    return min(decay, (1.0 + step) / (10.0 + step))


@torch.no_grad()
def ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    for e, p in zip(ema.parameters(), model.parameters(), strict=True):
        e.lerp_(p.detach(), 1.0 - decay)


# ------------------------------------------------------------------ building


def policy_config(info: DatasetInfo, tc: TrainConfig, ds_features: dict):
    from lerobot.configs.types import FeatureType, PolicyFeature

    inputs = {
        c: PolicyFeature(FeatureType.VISUAL, (3, tc.image_size, tc.image_size))
        for c in info.cameras
    }
    inputs["observation.state"] = PolicyFeature(
        FeatureType.STATE, tuple(ds_features["observation.state"]["shape"])
    )
    if tc.relative_actions:
        if EE_POSE_KEY not in ds_features:
            raise DatasetSchemaError(
                f"--relative-actions needs the '{EE_POSE_KEY}' column (the measured end "
                "effector); collect the dataset again with `hint bench collect`"
            )
        inputs[EE_POSE_KEY] = PolicyFeature(
            FeatureType.STATE, tuple(ds_features[EE_POSE_KEY]["shape"])
        )
    outputs = {"action": PolicyFeature(FeatureType.ACTION, tuple(ds_features["action"]["shape"]))}
    return TinyVLAConfig(
        input_features=inputs,
        output_features=outputs,
        device="cpu",
        push_to_hub=False,
        action_space=info.action_space,
        highlight_style=info.highlight_style,
        **tc.policy_kwargs(),
    )


def check_recovery_sets(infos: list[DatasetInfo], tc: TrainConfig) -> None:
    """``--recovery-weight`` needs takeover sets it can recognise (checked before the cache)."""
    if tc.recovery_weight == 1:
        return
    unknown = [str(i.root) for i in infos if i.takeover is None]
    if unknown:
        raise DatasetSchemaError(
            f"--recovery-weight: cannot tell whether {', '.join(unknown)} holds takeover "
            "episodes (a render whose source dataset, with the collect log, is gone); "
            "render it again from its source"
        )
    if not any(i.takeover for i in infos):
        raise DatasetSchemaError(
            "--recovery-weight weights takeover episodes, and none of the datasets has any "
            "(collect them with `hint bench collect --takeover-policy`)"
        )


def check_reach_labels(infos: list[DatasetInfo], tc: TrainConfig) -> None:
    """``--reach-weight`` needs every dataset's ``hint.pattern`` labels (checked before
    the cache)."""
    if tc.reach_weight == 1:
        return
    unlabelled = [
        str(i.root)
        for i in infos
        if PATTERN_KEY not in json.loads((i.root / "meta" / "info.json").read_text())["features"]
    ]
    if unlabelled:
        raise DatasetSchemaError(
            f"--reach-weight finds the reaches by the '{PATTERN_KEY}' labels, and "
            f"{', '.join(unlabelled)} has none (`hint bench collect` writes them; for other "
            "data, `hint router annotate --write-dataset`)"
        )


def sampling_weights(infos: list[DatasetInfo], caches: list, tc: TrainConfig):
    """Per-frame draw probabilities over the pooled frames, and the expected share of
    the draws on takeover-episode heads and on reach frames (None where that weight is 1);
    (None, {}) for uniform draws."""
    if tc.recovery_weight == 1 and tc.reach_weight == 1:
        return None, {}
    recovery, reach = [], []
    for i, c in zip(infos, caches, strict=True):
        ends = np.asarray(c.episode_end)
        recovery.append(
            recovery_weights(ends, bool(i.takeover), tc.recovery_frames, tc.recovery_weight)
        )
        reach.append(
            np.ones(len(ends))
            if tc.reach_weight == 1
            else reach_weights(c.pattern, ends, tc.reach_frames, tc.reach_weight)
        )
    w_recovery, w_reach = np.concatenate(recovery), np.concatenate(reach)
    w = w_recovery * w_reach
    probs = w / w.sum()
    share = lambda wk, weight: None if weight == 1 else round(float(probs[wk != 1].sum()), 4)  # noqa: E731
    return probs, {
        "recovery_share": share(w_recovery, tc.recovery_weight),
        "reach_share": share(w_reach, tc.reach_weight),
    }


def set_target_centre_stats(policy, caches) -> None:
    """The standardisation of the centres --target-conditioning acts on: per view and
    axis, the mean and std of the training frames' labelled target centres (a view that
    never shows a target keeps mean 0, std 1)."""
    flat = np.concatenate([np.asarray(c.target_xy, np.float64) for c in caches])
    flat = flat.reshape(len(flat), -1)
    seen = ~np.isnan(flat).all(0)
    mean, std = np.zeros(flat.shape[1]), np.ones(flat.shape[1])
    mean[seen] = np.nanmean(flat[:, seen], 0)
    std[seen] = np.maximum(np.nanstd(flat[:, seen], 0), 1e-3)
    policy.model.target_centre_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
    policy.model.target_centre_std.copy_(torch.as_tensor(std, dtype=torch.float32))


def set_action_periods(policy, action_std, names) -> None:
    """--symmetric-gripper: half a turn of each yaw action in the normalised units the
    model predicts (pi / its std); the other dims get 0 (not periodic)."""
    std = torch.as_tensor(action_std, dtype=torch.float32).flatten()
    yaw = yaw_dims(names)
    if len(names) != len(std) or not yaw:
        raise ValueError(
            f"--symmetric-gripper needs ee actions with yaw dims; got action names {names}"
        )
    period = torch.zeros_like(std)
    period[yaw] = math.pi / std[yaw].clamp_min(1e-6)
    policy.model.action_period.copy_(period)


def set_language_stats(policy, prompts) -> dict:
    """``--language-norm``: the training prompts' mean MiniLM embedding and their RMS
    distance from it per dimension (each distinct prompt counted once), into the model's
    buffers; returns them as numbers for the run's metrics."""
    from hint.policies.tiny_vla.language import embed_tasks

    texts = sorted(set(prompts))
    e = embed_tasks(texts).double()
    mean = e.mean(0)
    # one scale for every dimension: no direction is blown up by a small per-dim spread
    scale = float((e - mean).pow(2).mean().sqrt()) if len(texts) > 1 else 1.0
    scale = max(scale, 1e-4)
    policy.model.lang_mean.copy_(mean.float())
    policy.model.lang_scale.fill_(scale)
    return {"prompts": len(texts), "scale": scale}


def check_language_tokens(prompts, length: int) -> None:
    """``--language-tokens L``: every training prompt fits in L word pieces."""
    from hint.policies.tiny_vla.language import count_word_pieces

    long = {t: n for t in sorted(set(prompts)) if (n := count_word_pieces(t)) > length}
    if long:
        worst = max(long, key=long.get)
        raise ValueError(
            f"{len(long)} training prompt(s) need more than --language-tokens {length} word "
            f"pieces, up to {long[worst]} ({worst!r}); give --language-tokens {long[worst]} "
            "or more"
        )


def scaled_waypoints(infos: list[DatasetInfo], caches: list) -> tuple[np.ndarray, list]:
    """``--waypoint-loss`` targets of the pooled frames, (N, arms, 3) divided by their std
    per arm and axis (NaN: no gripper change ahead), and that std in metres."""
    lacking = [str(i.root) for i, c in zip(infos, caches, strict=True) if c.ee_pose is None]
    if lacking or infos[0].action_space != "ee":
        raise DatasetSchemaError(
            "--waypoint-loss needs ee actions and the observation.ee_pose column (collect "
            f"with `hint bench collect --action-space ee`); {', '.join(lacking) or infos[0].root} "
            "has none"
        )
    wp = np.concatenate([waypoint_offsets(c.action, c.ee_pose, c.episode_end) for c in caches])
    if not np.isfinite(wp).any(axis=0).all():
        raise DatasetSchemaError(
            "--waypoint-loss: some arm never opens or closes its gripper in these datasets"
        )
    std = np.maximum(np.nanstd(wp, axis=0), 1e-3)  # 1 mm floor: a change from one pose only
    return (wp / std).astype(np.float32), std.round(5).tolist()


def prompt_shifts(n: int, jitter: int, gen: torch.Generator) -> np.ndarray | None:
    """Per sample, how many steps away its plan prompt is read: U{-jitter..jitter}; None
    (the frame's own prompt, and no draw from ``gen``) when ``jitter`` is 0."""
    if jitter == 0:
        return None
    return torch.randint(-jitter, jitter + 1, (n,), generator=gen).numpy()


def draw_frames(n: int, batch: int, probs: np.ndarray | None, gen: torch.Generator) -> np.ndarray:
    """Frame indices for one batch: uniform (as every run before the weights), or by ``probs``."""
    if probs is None:
        return torch.randint(0, n, (batch,), generator=gen).numpy()
    return torch.multinomial(torch.from_numpy(probs), batch, True, generator=gen).numpy()


def dataset_stats(roots, keys) -> dict:
    """Normalisation stats for ``keys`` (meta/stats.json), pooled over the datasets."""
    from lerobot.datasets.compute_stats import aggregate_stats

    from hint.data.schema import open_dataset

    roots = [roots] if isinstance(roots, (str, Path)) else list(roots)
    per = []
    for root in roots:
        stats = open_dataset(root).meta.stats
        missing = [k for k in keys if k not in stats]
        if missing:
            raise ValueError(f"'{root}' has no stats for {missing} (meta/stats.json)")
        per.append({k: {s: np.asarray(v) for s, v in stats[k].items()} for k in keys})
    pooled = per[0] if len(per) == 1 else aggregate_stats(per)
    return {
        k: {s: torch.as_tensor(np.asarray(v), dtype=torch.float32) for s, v in pooled[k].items()}
        for k in keys
    }


def dataset_field(datasets: list[Path]) -> str | list[str]:
    """How train_config.json / metrics.json name the training data (one path or a list)."""
    paths = [str(d.resolve()) for d in datasets]
    return paths[0] if len(paths) == 1 else paths


def _save_checkpoint(out: Path, step: int, policy, ema, pre, post, opt, sched, gen, history, tc):
    from safetensors.torch import save_file

    ckpt = out / "checkpoints" / f"{step:06d}"
    tmp = ckpt.with_name(ckpt.name + ".tmp")
    model_dir, state_dir = tmp / "pretrained_model", tmp / "training_state"
    ema.save_pretrained(model_dir)  # the EMA weights are the policy
    pre.save_pretrained(model_dir)
    post.save_pretrained(model_dir)
    (model_dir / "train_config.json").write_text(json.dumps(tc.to_json(), indent=1))
    state_dir.mkdir(parents=True)
    save_file(
        {k: v.contiguous() for k, v in policy.state_dict().items()}, state_dir / "model.safetensors"
    )
    torch.save(
        {
            "step": step,
            "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "generator": gen.get_state(),
            "history": history,
        },
        state_dir / "optimizer.pt",
    )
    if ckpt.exists():
        import shutil

        shutil.rmtree(ckpt)
    tmp.rename(ckpt)  # a checkpoint appears complete or not at all
    link = out / "checkpoints" / LAST
    tmp_link = link.with_name(LAST + ".tmp")
    tmp_link.unlink(missing_ok=True)
    tmp_link.symlink_to(ckpt.name)
    os.replace(tmp_link, link)
    return ckpt


def _resume(out: Path, policy, ema, opt, sched, gen):
    from safetensors.torch import load_file

    last = out / "checkpoints" / LAST
    if not last.exists():
        return 0, []
    state = torch.load(last / "training_state" / "optimizer.pt", weights_only=True)
    policy.load_state_dict(load_file(last / "training_state" / "model.safetensors"))
    ema.load_state_dict(load_file(last / "pretrained_model" / "model.safetensors"))
    opt.load_state_dict(state["optimizer"])
    sched.load_state_dict(state["scheduler"])
    gen.set_state(state["generator"])
    return int(state["step"]), list(state["history"])


def _check_resumable(out: Path, tc: TrainConfig, datasets: list[Path]) -> None:
    path = out / "train_config.json"
    if not path.is_file():
        if (out / "checkpoints").exists():
            raise FileExistsError(f"'{out}' has checkpoints but no train_config.json")
        return
    saved = json.loads(path.read_text())
    want = {"dataset": dataset_field(datasets), **tc.to_json()}
    # an option added after the run started has its default there
    default = TrainConfig(variant=tc.variant).to_json()
    diff = sorted(
        k
        for k in want
        if k not in ("steps", "save_every") and saved.get(k, default.get(k)) != want[k]
    )
    if diff:
        raise ValueError(
            f"'{out}' holds a run with other options ({', '.join(diff)}); resume with the same "
            "options (only --steps may grow) or choose a new --out"
        )


def plot_losses(
    history: list, path: Path, title: str, ylabel: str = "L1 (normalised actions)"
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([h[0] for h in history])
    loss = np.array([h[1] for h in history])
    k = max(1, len(loss) // 50)
    smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    ax.plot(steps, loss, lw=0.6, alpha=0.4, label="batch")
    ax.plot(steps[k - 1 :], smooth, lw=1.5, label=f"mean of {k}")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# ------------------------------------------------------------------ the run


def train_tiny_vla(
    dataset: str | Path | list,
    out: str | Path,
    tc: TrainConfig | None = None,
    cache: str | Path | None = None,
    progress: bool = True,
) -> dict:
    """Train (or resume) one variant on one dataset or several pooled; returns the metrics
    written to ``OUT/metrics.json``."""
    from lerobot.policies.factory import make_pre_post_processors

    from hint.injection.adapters.tiny_vla import TinyVLAInjector
    from hint.policies.tiny_vla import TinyVLAPolicy

    tc = tc or TrainConfig()
    datasets = [Path(d) for d in ([dataset] if isinstance(dataset, (str, Path)) else dataset)]
    if not datasets:
        raise ValueError("give at least one --dataset")
    out = Path(out)
    infos = [inspect_dataset(d) for d in datasets]
    check_compatible(infos)
    info = infos[0]
    for i in infos:
        check_dataset_for(i, tc.variant, tc.grid)
    if tc.action_space is not None and tc.action_space != info.action_space:
        raise ValueError(
            f"--action-space {tc.action_space}, but '{info.root}' stores {info.action_space} "
            f"actions (collect with `hint bench collect --action-space {tc.action_space}`)"
        )
    check_recovery_sets(infos, tc)
    check_reach_labels(infos, tc)
    _check_resumable(out, tc, datasets)
    out.mkdir(parents=True, exist_ok=True)
    (out / "train_config.json").write_text(
        json.dumps({"dataset": dataset_field(datasets), **tc.to_json()}, indent=1)
    )

    t0 = time.perf_counter()
    cache_root = Path(cache or out / "cache")
    caches = [
        build_cache(
            i,
            cache_root if len(infos) == 1 else cache_root / f"{k}",
            tc.image_size,
            progress=progress,
        )
        for k, i in enumerate(infos)
    ]
    if tc.keep_highlight:  # where the render drew the highlight, to draw it again
        caches = [add_highlight_masks(c, i) for c, i in zip(caches, infos, strict=True)]
    if tc.prompt != "episode":  # the per-frame plan prompts, from the episodes' plans
        caches = [add_plan_prompts(c, i, tc.prompt) for c, i in zip(caches, infos, strict=True)]
    frames = caches[0] if len(caches) == 1 else ConcatFrames(caches)
    # the texts the policy trains on: the datasets' instructions or their plan prompts
    prompts = (
        frames.tasks
        if tc.prompt == "episode"
        else sorted({t for c in caches for t in c.plan_prompts[tc.prompt][0]})
    )
    if tc.language_tokens:  # refuse before any training work, not at the first long prompt
        check_language_tokens(prompts, tc.language_tokens)
    if tc.target_loss_weight > 0 or tc.keypoint_target_weight > 0:
        lacking = [str(i.root) for i, c in zip(infos, caches, strict=True) if c.target_xy is None]
        if lacking:
            raise DatasetSchemaError(
                f"{'--target-loss' if tc.target_loss_weight > 0 else '--keypoint-target-loss'} "
                "needs the hint.box.<view> columns `hint bench collect` writes; "
                f"{', '.join(lacking)} has none"
            )
    waypoints, waypoint_std = None, None
    if tc.waypoint_loss_weight > 0:
        waypoints, waypoint_std = scaled_waypoints(infos, caches)
    cache_s = time.perf_counter() - t0
    draw, shares = sampling_weights(infos, caches, tc)

    feats = json.loads((info.root / "meta" / "info.json").read_text())["features"]
    torch.manual_seed(tc.seed)
    cfg = policy_config(info, tc, feats)
    policy = TinyVLAPolicy(cfg).train()
    if tc.vision_init is not None:  # a resumed run overwrites it with its checkpoint
        load_encoder(policy.model, tc.vision_init)
    if cfg.target_conditioning:
        set_target_centre_stats(policy, caches)
    language = None
    if cfg.language_norm:  # a resumed run overwrites them with its checkpoint's
        language = set_language_stats(policy, prompts)
    ema = copy.deepcopy(policy).eval().requires_grad_(False)
    proprio = list(cfg.proprio_keys)
    stats = dataset_stats(datasets, [*info.cameras, *proprio, "action"])
    if cfg.relative_actions:  # normalise the offsets the model predicts, not world positions
        names = action_names(cfg)
        rel = relative_action_stats(frames, cfg.chunk_size, lambda a, e: to_ee_offsets(a, e, names))
        stats["action"] = {k: torch.as_tensor(v) for k, v in rel.items()}
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    if cfg.symmetric_gripper:  # a resumed run overwrites them with its checkpoint's (equal)
        for m in (policy, ema):
            set_action_periods(m, stats["action"]["std"], action_names(cfg))
    opt = torch.optim.AdamW(
        param_groups(policy.model, tc.lr, tc.vision_lr_scale),
        lr=tc.lr,
        weight_decay=tc.weight_decay,
    )
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, tc.steps, tc.warmup_steps, tc.min_lr_ratio)
    )
    gen = torch.Generator().manual_seed(tc.seed)
    start, history = _resume(out, policy, ema, opt, sched, gen)
    if start > tc.steps:
        raise ValueError(f"'{out}' is already at step {start} > --steps {tc.steps}")
    for g, base in zip(opt.param_groups, sched.base_lrs, strict=True):  # a longer run's schedule
        g["lr"] = base * lr_factor(start, tc.steps, tc.warmup_steps, tc.min_lr_ratio)

    with_prior = WITH_PRIOR[tc.variant]
    injector = None
    if with_prior:
        injector = TinyVLAInjector(
            policy, tc.vision_layers, tc.policy_layers, alpha=tc.alpha, skip_zero=True
        )
    applied: dict[str, int] = {}
    n = len(frames)
    cams = list(frames.cameras)
    jitter = dict(strength=tc.color_jitter, hue_deg=tc.hue_jitter, prob=tc.jitter_prob)
    style = None
    if tc.keep_highlight:
        from hint.injection.highlight import HighlightStyle

        style = HighlightStyle.from_dict(info.highlight_style)
    fixed = draw_frames(n, tc.batch_size, draw, gen) if tc.overfit else None
    t1 = time.perf_counter()
    bar = tqdm(
        total=tc.steps,
        initial=start,
        desc=f"tiny_vla {tc.variant}",
        unit="step",
        disable=not progress,
    )
    ckpt = None
    with injector if injector is not None else contextlib.nullcontext():
        for step in range(start, tc.steps):
            idx = fixed if fixed is not None else draw_frames(n, tc.batch_size, draw, gen)
            shift = prompt_shifts(len(idx), tc.prompt_jitter, gen)
            raw, priors = frames.batch(
                idx, cfg.chunk_size, with_prior, tc.keep_highlight, tc.prompt, shift
            )
            target_xy = raw.pop(TARGET_XY_KEY, None)  # not a LeRobot feature: kept out of `pre`
            views = [raw[c] for c in cams]
            if style is not None:
                masks = raw.pop(HIGHLIGHT_MASK_KEY).unbind(1)
                jittered = jitter_colors_under_highlight(views, masks, style, gen=gen, **jitter)
            else:
                jittered = jitter_colors(views, gen=gen, **jitter)
            jittered, target_xy = shift_views(jittered, target_xy, tc.random_shift, gen)
            for c, v in zip(cams, jittered, strict=True):
                raw[c] = v
            batch = pre(raw)
            if tc.target_loss_weight > 0 or tc.keypoint_target_weight > 0:
                batch[TARGET_XY_KEY] = target_xy
            if waypoints is not None:  # frames.batch returns the frames sorted
                batch[WAYPOINT_KEY] = torch.from_numpy(waypoints[np.sort(idx)])
            for key in proprio:  # model inputs only: the offsets use the exact ee pose
                batch[key] = noisy_state(batch[key], tc.state_noise, gen)
            if injector is not None:
                with injector.step(priors):
                    loss, _ = policy.forward(batch)
                for k, c in injector.applied.items():
                    applied[k] = applied.get(k, 0) + c
            else:
                loss, _ = policy.forward(batch)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"loss is {float(loss)} at step {step}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(policy.parameters(), tc.grad_clip)
            lr = opt.param_groups[0]["lr"]
            opt.step()
            sched.step()
            ema_update(ema, policy, ema_decay_at(step, tc.ema_decay))
            history.append((step + 1, float(loss.detach()), float(gnorm), lr))
            bar.update(1)
            bar.set_postfix(loss=f"{history[-1][1]:.4f}")
            if (step + 1) % tc.save_every == 0 or step + 1 == tc.steps:
                ckpt = _save_checkpoint(
                    out, step + 1, policy, ema, pre, post, opt, sched, gen, history, tc
                )
    bar.close()
    train_s = time.perf_counter() - t1
    done = tc.steps - start
    if done == 0 and (out / "metrics.json").is_file():
        # a rerun of a finished run trains nothing: keep the run's own record (its time,
        # speed and prior calls) instead of overwriting it with an empty one
        metrics = json.loads((out / "metrics.json").read_text())
        metrics["wrote_checkpoint"] = False
        return metrics
    last = out / "checkpoints" / LAST
    losses = [h[1] for h in history]
    tail = losses[-max(1, min(50, len(losses) // 10)) :]
    metrics = {
        "variant": tc.variant,
        "dataset": dataset_field(datasets),
        "frames": sum(i.frames for i in infos),
        "episodes": sum(i.episodes for i in infos),
        "tasks": frames.tasks,
        "prompt": tc.prompt,
        "language_norm": language,
        "language_tokens": cfg.language_tokens,
        # the plan prompts trained on (--prompt subtask / phase), sorted
        "subtask_prompts": prompts if tc.prompt != "episode" else None,
        "action_space": info.action_space,
        "parameters": sum(p.numel() for p in policy.parameters()),
        "steps": tc.steps,
        "resumed_from": start,
        "batch_size": tc.batch_size,
        # expected share of the draws on takeover-episode heads / reach frames (None: not
        # weighted)
        "recovery_share": shares.get("recovery_share"),
        "reach_share": shares.get("reach_share"),
        # the --waypoint-loss targets' scale (m), per arm x y z (None: no waypoint loss)
        "waypoint_std": waypoint_std,
        "first_loss": losses[0] if losses else None,
        "final_loss": float(np.mean(tail)) if tail else None,
        "cache_s": round(cache_s, 2),
        "train_s": round(train_s, 2),
        "steps_per_s": round(done / train_s, 3) if done and train_s > 0 else None,
        "torch_threads": torch.get_num_threads(),
        "prior_applied_calls": applied,  # this invocation's biased attention calls per site
        "checkpoint": str(last.absolute() / "pretrained_model") if last.exists() else None,
        "config": tc.to_json(),
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    if history:
        names = " + ".join(d.name for d in datasets)
        plot_losses(history, out / "loss.png", f"tiny_vla {tc.variant} on {names}")
    metrics["wrote_checkpoint"] = ckpt is not None
    return metrics
