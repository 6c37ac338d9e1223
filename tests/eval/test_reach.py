"""hint.eval.reach: how near each plan item's arm came, from a real closed-loop episode."""

from types import SimpleNamespace

import numpy as np
import pytest

from hint.eval.reach import ReachTracker, place_funnel, reach_funnel
from hint.eval.records import TrialRecord


def test_tracker_keeps_the_closest_approach_and_the_lowest_height_near_the_item():
    t = ReachTracker([("apple", "left"), ("pear", "right")], ["left", "right"], ee_dim=5)
    items = {"apple": np.array([0.10, 0.40, 0.0]), "pear": np.array([-0.2, 0.5, 0.0])}
    # left gripper: far (no height kept), then 10 mm off at 80 mm, then 15 mm off at 31 mm
    for left in ([0.2, 0.4, 0.05], [0.11, 0.40, 0.08], [0.10, 0.415, 0.031]):
        t.update(np.array([*left, 0, 1, 0.9, 0.9, 0.2, 0, 1]), items)
    apple, pear = t.summary()
    assert apple == {
        "object": "apple",
        "arm": "left",
        "min_xy_mm": 10.0,
        "min_z_mm": 31.0,
        "grasp_mm": 29.0,  # no grasp height given: the expert's default
    }
    # the right gripper stayed over a metre away: never near, no height
    assert pear["min_z_mm"] is None and pear["min_xy_mm"] == pytest.approx(1170.5, abs=0.1)


def test_descent_is_judged_against_each_items_own_grasp_height():
    # a peg block is grasped 40 mm up: a hand 50 mm up over it is at grasp height, the
    # same hand over a sorting item (29 mm) is not; rows written before grasp_mm use 29
    block = ReachTracker([("red_block", "left", "fixture", 0.03, 0.040)], ["left"], 5)
    item = ReachTracker([("apple", "left")], ["left"], 5)
    for t, name in ((block, "red_block"), (item, "apple")):
        t.update(np.array([0.0, 0.5, 0.050, 0, 1]), {name: np.array([0.005, 0.5, 0.0])})
    (b,), (a,) = block.summary(), item.summary()
    assert b["grasp_mm"] == 40.0 and b["min_z_mm"] == a["min_z_mm"] == 50.0

    def rec(row):  # what reach_funnel reads of a trial record
        return SimpleNamespace(reach=[row], cycles=[])

    assert reach_funnel([rec(b)])["descended"] == 1
    assert reach_funnel([rec(a)])["descended"] == 0
    old = {k: v for k, v in b.items() if k != "grasp_mm"}
    assert reach_funnel([rec(old)])["descended"] == 0


def test_tracker_follows_each_item_to_its_goal():
    items = [("apple", "left", "basket", 0.05), ("pear", "right", "hole"), ("fig", "left")]
    t = ReachTracker(items, ["left", "right"], 5)
    basket, hole = np.array([0.3, 0.4, 0.0]), np.array([0.0, 0.5, 0.0])
    # the apple is carried over the basket's footprint (half 50 mm), then dropped 40 mm
    # beyond its edge; the pear (a goal without a footprint: its centre) ends 3, 4 mm off
    for apple in ([0.10, 0.40, 0.0], [0.32, 0.41, 0.1], [0.39, 0.40, 0.0]):
        pos = {"apple": np.array(apple), "pear": np.array([0.003, 0.504, 0]), "basket": basket}
        t.update(np.zeros(10), pos | {"hole": hole, "fig": np.zeros(3)})
    apple, pear, fig = t.summary()
    assert apple["goal"] == "basket" and apple["goal_min_xy_mm"] == 0.0
    assert apple["goal_end_xy_mm"] == pytest.approx(40.0)
    assert pear["goal_min_xy_mm"] == pear["goal_end_xy_mm"] == pytest.approx(5.0)
    assert "goal" not in fig  # no goal given: the reach fields only
    assert t.names() == {"apple", "pear", "fig", "basket", "hole"}


def test_the_expert_reaches_descends_to_grasp_height_and_grasps(tmp_path):
    from hint.eval.runner import EvalConfig, run_trial

    cfg = EvalConfig(task="sorting", planner="oracle", image_size=32, video=False, max_steps=90)
    rec = run_trial(cfg, seed=0)
    first = rec.reach[0]
    assert first["object"] == rec.plan[0]["object"] and len(rec.reach) == len(rec.plan)
    assert first["min_xy_mm"] < 5  # the expert centres over the item ...
    assert 20 < first["min_z_mm"] < 35  # ... and closes at its 29 mm grasp height
    assert first["grasp_mm"] == 29.0
    funnel = reach_funnel([rec, TrialRecord.from_dict(rec.as_dict())])
    assert funnel["trials"] == 2 and funnel["above"] == funnel["descended"] == 2
    assert funnel["grasped"] == 2
    # records from before the field are not counted (None when none has it)
    old = TrialRecord.from_dict({**rec.as_dict(), "reach": []})
    assert reach_funnel([old]) is None
    # ... and the expert carries the item into its basket: it rests near the centre
    assert first["goal"] == rec.plan[0]["goal"]
    assert rec.cycles[0]["place"] == first["goal"]
    assert first["goal_min_xy_mm"] == first["goal_end_xy_mm"] == 0  # inside its footprint
    placed = place_funnel([rec, old])
    assert placed["trials"] == placed["grasped"] == placed["brought"] == placed["placed"] == 1
    assert placed["median_goal_end_xy_mm"] == first["goal_end_xy_mm"]
    assert place_funnel([old]) is None
    # the report's two tables count them (the record without reach data is left out)
    from hint.eval.report import aggregate, outcome_tables_markdown

    md = "\n".join(outcome_tables_markdown(aggregate([rec, old])))
    assert "## Reaching the first item" in md and "## Placing the first item" in md
    rows = [ln for ln in md.split("## Placing the first item")[1].splitlines() if ln[:1] == "|"]
    assert [c.strip() for c in rows[2].split("|")[3:8]] == ["1/1", "1/1", "1/1", "0", "0"]
