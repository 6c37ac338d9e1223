"""Builders shared by the runtime tests and benchmarks/runtime_latency.py."""

import numpy as np
import torch

VIEWS = ("global", "left_wrist", "right_wrist")
SIZE = 64  # HINT-Bench renders at 64 px in these tests (fast); ACT's grid is then 2x2


def build_act_checkpoint(root, size=SIZE, default_size=False):
    """A tiny random LeRobot ACTPolicy saved with its processors, as lerobot-train does
    (``default_size``: ACT's own default architecture, for benchmarks)."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    feats = {
        f"observation.images.{v}": PolicyFeature(FeatureType.VISUAL, (3, size, size)) for v in VIEWS
    }
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (14,))
    small = (
        {}
        if default_size
        else {
            "dim_model": 32,
            "n_heads": 4,
            "dim_feedforward": 64,
            "n_encoder_layers": 1,
            "n_decoder_layers": 2,
            "n_vae_encoder_layers": 1,
        }
    )
    cfg = ACTConfig(
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
        **small,
        chunk_size=4,
        n_action_steps=1,
        pretrained_backbone_weights=None,
        device="cpu",
    )
    torch.manual_seed(0)
    policy = ACTPolicy(cfg)
    stats = {
        k: {
            "mean": np.zeros(3 if "images" in k else 14, np.float32).reshape(-1, 1, 1)
            if "images" in k
            else np.zeros(14, np.float32),
            "std": (
                np.ones(3, np.float32).reshape(-1, 1, 1)
                if "images" in k
                else np.ones(14, np.float32)
            ),
        }
        for k in feats
    }
    stats["action"] = {"mean": np.zeros(14, np.float32), "std": np.full(14, 0.1, np.float32)}
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    policy.save_pretrained(root)
    pre.save_pretrained(root)
    post.save_pretrained(root)
    return root
