"""Highlight-only injection for any LeRobot policy, as a step of its real preprocessor."""

import numpy as np
import pytest
import torch
from tiny_policies import act_batch

from hint.injection.highlight import HighlightStyle
from hint.injection.processor import HighlightStep


def _disk(h, w, cy, cx, r):
    yy, xx = np.mgrid[:h, :w]
    return (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r


def test_step_in_acts_real_preprocessor(act_policy):
    from lerobot.policies.act.processor_act import make_act_pre_post_processors

    pre, _ = make_act_pre_post_processors(act_policy.config, dataset_stats=None)
    step = HighlightStep()
    pre.steps.insert(0, step)
    batch = act_batch(act_policy, batch_size=1)
    obs = {k: v for k, v in batch.items() if k.startswith("observation.")}
    obs = {k: (torch.round(v * 255) / 255 if "images" in k else v) for k, v in obs.items()}
    mask = _disk(96, 128, 40, 60, 15)
    step.set_masks({"left_wrist": mask, "global": None})
    out = pre(dict(obs))
    key = "observation.images.left_wrist"
    u8 = np.rint(obs[key][0].permute(1, 2, 0).numpy() * 255).astype(np.uint8)
    got = np.rint(out[key][0].permute(1, 2, 0).numpy() * 255).astype(np.uint8)
    # the pixels `hint data render` writes (at 96 px: the paper's contour scaled to 1 px)
    assert np.array_equal(got, HighlightStyle().apply(u8, mask))
    assert torch.equal(out["observation.images.global"], obs["observation.images.global"])
    assert torch.isfinite(act_policy.select_action(out)).all()
    step.clear()
    assert torch.equal(pre(dict(obs))[key], obs[key])


def test_step_config_and_errors():
    step = HighlightStep(alpha=0.5)
    assert step.get_config()["alpha"] == 0.5
    step.set_masks({"global": np.ones((4, 4), bool)})
    with pytest.raises(ValueError, match="mask for"):
        step.observation({"observation.images.global": torch.zeros(3, 5, 5)})
    with pytest.raises(KeyError, match="no such image"):
        step.observation({})
    with pytest.raises(TypeError, match="bool"):
        step.set_masks({"global": np.ones((4, 4))})
    out = step.observation({"observation.images.global": torch.zeros(3, 4, 4)})
    assert out["observation.images.global"].shape == (3, 4, 4)
