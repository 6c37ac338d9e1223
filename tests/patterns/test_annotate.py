import numpy as np
import pytest

from hint.data.synthetic import SynthConfig, proprio_and_effort, simulate_episode
from hint.patterns.annotate import (
    StateLayout,
    agreement,
    annotate_episode,
    calibrate,
    extract_signals,
    otsu_threshold,
)


def test_otsu_finds_the_gap_and_refuses_unimodal(rng):
    values = np.concatenate([rng.normal(0, 0.1, 300), rng.normal(1, 0.1, 100)])
    t = otsu_threshold(values)
    assert 0.3 < t < 0.7
    assert otsu_threshold(rng.normal(0, 1, 400)) is None
    assert otsu_threshold(np.ones(10)) is None


def test_agreement_on_a_hand_made_example():
    ref = np.array([1, 1, 1, 2, 2, 6, 6, 6, 1, 1])
    prop = np.array([1, 1, 2, 2, 2, 6, 6, 1, 1, 1])  # boundaries off by 1, 0, 1
    rep = agreement([prop], [ref])
    assert rep["frame_accuracy"] == pytest.approx(0.8)
    assert rep["matched_boundaries"] == 3 and rep["missed_boundaries"] == 0
    assert rep["mean_boundary_error_frames"] == pytest.approx(2 / 3)
    assert rep["per_label_accuracy"]["pre_contact_left"] == 1.0
    missing = agreement([np.ones(10, np.int64)], [ref])
    assert missing["missed_boundaries"] == 3 and missing["matched_boundaries"] == 0
    with pytest.raises(ValueError, match="lengths differ"):
        agreement([prop[:5]], [ref])


def test_auto_annotator_recovers_synthetic_ground_truth():
    cfg = SynthConfig()
    rng = np.random.default_rng(7)
    episodes = [simulate_episode(rng, cfg) for _ in range(12)]
    signals = [
        extract_signals(*proprio_and_effort(e, rng, cfg.noise, cfg.fps), cfg.fps) for e in episodes
    ]
    cal = calibrate(signals)
    assert cal.grip is not None and cal.dexterous is not None
    proposed = [annotate_episode(s, cfg.fps, cal) for s in signals]
    rep = agreement(proposed, [e.labels for e in episodes])
    assert rep["frame_accuracy"] > 0.9
    assert rep["mean_boundary_error_frames"] < 1.5
    assert rep["missed_boundaries"] <= 0.05 * rep["boundaries"]


def test_no_grasp_signal_means_all_free_move(rng):
    state = rng.normal(0, 0.1, (40, 14))
    effort = rng.normal(0, 0.1, (40, 14))
    sig = extract_signals(state, effort, fps=10)
    cal = calibrate([sig])
    assert cal.grip is None and cal.notes
    assert (annotate_episode(sig, 10, cal) == 1).all()


def test_layout_mismatch_is_reported():
    with pytest.raises(ValueError, match="does not fit layout"):
        extract_signals(np.zeros((5, 7)), np.zeros((5, 7)), 10, StateLayout.aloha())
    sig = extract_signals(np.zeros((5, 7)), np.zeros((5, 7)), 10, StateLayout.single_arm())
    assert sig.speed.shape == (5, 1)


def test_pre_contact_keeps_its_minimum_length():
    """A speed minimum right before the grasp still gives a min-length approach."""
    from hint.patterns.annotate import AnnotatorConfig, Calibration, Signals

    T = 20
    speed = np.abs(np.arange(T) - 8.0)[:, None] + 1.0  # minimum at frame 8 = grasp - 2
    grip = np.zeros((T, 1))
    grip[10:16] = 1.0
    sig = Signals(
        aperture=np.ones((T, 1)), grip_force=grip, arm_effort=np.zeros((T, 1)), speed=speed
    )
    from hint.patterns.vocabulary import SINGLE_ARM

    labels = annotate_episode(sig, 10, Calibration(0.5, None), SINGLE_ARM, AnnotatorConfig())
    assert labels[:8].tolist() == [1] * 8
    assert labels[8:10].tolist() == [2, 2]  # pre_contact, two frames
    assert labels[10:16].tolist() == [4] * 6  # transport (single-arm id 4)
