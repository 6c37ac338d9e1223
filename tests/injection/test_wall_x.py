"""Proofs (a)-(d) on a tiny real LeRobot WallXPolicy (Qwen2.5-VL vision tower + MoE LLM).

The policy is LeRobot's own ``WallXPolicy``, loaded through its real
``Qwen2_5_VLMoEForAction.from_pretrained`` from a random checkpoint written by the test
(tiny sizes, no download). LeRobot makes it bfloat16 (layernorms and action head float32).
Every camera is resized by Wall-X to 252 px: 18x18 patches in the tower, 9x9 tokens in
the LLM. The vision config keeps 2 of 4 blocks windowed (blocks 1, 3) and 2 full (2, 4).
Captured weights are bf16 (eager returns them in the query dtype), so the "+1 on the
target logits" odds checks use rtol 5e-2: no bias would give 1, not e.
"""

import contextlib

import numpy as np
import pytest
import torch
from tiny_policies import count_params, no_hooks, same_state, snapshot, wall_x_batch

from hint.injection.adapters.wall_x import (
    WallXInjector,
    default_decoder_layers,
    default_vision_layers,
    merge_pool,
    tower_order,
)
from hint.injection.bias import InjectionLayoutError, UnsupportedAttentionError
from hint.injection.prior import patch_prior

G = 18  # patch grid a view (252 / 14)
N = G * G
M = G // 2  # LLM grid a view after the 2x2 merge
CAMS = ("global", "left_wrist", "right_wrist")
TARGET_PATCHES = np.array([5, 40, 41, 200])  # vision level, row-major on 18x18
TARGET_CELLS = np.array([5, 17, 40])  # LLM level, row-major on 9x9


@pytest.fixture(scope="module")
def pol(wall_x_policy):
    visual = wall_x_policy.model.visual
    assert all(b.attn.config is visual.config for b in visual.blocks)
    visual.config._attn_implementation = "eager"  # attention weights are only returned by eager
    return wall_x_policy


def names(policy):
    out = {}
    for i, block in enumerate(policy.model.visual.blocks):
        out[id(block.attn)] = f"vision.{i + 1}"
    for i, layer in enumerate(policy.model.model.layers):
        out[id(layer.self_attn)] = f"llm.{i + 1}"
    return out


@contextlib.contextmanager
def capture(policy):
    """(name, softmax weights) of every eager attention call (vision: one per chunk)."""
    from transformers.models.qwen2_5_vl import modeling_qwen2_5_vl

    calls, by_id = [], names(policy)
    original = modeling_qwen2_5_vl.eager_attention_forward

    def recorder(module, *args, **kwargs):
        out = original(module, *args, **kwargs)
        calls.append((by_id[id(module)], out[1].detach().float().clone()))
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(modeling_qwen2_5_vl, "eager_attention_forward", recorder)
        yield calls


def patches_prior(patches=TARGET_PATCHES, value=1.0):
    p = np.zeros(N, np.float32)
    p[patches] = value
    return p


