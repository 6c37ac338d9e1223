"""The per-view state machine on scripted confidence sequences, and the oracle backends."""

import numpy as np
import pytest

from hint.semantics.grounder import (
    Grounding,
    GroundingError,
    OracleGrounder,
    ReusingGrounder,
    mask_to_box,
)
from hint.semantics.tracker import OracleTracker, TargetTracking, Track, TrackerError
from hint.types import Box, Commitment, Role, TargetSource, View

G, L, R = View.GLOBAL, View.LEFT_WRIST, View.RIGHT_WRIST
IMG = {v: np.zeros((40, 60, 3), np.uint8) for v in (G, L, R)}
BOX = Box(10, 5, 30, 25)


def commit(target, role=Role.OBJECT, index=0):
    return Commitment(f"act on {target}", target, role, index)


class ScriptedGrounder:
    """Returns BOX, or follows a script of results: 'box' | None | 'error'."""

    privileged = False

    def __init__(self, script=()):
        self.script = list(script)
        self.calls = []

    def ground(self, image, view, commitment):
        self.calls.append((view, commitment.target))
        step = self.script.pop(0) if self.script else "box"
        if step == "error":
            raise GroundingError("VLM timeout")
        return None if step is None else Grounding(BOX, 0.9)


class ScriptedTracker:
    """Confidence per update from a per-view script (default 0.9)."""

    privileged = False

    def __init__(self, script=None):
        self.script = {v: list(s) for v, s in (script or {}).items()}
        self.events = []

    def start(self, view, image, box, target):
        self.events.append(("start", view, target))
        return Track(np.ones(image.shape[:2], bool), box, 1.0)

    def update(self, view, image):
        self.events.append(("update", view))
        seq = self.script.get(view, [])
        conf = seq.pop(0) if seq else 0.9
        if conf == "error":
            raise TrackerError("boom")
        return Track(None, BOX, conf)

    def forget(self, view):
        self.events.append(("forget", view))


def sources(states):
    return {v: s.source for v, s in states.items()}


def test_low_confidence_regrounds_with_the_same_phrase():
    grounder = ScriptedGrounder()
    tracker = ScriptedTracker({L: [0.9, 0.7, 0.49, 0.8, 0.2]})
    m = TargetTracking(grounder, tracker)
    assert sources(m.on_transition(commit("apple"), (L,), IMG)) == {L: TargetSource.GROUNDED}
    seen = [m.on_frame(IMG)[L].source for _ in range(5)]
    assert seen == [
        TargetSource.TRACKED,
        TargetSource.TRACKED,
        TargetSource.REGROUNDED,
        TargetSource.TRACKED,
        TargetSource.REGROUNDED,
    ]
    assert grounder.calls == [(L, "apple")] * 3


def test_only_routed_views_are_updated_and_others_keep_memory():
    tracker = ScriptedTracker()
    m = TargetTracking(ScriptedGrounder(), tracker)
    m.on_transition(commit("apple"), (L,), IMG)
    m.on_frame(IMG)
    m.on_transition(commit("apple"), (G,), IMG)  # view changes: G starts, L untouched
    tracker.events.clear()
    out = m.on_frame(IMG)
    assert set(out) == {G}
    assert tracker.events == [("update", G)]
    assert m.memory[L].tracking and m.memory[L].phrase == "apple"


def test_transition_keeps_state_when_view_and_entity_are_unchanged():
    grounder, tracker = ScriptedGrounder(), ScriptedTracker()
    m = TargetTracking(grounder, tracker)
    m.on_transition(commit("apple"), (L,), IMG)
    out = m.on_transition(commit("apple", index=0), (L,), IMG)  # pre_contact -> pre_contact
    assert out[L].source is TargetSource.TRACKED and len(grounder.calls) == 1
    # the entity changes: a new state, even on the same view
    out = m.on_transition(commit("blue basket", Role.GOAL), (L,), IMG)
    assert out[L].source is TargetSource.GROUNDED and grounder.calls[-1] == (L, "blue basket")
    assert ("forget", L) in tracker.events


def test_view_routed_again_after_a_gap_is_reinitialised():
    grounder = ScriptedGrounder()
    m = TargetTracking(grounder, ScriptedTracker())
    m.on_transition(commit("apple"), (L,), IMG)
    m.on_transition(commit("apple"), (G,), IMG)
    out = m.on_transition(commit("apple"), (L,), IMG)
    assert out[L].source is TargetSource.GROUNDED
    assert grounder.calls == [(L, "apple"), (G, "apple"), (L, "apple")]


def test_failures_hold_the_last_state_and_retry_next_frame():
    # first grounding fails twice (no detection, then a VLM error), then succeeds
    grounder = ScriptedGrounder([None, "error", "box"])
    m = TargetTracking(grounder, ScriptedTracker({L: [0.1]}))
    s = m.on_transition(commit("apple"), (L,), IMG)[L]
    assert s.source is TargetSource.HELD and s.box is None and s.confidence == 0.0
    assert m.on_frame(IMG)[L].source is TargetSource.HELD
    assert m.on_frame(IMG)[L].source is TargetSource.GROUNDED
    assert dict(m.failures) == {"no_detection": 1, "grounder_error": 1}
    # tracking drops, re-grounding fails: the last good box is held, then retried
    grounder.script = [None]
    held = m.on_frame(IMG)[L]
    assert held.source is TargetSource.HELD and held.box == BOX and held.confidence == 0.9
    assert m.on_frame(IMG)[L].source is TargetSource.GROUNDED
    assert m.failures["no_detection"] == 2


