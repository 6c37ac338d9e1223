import numpy as np
import pytest

from hint.semantics import Perception
from hint.semantics.grounder import OracleGrounder
from hint.semantics.manager import StaticPlanner
from hint.semantics.plan import sorting_plan
from hint.semantics.tracker import OracleTracker
from hint.types import TargetSource, View

G, L = View.GLOBAL, View.LEFT_WRIST
IMG = {v: np.zeros((32, 48, 3), np.uint8) for v in View}


class Scene:
    def __init__(self):
        self.visible = {"apple", "blue basket", "carrot", "red basket"}
        self.boxes = {
            "apple": (2, 2),
            "blue basket": (10, 20),
            "carrot": (20, 4),
            "red basket": (5, 30),
        }

    def target_mask(self, view, entity):
        m = np.zeros((32, 48), bool)
        if entity in self.visible:
            y, x = self.boxes[entity]
            m[y : y + 6, x : x + 6] = True
        return m


def _perception(scene):
    plan = sorting_plan(
        "fruits go to the blue basket and vegetables to the red one",
        [{"label": "apple", "category": "fruit"}, {"label": "carrot", "category": "vegetable"}],
        {"fruit": "blue basket", "vegetable": "red basket"},
    )
    return Perception(StaticPlanner(plan), OracleGrounder(scene), OracleTracker(scene))


def test_episode_walks_the_plan_with_routed_views():
    scene = Scene()
    p = _perception(scene)
    plan = p.on_reset("sort", IMG)
    assert len(plan) == 2 and p.privileged
    s = p.on_transition(1, IMG)  # free_move -> global, object
    assert set(s) == {G} and s[G].source is TargetSource.GROUNDED
    assert p.commitment.target == "apple" and s[G].box.as_xyxy() == (2, 2, 8, 8)
    assert p.on_frame(IMG)[G].source is TargetSource.TRACKED
    s = p.on_transition(2, IMG)  # pre_contact -> left wrist
    assert set(s) == {L} and p.commitment.target == "apple"
    s = p.on_transition(6, IMG)  # transport -> global, goal
    assert p.commitment.target == "blue basket" and s[G].box.as_xyxy() == (20, 10, 26, 16)
    scene.boxes["apple"] = (11, 21)  # released inside the blue basket
    s = p.on_transition(1, IMG)  # cycle closed, apple seen at its goal: next subtask
    assert p.commitment.target == "carrot" and p.commitment.subtask_index == 1
    p.on_transition(6, IMG)
    scene.boxes["carrot"] = (6, 31)
    assert p.on_transition(1, IMG) == {} and p.commitment is None
    assert p.on_frame(IMG) == {}
    report = p.report()
    assert report["privileged"] is True and report["completed"] == [0, 1]


def test_a_cycle_that_closes_without_the_object_at_its_goal_retries_the_subtask():
    scene = Scene()
    p = _perception(scene)
    p.on_reset("sort", IMG)
    p.on_transition(1, IMG)
    p.on_transition(6, IMG)  # carrying the apple ...
    p.on_transition(1, IMG)  # ... but it was dropped beside the basket: pick it again
    assert p.commitment.target == "apple" and p.commitment.subtask_index == 0
    assert p.report()["unplaced"] == 1 and p.report()["completed"] == []
    p.on_transition(6, IMG)
    scene.boxes["apple"] = (12, 22)
    p.on_transition(1, IMG)
    assert p.commitment.target == "carrot" and p.report()["completed"] == [0]
    # the carrot dropped beside its basket, twice: the second time the basket is hidden
    # at the check, and its box from this carry's grounding says the carrot is not in it
    p.on_transition(6, IMG)
    p.on_transition(1, IMG)
    assert p.commitment.target == "carrot" and p.report()["unplaced"] == 2
    p.on_transition(6, IMG)
    scene.visible.discard("red basket")
    p.on_transition(1, IMG)
    assert p.commitment.target == "carrot" and p.report()["unplaced"] == 3
    # a goal never seen at all: cannot tell, so the cycle counts as it did before the check
    scene = Scene()
    scene.visible.discard("red basket")
    p = _perception(scene)
    p.on_reset("sort", IMG)
    p.on_transition(1, IMG)
    p.on_transition(6, IMG)
    scene.boxes["apple"] = (12, 22)
    p.on_transition(1, IMG)
    p.on_transition(6, IMG)  # carrying the carrot to a basket never seen
    assert p.on_transition(1, IMG) == {} and p.report()["completed"] == [0, 1]
    # without the check every closed cycle completes its subtask
    blind = _perception(Scene())
    blind.verify_placement = False
    blind.on_reset("sort", IMG)
    for label in (1, 6, 1):
        blind.on_transition(label, IMG)
    assert blind.commitment.target == "carrot"


