import numpy as np
import pytest

from hint.patterns.metrics import confusion_matrix, pattern_sr, routing_report, switch_events
from hint.patterns.vocabulary import BIMANUAL
from hint.types import Transition, TransitionReason


def test_confusion_and_pattern_sr():
    true = np.array([1, 1, 2, 2, 6])
    pred = np.array([1, 2, 2, 2, 1])
    m = confusion_matrix(true, pred, 6)
    assert m[0, 0] == 1 and m[0, 1] == 1 and m[1, 1] == 2 and m[5, 0] == 1
    sr = pattern_sr(m)
    assert sr[1] == 0.5 and sr[2] == 1.0 and sr[6] == 0.0 and sr[3] is None


def test_switch_events_tolerance():
    true = np.array([1] * 5 + [2] * 5 + [6] * 5)
    events = [
        Transition(1, 2, 7, TransitionReason.GATED),
        Transition(2, 6, 14, TransitionReason.UNGATED),
    ]
    out = switch_events(true, events, k=2)
    assert [(s["frame"], s["switched"], s["delay"]) for s in out] == [
        (5, True, 2),
        (10, False, None),
    ]
    assert switch_events(true, events, k=4)[1]["switched"]


def test_routing_report_perfect_predictions():
    labels = np.array([1] * 6 + [3] * 4 + [6] * 5 + [1] * 3)
    from hint.patterns.labels import progress_targets

    targets, mask = progress_targets(labels)
    rep = routing_report(labels, labels, targets, targets, mask, np.zeros(len(labels)), BIMANUAL)
    assert rep["frame_accuracy"] == 1.0
    assert rep["switch"]["switch_sr"] == 1.0 and rep["switch"]["spurious_transitions"] == 0
    assert rep["progress_mae"] == pytest.approx(0.0)
    assert rep["pattern_sr"]["pre_contact_right"] == 1.0


def test_one_event_cannot_switch_two_boundaries():
    true = np.array([1] * 10 + [2] * 3 + [6] * 3 + [2] * 6)
    events = [Transition(1, 2, 12, TransitionReason.GATED)]
    out = switch_events(true, events, k=5)
    assert [s["switched"] for s in out] == [True, False, False]
    assert out[0]["event"] == 0 and out[0]["delay"] == 2
