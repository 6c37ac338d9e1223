import av
import numpy as np
import pytest

from hint.eval.video import EpisodeVideo, draw_box
from hint.types import Box

VIEWS = ("global", "left_wrist", "right_wrist")


def frames(h=48, w=64, n=6):
    rng = np.random.default_rng(0)
    for t in range(n):
        base = np.full((h, w, 3), 90, np.uint8)
        base[..., 0] = rng.integers(60, 120)
        yield {v: base.copy() for v in VIEWS}, t


def test_writes_an_mp4_that_reads_back(tmp_path):
    mask = np.zeros((48, 64), bool)
    mask[10:30, 20:44] = True
    path = tmp_path / "ep.mp4"
    with EpisodeVideo(path, VIEWS, fps=10, min_tile_width=0) as video:  # native size
        for images, t in frames():
            video.add_frame(
                images,
                masks={"global": mask, "left_wrist": None},
                boxes={"global": Box(20, 10, 44, 30), "right_wrist": None},
                label=f"pre_contact_left | pick up the apple\nt={t}",
                routed={"left_wrist"},
            )
    assert video.codec in ("libx264", "mpeg4")
    width, height = video.size
    assert width % 2 == 0 and height % 2 == 0 and width >= 3 * 64
    with av.open(str(path)) as f:
        decoded = [fr.to_ndarray(format="rgb24") for fr in f.decode(video=0)]
        codec = f.streams.video[0].codec_context.name
    assert len(decoded) == 6 and decoded[0].shape == (height, width, 3)
    assert codec in ("h264", "mpeg4")
    # the highlighted target (green tint) survives encoding: inside is greener than outside
    first = decoded[0][14:, :64].astype(int)  # below the view-name strip, the global tile
    inside, outside = first[14:26, 24:40], first[38:46, 2:14]
    assert (
        inside[..., 1].mean() - inside[..., 0].mean()
        > outside[..., 1].mean() - outside[..., 0].mean() + 20
    )


def test_small_views_are_enlarged_and_long_labels_wrapped(tmp_path):
    video = EpisodeVideo(tmp_path / "z.mp4", VIEWS)  # default: tiles at least 240 px wide
    images, _ = next(frames())
    frame = video.compose(images, label="word " * 200)
    assert frame.shape[1] >= 3 * 240 and frame.shape[1] % 2 == 0
    # three wrapped lines of text in the bar, nothing drawn past it
    bar = frame[-3 * 18 :]
    assert (bar.max(axis=(1, 2)) > 200).sum() > 20


def test_bad_input_named(tmp_path):
    video = EpisodeVideo(tmp_path / "x.mp4", VIEWS)
    images = {v: np.zeros((8, 8, 3), np.uint8) for v in VIEWS[:2]}
    with pytest.raises(KeyError, match="right_wrist"):
        video.add_frame(images)
    images["right_wrist"] = np.zeros((8, 8), np.uint8)
    with pytest.raises(ValueError, match="'right_wrist' image must be uint8 HxWx3"):
        video.add_frame(images)
    assert video.close() is None and not (tmp_path / "x.mp4").exists()
    with pytest.raises(ValueError, match="at least one view"):
        EpisodeVideo(tmp_path / "y.mp4", [])


def test_draw_box_clips_to_image():
    img = np.zeros((10, 10, 3), np.uint8)
    draw_box(img, Box(5, 5, 30, 30), px=1)
    assert img[5, 5:].any(axis=-1).all() and img[5:, 5].any(axis=-1).all()
    assert not img[:5, :5].any() and not img[7, 7].any()


def test_trial_video_from_agent_steps(tmp_path):
    """The runner's call: add_frame(step, obs, env, t) with StepRecord-like steps."""
    from types import SimpleNamespace

    from hint.eval.video import TrialVideo
    from hint.types import (
        Commitment,
        Role,
        TargetSource,
        TargetState,
        Transition,
        TransitionReason,
        View,
    )

    mask = np.zeros((48, 64), bool)
    mask[10:20, 10:30] = True
    state = TargetState(View.LEFT_WRIST, Box(10, 10, 30, 20), 0.9, mask, TargetSource.TRACKED)
    step = SimpleNamespace(
        label=2,
        raw_label=2,
        kind="tracking",
        pending=False,
        transition=Transition(1, 2, 3, TransitionReason.GATED),
        commitment=Commitment("pick up the apple", "apple", Role.OBJECT, 0),
        targets={View.LEFT_WRIST: state},
        routed=(View.LEFT_WRIST,),
    )
    env = SimpleNamespace(variant=SimpleNamespace(instruction="sort the fruit"))
    video = TrialVideo(tmp_path / "videos" / "t.mp4")
    for t, (images, _) in enumerate(frames(n=3)):
        video.add_frame(step if t else None, {"pixels": images}, env, t)
    text = video.label(step, 3)
    assert "pre_contact_left" in text and "TRANSITION free_move -> pre_contact_left" in text
    assert "target 'apple'" in text and "left_wrist: tracked 0.90" in text
    assert video.label(None, 0, "sort the fruit").endswith("sort the fruit")
    assert video.close() == tmp_path / "videos" / "t.mp4"
    with av.open(str(tmp_path / "videos" / "t.mp4")) as f:
        assert sum(1 for _ in f.decode(video=0)) == 3