def cells_prior(cells=TARGET_CELLS):
    """Whole 2x2 merge units: the LLM-level prior is exactly 1 on these cells."""
    p = np.zeros((M, 2, M, 2), np.float32)
    p[cells // M, :, cells % M, :] = 1.0
    return p.reshape(-1)


def run(policy, batch, train=False):
    torch.manual_seed(3)
    if train:
        return policy.forward(batch)[0]
    return policy.predict_action_chunk({k: v for k, v in batch.items() if k != "action"})


def tokens(policy, batch):
    """(image positions (B, n_img), action rows (B, L)) from the prompt's input_ids."""
    tok = policy.model.processor.tokenizer
    ids = policy.preprocess_inputs(batch)["input_ids"]
    image = ids == tok.convert_tokens_to_ids("<|image_pad|>")
    action = ids == tok.convert_tokens_to_ids("<|action|>")
    pos = torch.stack([row.nonzero()[:, 0] for row in image])
    return pos, action


def _mass(w, keys):
    return w[..., keys].sum(-1)


# ------------------------------------------------------------------ layout and geometry


def test_layout_from_the_config_and_the_prompt(pol):
    inj = WallXInjector(pol, vision_layers=[2], decoder_layers=[3])
    assert inj.grid == (G, G) and inj.tokens_per_view == N and inj.llm_grid == (M, M)
    assert inj.camera_keys == tuple(f"observation.images.{c}" for c in CAMS)
    batch = wall_x_batch(pol)
    with inj, inj.step({"global": patches_prior()}):
        run(pol, batch, train=True)
        layout = inj._layout
    pos, action = tokens(pol, batch)
    assert layout.cameras == inj.camera_keys
    assert torch.equal(layout.action, action) and (action.sum(1) == 4).all()  # chunk_size
    assert (layout.image.sum(1) == 3 * M * M).all()
    # the two tasks differ in length: the action queries sit at different positions
    assert not torch.equal(action[0], action[1])
    assert torch.equal(layout.image.nonzero()[:, 1].view(2, -1), pos)


def test_default_layers_are_middle_concentrated():
    assert default_vision_layers(32) == (6, 12, 17, 18, 19, 20, 21, 24, 30)
    assert default_decoder_layers(36) == (20, 21, 22, 23)
    assert default_vision_layers(4) == (1, 2, 3, 4) and default_decoder_layers(4) == (1, 2, 3, 4)


@pytest.mark.parametrize("grid", [(18, 18), (14, 18), (32, 32), (8, 8)])
def test_tower_order_is_the_models_window_order(pol, grid):
    visual = pol.model.visual
    window = visual.window_size // visual.spatial_merge_size // visual.patch_size  # 4 units
    order, lengths = tower_order(*grid, visual.spatial_merge_size, window)
    assert sorted(order.tolist()) == list(range(grid[0] * grid[1]))  # a permutation
    thw = torch.tensor([[1, *grid], [1, *grid]])  # two images: windows never cross them
    window_index, cu = visual.get_window_index(thw)
    units = order.reshape(-1, 4)[:, 0]  # first patch of each merge unit, in tower order
    gw = grid[1]
    unit_ids = (units // gw // 2) * (gw // 2) + (units % gw) // 2
    n_units = grid[0] * grid[1] // 4
    assert torch.equal(window_index, torch.as_tensor(np.r_[unit_ids, unit_ids + n_units]))
    ends = np.cumsum(np.r_[lengths, lengths])
    assert torch.unique_consecutive(torch.tensor(cu))[1:].tolist() == ends.tolist()


def test_processor_emits_patches_in_merge_unit_order(pol):
    """The other half of the permutation: the image processor's patch order."""
    ip = pol.model.processor.image_processor
    gh, gw = 14, 18
    ids = np.arange(gh * gw).reshape(gh, gw)
    img = np.zeros((gh * 14, gw * 14, 3), np.uint8)  # each patch painted with its index
    img[..., 0] = np.kron(ids % 256, np.ones((14, 14)))
    img[..., 1] = np.kron(ids // 256, np.ones((14, 14)))
    out = ip(images=[img], return_tensors="pt")
    assert out["image_grid_thw"].tolist() == [[1, gh, gw]]
    px = out["pixel_values"].view(gh * gw, 3, 2, 14, 14)[:, :, 0].mean(dim=(2, 3))
    mean, std = torch.tensor(ip.image_mean), torch.tensor(ip.image_std)
    rgb = ((px * std + mean) * 255).round().long()
    got = (rgb[:, 0] + 256 * rgb[:, 1]).numpy()
    units = ids.reshape(gh // 2, 2, gw // 2, 2).transpose(0, 2, 1, 3).reshape(-1)
    assert np.array_equal(got, units)
    # the tower's window index over these units gives tower_order
    order, _ = tower_order(gh, gw, 2, 4)
    window_index, _ = pol.model.visual.get_window_index(torch.tensor([[1, gh, gw]]))
    assert np.array_equal(units.reshape(-1, 4)[window_index.numpy()].reshape(-1), order)


def test_merge_pool_is_the_coarse_patch_prior():
    rng = np.random.default_rng(0)
    mask = rng.random((90, 130)) > 0.6
    fine = torch.from_numpy(patch_prior(mask, (14, 18)))[None]
    coarse = merge_pool(fine, (14, 18), 2)[0].numpy()
    assert np.allclose(coarse, patch_prior(mask, (7, 9)), atol=1e-6)


def test_priors_from_masks_follow_wall_x_resize(pol, monkeypatch):
    from lerobot.policies.wall_x import modeling_wall_x

    mask = np.zeros((96, 96), bool)
    mask[10:50, 30:70] = True
    inj = WallXInjector(pol, vision_layers=[1], decoder_layers=())
    out = inj.priors_from_masks({"global": mask, "left_wrist": mask}, routed=["global"])
    assert inj.letterbox is None  # Wall-X stretches (two full-frame resizes), no padding
    assert np.array_equal(out["global"], patch_prior(mask, (G, G)))
    assert not out["left_wrist"].any()
    # the paper's 448 px Wall-OSS geometry: Wall-X's RESOLUTION at 448 -> 32x32 patches
    monkeypatch.setattr(modeling_wall_x, "RESOLUTION", 448)
    big = WallXInjector(pol, vision_layers=[1], decoder_layers=())
    assert big.grid == (32, 32) and big.tokens_per_view == 1024 and big.llm_grid == (16, 16)
    assert out_shape(big.priors_from_masks({"global": mask}, ["global"])) == (1024,)
    with pytest.raises(KeyError, match="cameras"):
        inj.priors_from_masks({"front": mask}, routed=["front"])


def out_shape(priors):
    return priors["global"].shape


# ------------------------------------------------------------------ (a), (b)


def test_a_params_and_b_zero_prior_bit_identical(pol):
    batch = wall_x_batch(pol)
    n = count_params(pol)
    ref_act, ref_loss = run(pol, batch), run(pol, batch, train=True)
    for skip_zero in (True, False):
        inj = WallXInjector(pol, vision_layers=[1, 2], decoder_layers=[3, 4], skip_zero=skip_zero)
        zeros = {k: np.zeros(N, np.float32) for k in inj.camera_keys}
        with inj, inj.step(zeros):
            assert count_params(pol) == n
            act, loss = run(pol, batch), run(pol, batch, train=True)
            if not skip_zero:  # the float32 add path really ran, in both levels
                assert {"wall_x.vision.1", "wall_x.llm.3", "wall_x.llm.4"} <= set(inj.applied)
        assert torch.equal(act, ref_act) and torch.equal(loss, ref_loss)
    inj = WallXInjector(pol, vision_layers=[1], decoder_layers=[3], skip_zero=False)
    obs = {k: v for k, v in batch.items() if k != "action"}
    pol.reset()
    with inj, inj.step({"global": np.zeros(N, np.float32)}):
        torch.manual_seed(3)
        first = pol.select_action(obs)  # the queue path: one predict_action_chunk
        assert inj.applied == {"wall_x.vision.1": 1, "wall_x.llm.3": 10}
    assert torch.equal(first, ref_act[:, 0])


# ------------------------------------------------------------------ (c) action decoder


def test_c_decoder_training_pass_only_action_rows_at_injected_layer(pol):
    batch = wall_x_batch(pol)
    pos, action = tokens(pol, batch)
    inj = WallXInjector(pol, vision_layers=(), decoder_layers=[3])
    with capture(pol) as base:
        run(pol, batch, train=True)
    with inj, inj.step({"left_wrist": cells_prior()}), capture(pol) as biased:
        run(pol, batch, train=True)
    assert inj.applied == {"wall_x.llm.3": 1}
    b, h = dict(base), dict(biased)
    assert all(torch.equal(b[k], h[k]) for k in b if k.startswith("vision"))
    assert torch.equal(b["llm.1"], h["llm.1"]) and torch.equal(b["llm.2"], h["llm.2"])
    assert not torch.equal(b["llm.4"], h["llm.4"])  # downstream of the injection
    w0, w1 = b["llm.3"], h["llm.3"]  # (B, heads, L, L)
    for s in range(2):
        rows = action[s]
        keys = pos[s, M * M + TARGET_CELLS]  # left_wrist is the second view of the prompt
        other = pos[s, M * M + 6]  # a non-target image key of the same view
        assert torch.equal(w0[s][:, ~rows], w1[s][:, ~rows])  # every non-action row
        a0, a1 = w0[s][:, rows], w1[s][:, rows]
        assert (_mass(a1, keys) > _mass(a0, keys)).all()
        # exactly +1 on the target logits: the odds against another image key grow by e
        odds = (a1[..., keys[0]] / a1[..., other]) / (a0[..., keys[0]] / a0[..., other])
        assert torch.allclose(odds, torch.full_like(odds, np.e), rtol=5e-2)
        # the other views' keys keep their odds against each other (zero bias there)
        g0, g1 = a0[..., pos[s, :2]], a1[..., pos[s, :2]]
        assert torch.allclose(g1[..., 0] / g1[..., 1], g0[..., 0] / g0[..., 1], rtol=5e-2)


def test_c_decoder_inference_every_ode_step_biased(pol):
    batch = wall_x_batch(pol)
    pos, action = tokens(pol, batch)
    inj = WallXInjector(pol, vision_layers=(), decoder_layers=[3])
    with capture(pol) as base:
        ref = run(pol, batch)
    with inj, inj.step({"global": cells_prior()}), capture(pol) as biased:
        out = run(pol, batch)
    assert inj.applied == {"wall_x.llm.3": 10}  # Wall-X's 10 Euler steps, full sequence each
    assert not torch.equal(out, ref)
    assert [n for n, _ in base] == [n for n, _ in biased]
    first = {}
    for (name, w0), (_, w1) in zip(base, biased, strict=True):
        if name.startswith("vision"):
            assert torch.equal(w0, w1), name
        elif name not in first:
            first[name] = (w0, w1)
    assert torch.equal(*first["llm.1"]) and torch.equal(*first["llm.2"])
    w0, w1 = first["llm.3"]
    for s in range(2):
        rows, keys = action[s], pos[s, TARGET_CELLS]
        assert torch.equal(w0[s][:, ~rows], w1[s][:, ~rows])
        assert (_mass(w1[s][:, rows], keys) > _mass(w0[s][:, rows], keys)).all()


def test_missing_camera_shifts_the_token_layout(pol):
    batch = wall_x_batch(pol, drop=("left_wrist",))  # Wall-X drops it from the prompt
    pos, action = tokens(pol, batch)
    assert pos.shape[1] == 2 * M * M
    inj = WallXInjector(pol, vision_layers=(), decoder_layers=[1])
    with capture(pol) as base:
        run(pol, batch, train=True)
    priors = {"right_wrist": cells_prior(), "left_wrist": cells_prior()}
    with inj, inj.step(priors), capture(pol) as biased:
        run(pol, batch, train=True)
    w0, w1 = dict(base)["llm.1"], dict(biased)["llm.1"]
    for s in range(2):
        a0, a1 = w0[s][:, action[s]], w1[s][:, action[s]]
        right = pos[s, M * M + TARGET_CELLS]  # right_wrist is now the second view
        glob = pos[s, TARGET_CELLS]
        assert (_mass(a1, right) > _mass(a0, right)).all()
        assert torch.allclose(
            a1[..., glob[0]] / a1[..., glob[1]], a0[..., glob[0]] / a0[..., glob[1]], rtol=5e-2
        )


# ------------------------------------------------------------------ (c) vision tower


def test_c_vision_windowed_block_bias_lands_on_the_permuted_patches(pol):
    """Block 1 attends within 4x4-unit windows: only the routed camera's windows that
    hold a target patch change, and there by exactly +1 on the target keys."""
    batch = wall_x_batch(pol)
    inj = WallXInjector(pol, vision_layers=[1], decoder_layers=())
    with capture(pol) as base:
        run(pol, batch, train=True)
    with inj, inj.step({"left_wrist": patches_prior()}), capture(pol) as biased:
        run(pol, batch, train=True)
    assert inj.applied == {"wall_x.vision.1": 1}
    v0 = [w for n, w in base if n == "vision.1"]
    v1 = [w for n, w in biased if n == "vision.1"]
    order, lengths = tower_order(G, G, 2, 4)
    where = np.argsort(order)  # patch -> tower position
    starts = np.r_[0, np.cumsum(lengths)[:-1]]
    per_image = len(lengths)
    assert len(v0) == len(v1) == 2 * 3 * per_image  # images sample-major, camera-minor
    hits = 0
    for i, (w0, w1) in enumerate(zip(v0, v1, strict=True)):
        image, win = divmod(i, per_image)
        lo, hi = starts[win], starts[win] + lengths[win]
        inside = [int(where[p]) - lo for p in TARGET_PATCHES if lo <= where[p] < hi]
        if image % 3 != 1 or not inside:
            assert torch.equal(w0, w1), (image, win)
            continue
        hits += len(inside)
        other = next(k for k in range(hi - lo) if k not in inside)
        assert (_mass(w1, inside) > _mass(w0, inside)).all()  # every query, every head
        odds = (w1[..., inside[0]] / w1[..., other]) / (w0[..., inside[0]] / w0[..., other])
        assert torch.allclose(odds, torch.full_like(odds, np.e), rtol=5e-2)
    assert hits == 2 * len(TARGET_PATCHES)  # every target found in both samples


def test_c_vision_full_block_only_routed_camera_and_downstream(pol):
    batch = wall_x_batch(pol)
    inj = WallXInjector(pol, vision_layers=[2], decoder_layers=())
    with capture(pol) as base:
        run(pol, batch, train=True)
    with inj, inj.step({"global": patches_prior()}), capture(pol) as biased:
        run(pol, batch, train=True)
    full = {n: [w for m, w in base if m == n] for n in ("vision.2", "vision.4")}
    full1 = {n: [w for m, w in biased if m == n] for n in ("vision.2", "vision.4")}
    where = np.argsort(tower_order(G, G, 2, 4)[0])[TARGET_PATCHES]
    for image in range(6):
        w0, w1 = full["vision.2"][image], full1["vision.2"][image]
        if image % 3 == 0:  # the global view of each sample
            assert (_mass(w1, where) > _mass(w0, where)).all()
            assert not torch.equal(full["vision.4"][image], full1["vision.4"][image])
        else:
            assert torch.equal(w0, w1) and torch.equal(
                full["vision.4"][image], full1["vision.4"][image]
            )
    ref = run(pol, batch)  # the inference path biases the tower the same way
    with inj, inj.step({"global": patches_prior()}):
        assert not torch.equal(run(pol, batch), ref)
        assert inj.applied == {"wall_x.vision.2": 1}
    v1_0 = [w for m, w in base if m == "vision.1"]
    v1_1 = [w for m, w in biased if m == "vision.1"]
    assert all(torch.equal(a, b) for a, b in zip(v1_0, v1_1, strict=True))  # before block 2


def test_sdpa_vision_is_biased_like_eager(pol):
    visual = pol.model.visual
    batch = wall_x_batch(pol)
    inj = WallXInjector(pol, vision_layers=[1, 2], decoder_layers=())
    ref = run(pol, batch, train=True)
    outs = {}
    try:
        for impl in ("eager", "sdpa"):
            visual.config._attn_implementation = impl
            with inj, inj.step({"global": patches_prior(value=3.0)}):
                outs[impl] = run(pol, batch, train=True)
                assert inj.applied == {"wall_x.vision.1": 1, "wall_x.vision.2": 1}
    finally:
        visual.config._attn_implementation = "eager"
    assert torch.allclose(outs["eager"], outs["sdpa"], atol=2e-3)
    assert not torch.equal(outs["eager"], ref)


def test_varlen_blocks_take_the_sdpa_path_only_while_biased(pol):
    attn = pol.model.visual.blocks[0].attn
    assert hasattr(attn, "_resolve_backend")  # LeRobot's WallXVisionAttention
    inj = WallXInjector(pol, vision_layers=[1], decoder_layers=())
    hidden = torch.zeros(4, 32, dtype=torch.bfloat16)
    original = attn._resolve_backend
    with inj:
        with inj.step({"global": patches_prior()}):
            assert attn._resolve_backend(hidden, None) == "sdpa"
        with inj.step({"global": np.zeros(N, np.float32)}):  # zero: LeRobot decides
            assert attn._resolve_backend(hidden, None) == original(hidden, None)
    assert "_resolve_backend" not in vars(attn)


# ------------------------------------------------------------------ (d), errors


def test_d_policy_exactly_as_before_after_exit(pol):
    from transformers.models.qwen2_5_vl import modeling_qwen2_5_vl

    registry = modeling_qwen2_5_vl.ALL_ATTENTION_FUNCTIONS
    batch = wall_x_batch(pol)
    snap, ref, ref_loss = snapshot(pol), run(pol, batch), run(pol, batch, train=True)
    inj = WallXInjector(pol, vision_layers=[1, 2], decoder_layers=[3, 4])
    with inj, inj.step({"global": patches_prior(), "right_wrist": cells_prior()}):
        assert not torch.equal(run(pol, batch), ref)
        assert modeling_qwen2_5_vl.ALL_ATTENTION_FUNCTIONS is not registry
        assert "forward" in vars(pol.model.visual.blocks[0].attn)
    assert modeling_qwen2_5_vl.ALL_ATTENTION_FUNCTIONS is registry
    assert "preprocess_inputs" not in vars(pol)
    for block in pol.model.visual.blocks:
        assert "forward" not in vars(block.attn) and "_resolve_backend" not in vars(block.attn)
    assert no_hooks(pol) and same_state(pol, snap)
    assert torch.equal(run(pol, batch), ref) and torch.equal(run(pol, batch, train=True), ref_loss)


def test_clear_errors(pol):
    inj = WallXInjector(pol, vision_layers=[1], decoder_layers=[1])
    with inj:
        with (
            pytest.raises(ValueError, match=r"\(324,\).*18x18"),
            inj.step({"global": np.ones(256)}),
        ):
            pass
        with pytest.raises(KeyError, match="cameras"), inj.step({"front": patches_prior()}):
            pass
    wrong = wall_x_batch(pol)
    wrong["observation.images.global"] = torch.rand(2, 3, 96, 160)  # not the config's size
    with inj:
        run(pol, wrong, train=True)  # unbiased: the policy runs as usual
        with (
            inj.step({"global": patches_prior()}),
            pytest.raises(InjectionLayoutError, match="grids"),
        ):
            run(pol, wrong, train=True)
    with pytest.raises(ValueError, match=r"outside 1\.\.4"):
        WallXInjector(pol, vision_layers=[5])
    visual = pol.model.visual
    batch = wall_x_batch(pol)
    try:
        for impl in ("flash_attention_2", "flex_attention"):
            visual.config._attn_implementation = impl
            with (
                inj,
                inj.step({"global": patches_prior()}),
                pytest.raises(UnsupportedAttentionError, match=impl),
            ):
                run(pol, batch, train=True)
    finally:
        visual.config._attn_implementation = "eager"
    assert no_hooks(pol)
