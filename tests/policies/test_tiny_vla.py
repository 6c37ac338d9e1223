"""tiny_vla: a real LeRobot plugin policy, and the issue-5 injection proofs on it."""

import numpy as np
import pytest
import torch
from tiny_vla_helpers import CAMERAS, random_batch, small_config

from hint.injection.adapters.tiny_vla import TinyVLAInjector
from hint.injection.bias import InjectionLayoutError
from hint.injection.train import InjectionOptions, attach
from hint.policies.tiny_vla import TinyVLAPolicy, capture_attention
from hint.policies.tiny_vla.modeling_tiny_vla import (
    KEYPOINT_BIAS_GAIN,
    keypoint_grid,
    spatial_softmax,
)

N = 64  # 96 px / 12 px patches = 8x8


def no_hooks(module) -> bool:
    return all(not m._forward_pre_hooks and not m._forward_hooks for m in module.modules())


def test_forward_backward_and_shapes(tiny_policy):
    cfg = tiny_policy.config
    batch = random_batch(cfg, b=2)
    tiny_policy.train()
    loss, info = tiny_policy.forward(batch)
    assert loss.ndim == 0 and torch.isfinite(loss) and info["l1_loss"] == pytest.approx(loss.item())
    loss.backward()
    grads = [p.grad for p in tiny_policy.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert tiny_policy.predict_action_chunk(batch).shape == (2, cfg.chunk_size, 14)
    # padded chunk steps do not count
    pad = dict(batch, action_is_pad=torch.ones(2, cfg.chunk_size, dtype=torch.bool))
    pad["action_is_pad"][:, 0] = False
    pad["action"] = batch["action"].clone()
    pad["action"][:, 1:] += 100.0
    tiny_policy.eval()
    first = tiny_policy.predict_action_chunk(batch)[:, :1]
    with torch.no_grad():
        padded_loss = tiny_policy.forward(pad)[0].item()
    assert padded_loss == pytest.approx(
        float((first - batch["action"][:, :1]).abs().mean()), rel=1e-5
    )


def test_select_action_queues_the_chunk(tiny_policy):
    batch = random_batch(tiny_policy.config, b=2)
    chunk = tiny_policy.predict_action_chunk(batch)
    tiny_policy.reset()
    a0 = tiny_policy.select_action(batch)
    a1 = tiny_policy.select_action(random_batch(tiny_policy.config, b=2, seed=5))  # from the queue
    assert torch.equal(a0, chunk[:, 0]) and torch.equal(a1, chunk[:, 1])
    a2 = tiny_policy.select_action(batch)  # queue of n_action_steps=2 empty: re-plan
    assert torch.equal(a2, chunk[:, 0])


def test_other_image_sizes_are_resized_and_views_are_in_config_order(tiny_policy):
    batch = random_batch(tiny_policy.config, b=2, size=120)
    assert tiny_policy.predict_action_chunk(batch).shape == (2, 4, 14)
    swapped = dict(batch)
    k0, k1 = list(tiny_policy.config.image_features)[:2]
    swapped[k0], swapped[k1] = batch[k1], batch[k0]
    assert not torch.equal(
        tiny_policy.predict_action_chunk(batch), tiny_policy.predict_action_chunk(swapped)
    )


def test_lerobot_resolves_the_plugin_by_its_own_factory():
    from lerobot.policies.factory import (
        get_policy_class,
        make_policy_config,
        make_pre_post_processors,
    )

    assert get_policy_class("tiny_vla") is TinyVLAPolicy
    cfg = make_policy_config("tiny_vla", **{"device": "cpu"})
    assert cfg.type == "tiny_vla" and cfg.grid == 8
    pre, post = make_pre_post_processors(small_config())
    names = [type(s).__name__ for s in pre.steps]
    assert "NormalizerProcessorStep" in names and "DeviceProcessorStep" in names
    assert type(post.steps[0]).__name__ == "UnnormalizerProcessorStep"


def test_without_state_the_actions_do_not_depend_on_proprio():
    torch.manual_seed(0)
    batch = random_batch(small_config(), b=2)
    moved = dict(batch, **{"observation.state": batch["observation.state"] + 3.0})
    blind = TinyVLAPolicy(small_config(use_state=False)).eval()
    assert torch.equal(blind.predict_action_chunk(batch), blind.predict_action_chunk(moved))
    torch.manual_seed(0)
    sighted = TinyVLAPolicy(small_config()).eval()  # the default reads the state
    assert not torch.allclose(
        sighted.predict_action_chunk(batch), sighted.predict_action_chunk(moved)
    )


def test_spatial_softmax_gives_each_maps_peak_in_image_coordinates():
    maps = torch.full((1, 3, 5, 7), -50.0)
    maps[0, 0, 0, 6] = maps[0, 1, 4, 0] = maps[0, 2, 2, 3] = 50.0
    xy = spatial_softmax(maps)
    assert torch.allclose(xy[0], torch.tensor([[1.0, -1.0], [-1.0, 1.0], [0.0, 0.0]]), atol=1e-5)


def test_keypoints_feed_the_proprio_token_and_train():
    cfg = small_config(keypoints=4)
    policy = TinyVLAPolicy(cfg).train()
    batch = random_batch(cfg, b=2)
    loss, _ = policy.forward(batch)
    loss.backward()
    kp = policy.model.keypoint_proj
    assert kp.in_features == 2 * 4 * len(CAMERAS) and kp.weight.grad.abs().sum() > 0
    # off by default: no extra parameters, the same state-dict keys as before keypoints
    plain = TinyVLAPolicy(small_config())
    assert not any("keypoint" in k for k in plain.state_dict())
    with pytest.raises(ValueError, match="keypoints must be >= 0"):
        small_config(keypoints=-1)


def keypoints_of(model, images) -> torch.Tensor:
    """(B, V, K, 2) keypoints, as they enter keypoint_proj."""
    seen = {}
    hook = model.keypoint_proj.register_forward_hook(lambda m, i, o: seen.update(kp=i[0]))
    try:
        with torch.no_grad():
            model.encode_views(images)
    finally:
        hook.remove()
    b, v = images.shape[:2]
    return seen["kp"].reshape(b, v, -1, 2)


def test_keypoint_position_bias_starts_neutral_and_moves_a_keypoint():
    torch.manual_seed(0)
    plain = TinyVLAPolicy(small_config(keypoints=3)).eval()
    biased = TinyVLAPolicy(small_config(keypoints=3, keypoint_position_bias=True)).eval()
    side = keypoint_grid(96)
    assert side == 24 and biased.model.keypoint_bias.shape == (len(CAMERAS), 3, side, side)
    missing = biased.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert missing == ["model.keypoint_bias"]
    batch = random_batch(biased.config, b=2)
    images, _, _ = biased._inputs(batch)
    # zero at the start: exactly the unbiased policy
    assert torch.equal(plain.predict_action_chunk(batch), biased.predict_action_chunk(batch))
    # a strong peak at the bottom-left cell of view 1, keypoint 2, pulls that keypoint (only)
    # there in every sample: the bias is laid out camera-minor, as the views are encoded
    before = keypoints_of(biased.model, images)
    with torch.no_grad():
        biased.model.keypoint_bias[1, 2, -1, 0] = 100.0 / KEYPOINT_BIAS_GAIN
    after = keypoints_of(biased.model, images)
    assert torch.allclose(after[:, 1, 2], torch.tensor([-1.0, 1.0]).expand(2, 2), atol=1e-4)
    others = torch.ones(len(CAMERAS), 3, dtype=torch.bool)
    others[1, 2] = False
    assert torch.equal(after[:, others], before[:, others])
    # trained like any weight
    biased.train()
    biased.forward(batch)[0].backward()
    assert biased.model.keypoint_bias.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="needs keypoints > 0"):
        small_config(keypoint_position_bias=True)


