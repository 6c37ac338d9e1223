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


def test_online_steps_match_the_training_windows(synth_frames):
    """Online history padding and preprocessing equal the offline samples."""
    torch.manual_seed(0)
    router = PatternRouter(RouterConfig(image_size=(48, 64))).eval()
    online = OnlinePatternRouter(router)
    online.reset()
    rows = synth_frames.episode_rows(synth_frames.episodes[0])[:15]
    samples = RouterSamples(synth_frames, rows, router.config.history)
    for i, r in enumerate(rows):
        # rebuild the observation the dataset frame came from (cached uint8 images)
        images = {
            v: synth_frames.images[r, j].transpose(1, 2, 0)
            for j, v in enumerate(router.config.views)
        }
        step = online.step(Observation(images, synth_frames.state[r], synth_frames.effort[r]))
        s = samples[i]
        with torch.no_grad():
            logits, prog = router(
                to_unit_range(s["images"][None]), s["state"][None], s["effort"][None]
            )
        assert step.raw_label == int(logits.argmax()) + 1
        np.testing.assert_allclose(step.progress, prog[0].numpy(), atol=1e-5)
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
