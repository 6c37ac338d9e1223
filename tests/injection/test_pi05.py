"""Proofs (a)-(d) on a tiny real LeRobot PI05Policy (SigLIP + PaliGemma + Gemma expert)."""

import contextlib

import numpy as np
import pytest
import torch
from tiny_policies import count_params, no_hooks, pi05_batch, same_state, snapshot

from hint.injection.adapters.pi05 import PI05Injector
from hint.injection.bias import UnsupportedAttentionError

N = 256  # 224 / 14 = 16x16 tokens a view
TARGET = np.array([5, 17, 40, 41, 200])


@pytest.fixture(scope="module")
def pol(pi05_policy):
    vision = pi05_policy.model.paligemma_with_expert.paligemma.model.vision_tower
    vision.config._attn_implementation = "eager"  # attention weights are only returned by eager
    return pi05_policy


def names(policy):
    pwe = policy.model.paligemma_with_expert
    out = {}
    for i, layer in enumerate(pwe.paligemma.model.vision_tower.vision_model.encoder.layers):
        out[id(layer.self_attn)] = f"siglip.{i + 1}"
    for i, layer in enumerate(pwe.paligemma.model.language_model.layers):
        out[id(layer.self_attn)] = f"prefix.{i + 1}"
    for i, layer in enumerate(pwe.gemma_expert.model.layers):
        out[id(layer.self_attn)] = f"expert.{i + 1}"
    return out


@contextlib.contextmanager
def capture(policy):
    """Per-head softmax weights of every eager attention call, in call order."""
    from transformers.models.gemma import modeling_gemma
    from transformers.models.siglip import modeling_siglip

    calls, by_id = [], names(policy)

    def recorder(original):
        def fn(module, *args, **kwargs):
            out = original(module, *args, **kwargs)
            calls.append((by_id[id(module)], out[1].detach().clone()))
            return out

        return fn

    with pytest.MonkeyPatch.context() as mp:
        for mod in (modeling_gemma, modeling_siglip):
            mp.setattr(mod, "eager_attention_forward", recorder(mod.eager_attention_forward))
        yield calls


def prior(value=1.0):
    p = np.zeros(N, np.float32)
    p[TARGET] = value
    return p


def run(policy, batch, train=False):
    torch.manual_seed(3)
    if train:
        return policy.forward(batch)[0]
    return policy.predict_action_chunk(batch)


def test_layout_from_the_config(pol):
    inj = PI05Injector(pol, vision_layers=[2], decoder_layers=[3])
    assert inj.grid == (16, 16) and inj.tokens_per_view == N and inj.chunk_size == 4
    assert inj.camera_keys == tuple(
        f"observation.images.{v}" for v in ("global", "left_wrist", "right_wrist")
    )


def test_paper_defaults_need_the_full_model(pol):
    with pytest.raises(ValueError, match="SigLIP"):
        PI05Injector(pol)


def test_a_params_and_b_zero_prior_bit_identical(pol):
    batch = pi05_batch(pol)
    n = count_params(pol)
    ref_act, ref_loss = run(pol, batch), run(pol, batch, train=True)
    for skip_zero in (True, False):
        inj = PI05Injector(pol, vision_layers=[1, 2], decoder_layers=[3, 4], skip_zero=skip_zero)
        zeros = {k: np.zeros(N, np.float32) for k in inj.camera_keys}
        with inj, inj.step(zeros):
            assert count_params(pol) == n
            act, loss = run(pol, batch), run(pol, batch, train=True)
            if not skip_zero:  # the float32 add path really ran
                assert {"pi05.siglip.1", "pi05.expert.3", "pi05.joint.4"} <= set(inj.applied)
        assert torch.equal(act, ref_act) and torch.equal(loss, ref_loss)


def _mass(w, keys):
    return w[..., keys].sum(-1)


def test_c_decoder_training_pass_only_action_rows_at_injected_layer(pol):
    batch = pi05_batch(pol)
    inj = PI05Injector(pol, vision_layers=(), decoder_layers=[3])
    with capture(pol) as base:
        run(pol, batch, train=True)
    with inj, inj.step({"global": prior()}), capture(pol) as biased:
        run(pol, batch, train=True)
    assert inj.applied == {"pi05.joint.3": 1}
    b, h = dict(base), dict(biased)  # the joint pass calls each PaliGemma layer once
    assert all(torch.equal(b[k], h[k]) for k in b if k.startswith("siglip"))
    assert torch.equal(b["prefix.1"], h["prefix.1"]) and torch.equal(b["prefix.2"], h["prefix.2"])
    w0, w1 = b["prefix.3"], h["prefix.3"]  # (B, heads, Q, K), Q = K = prefix + chunk
    rows = slice(w0.shape[2] - 4, None)
    assert torch.equal(w0[:, :, : w0.shape[2] - 4], w1[:, :, : w0.shape[2] - 4])  # prefix rows
    assert (_mass(w1[:, :, rows], TARGET) > _mass(w0[:, :, rows], TARGET)).all()
    # exactly +1 on the logits of target keys: the odds against a non-target image key grow by e
    odds = (w1[:, :, rows, 5] / w1[:, :, rows, 6]) / (w0[:, :, rows, 5] / w0[:, :, rows, 6])
    assert torch.allclose(odds, torch.full_like(odds, np.e), rtol=1e-4)
    # keys the policy masks for action queries (padded language tail) stay at zero weight
    lang_pad = [3 * N + 4, 3 * N + 5]
    assert (w1[:, :, rows][..., lang_pad] == 0).all()