def test_a_goal_hidden_at_the_check_is_taken_where_it_was_last_grounded():
    scene = Scene()
    p = _perception(scene)
    p.on_reset("sort", IMG)
    p.on_transition(1, IMG)
    p.on_transition(6, IMG)  # the blue basket grounded in the global view
    scene.visible.discard("blue basket")  # the arm over it hides it at the release ...
    p.on_transition(1, IMG)  # ... and the apple never left its place: not at its goal
    assert p.commitment.target == "apple" and p.report()["unplaced"] == 1
    assert p.report()["completed"] == [] and p.rechecks == {}
    p.on_transition(6, IMG)  # the basket still hidden: its last grounded box is kept
    scene.boxes["apple"] = (11, 21)  # released inside where the basket was seen
    p.on_transition(1, IMG)
    assert p.commitment.target == "carrot" and p.report()["completed"] == [0]
    # the runtime's split transition (commit, then the machine grounds) remembers it too
    split = _perception(Scene())
    split.on_reset("sort", IMG)
    split.on_transition(1, IMG)
    split.machine.on_transition(split.commit(6, IMG), (G,), IMG)
    assert split.machine.last_grounded[(G, "blue basket")].as_xyxy() == (20, 10, 26, 16)
    p.on_reset("sort", IMG)  # a new episode forgets the goals' places
    p.on_transition(1, IMG)
    p.on_transition(6, IMG)  # the blue basket hidden from the start of this carry
    p.on_transition(1, IMG)  # never seen: cannot tell, the cycle counts
    assert p.commitment.target == "carrot" and p.report()["completed"] == [0]


def test_lost_target_is_held_counted_and_retried():
    scene = Scene()
    p = _perception(scene)
    p.on_reset("sort", IMG)
    p.on_transition(1, IMG)
    scene.visible.discard("apple")
    held = p.on_frame(IMG)[G]
    assert held.source is TargetSource.HELD and held.box is not None  # last good box kept
    assert p.commitment.target == "apple"  # the commitment is unchanged
    assert p.failures["no_detection"] == 1
    scene.visible.add("apple")
    assert p.on_frame(IMG)[G].source is TargetSource.GROUNDED
    p.on_reset("sort", IMG)
    assert p.failures == {} and p.states == {}


def _release_apple_hidden(scene):
    """Carry the apple and let go with the hand still over it: not seen at the check."""
    p = _perception(scene)
    p.on_reset("sort", IMG)
    p.on_transition(1, IMG)
    p.on_transition(6, IMG)
    scene.visible.discard("apple")
    p.on_transition(1, IMG)
    return p


def test_a_hidden_object_completes_on_trust_and_is_confirmed_when_seen_at_its_goal():
    scene = Scene()
    p = _release_apple_hidden(scene)
    # the policy is sent on to the next object rather than back to one it cannot see
    assert p.commitment.target == "carrot" and p.report()["completed"] == [0]
    assert p.rechecks == {"trusted": 1}
    scene.boxes["apple"] = (12, 22)  # the hand moves away: the apple lies in its basket
    scene.visible.add("apple")
    for _ in range(p.recheck_every):
        p.on_frame(IMG)
    assert p.rechecks == {"trusted": 1, "confirmed": 1}
    assert p.commitment.target == "carrot" and p.report()["unplaced"] == 0


def test_a_hidden_object_later_seen_away_from_its_goal_reopens_its_subtask():
    scene = Scene()
    p = _release_apple_hidden(scene)
    for _ in range(p.recheck_every - 1):  # still hidden, and not yet due
        assert p.on_frame(IMG)[G].source is TargetSource.TRACKED
    scene.visible.add("apple")  # it had fallen beside the basket
    states = p.on_frame(IMG)
    assert p.commitment.target == "apple" and p.commitment.subtask_index == 0
    assert states[G].source is TargetSource.GROUNDED and states[G].box.as_xyxy() == (2, 2, 8, 8)
    report = p.report()
    assert report["completed"] == [] and report["unplaced"] == 1
    assert report["rechecks"] == {"trusted": 1, "reopened": 1}
    assert p.on_frame(IMG)[G].source is TargetSource.TRACKED  # no more looks pending


def test_a_completion_on_trust_stands_when_the_object_stays_hidden_or_a_new_carry_begins():
    scene = Scene()
    p = _release_apple_hidden(scene)
    for _ in range(p.recheck_frames + 5):
        p.on_frame(IMG)
    assert p.rechecks == {"trusted": 1, "unresolved": 1}
    scene.visible.add("apple")  # seen only after the window: the completion stands
    p.on_frame(IMG)
    assert p.commitment.target == "carrot" and p.report()["completed"] == [0]
    # a transport phase starting inside the window ends the looks as well
    p = _release_apple_hidden(Scene())
    p.on_transition(6, IMG)
    assert p.rechecks == {"trusted": 1, "unresolved": 1} and p.commitment.target == "red basket"
    # without rechecks a hidden object is not at its goal (the subtask is retried)
    scene = Scene()
    strict = _perception(scene)
    strict.recheck_frames = 0
    strict.on_reset("sort", IMG)
    for label in (1, 6):
        strict.on_transition(label, IMG)
    scene.visible.discard("apple")
    strict.on_transition(1, IMG)
    assert strict.commitment.target == "apple" and strict.report()["unplaced"] == 1


def test_recheck_settings_are_validated():
    plan = _perception(Scene()).planner
    with pytest.raises(ValueError, match="recheck_every"):
        Perception(plan, OracleGrounder(Scene()), OracleTracker(Scene()), recheck_every=0)
