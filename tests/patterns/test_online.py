import numpy as np
import pytest
import torch

from hint.data.synthetic import SynthConfig, proprio_and_effort, render_frame, simulate_episode
from hint.patterns.dataset import RouterSamples
from hint.patterns.online import OnlinePatternRouter
from hint.patterns.router import PatternRouter, RouterConfig, to_unit_range
from hint.types import Observation, View


def _episode():
    cfg = SynthConfig(image_size=(48, 64))
    rng = np.random.default_rng(2)
    ep = simulate_episode(rng, cfg)
    state, effort = proprio_and_effort(ep, rng, cfg.noise, cfg.fps)
    return ep, state, effort, cfg


def test_online_steps_match_the_training_windows(synth_dataset, synth_frames):
    """Online history padding and preprocessing (from native-size camera frames)
    reproduce the offline training samples exactly."""
    torch.manual_seed(0)
    router = PatternRouter(RouterConfig(image_size=(48, 64))).eval()
    online = OnlinePatternRouter(router)
    online.reset()
    rows = synth_frames.episode_rows(synth_frames.episodes[0])[:15]
    samples = RouterSamples(synth_frames, rows, router.config.history)
    for i, r in enumerate(rows):
        item = synth_dataset[int(r)]  # decoded 60x80 frames, float in [0, 1]
        images = {
            v: (item[f"observation.images.{v}"] * 255).round().byte().permute(1, 2, 0).numpy()
            for v in router.config.views
        }
        assert images[View.GLOBAL].shape == (60, 80, 3)
        step = online.step(Observation(images, synth_frames.state[r], synth_frames.effort[r]))
        s = samples[i]
        with torch.no_grad():
            logits, prog = router(
                to_unit_range(s["images"][None]), s["state"][None], s["effort"][None]
            )
        assert step.raw_label == int(logits.argmax()) + 1
        np.testing.assert_allclose(step.progress, prog[0].numpy(), atol=1e-6)
        assert step.routed_views == router.config.vocab.routed_views(step.label)
        assert step.latency_ms > 0


def test_online_rejects_incomplete_observations():
    ep, state, effort, cfg = _episode()
    online = OnlinePatternRouter(PatternRouter(RouterConfig(image_size=(48, 64))))
    images = render_frame(ep, 0, cfg.image_size)
    with pytest.raises(ValueError, match="lacks camera views"):
        online.step(Observation({View.GLOBAL: images[View.GLOBAL]}, state[0], effort[0]))
    with pytest.raises(ValueError, match="needs joint effort"):
        online.step(Observation(images, state[0], None))
    bad = state[0].copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="state contains NaN"):
        online.step(Observation(images, bad, effort[0]))
    with pytest.raises(ValueError, match=r"state must have shape \(14,\)"):
        online.step(Observation(images, state[0][:7], effort[0]))
    online.step(Observation(images, state[0], effort[0]))  # the bad step left no trace
    assert online.step(Observation(images, state[1], effort[1])).latency_ms > 0


def test_a_restricted_router_never_routes_outside_the_plans_families():
    """restrict(): the argmax runs over the allowed families' labels only, whatever the
    logits say (a router that always says dexterous contact says transport instead)."""
    from hint.types import Family

    ep, state, effort, cfg = _episode()
    torch.manual_seed(0)
    router = PatternRouter(RouterConfig(image_size=(48, 64))).eval()
    with torch.no_grad():  # label 4 (dexterous, left) always wins, then 6 (transport)
        router.pattern_head.weight.zero_()
        router.pattern_head.bias.copy_(torch.tensor([0.0, 1.0, 1.0, 9.0, 8.0, 5.0]))
    online = OnlinePatternRouter(router)
    images = render_frame(ep, 0, cfg.image_size)
    assert online.step(Observation(images, state[0], effort[0])).raw_label == 4
    no_insertion = (Family.FREE_MOVE, Family.PRE_CONTACT, Family.TRANSPORT_CONTACT)
    online.restrict(no_insertion)
    assert online.allowed == {1, 2, 3, 6}
    steps = [online.step(Observation(images, state[t], effort[t])) for t in range(1, 6)]
    assert [s.raw_label for s in steps] == [6] * 5
    assert steps[-1].label == 6  # the gate, fed 6 for its persistence, switched to it
    online.restrict(None)  # every label again
    assert online.step(Observation(images, state[6], effort[6])).raw_label == 4
    with pytest.raises(ValueError, match="must keep free_move"):
        online.restrict((Family.TRANSPORT_CONTACT,))