def test_target_conditioning_starts_as_the_plain_readout_and_acts_on_the_target_estimate():
    torch.manual_seed(0)
    plain = TinyVLAPolicy(small_config(target_loss_weight=1.0)).eval()
    cond = TinyVLAPolicy(small_config(target_loss_weight=1.0, target_conditioning=True)).eval()
    missing = cond.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert sorted(missing) == [
        "model.target_centre_mean",
        "model.target_centre_std",
        "model.target_gain.bias",
        "model.target_gain.weight",
        "model.target_to_action.weight",
    ]
    batch = random_batch(cond.config, b=2)
    # the gain is zero at the start: exactly the plain policy
    assert torch.equal(plain.predict_action_chunk(batch), cond.predict_action_chunk(batch))
    with torch.no_grad():
        cond.model.target_gain.bias.fill_(1.0)
        a = cond.predict_action_chunk(batch)
        cond.model.target_head.bias.add_(0.5)  # another target estimate moves the actions
        b = cond.predict_action_chunk(batch)
        expect = cond.model.target_to_action.weight.sum(1) * 0.5  # every chunk step alike
    assert torch.allclose(b - a, expect.expand_as(a), atol=1e-5)
    # trained through the action loss; the estimate itself only through the target loss
    cond.train().zero_grad()
    loss, info = cond.forward(batch)  # no target columns: the action loss alone
    loss.backward()
    assert "target_l1" not in info
    assert cond.model.target_gain.weight.grad.abs().sum() > 0
    assert cond.model.target_to_action.weight.grad.abs().sum() > 0
    assert (
        cond.model.target_head.weight.grad is None or not cond.model.target_head.weight.grad.any()
    )
    with pytest.raises(ValueError, match="target_conditioning needs target_loss_weight"):
        small_config(target_conditioning=True)


