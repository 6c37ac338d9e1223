"""Sam2Tracker on a tiny random Sam2VideoModel, streamed frame by frame."""

import math

import numpy as np
import pytest
import torch
from tiny_models import tiny_sam2

from hint.semantics.tracker import Sam2Tracker, Sam2TrackerConfig, TrackerError
from hint.types import Box, View

H, W = 72, 96


@pytest.fixture(scope="module")
def sam2():
    torch.manual_seed(0)
    return tiny_sam2()


def frames(n, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    for t in range(n):
        frame = base.copy()
        x = 10 + t % 50
        frame[20:40, x : x + 20] = (250, 30, 30)  # a moving red square
        yield frame


def session_bytes(session):
    """Bytes of every tensor the streaming session holds (frames, outputs, cache)."""
    seen, total = set(), 0

    def walk(v):
        nonlocal total
        if isinstance(v, torch.Tensor):
            if id(v) not in seen:
                seen.add(id(v))
                total += v.numel() * v.element_size()
        elif isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, list | tuple):
            for x in v:
                walk(x)

    walk(session.processed_frames)
    walk(session.output_dict_per_obj)
    walk(vars(session.cache))
    return total


def rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def test_start_gives_a_mask_box_and_sigmoid_confidence(sam2):
    tracker = Sam2Tracker(*sam2)
    frame = next(frames(1))
    track = tracker.start(View.LEFT_WRIST, frame, Box(10, 20, 30, 40), "red square")
    assert track.mask.shape == (H, W) and track.mask.dtype == np.bool_
    logit = tracker.last_logit[View.LEFT_WRIST]
    assert track.confidence == pytest.approx(1 / (1 + math.exp(-logit)))
    assert (track.box is None) == (not track.mask.any())
    with pytest.raises(TrackerError, match="start"):
        tracker.update(View.GLOBAL, frame)


def test_streaming_keeps_memory_flat_over_200_frames(sam2):
    window = 24
    tracker = Sam2Tracker(*sam2, Sam2TrackerConfig(window=window))
    view = View.GLOBAL
    sizes, rss = {}, {}
    for t, frame in enumerate(frames(220)):
        if t == 0:
            tracker.start(view, frame, Box(10, 20, 30, 40), "red square")
            continue
        track = tracker.update(view, frame)
        assert 0.0 <= track.confidence <= 1.0
        if t in (60, 219):
            s = tracker.session(view)
            sizes[t] = session_bytes(s)
            rss[t] = rss_mb()
            kept = [i for i, f in s.processed_frames.items() if f is not None]
            assert kept == list(range(t - window + 1, t + 1))
            assert s.num_frames == t + 1  # the frame counter still advances
            outs = s.output_dict_per_obj[0]
            assert len(outs["non_cond_frame_outputs"]) == window
            assert list(outs["cond_frame_outputs"]) == [0]  # the grounding frame stays
    assert sizes[219] == sizes[60]
    assert rss[219] - rss[60] < 64  # MB; noisy, but unbounded growth would be far above


def test_new_box_reinitialises_the_session(sam2):
    tracker = Sam2Tracker(*sam2)
    stream = frames(6)
    tracker.start(View.GLOBAL, next(stream), Box(10, 20, 30, 40), "a")
    for _ in range(3):
        tracker.update(View.GLOBAL, next(stream))
    first = tracker.session(View.GLOBAL)
    tracker.start(View.GLOBAL, next(stream), Box(40, 10, 70, 30), "a")
    assert tracker.session(View.GLOBAL) is not first
    assert tracker.session(View.GLOBAL).num_frames == 1
    tracker.update(View.GLOBAL, next(stream))
    tracker.forget(View.GLOBAL)
    assert tracker.session(View.GLOBAL) is None


def test_window_shorter_than_model_memory_is_rejected(sam2):
    with pytest.raises(ValueError, match="memory"):
        Sam2Tracker(*sam2, Sam2TrackerConfig(window=3))


def test_missing_weights_name_the_backend():
    with pytest.raises(TrackerError, match=r"Sam2Tracker.*hf download"):
        Sam2Tracker.from_pretrained("/nonexistent/sam2")


@pytest.mark.slow
def test_memory_stays_flat_over_1200_frames(sam2):
    tracker = Sam2Tracker(*sam2)
    rss = {}
    for t, frame in enumerate(frames(1200, seed=1)):
        if t == 0:
            tracker.start(View.GLOBAL, frame, Box(10, 20, 30, 40), "red square")
        else:
            tracker.update(View.GLOBAL, frame)
        if t in (100, 1199):
            rss[t] = (rss_mb(), session_bytes(tracker.session(View.GLOBAL)))
    assert rss[1199][1] == rss[100][1]
    assert rss[1199][0] - rss[100][0] < 64
