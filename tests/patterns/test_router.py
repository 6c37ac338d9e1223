import numpy as np
import pytest
import torch
from torchvision.models import resnet18

from hint.patterns.router import PatternRouter, RouterConfig, preprocess_images, resize_images

SMALL = RouterConfig(image_size=(48, 64))


def _inputs(cfg: RouterConfig, batch=2, views=3):
    torch.manual_seed(0)
    images = torch.rand(batch, views, 3, *cfg.image_size) * 2 - 1
    return (
        images,
        torch.randn(batch, cfg.history, cfg.state_dim),
        torch.randn(batch, cfg.history, cfg.effort_dim),
    )


def expected_parameters(cfg: RouterConfig, views: int, labels: int) -> int:
    """The architecture of DESIGN.md, counted by hand."""
    c, d = cfg.adapter_channels, cfg.view_dim
    trunk = sum(p.numel() for n, p in resnet18().named_parameters() if not n.startswith("fc."))
    adapter = (3 * c * 9 + c) + (c * 3 * 9 + 3)
    view_proj = 512 * d + d + 2 * d  # linear + layernorm

    def seq(in_dim):  # embedding + 1-layer GRU + layernorm
        e, h = cfg.embed_dim, cfg.gru_dim
        return in_dim * e + e + 3 * (e * h + h * h + 2 * h) + 2 * h

    streams = views + 2
    fusion = streams * (d * cfg.fusion_dim + cfg.fusion_dim) + streams * d * streams + streams
    heads = cfg.fusion_dim * labels + labels + cfg.fusion_dim * 4 + 4
    return (
        trunk
        + views * (adapter + view_proj)
        + seq(cfg.state_dim)
        + seq(cfg.effort_dim)
        + fusion
        + heads
    )


def test_full_size_shapes_and_parameter_count():
    model = PatternRouter()
    assert model.config.history == 12 and model.config.image_size == (120, 160)
    n = sum(p.numel() for p in model.parameters())
    assert n == expected_parameters(model.config, views=3, labels=6)
    logits, prog = model(*_inputs(model.config, batch=2))
    assert logits.shape == (2, 6) and prog.shape == (2, 4)
    assert ((prog > 0) & (prog < 1)).all()
    _, weights = model.encode(*_inputs(model.config, batch=2))
    assert weights.shape == (2, 5)
    torch.testing.assert_close(weights.sum(-1), torch.ones(2))


def test_single_arm_router():
    cfg = RouterConfig(vocabulary="single_arm", image_size=(48, 64), state_dim=7, effort_dim=7)
    model = PatternRouter(cfg)
    assert sum(p.numel() for p in model.parameters()) == expected_parameters(cfg, 2, 4)
    logits, prog = model(*_inputs(cfg, batch=3, views=2))
    assert logits.shape == (3, 4) and prog.shape == (3, 4)


def test_preprocess_is_shared_and_exact():
    frames = torch.randint(0, 256, (2, 3, 3, 96, 128), dtype=torch.uint8)
    a = preprocess_images(frames)
    b = preprocess_images(frames.float() / 255.0)  # LeRobot's decoded float frames
    assert a.shape == (2, 3, 3, 120, 160) and a.dtype == torch.float32
    torch.testing.assert_close(a, b)
    assert a.min() >= -1 and a.max() <= 1
    # the uint8 cache used in training maps to the same floats
    torch.testing.assert_close(resize_images(frames).float() / 127.5 - 1, a)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        preprocess_images(torch.full((3, 8, 8), 2.0))
    with pytest.raises(ValueError, match="channel-first"):
        preprocess_images(np.zeros((8, 8, 3), np.uint8))


def test_bad_inputs_give_clear_errors():
    model = PatternRouter(SMALL)
    images, state, effort = _inputs(SMALL)
    with pytest.raises(ValueError, match=r"images must be \(B, 3, 3, 48, 64\)"):
        model(images[..., :32], state, effort)
    with pytest.raises(ValueError, match="state must be"):
        model(images, state[:, :5], effort)
    bad = state.clone()
    bad[1, 4, 2] = float("nan")
    with pytest.raises(ValueError, match=r"state contains NaN/inf .*batch 1, history frame 4"):
        model(images, bad, effort)


def test_save_and_from_pretrained_roundtrip(tmp_path):
    model = PatternRouter(SMALL).eval()
    model.set_normalization(np.random.randn(50, 14) * 3 + 1, np.random.randn(50, 14))
    model.save_pretrained(tmp_path / "ckpt")
    loaded = PatternRouter.from_pretrained(tmp_path / "ckpt")
    assert loaded.config == model.config
    inputs = _inputs(SMALL)
    with torch.no_grad():
        for a, b in zip(model(*inputs), loaded(*inputs), strict=True):
            torch.testing.assert_close(a, b)
    with pytest.raises(FileNotFoundError, match="not a router checkpoint"):
        PatternRouter.from_pretrained(tmp_path)


def test_a_half_precision_checkpoint_loads_into_a_float32_router(tmp_path):
    from safetensors.torch import load_file

    model = PatternRouter(SMALL).eval()
    model.set_normalization(np.random.randn(50, 14) * 3 + 1, np.random.randn(50, 14))
    model.save_pretrained(tmp_path / "full")
    model.save_pretrained(tmp_path / "half", dtype=torch.float16)
    half = load_file(tmp_path / "half" / "model.safetensors")
    floats = [v for v in half.values() if v.is_floating_point()]
    assert floats and all(v.dtype == torch.float16 for v in floats)
    assert any(not v.is_floating_point() for v in half.values())  # BN counters stay integers
    size = lambda d: (tmp_path / d / "model.safetensors").stat().st_size  # noqa: E731
    assert size("half") < 0.6 * size("full")
    loaded = PatternRouter.from_pretrained(tmp_path / "half")
    assert all(p.dtype == torch.float32 for p in loaded.parameters())
    inputs = _inputs(SMALL)
    with torch.no_grad():
        for a, b in zip(model(*inputs), loaded(*inputs), strict=True):
            torch.testing.assert_close(a, b, atol=2e-2, rtol=2e-2)


def test_local_imagenet_weights_freeze_stem_and_layer1_2(tmp_path):
    reference = resnet18()
    path = tmp_path / "resnet18.pth"
    torch.save(reference.state_dict(), path)
    model = PatternRouter(RouterConfig(image_size=(48, 64), backbone_weights=str(path)))
    torch.testing.assert_close(
        model.backbone.layer3[0].conv1.weight, reference.layer3[0].conv1.weight
    )
    frozen = {n for n, p in model.backbone.named_parameters() if not p.requires_grad}
    assert frozen and all(n.startswith(("conv1", "bn1", "layer1", "layer2")) for n in frozen)
    assert all(p.requires_grad for p in model.backbone.layer3.parameters())
    model.train()
    assert not model.backbone.bn1.training and model.backbone.layer3[0].bn1.training
    with pytest.raises(FileNotFoundError, match="ResNet-18 weights not found"):
        PatternRouter(RouterConfig(backbone_weights=str(tmp_path / "missing.pth")))
