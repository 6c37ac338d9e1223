import numpy as np
import pytest

from hint.patterns.gate import TransitionGate, run_gate
from hint.types import TransitionReason

# progress vectors: [free_move, pre_contact, transport_contact, dexterous_contact]
DONE_FREE_NEW_PRE = np.array([0.9, 0.1, 0.0, 0.0])  # gate passes for 1 -> 2/3
MID_FREE = np.array([0.5, 0.5, 0.0, 0.0])  # gate fails: free move not finished


def test_gated_accept():
    gate = TransitionGate()
    gate.reset()
    assert gate.update(1, MID_FREE) is None
    event = gate.update(2, DONE_FREE_NEW_PRE)
    assert event is not None
    assert (event.from_label, event.to_label, event.frame) == (1, 2, 1)
    assert event.reason is TransitionReason.GATED
    assert gate.current == 2


def test_gated_reject_then_candidate_dropped():
    gate = TransitionGate()
    gate.reset()
    for _ in range(3):
        assert gate.update(3, MID_FREE) is None
    assert gate.current == 1
    assert gate.update(1, MID_FREE) is None  # raw agrees with current: streak reset
    for _ in range(4):
        assert gate.update(3, MID_FREE) is None  # 4 < persistence 5
    assert gate.current == 1


def test_candidate_progress_too_high_rejects():
    gate = TransitionGate()
    gate.reset()
    assert gate.update(2, np.array([0.9, 0.5, 0, 0])) is None


def test_persistence_override_counts_the_current_frame():
    gate = TransitionGate(persistence=5)
    gate.reset()
    events = [gate.update(3, MID_FREE) for _ in range(5)]
    assert events[:4] == [None] * 4
    assert events[4].reason is TransitionReason.PERSISTENCE
    assert events[4].frame == 4 and gate.current == 3


def test_changing_candidate_restarts_the_streak():
    gate = TransitionGate(persistence=3)
    gate.reset()
    seq = [2, 2, 3, 3, 3]
    events = [gate.update(lab, MID_FREE) for lab in seq]
    assert [e is not None for e in events] == [False, False, False, False, True]
    assert events[-1].to_label == 3


def test_contact_side_transitions_are_ungated():
    gate = TransitionGate()
    gate.reset(initial_label=2)
    # pre_contact -> transport with progress that would fail any gate
    event = gate.update(6, np.array([0.0, 0.1, 0.9, 0.0]))
    assert event.reason is TransitionReason.UNGATED and gate.current == 6
    assert gate.update(4, np.zeros(4)).reason is TransitionReason.UNGATED


def test_leaving_free_move_into_and_out_of_it_is_gated():
    gate = TransitionGate()
    gate.reset(initial_label=6)
    # transport -> free move needs transport progress > 0.7 and free move < 0.3
    assert gate.update(1, np.array([0.5, 0, 0.5, 0])) is None
    assert gate.update(1, np.array([0.1, 0, 0.8, 0])).reason is TransitionReason.GATED


def test_bad_inputs():
    with pytest.raises(ValueError, match="lo <= hi"):
        TransitionGate(hi=0.2, lo=0.5)
    gate = TransitionGate()
    with pytest.raises(ValueError, match="unknown pattern label"):
        gate.update(9, np.zeros(4))
    with pytest.raises(ValueError, match="4 finite"):
        gate.update(1, np.array([0.1, np.nan, 0, 0]))


def test_run_gate_replays_an_episode():
    labels = np.array([1, 1, 2, 2, 2, 6, 6, 1, 1])
    prog = np.array(
        [[0.5, 0, 0, 0]] * 2
        + [[0.9, 0.1, 0, 0]] * 3
        + [[0, 0.9, 0.1, 0]] * 2
        + [[0.1, 0, 0.9, 0]] * 2
    )
    gated, events = run_gate(labels, prog)
    np.testing.assert_array_equal(gated, labels)
    assert [(e.to_label, e.frame) for e in events] == [(2, 2), (6, 5), (1, 7)]