def test_c_decoder_inference_prefix_untouched_denoising_biased(pol):
    batch = pi05_batch(pol)
    inj = PI05Injector(pol, vision_layers=(), decoder_layers=[3])
    with capture(pol) as base:
        run(pol, batch)
    with inj, inj.step({"global": prior()}), capture(pol) as biased:
        run(pol, batch)
    assert inj.applied == {"pi05.expert.3": 2}  # two denoising steps
    assert [n for n, _ in base] == [n for n, _ in biased]
    first_step = {}
    for (name, w0), (_, w1) in zip(base, biased, strict=True):
        if name.startswith(("siglip", "prefix")):
            assert torch.equal(w0, w1), name  # prefix pass: no action queries
        elif name not in first_step:
            first_step[name] = (w0, w1)
    assert torch.equal(*first_step["expert.1"]) and torch.equal(*first_step["expert.2"])
    w0, w1 = first_step["expert.3"]  # (B, heads, chunk, prefix + chunk)
    assert (_mass(w1, TARGET) > _mass(w0, TARGET)).all()


def test_c_vision_encoder_only_the_routed_camera_at_injected_layers(pol):
    batch = pi05_batch(pol)
    inj = PI05Injector(pol, vision_layers=[2], decoder_layers=())
    with capture(pol) as base:
        run(pol, batch)
    with inj, inj.step({"left_wrist": prior()}), capture(pol) as biased:
        run(pol, batch)
    assert inj.applied == {"pi05.siglip.2": 1}
    vis0 = [w for n, w in base if n.startswith("siglip")]
    vis1 = [w for n, w in biased if n.startswith("siglip")]
    assert len(vis0) == 3 * 4  # camera-major: 3 cameras x 4 layers
    for i, (w0, w1) in enumerate(zip(vis0, vis1, strict=True)):
        camera, layer = divmod(i, 4)
        if camera == 1 and layer == 1:
            assert (_mass(w1, TARGET) > _mass(w0, TARGET)).all()  # every patch query
        elif camera == 1 and layer > 1:
            assert not torch.equal(w0, w1)  # downstream of the injection
        else:
            assert torch.equal(w0, w1), (camera, layer)


def test_sdpa_vision_is_biased_like_eager(pol):
    vision = pol.model.paligemma_with_expert.paligemma.model.vision_tower
    batch = pi05_batch(pol)
    inj = PI05Injector(pol, vision_layers=[1, 2], decoder_layers=())
    ref = run(pol, batch)
    outs = {}
    for impl in ("eager", "sdpa"):
        vision.config._attn_implementation = impl
        with inj, inj.step({"global": prior(2.0)}):
            outs[impl] = run(pol, batch)
    vision.config._attn_implementation = "eager"
    assert torch.allclose(outs["eager"], outs["sdpa"], atol=1e-5)
    assert not torch.allclose(outs["eager"], ref, atol=1e-5)


def test_missing_camera_shifts_the_token_layout(pol):
    batch = pi05_batch(pol, drop=("left_wrist",))  # order: global, right_wrist, (left_wrist pad)
    inj = PI05Injector(pol, vision_layers=(), decoder_layers=[1])
    with capture(pol) as base:
        run(pol, batch)
    with inj, inj.step({"right_wrist": prior()}), capture(pol) as biased:
        run(pol, batch)
    w0 = next(w for n, w in base if n == "expert.1")
    w1 = next(w for n, w in biased if n == "expert.1")
    assert (_mass(w1, N + TARGET) > _mass(w0, N + TARGET)).all()
    assert (w1[..., 2 * N : 3 * N] == 0).all()  # the padded camera stays masked


def test_d_policy_exactly_as_before_after_exit(pol):
    from transformers.models.gemma import modeling_gemma

    eager = modeling_gemma.eager_attention_forward
    pwe = pol.model.paligemma_with_expert
    batch = pi05_batch(pol)
    snap, ref = snapshot(pol), run(pol, batch)
    inj = PI05Injector(pol, vision_layers=[2], decoder_layers=[3, 4])
    with inj, inj.step({"global": prior()}):
        assert not torch.equal(run(pol, batch), ref)
        assert modeling_gemma.eager_attention_forward is not eager
    assert modeling_gemma.eager_attention_forward is eager
    assert "_preprocess_images" not in vars(pol) and "embed_image" not in vars(pwe)
    assert no_hooks(pol) and same_state(pol, snap)
    assert torch.equal(run(pol, batch), ref)


def test_flash_and_flex_are_refused_clearly(pol):
    vision = pol.model.paligemma_with_expert.paligemma.model.vision_tower
    inj = PI05Injector(pol, vision_layers=[1], decoder_layers=())
    batch = pi05_batch(pol)
    try:
        for impl in ("flash_attention_2", "flex_attention"):
            vision.config._attn_implementation = impl
            with (
                inj,
                inj.step({"global": prior()}),
                pytest.raises(UnsupportedAttentionError, match=impl),
            ):
                run(pol, batch)
    finally:
        vision.config._attn_implementation = "eager"
    assert no_hooks(pol)


def test_priors_from_masks_use_the_policy_geometry(pol):
    from hint.injection.prior import letterbox_prior

    inj = PI05Injector(pol, vision_layers=[1], decoder_layers=())
    wide = np.zeros((120, 200), bool)
    wide[40:80, 50:120] = True
    out = inj.priors_from_masks(
        {"global": wide, "left_wrist": wide}, routed=["global"], confidences={"global": 0.9}
    )
    assert np.array_equal(out["global"], letterbox_prior(wide, 16, (224, 224)))
    assert not out["left_wrist"].any()  # not routed
    with pytest.raises(KeyError, match="cameras"):
        inj.priors_from_masks({"front": wide}, routed=["front"])
