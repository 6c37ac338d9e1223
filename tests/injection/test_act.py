"""Proofs (a)-(d) on a tiny real LeRobot ACTPolicy."""

import contextlib

import numpy as np
import pytest
import torch
from tiny_policies import act_batch, build_act, count_params, no_hooks, same_state, snapshot

from hint.injection.adapters.act import ACTInjector, feature_grid
from hint.injection.bias import InjectionLayoutError


@contextlib.contextmanager
def capture_attention(policy):
    """Head-averaged attention weights of every MultiheadAttention call, by module name."""
    seen, handles = {}, []

    def keep(name):
        def hook(_module, _args, out):
            seen[name] = out[1]

        return hook

    for name, m in policy.named_modules():
        if isinstance(m, torch.nn.MultiheadAttention):
            handles.append(m.register_forward_hook(keep(name)))
    try:
        yield seen
    finally:
        for h in handles:
            h.remove()


def _target_prior(inj, seed=0):
    """A random block of target patches per camera, plus the key indices it covers."""
    rng = np.random.default_rng(seed)
    priors, keys = {}, []
    for c, key in enumerate(inj.camera_keys):
        p = np.zeros(inj.tokens_per_view, np.float32)
        idx = rng.choice(inj.tokens_per_view, 3, replace=False)
        p[idx] = 1.0
        priors[key] = p
        keys += list(inj.n_nonvisual + c * inj.tokens_per_view + idx)
    return priors, np.array(keys)


def test_feature_grid_matches_the_backbone(act_policy):
    h, w = next(iter(act_policy.config.image_features.values())).shape[-2:]
    fmap = act_policy.model.backbone(torch.zeros(1, 3, h, w))["feature_map"]
    assert tuple(fmap.shape[-2:]) == feature_grid(h, w) == (3, 4)


def test_a_parameter_count_and_b_zero_prior_is_bit_identical(act_policy):
    batch = act_batch(act_policy)
    n = count_params(act_policy)
    ref = act_policy.predict_action_chunk(batch)
    for skip_zero in (True, False):
        inj = ACTInjector(act_policy, skip_zero=skip_zero)
        zeros = {k: np.zeros(inj.tokens_per_view, np.float32) for k in inj.camera_keys}
        with inj, inj.step(zeros):
            assert count_params(act_policy) == n
            out = act_policy.predict_action_chunk(batch)
            assert inj.applied == (
                {} if skip_zero else {"act.decoder.1.cross_attn": 1, "act.decoder.2.cross_attn": 1}
            )
        assert torch.equal(out, ref)


def test_c_prior_raises_target_mass_only_at_injected_layers(act_policy):
    batch = act_batch(act_policy)
    inj = ACTInjector(act_policy, layers=[2])
    priors, target = _target_prior(inj)
    with capture_attention(act_policy) as base:
        act_policy.predict_action_chunk(batch)
    with inj, inj.step(priors), capture_attention(act_policy) as biased:
        out = act_policy.predict_action_chunk(batch)
    assert inj.applied == {"act.decoder.2.cross_attn": 1}
    assert torch.isfinite(out).all()
    # layers before the injection point see exactly the same attention
    for name in base:
        if not name.startswith("model.decoder.layers.1."):
            assert torch.equal(base[name], biased[name]), name
    w0, w1 = (
        base["model.decoder.layers.1.multihead_attn"],
        biased["model.decoder.layers.1.multihead_attn"],
    )
    m0, m1 = w0[..., target].sum(-1), w1[..., target].sum(-1)  # (B, chunk)
    assert (m1 > m0).all()  # every action query, every sample
    # the other keys lose mass in proportion; nothing leaks to the latent/state tokens
    assert torch.allclose(w1.sum(-1), torch.ones_like(m1))


def test_c_per_sample_priors_and_training_forward():
    policy = build_act()
    policy.train()
    batch = act_batch(policy, batch_size=2)
    inj = ACTInjector(policy)
    p = np.zeros((2, inj.tokens_per_view), np.float32)
    p[1, :4] = 1.0  # only sample 1 has a target
    torch.manual_seed(0)
    ref, _ = policy.forward(batch)
    with inj, inj.step({"global": p}):
        torch.manual_seed(0)
        loss, _ = policy.forward(batch)
        loss.backward()
    assert torch.isfinite(loss) and loss != ref
    grads = [q.grad for q in policy.parameters() if q.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads[:5])


def test_d_policy_is_exactly_as_before_after_exit(act_policy):
    batch = act_batch(act_policy)
    snap = snapshot(act_policy)
    ref = act_policy.predict_action_chunk(batch)
    inj = ACTInjector(act_policy)
    priors, _ = _target_prior(inj)
    with inj, inj.step(priors):
        assert act_policy.predict_action_chunk(batch).ne(ref).any()
    assert no_hooks(act_policy) and same_state(act_policy, snap)
    assert torch.equal(act_policy.predict_action_chunk(batch), ref)
    with inj:  # re-usable: hooks can be installed again
        pass
    assert no_hooks(act_policy)


def test_clear_errors(act_policy):
    inj = ACTInjector(act_policy)
    with pytest.raises(ValueError, match=r"outside 1\.\.2"):
        ACTInjector(act_policy, layers=[3])
    with inj:
        with pytest.raises(KeyError, match="cameras"):
            inj.make_step({"front": np.zeros(12)})
        with pytest.raises(ValueError, match="3x4 patch grid"):
            inj.make_step({"global": np.zeros(16)})
        batch = act_batch(act_policy)
        batch = {k: (v[..., :64, :64] if "images" in k else v) for k, v in batch.items()}
        with inj.step({"global": np.ones(12)}), pytest.raises(InjectionLayoutError, match="keys"):
            act_policy.predict_action_chunk(batch)
    with pytest.raises(RuntimeError, match="enter the engine"), inj.step({}):
        pass


def test_priors_from_masks_on_the_feature_grid(act_policy):
    from hint.injection.prior import patch_prior

    inj = ACTInjector(act_policy)
    mask = np.zeros((96, 128), bool)
    mask[:32, :32] = True  # the top-left feature cell exactly
    out = inj.priors_from_masks({"right_wrist": mask}, routed=["right_wrist"])
    assert np.array_equal(out["right_wrist"], patch_prior(mask, (3, 4)))
    assert out["right_wrist"][0] == 1.0 and out["right_wrist"][1:].sum() == 0
