"""Tiny instances of LeRobot's real policy classes (random weights, no download)."""

import torch


def count_params(module) -> int:
    return sum(p.numel() for p in module.parameters())


def snapshot(module) -> dict:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def same_state(module, snap) -> bool:
    now = module.state_dict()
    return now.keys() == snap.keys() and all(torch.equal(now[k], snap[k]) for k in snap)


def no_hooks(module) -> bool:
    return all(not m._forward_pre_hooks and not m._forward_hooks for m in module.modules())


def build_act(cameras=("global", "left_wrist", "right_wrist"), image_hw=(96, 128)):
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy

    feats = {
        f"observation.images.{c}": PolicyFeature(FeatureType.VISUAL, (3, *image_hw))
        for c in cameras
    }
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (14,))
    cfg = ACTConfig(
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
        chunk_size=5,
        n_action_steps=5,
        dim_model=32,
        n_heads=4,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_decoder_layers=2,
        n_vae_encoder_layers=1,
        pretrained_backbone_weights=None,
        device="cpu",
    )
    torch.manual_seed(0)
    return ACTPolicy(cfg).eval()


def act_batch(policy, batch_size=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    batch = {
        k: torch.rand(batch_size, *f.shape, generator=g)
        for k, f in policy.config.image_features.items()
    }
    batch["observation.state"] = torch.rand(batch_size, 14, generator=g)
    batch["action"] = torch.rand(batch_size, policy.config.chunk_size, 14, generator=g)
    batch["action_is_pad"] = torch.zeros(batch_size, policy.config.chunk_size, dtype=torch.bool)
    return batch