def test_target_conditioning_standardises_the_centres():
    torch.manual_seed(0)
    cfg = small_config(target_loss_weight=1.0, target_conditioning=True)
    policy = TinyVLAPolicy(cfg).eval()
    m = policy.model
    batch = random_batch(cfg, b=2)
    with torch.no_grad():
        m.target_gain.bias.fill_(1.0)
        m.target_centre_std.fill_(0.5)
        a = policy.predict_action_chunk(batch)
        m.target_centre_mean.fill_(0.25)  # a shifted mean moves every centre by -0.5 std
        b = policy.predict_action_chunk(batch)
        expect = m.target_to_action.weight.sum(1) * -0.5
    assert torch.allclose(b - a, expect.expand_as(a), atol=1e-5)


def _square_scenes(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(n, V, 3, 96, 96) dark views with one bright 12 px square in view 0, and its centre
    per view (n, V, 2) in [-1, 1], NaN in the views without it."""
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(n, len(CAMERAS), 3, 96, 96, generator=g) * 0.1
    xy = torch.full((n, len(CAMERAS), 2), float("nan"))
    for i, (u, v) in enumerate(torch.randint(0, 84, (n, 2), generator=g).tolist()):
        images[i, 0, :, v : v + 12, u : u + 12] = 1.0
        xy[i, 0] = torch.tensor([(2 * u + 12) / 96 - 1, (2 * v + 12) / 96 - 1])
    return images, xy


def test_keypoint_target_loss_makes_keypoint_0_find_the_target():
    torch.manual_seed(0)
    cfg = small_config(keypoints=3, keypoint_target_weight=1.0)
    policy = TinyVLAPolicy(cfg).train()
    m = policy.model
    images, xy = _square_scenes(16, seed=1)
    batch = random_batch(cfg, b=16) | {"hint.target_xy": xy}
    for v, cam in enumerate(m.cameras):
        batch[cam] = images[:, v]
    inputs = policy._inputs(batch)

    def error() -> float:
        with torch.no_grad():
            return float((m.prefix(*inputs)[4][:, 0] - xy[:, 0]).abs().mean())

    before = error()
    # the loss forward computes (the action L1 plus keypoint 0's L1 where a view has a
    # target, the NaN views masked), stepping only the keypoint CNN
    opt = torch.optim.Adam(m.keypoint_maps.parameters(), lr=3e-3)
    for _ in range(150):
        opt.zero_grad()
        loss, info = policy.forward(batch)
        loss.backward()
        opt.step()
    assert error() < 0.4 * before
    assert set(info) == {"l1_loss", "keypoint_target_l1"}
    with pytest.raises(ValueError, match="give keypoints > 0"):
        small_config(keypoint_target_weight=1.0)


def test_target_source_keypoint_hands_the_actions_keypoint_0():
    torch.manual_seed(0)
    cfg = small_config(
        keypoints=3,
        keypoint_target_weight=1.0,
        target_loss_weight=1.0,
        target_conditioning=True,
        target_source="keypoint",
    )
    policy = TinyVLAPolicy(cfg).eval()
    m = policy.model
    batch = random_batch(cfg, b=2)
    seen = {}
    hook = m.target_to_action.register_forward_hook(lambda mod, i, o: seen.update(c=i[0]))
    try:
        policy.predict_action_chunk(batch)
    finally:
        hook.remove()
    with torch.no_grad():
        kp0 = m.prefix(*policy._inputs(batch))[4]
    assert torch.allclose(seen["c"], kp0.flatten(1), atol=1e-6)  # mean 0, std 1 at the start
    with pytest.raises(ValueError, match="target_source must be"):
        small_config(target_source="box")
    with pytest.raises(ValueError, match="needs target_conditioning and keypoint_target_weight"):
        small_config(keypoints=3, target_source="keypoint")


def test_config_rejects_bad_geometry():
    with pytest.raises(ValueError, match="multiple of patch_size"):
        small_config(image_size=100)
    with pytest.raises(ValueError, match="n_action_steps"):
        small_config(n_action_steps=9)
    with pytest.raises(ValueError, match="action_space"):
        small_config(action_space="torque")


# ------------------------------------------------------------------ injection


def test_attach_gives_the_tiny_vla_injector_with_the_prior_grid(tiny_policy):
    inj = attach(tiny_policy)
    assert isinstance(inj, TinyVLAInjector)
    assert inj.grid == (8, 8) and inj.tokens_per_view == N
    assert inj.vision_layers == (2,) and inj.policy_layers == (2, 3)  # config defaults
    inj = attach(tiny_policy, InjectionOptions(vision_layers=(1,), decoder_layers=(3,)))
    assert [s.name for s in inj.engine.sites] == ["tiny_vla.vision.1", "tiny_vla.policy.3"]
    with pytest.raises(ValueError, match=r"outside 1\.\.3"):
        TinyVLAInjector(tiny_policy, policy_layers=(4,))


def test_priors_from_masks_gives_the_patch_grid(tiny_policy):
    inj = attach(tiny_policy)
    mask = np.zeros((240, 240), bool)
    mask[:120, :60] = True  # top half, left quarter of a 240 px camera
    pri = inj.priors_from_masks({"global": mask, "left_wrist": mask}, routed=["global"])
    grid = pri["global"].reshape(8, 8)
    assert pri["global"].shape == (N,)
    np.testing.assert_allclose(grid[:4, :2], 1.0)
    assert grid[4:].sum() == 0 and grid[:, 2:].sum() == 0
    assert not pri["left_wrist"].any()  # not routed
    with pytest.raises(ValueError, match="8x8 patch grid"):
        inj.make_step({"global": np.ones(16, np.float32)})  # a 4x4 prior: grid mismatch


def test_parameters_unchanged_and_zero_prior_bit_identical(tiny_policy):
    batch = random_batch(tiny_policy.config)
    ref = tiny_policy.predict_action_chunk(batch)
    params = {k: v.clone() for k, v in tiny_policy.state_dict().items()}
    inj = TinyVLAInjector(tiny_policy, vision_layers=(1, 2), policy_layers=(1, 2, 3))
    with inj:
        assert sum(p.numel() for p in tiny_policy.parameters()) == sum(
            v.numel() for v in params.values()
        )
        with inj.step({c: np.zeros(N, np.float32) for c in CAMERAS}):
            assert torch.equal(tiny_policy.predict_action_chunk(batch), ref)
        assert inj.applied == {}
        with inj.step({"global": np.ones(N, np.float32)}):
            assert not torch.equal(tiny_policy.predict_action_chunk(batch), ref)
    assert no_hooks(tiny_policy)  # exact restore after exit
    assert torch.equal(tiny_policy.predict_action_chunk(batch), ref)
    assert all(torch.equal(v, params[k]) for k, v in tiny_policy.state_dict().items())


def _prior(seed=0):
    w = np.zeros(N, np.float32)
    w[np.random.default_rng(seed).choice(N, 10, replace=False)] = 1.0
    return w


def _reweighted(w_old, bias):
    """softmax(z + b) from softmax(z): w * e^b, renormalised."""
    out = w_old * torch.exp(bias)
    return out / out.sum(-1, keepdim=True)


@pytest.mark.parametrize("language_tokens", [0, 12])
def test_policy_level_biases_only_action_query_rows_at_injected_layers(language_tokens):
    torch.manual_seed(0)
    tiny_policy = TinyVLAPolicy(small_config(language_tokens=language_tokens)).eval()
    cfg = tiny_policy.config
    batch = random_batch(cfg)
    w = _prior()
    with capture_attention(tiny_policy) as blocks:
        tiny_policy.predict_action_chunk(batch)
        before = {k: b.weights.clone() for k, b in blocks.items()}
        inj = TinyVLAInjector(tiny_policy, vision_layers=(), policy_layers=(2,))
        with inj, inj.step({"left_wrist": w}):
            tiny_policy.predict_action_chunk(batch)
            after = {k: b.weights.clone() for k, b in blocks.items()}
            assert inj.applied == {"tiny_vla.policy.2": 1}
    prefix = max(language_tokens, 1) + 1  # language, proprio
    assert cfg.prefix_tokens == prefix
    q, start = cfg.chunk_size, prefix + N  # left_wrist is the second view
    target = torch.zeros(prefix + 3 * N + q, dtype=torch.bool)
    target[start : start + N] = torch.from_numpy(w > 0)
    for k in ("vision.1", "vision.2", "policy.1"):  # upstream of / not injected
        assert torch.equal(after[k], before[k]), k
    b2, a2 = before["policy.2"], after["policy.2"]
    assert torch.equal(a2[..., :-q, :], b2[..., :-q, :])  # lang, proprio, visual rows
    assert (a2[..., -q:, :][..., target].sum(-1) > b2[..., -q:, :][..., target].sum(-1)).all()
    bias = target.float()  # alpha = 1, w in {0, 1}
    torch.testing.assert_close(a2[..., -q:, :], _reweighted(b2[..., -q:, :], bias))


def test_vision_level_biases_the_routed_view_only(tiny_policy):
    batch = random_batch(tiny_policy.config)
    w = _prior(1)
    with capture_attention(tiny_policy) as blocks:
        tiny_policy.predict_action_chunk(batch)
        before = {k: b.weights.clone() for k, b in blocks.items()}
        inj = TinyVLAInjector(tiny_policy, vision_layers=(1,), policy_layers=())
        with inj, inj.step({"global": w}):
            tiny_policy.predict_action_chunk(batch)
            after = {k: b.weights.clone() for k, b in blocks.items()}
            assert inj.applied == {"tiny_vla.vision.1": 1}
    b1 = before["vision.1"].view(2, 3, *before["vision.1"].shape[1:])  # (B, V, H, N, N)
    a1 = after["vision.1"].view_as(b1)
    assert torch.equal(a1[:, 1:], b1[:, 1:])  # the wrist views: no prior
    target = torch.from_numpy(w > 0)
    assert (a1[:, 0][..., target].sum(-1) > b1[:, 0][..., target].sum(-1)).all()
    torch.testing.assert_close(a1[:, 0], _reweighted(b1[:, 0], target.float()))


def test_batched_priors_and_layout_errors(tiny_policy):
    batch = random_batch(tiny_policy.config)
    inj = TinyVLAInjector(tiny_policy)
    w = np.stack([_prior(0), np.zeros(N, np.float32)])  # per sample: second sample unbiased
    ref = tiny_policy.predict_action_chunk(batch)
    with inj, inj.step({"global": w}):
        out = tiny_policy.predict_action_chunk(batch)
    assert not torch.allclose(out[0], ref[0], atol=1e-4)
    # the unbiased sample runs through the masked kernel: equal up to rounding only
    torch.testing.assert_close(out[1], ref[1], rtol=1e-5, atol=1e-5)
    bad = TinyVLAInjector(tiny_policy)
    bad.tokens_per_view = 16  # as if the policy expected a 4x4 grid
    with bad, bad.step({}), pytest.raises(InjectionLayoutError, match="patches"):
        tiny_policy.predict_action_chunk(batch)


# ------------------------------------------------------------------ checkpoint round trip


def test_save_pretrained_then_hint_loads_it_and_acts(tiny_policy, tmp_path):
    from lerobot.policies.factory import make_pre_post_processors

    from hint.runtime.policy import LeRobotPolicy, PolicyInput

    cfg = tiny_policy.config
    stats = {
        k: {"mean": torch.full((3, 1, 1), 0.4), "std": torch.full((3, 1, 1), 0.2)}
        for k in cfg.image_features
    }
    stats["observation.state"] = {"mean": torch.zeros(14), "std": torch.ones(14)}
    stats["action"] = {"mean": torch.full((14,), 0.5), "std": torch.full((14,), 2.0)}
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    folder = tmp_path / "pretrained_model"
    tiny_policy.save_pretrained(folder)
    pre.save_pretrained(folder)
    post.save_pretrained(folder)

    loaded = LeRobotPolicy.from_pretrained(str(folder))
    assert isinstance(loaded.policy, TinyVLAPolicy) and isinstance(loaded.injector, TinyVLAInjector)
    assert loaded.action_space == "joint"  # from the saved config, for `hint eval`
    sd = tiny_policy.state_dict()
    assert all(torch.equal(v, sd[k]) for k, v in loaded.policy.state_dict().items())
    rng = np.random.default_rng(0)
    imgs = {c: rng.integers(0, 256, (96, 96, 3), dtype=np.uint8) for c in CAMERAS}
    inp = PolicyInput(
        images=imgs, state=rng.standard_normal(14).astype(np.float32), task="spell CAT"
    )
    loaded.reset()
    action = loaded.act(inp)
    assert action.shape == (14,) and action.dtype == np.float32 and np.isfinite(action).all()
    # the same numbers by hand: normalise, predict, unnormalise
    x = {
        f"observation.images.{c}": torch.from_numpy(imgs[c]).permute(2, 0, 1)[None] / 255.0
        for c in CAMERAS
    }
    x = {k: (v - 0.4) / 0.2 for k, v in x.items()}
    x["observation.state"] = torch.from_numpy(inp.state)[None]
    x["task"] = ["spell CAT"]
    want = tiny_policy.predict_action_chunk(x)[0, 0] * 2.0 + 0.5
    np.testing.assert_allclose(action, want.numpy(), rtol=1e-5, atol=1e-5)
    # with priors through the injector the policy loaded for `hint eval`
    loaded.reset()
    biased = loaded.act(PolicyInput(imgs, inp.state, inp.task, priors={"global": _prior()}))
    assert loaded.injector.applied and not np.array_equal(biased, action)
    loaded.close()
    assert no_hooks(loaded.policy)
    # `hint eval` refuses to drive the env in another action space than the policy's
    from hint.eval.runner import EvalConfig, make_policy

    with pytest.raises(ValueError, match="outputs joint actions"):
        make_policy(EvalConfig(task="sorting", policy=str(folder), action_space="ee"), env=None)
    make_policy(EvalConfig(task="sorting", policy=str(folder)), env=None).close()


def test_flow_head_trains_on_the_velocity_and_samples_reproducibly():
    torch.manual_seed(0)
    policy = TinyVLAPolicy(small_config(action_head="flow", flow_steps=4))
    batch = random_batch(policy.config, b=2)
    policy.train()
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and info["flow_loss"] == pytest.approx(loss.item())
    assert "l1_loss" not in info
    loss.backward()
    assert policy.model.noisy_action_proj.weight.grad.abs().sum() > 0
    assert policy.model.time_mlp[0].weight.grad.abs().sum() > 0
    # every episode draws the same noise: the chunk is a function of the observation
    policy.reset()
    a = policy.predict_action_chunk(batch)
    b = policy.predict_action_chunk(batch)  # the next draw
    policy.reset()
    assert torch.equal(policy.predict_action_chunk(batch), a) and not torch.equal(a, b)
    assert a.shape == (2, policy.config.chunk_size, 14)
    # inference is flow_steps Euler steps of the velocity from the noise, one vision pass
    g = torch.Generator().manual_seed(3)
    noise = torch.randn(2, policy.config.chunk_size, 14, generator=torch.Generator().manual_seed(3))
    inputs = policy._inputs(batch)
    with torch.no_grad():
        prefix = policy.model.prefix(*inputs)
        x = noise
        for i in range(4):
            x = x + policy.model.decode(prefix, x, torch.full((2,), i / 4))[0] / 4
    assert torch.allclose(policy.model.sample(*inputs, generator=g), x, atol=1e-6)
    with pytest.raises(ValueError, match="needs the noisy chunk"):
        policy.model.run(*inputs)
    with pytest.raises(ValueError, match="action_head must be 'l1' or 'flow'"):
        small_config(action_head="diffusion")
    with pytest.raises(ValueError, match="use one or the other"):
        small_config(action_head="flow", target_loss_weight=1.0, target_conditioning=True)


def test_flow_head_samples_each_demonstrated_mode_where_l1_averages_them():
    """One observation, two demonstrated chunks (+1 and -1 everywhere): the L1 head learns
    their median (a chunk between the two) and the flow head draws chunks near one or
    the other, each about half the time."""
    torch.manual_seed(0)
    results = {}
    for head in ("l1", "flow"):
        cfg = small_config(action_head=head, flow_steps=8, image_size=24, patch_size=6)
        policy = TinyVLAPolicy(cfg)
        batch = random_batch(cfg, b=2, size=24)
        one = {k: v[:1].expand(16, *v.shape[1:]) for k, v in batch.items() if torch.is_tensor(v)}
        one["task"] = ["sort the items"] * 16
        sign = torch.tensor([1.0, -1.0]).repeat(8)
        one["action"] = sign[:, None, None].expand(16, cfg.chunk_size, 14).clone()
        opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
        policy.train()
        for _ in range(200):
            opt.zero_grad()
            policy.forward(one)[0].backward()
            opt.step()
        policy.eval().reset()
        draws = torch.cat([policy.predict_action_chunk(one) for _ in range(2)])  # 32 chunks
        results[head] = draws.mean(dim=(1, 2))
    assert results["l1"].abs().max() < 0.5  # the median between the two
    flow = results["flow"]
    assert (flow.abs() > 0.6).float().mean() > 0.8  # near one of the two behaviours
    assert 0.2 < (flow > 0).float().mean() < 0.8  # and both of them
