import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hint.patterns.labels import (
    LabelError,
    Segment,
    boundaries,
    labels_to_segments,
    progress,
    progress_targets,
    segments_to_labels,
    validate_episode_labels,
)
from hint.patterns.vocabulary import UnknownLabelError


def test_segments_roundtrip_and_boundaries():
    labels = np.array([1, 1, 1, 2, 2, 6, 1])
    segs = labels_to_segments(labels)
    assert segs == [Segment(0, 2, 1), Segment(3, 4, 2), Segment(5, 5, 6), Segment(6, 6, 1)]
    np.testing.assert_array_equal(segments_to_labels(segs, len(labels)), labels)
    assert boundaries(labels) == [(3, 1, 2), (5, 2, 6), (6, 6, 1)]


def test_progress_edge_cases():
    # a 4-frame run goes 0, 1/3, 2/3, 1; a one-frame run gets 0; a 2-frame run 0, 1
    np.testing.assert_allclose(
        progress(np.array([1, 1, 1, 1, 6, 2, 2])), [0, 1 / 3, 2 / 3, 1, 0, 0, 1], rtol=1e-6
    )
    np.testing.assert_array_equal(progress(np.array([3])), [0.0])


def test_progress_targets_supervise_the_active_and_the_just_left_family():
    labels = np.array([1, 1, 1, 3, 3, 2, 6, 6, 6, 5])
    targets, mask = progress_targets(labels)
    assert targets.shape == mask.shape == (10, 4)
    # first segment: only free_move; later: active family + the family just left
    expected_mask = [
        [1, 0, 0, 0],
        [1, 0, 0, 0],
        [1, 0, 0, 0],
        [1, 1, 0, 0],
        [1, 1, 0, 0],  # pre_contact right, after free move
        [0, 1, 0, 0],  # pre_contact left after right: same family, nothing "left"
        [0, 1, 1, 0],
        [0, 1, 1, 0],
        [0, 1, 1, 0],  # transport, after pre_contact
        [0, 0, 1, 1],  # dexterous after transport
    ]
    np.testing.assert_array_equal(mask, np.array(expected_mask, bool))
    np.testing.assert_allclose(targets[:, 0], [0, 0.5, 1, 1, 1, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(targets[:, 1], [0, 0, 0, 0, 1, 0, 1, 1, 1, 0])
    np.testing.assert_allclose(targets[:, 2], [0, 0, 0, 0, 0, 0, 0, 0.5, 1, 1])
    assert (targets[~mask] == 0).all()


def test_validation_errors_are_clear():
    with pytest.raises(LabelError, match="no frames"):
        validate_episode_labels(np.array([], dtype=np.int64))
    with pytest.raises(UnknownLabelError, match="frame 1 has unknown pattern label 8"):
        validate_episode_labels(np.array([1, 8]))
    with pytest.raises(LabelError, match="gap at frame 3"):
        segments_to_labels([Segment(0, 2, 1), Segment(4, 5, 2)])
    with pytest.raises(LabelError, match="overlap"):
        segments_to_labels([Segment(0, 2, 1), Segment(2, 5, 2)])
    with pytest.raises(LabelError, match="cover 6 frames but the episode has 7"):
        segments_to_labels([Segment(0, 5, 1)], length=7)
    with pytest.raises(UnknownLabelError):
        segments_to_labels([Segment(0, 5, 7)])
    with pytest.raises(LabelError, match="start <= end"):
        Segment(3, 2, 1)
    with pytest.raises(LabelError, match="no segments"):
        segments_to_labels([])


@given(st.lists(st.integers(1, 6), min_size=1, max_size=60))
def test_progress_properties(labels):
    labels = np.array(labels)
    phi = progress(labels)
    assert ((phi >= 0) & (phi <= 1)).all()
    for seg in labels_to_segments(labels):
        assert phi[seg.start] == 0.0
        if seg.length > 1:
            assert phi[seg.end] == pytest.approx(1.0)
            assert (np.diff(phi[seg.start : seg.end + 1]) > 0).all()
    np.testing.assert_array_equal(segments_to_labels(labels_to_segments(labels)), labels)
