"""Builders shared by the tiny_vla tests (a module with its own name, not conftest:
tests/runtime imports its conftest by name)."""

import torch

CAMERAS = ("global", "left_wrist", "right_wrist")

# TrainConfig fields of a small, fast training run: 48 px views, 6 px patches -> the 8x8
# grid of the default policy
SMALL_TRAIN = dict(
    image_size=48,
    patch_size=6,
    chunk_size=4,
    n_action_steps=2,
    dim_model=32,
    n_heads=2,
    dim_feedforward=64,
    stem_channels=8,
    n_vision_layers=2,
    n_policy_layers=2,
    policy_layers=(2,),
    batch_size=8,
    warmup_steps=2,
    save_every=1000,
)


def small_config(**kw):
    from lerobot.configs.types import FeatureType, PolicyFeature

    from hint.policies.tiny_vla import TinyVLAConfig

    feats = {
        f"observation.images.{c}": PolicyFeature(FeatureType.VISUAL, (3, 96, 96)) for c in CAMERAS
    }
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (14,))
    sizes = dict(dim_model=32, n_heads=2, dim_feedforward=64, stem_channels=8, chunk_size=4)
    sizes.update(n_action_steps=2, device="cpu")
    return TinyVLAConfig(
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
        **(sizes | kw),
    )


def random_batch(cfg, b=2, seed=0, size=96):
    g = torch.Generator().manual_seed(seed)
    batch = {k: torch.rand(b, 3, size, size, generator=g) for k in cfg.image_features}
    batch["observation.state"] = torch.randn(b, 14, generator=g)
    batch["action"] = torch.randn(b, cfg.chunk_size, 14, generator=g)
    batch["action_is_pad"] = torch.zeros(b, cfg.chunk_size, dtype=torch.bool)
    batch["task"] = ["put the red cube in the bin", "spell CAT"][:b] * (b // 2 or 1)
    return batch
