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


# Qwen2.5-VL's special tokens plus the ones Wall-X's prompt uses (get_wallx_normal_text)
WALLX_SPECIALS = [
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
    "<|propri|>",
    "<|action|>",
    "<|action_fast|>",
]
WALLX_CORPUS = [
    "system user assistant You are a helpful assistant.",
    "Observation: global view left wrist view right wrist view Instruction:",
    "Predict the next action in robot action. Proprioception:",
    "pick up the apple and put it in the blue basket",
]


def wall_x_processor():
    """A Qwen2.5-VL processor: real image processor (14 px patches, 2x2 merge), a byte-level
    BPE trained here on a few strings, with the special tokens Wall-X needs."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast, Qwen2_5_VLProcessor, Qwen2VLImageProcessor
    from transformers.models.qwen2_vl.video_processing_qwen2_vl import Qwen2VLVideoProcessor

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=320,
        special_tokens=WALLX_SPECIALS,
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
    )
    tok.train_from_iterator(WALLX_CORPUS, trainer)
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        eos_token="<|im_end|>",
        pad_token="<|endoftext|>",
        additional_special_tokens=WALLX_SPECIALS[1:],
    )
    return Qwen2_5_VLProcessor(
        image_processor=Qwen2VLImageProcessor(),
        tokenizer=tokenizer,
        video_processor=Qwen2VLVideoProcessor(),
    )


def write_wall_x_checkpoint(
    root, width=32, depth=4, vision_depth=4, vision_hidden=32, dof=8, fullatt=(1, 3)
):
    """A random Wall-X checkpoint directory in the layout ``Qwen2_5_VLMoEForAction.
    from_pretrained`` reads (config.json, processor files, model.safetensors), built with
    LeRobot's own config and model classes, so ``WallXPolicy`` loads it unchanged."""
    from lerobot.policies.wall_x.modeling_wall_x import Qwen2_5_VLMoEForAction
    from lerobot.policies.wall_x.qwen_model import Qwen2_5_VLConfig
    from safetensors.torch import save_file

    processor = wall_x_processor()
    tokenizer = processor.tokenizer
    ids = {t: tokenizer.convert_tokens_to_ids(t) for t in WALLX_SPECIALS}
    expert = dict(hidden_size=width, intermediate_size=2 * width, hidden_act="silu")
    half = width // 4 // 2  # rotary pairs of a head (4 heads); M-RoPE splits them t/h/w
    mrope = [half // 2, half // 4, half - half // 2 - half // 4]
    config = Qwen2_5_VLConfig(
        text_config=dict(
            vocab_size=len(tokenizer),
            hidden_size=width,
            intermediate_size=2 * width,
            num_hidden_layers=depth,
            num_attention_heads=4,
            num_key_value_heads=2,
            max_position_embeddings=2048,
            rope_parameters={
                "rope_type": "default",
                "rope_theta": 10000.0,
                "mrope_section": mrope,
            },
            num_experts=2,  # Wall-X routes text (0) and action (1) tokens to separate MLPs
            experts=[expert, expert],
            dim_inputs=(width, width),
            mlp_moe=True,
            dof_config={"arm": dof},
        ),
        vision_config=dict(
            depth=vision_depth,
            hidden_size=vision_hidden,
            intermediate_size=2 * vision_hidden,
            num_heads=2,
            out_hidden_size=width,
            window_size=112,  # Qwen2.5-VL's: 112 px = 4x4 merge units a window
            fullatt_block_indexes=list(fullatt),
        ),
        image_token_id=ids["<|image_pad|>"],
        video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"],
        vision_end_token_id=ids["<|vision_end|>"],
    )
    config.agent_pos_config = {"arm": dof}  # read by Wall-X's ActionHead
    config._attn_implementation = "eager"
    torch.manual_seed(0)
    model = Qwen2_5_VLMoEForAction(config, processor=processor)
    root.mkdir(parents=True, exist_ok=True)
    config.save_pretrained(root)
    processor.save_pretrained(root)
    state = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    save_file(state, str(root / "model.safetensors"))
    return root


def build_wall_x(
    root,
    cameras=("global", "left_wrist", "right_wrist"),
    image_hw=(96, 96),
    chunk_size=4,
    **sizes,
):
    """A tiny real WallXPolicy, loaded by LeRobot's own from_pretrained path from a random
    checkpoint written to ``root`` (``write_wall_x_checkpoint``). Wall-X resizes every
    camera to 252 px (18x18 patches, 9x9 LLM tokens a view) whatever its size."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.wall_x.configuration_wall_x import WallXConfig
    from lerobot.policies.wall_x.modeling_wall_x import WallXPolicy

    if not (root / "model.safetensors").exists():
        write_wall_x_checkpoint(root, **sizes)
    feats = {
        f"observation.images.{c}": PolicyFeature(FeatureType.VISUAL, (3, *image_hw))
        for c in cameras
    }
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (6,))
    cfg = WallXConfig(
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (6,))},
        chunk_size=chunk_size,
        n_action_steps=chunk_size,
        max_action_dim=8,
        max_state_dim=8,
        pretrained_name_or_path=str(root),
        device="cpu",
    )
    policy = WallXPolicy(cfg).eval()
    return policy


def wall_x_batch(policy, batch_size=2, seed=0, drop=(), tasks=None):
    """Tasks of different lengths by default, so the samples' prompts are padded differently."""
    g = torch.Generator().manual_seed(seed)
    cfg = policy.config
    batch = {
        k: torch.rand(batch_size, *f.shape, generator=g)
        for k, f in cfg.image_features.items()
        if k.split(".")[-1] not in drop
    }
    batch["observation.state"] = torch.rand(batch_size, 6, generator=g)
    batch["action"] = torch.rand(batch_size, cfg.chunk_size, 6, generator=g)
    default = ["pick up the apple and put it in the blue basket", "pick up the apple"]
    batch["task"] = list(tasks or (default * batch_size)[:batch_size])
    return batch
