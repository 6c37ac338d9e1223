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


def build_pi05(
    cameras=("global", "left_wrist", "right_wrist"),
    depth=4,
    vision_depth=4,
    chunk_size=4,
    lang_len=6,
    dtype="float32",
    width=32,
    vision_hidden=32,
    num_steps=2,
):
    """A tiny real PI05Policy: LeRobot's size table and SigLIP sizes patched for construction.

    ``modeling_pi05.get_gemma_config`` is the size table; SigLIP sizes are forced inside
    ``PaliGemmaWithExpertModel.__init__`` (so400m, projection 2048), so they are shrunk
    just before the PaliGemma constructor runs. Images stay 224 / patch 14 (256 tokens).
    Gemma keeps 8 heads: ``compute_layer_complete`` reshapes with 8.
    """
    import pytest
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.pi05 import modeling_pi05
    from lerobot.policies.pi05.configuration_pi05 import PI05Config

    def tiny_gemma(variant):
        return modeling_pi05.GemmaConfig(
            width=width,
            depth=depth,
            mlp_dim=2 * width,
            num_heads=8,
            num_kv_heads=1,
            head_dim=width // 8,
        )

    paligemma_cls = modeling_pi05.PaliGemmaForConditionalGenerationWithPiGemma
    original_init = paligemma_cls.__init__

    def small_vision_init(self, config):
        vc = config.vision_config
        vc.hidden_size, vc.intermediate_size = vision_hidden, 2 * vision_hidden
        vc.num_hidden_layers, vc.num_attention_heads = vision_depth, 2
        vc.projection_dim = config.text_config.hidden_size
        original_init(self, config)

    feats = {
        f"observation.images.{c}": PolicyFeature(FeatureType.VISUAL, (3, 224, 224)) for c in cameras
    }
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (14,))
    cfg = PI05Config(
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
        chunk_size=chunk_size,
        n_action_steps=chunk_size,
        num_inference_steps=num_steps,
        tokenizer_max_length=lang_len,
        dtype=dtype,
        device="cpu",
    )
    torch.manual_seed(0)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(modeling_pi05, "get_gemma_config", tiny_gemma)
        mp.setattr(paligemma_cls, "__init__", small_vision_init)
        policy = modeling_pi05.PI05Policy(cfg)
    return policy.eval()


def pi05_batch(policy, batch_size=2, seed=0, drop=()):
    g = torch.Generator().manual_seed(seed)
    cfg = policy.config
    batch = {
        k: torch.rand(batch_size, *f.shape, generator=g)
        for k, f in cfg.image_features.items()
        if k.split(".")[-1] not in drop
    }
    batch["observation.state"] = torch.rand(batch_size, 14, generator=g)
    n = cfg.tokenizer_max_length
    batch["observation.language.tokens"] = torch.randint(0, 1000, (batch_size, n), generator=g)
    lang_mask = torch.ones(batch_size, n, dtype=torch.bool)
    lang_mask[:, n - 2 :] = False  # padded language tail, as the tokenizer step produces
    batch["observation.language.attention_mask"] = lang_mask
    batch["action"] = torch.rand(batch_size, cfg.chunk_size, 14, generator=g)
    return batch
