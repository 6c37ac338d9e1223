"""hint.eval.reach: how near each plan item's arm came, from a real closed-loop episode."""

import numpy as np
import pytest

from hint.eval.reach import ReachTracker, reach_funnel
from hint.eval.records import TrialRecord


def test_tracker_keeps_the_closest_approach_and_the_lowest_height_near_the_item():
    t = ReachTracker([("apple", "left"), ("pear", "right")], ["left", "right"], ee_dim=5)
    items = {"apple": np.array([0.10, 0.40, 0.0]), "pear": np.array([-0.2, 0.5, 0.0])}
    # left gripper: far (no height kept), then 10 mm off at 80 mm, then 15 mm off at 31 mm
    for left in ([0.2, 0.4, 0.05], [0.11, 0.40, 0.08], [0.10, 0.415, 0.031]):
        t.update(np.array([*left, 0, 1, 0.9, 0.9, 0.2, 0, 1]), items)
    apple, pear = t.summary()
    assert apple == {"object": "apple", "arm": "left", "min_xy_mm": 10.0, "min_z_mm": 31.0}
    # the right gripper stayed over a metre away: never near, no height
    assert pear["min_z_mm"] is None and pear["min_xy_mm"] == pytest.approx(1170.5, abs=0.1)


def test_the_expert_reaches_descends_to_grasp_height_and_grasps(tmp_path):
    from hint.eval.runner import EvalConfig, run_trial

    cfg = EvalConfig(task="sorting", planner="oracle", image_size=32, video=False, max_steps=90)
    rec = run_trial(cfg, seed=0)
    first = rec.reach[0]
    assert first["object"] == rec.plan[0]["object"] and len(rec.reach) == len(rec.plan)
    assert first["min_xy_mm"] < 5  # the expert centres over the item ...
    assert 20 < first["min_z_mm"] < 35  # ... and closes at its 29 mm grasp height
    funnel = reach_funnel([rec, TrialRecord.from_dict(rec.as_dict())])
    assert funnel["trials"] == 2 and funnel["above"] == funnel["descended"] == 2
    assert funnel["grasped"] == 2
    # records from before the field are not counted (None when none has it)
    old = TrialRecord.from_dict({**rec.as_dict(), "reach": []})
    assert reach_funnel([old]) is None