def test_tracker_error_falls_back_to_regrounding():
    m = TargetTracking(ScriptedGrounder(), ScriptedTracker({L: ["error"]}))
    m.on_transition(commit("apple"), (L,), IMG)
    assert m.on_frame(IMG)[L].source is TargetSource.REGROUNDED
    assert m.failures["tracker_error"] == 1


def test_tracker_start_error_keeps_the_box_and_grounds_again():
    class FailingStart(ScriptedTracker):
        def start(self, view, image, box, target):
            raise TrackerError("no memory")

    grounder = ScriptedGrounder()
    m = TargetTracking(grounder, FailingStart())
    s = m.on_transition(commit("apple"), (L,), IMG)[L]
    assert s.source is TargetSource.GROUNDED and s.box == BOX
    assert m.on_frame(IMG)[L].source is TargetSource.GROUNDED  # retried, no update call
    assert len(grounder.calls) == 2 and m.failures["tracker_error"] == 2


def test_missing_routed_image_is_a_clear_error():
    m = TargetTracking(ScriptedGrounder(), ScriptedTracker())
    with pytest.raises(KeyError, match="left_wrist has no image"):
        m.on_transition(commit("apple"), (L,), {G: IMG[G]})


# ---------------------------------------------------------------- oracle backends


class Scene:
    """A synthetic SegmentationSource: square entities that move one pixel a frame."""

    def __init__(self, h=40, w=60):
        self.h, self.w, self.t = h, w, 0
        self.pos = {"apple": (5, 5), "blue basket": (20, 30)}
        self.hidden = set()

    def target_mask(self, view, entity):
        if entity not in self.pos:
            return None
        m = np.zeros((self.h, self.w), bool)
        if entity in self.hidden:
            return m
        y, x = self.pos[entity]
        m[y : y + 8, x + self.t : x + self.t + 8] = True
        return m


def test_mask_to_box_is_tight_and_exclusive():
    m = np.zeros((10, 10), bool)
    m[2:5, 3:7] = True
    assert mask_to_box(m).as_xyxy() == (3, 2, 7, 5)
    assert mask_to_box(np.zeros((4, 4), bool)) is None


def test_oracle_grounder_and_tracker_follow_the_entity():
    scene = Scene()
    grounder = OracleGrounder(scene, {"red apple": "apple"})
    tracker = OracleTracker(scene, {"red apple": "apple"})
    assert grounder.privileged and tracker.privileged
    m = TargetTracking(grounder, tracker)
    assert m.privileged
    s = m.on_transition(commit("red apple"), (G,), IMG)[G]
    assert s.box.as_xyxy() == (5, 5, 13, 13) and s.mask.sum() == 64
    for _ in range(3):
        scene.t += 1
        s = m.on_frame(IMG)[G]
    assert s.source is TargetSource.TRACKED and s.box.x1 == 8
    scene.hidden.add("apple")  # occluded: confidence 0 -> re-ground -> no detection -> held
    s = m.on_frame(IMG)[G]
    assert s.source is TargetSource.HELD and s.box.x1 == 8
    assert OracleGrounder(scene).ground(IMG[G], G, commit("unknown")) is None


def test_oracle_grounder_checks_mask_size():
    with pytest.raises(GroundingError, match="mask"):
        OracleGrounder(Scene(h=10)).ground(IMG[G], G, commit("apple"))


def test_reusing_grounder_caches_static_views_until_forgotten():
    inner = ScriptedGrounder()
    g = ReusingGrounder(inner)
    for view in (G, G, L, L):
        g.ground(IMG[view], view, commit("blue basket"))
    assert inner.calls == [(G, "blue basket"), (L, "blue basket"), (L, "blue basket")]
    assert g.reused == 1
    g.forget(G, "blue basket")
    g.ground(IMG[G], G, commit("blue basket"))
    assert len(inner.calls) == 4
    # a low-confidence track makes the state machine drop the cached box
    m = TargetTracking(g, ScriptedTracker({G: [0.1]}))
    m.on_transition(commit("blue basket"), (G,), IMG)
    calls = len(inner.calls)
    assert m.on_frame(IMG)[G].source is TargetSource.REGROUNDED
    assert len(inner.calls) == calls + 1


def test_recorded_segmentation_serves_the_active_target_only():
    from hint.data.schema import TARGET_KEY, mask_key, pack_mask
    from hint.semantics.oracle import RecordedSegmentation

    mask = np.zeros((40, 60), bool)
    mask[3:9, 4:14] = True
    source = RecordedSegmentation({0: "apple", 1: "blue basket"}, {G: (40, 60)})
    source.set_frame({TARGET_KEY: np.array([0]), mask_key(G): pack_mask(mask)})
    assert source.active_entity == "apple"
    assert np.array_equal(source.target_mask(G, "apple"), mask)
    assert source.target_mask(G, "blue basket") is None  # not the recorded target
    assert source.target_mask(L, "apple") is None  # view not recorded
    found = OracleGrounder(source).ground(IMG[G], G, commit("apple"))
    assert found.box.as_xyxy() == (4, 3, 14, 9)
    source.set_frame({TARGET_KEY: np.array([-1]), mask_key(G): pack_mask(mask)})
    assert source.active_entity is None and source.target_mask(G, "apple") is None
