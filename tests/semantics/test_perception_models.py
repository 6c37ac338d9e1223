"""Perception with the model-backed classes (tiny random Grounding DINO + SAM2)."""

import numpy as np
import torch
from tiny_models import tiny_grounding_dino, tiny_sam2

from hint.semantics.grounder import GroundingDinoConfig, GroundingDinoGrounder, ReusingGrounder
from hint.semantics.manager import StaticPlanner
from hint.semantics.perception import Perception
from hint.semantics.plan import pick_place_plan
from hint.semantics.tracker import Sam2Tracker
from hint.types import Box, TargetSource, View

H, W = 72, 96


def test_grounding_dino_and_sam2_through_the_facade(tmp_path):
    torch.manual_seed(0)
    dino = GroundingDinoGrounder(*tiny_grounding_dino(tmp_path), GroundingDinoConfig(0.0, 0.0))
    tracker = Sam2Tracker(*tiny_sam2())
    plan = pick_place_plan(
        "put the apple in the blue basket",
        {"steps": [{"object": "apple", "goal": "blue basket"}]},
    )
    p = Perception(StaticPlanner(plan), ReusingGrounder(dino), tracker)
    rng = np.random.default_rng(0)
    images = {v: rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for v in View}
    p.on_reset(plan.instruction, images)
    assert not p.privileged
    states = p.on_transition(2, images)  # pre_contact -> left wrist, the apple
    (state,) = states.values()
    assert state.view is View.LEFT_WRIST and state.source is TargetSource.GROUNDED
    assert isinstance(state.box, Box) and state.mask.shape == (H, W)
    assert tracker.session(View.LEFT_WRIST) is not None
    seen = []
    for _ in range(6):
        s = p.on_frame(images)[View.LEFT_WRIST]
        seen.append(s.source)
        assert s.mask is None or s.mask.shape == (H, W)
        assert 0.0 <= s.confidence <= 1.0
    assert set(seen) <= {TargetSource.TRACKED, TargetSource.REGROUNDED}
    calls = p.report()["calls"]
    assert calls["tracked"] == 6
    assert calls["grounded"] == 1 + seen.count(TargetSource.REGROUNDED)
    p.on_transition(6, images)  # transport -> global, the goal
    assert p.commitment.target == "blue basket" and set(p.states) == {View.GLOBAL}
    assert tracker.session(View.LEFT_WRIST) is not None  # not routed: memory kept
