"""`hint data render` on a small LeRobotDataset with HINT ground truth, written with LeRobot."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from hint.data import render as render_mod
from hint.data.checkpoint import dataset_files
from hint.data.render import RenderOptions, prior_key, render_dataset
from hint.data.schema import (
    EE_POSE_KEY,
    PATTERN_KEY,
    DatasetSchemaError,
    ee_action_names,
    ground_truth_features,
    hint_features,
    image_key,
    mask_key,
    open_dataset,
    pack_mask,
    unpack_mask,
)
from hint.injection.highlight import highlight
from hint.injection.prior import patch_prior
from hint.patterns.vocabulary import BIMANUAL

sys.path.insert(0, str(Path(__file__).parent))
from dataset_asserts import assert_same_frames

H, W = 28, 42
VIEWS = ("global", "left_wrist", "right_wrist")
LABELS = [[1, 2, 4, 6], [3, 5, 6]]  # every routed label appears


def write_gt_dataset(root, use_videos=False, ee=False, grippers=False, labels=LABELS):
    """Random frames with HINT ground truth; ``ee``: 10-d ee actions (named as `hint bench
    collect` names them) and the measured ee pose column; ``grippers`` (with ``ee``): both
    grippers open (1) for an episode's first two frames, closed (0) after."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rng = np.random.default_rng(0)
    feats = hint_features(image_size=(H, W), use_videos=use_videos)
    feats.update(ground_truth_features((H, W)))
    if ee:
        names = ee_action_names(("left", "right"))
        feats["action"] = feats[EE_POSE_KEY] = {"dtype": "float32", "shape": (10,), "names": names}
    ds = LeRobotDataset.create("local/gt", fps=10, features=feats, root=root, use_videos=use_videos)
    yy, xx = np.mgrid[:H, :W]
    for episode_labels in labels:
        pose = None
        for k, label in enumerate(episode_labels):
            frame = {}
            for v in VIEWS:
                frame[image_key(v)] = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
                cy, cx, r = rng.integers(4, H - 4), rng.integers(4, W - 4), rng.integers(3, 9)
                mask = (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
                frame[mask_key(v)] = pack_mask(mask)
                frame[f"hint.box.{v}"] = np.array([cx - r, cy - r, cx + r, cy + r], np.float32)
                if v == VIEWS[-1]:  # HINT-Bench writes NaN boxes when the target is not visible
                    frame[f"hint.box.{v}"] = np.full(4, np.nan, np.float32)
            frame["observation.state"] = rng.random(14, dtype=np.float32)
            frame["observation.effort"] = rng.random(14, dtype=np.float32)
            frame["action"] = rng.random(14, dtype=np.float32)
            if ee:  # a random walk of 1 cm steps from a random start; the action leads it
                if pose is None:
                    pose = rng.uniform(-0.5, 0.5, 10).astype(np.float32)
                    pose[3::5] = rng.uniform(-3.1, 3.1, 2)  # yaw
                step = rng.normal(0, 0.01, 10).astype(np.float32)
                if grippers:
                    pose[4::5] = step[4::5] = 0.0
                    pose[4::5] = 1.0 if k < 2 else 0.0
                frame[EE_POSE_KEY] = pose.copy()
                frame["action"] = pose + step
                pose = pose + step
            frame[PATTERN_KEY] = np.array([label], np.int64)
            frame["hint.subtask"] = np.array([0], np.int64)
            frame["hint.target"] = np.array([1], np.int64)
            frame["task"] = "sort the fruit"
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return root


@pytest.fixture(scope="module")
def gt_root(tmp_path_factory):
    return write_gt_dataset(tmp_path_factory.mktemp("gt") / "in")


def _u8(t):
    return np.rint(np.asarray(t).transpose(1, 2, 0) * 255).astype(np.uint8)


def test_render_highlights_routed_views_and_writes_priors(gt_root, tmp_path):
    before = sorted(p.name for p in gt_root.rglob("*"))
    out = render_dataset(gt_root, tmp_path / "out", RenderOptions(grid=4), progress=False)
    assert sorted(p.name for p in gt_root.rglob("*")) == before  # input untouched
    src, dst = open_dataset(gt_root), open_dataset(out)
    assert dst.num_frames == src.num_frames and dst.num_episodes == src.num_episodes
    assert dst.features[prior_key("global")]["shape"] == (16,)
    assert dst.features[prior_key("global")]["dtype"] == "float32"
    for i in range(src.num_frames):
        a, b = src[i], dst[i]
        routed = [str(v) for v in BIMANUAL.routed_views(int(a[PATTERN_KEY]))]
        for v in VIEWS:
            mask = unpack_mask(a[mask_key(v)], H, W)
            img = _u8(a[image_key(v)])
            # the paper's 3 px contour, scaled to this 28 px image: 1 px
            expect = highlight(img, mask, contour_px=1) if v in routed else img
            assert np.array_equal(_u8(b[image_key(v)]), expect), (i, v)
            prior = np.asarray(b[prior_key(v)])
            assert prior.dtype == np.float32
            if v in routed:
                assert np.allclose(prior, patch_prior(mask, 4)) and prior.any()
            else:
                assert not prior.any()
        for key in ("observation.state", "action", "hint.box.global", mask_key("left_wrist")):
            assert np.array_equal(np.asarray(a[key]), np.asarray(b[key]))
        # NaN boxes survive (an aggregate_datasets merge turned them into unloadable nulls)
        assert np.isnan(np.asarray(b[f"hint.box.{VIEWS[-1]}"])).all()
        assert a["task"] == b["task"]
    # a second run with the same options finds the finished render
    assert render_dataset(gt_root, out, RenderOptions(grid=4), progress=False) == out
    with pytest.raises(FileExistsError, match="different render"):
        render_dataset(gt_root, out, RenderOptions(grid=8), progress=False)


def test_an_interrupted_render_resumes_after_the_last_finished_episode(
    gt_root, tmp_path, monkeypatch
):
    opts = RenderOptions(highlight=False, grid=2)
    real, calls = render_mod.render_frame, []
    monkeypatch.setattr(render_mod, "FINALIZE_EVERY_S", 0.0)  # finalise after every episode

    def crash_in_second_episode(item, *args):
        calls.append(int(item["episode_index"]))
        if calls[-1] == 1:
            raise KeyboardInterrupt
        return real(item, *args)

    monkeypatch.setattr(render_mod, "render_frame", crash_in_second_episode)
    with pytest.raises(KeyboardInterrupt):
        render_dataset(gt_root, tmp_path / "out", opts, progress=False)
    assert open_dataset(tmp_path / "out").num_episodes == 1  # the finished episode is kept
    calls.clear()
    monkeypatch.setattr(
        render_mod, "render_frame", lambda it, *a: (calls.append(1), real(it, *a))[1]
    )
    out = render_dataset(gt_root, tmp_path / "out", opts, progress=False)
    assert len(calls) == len(LABELS[1])  # only the unfinished episode
    dst, src = open_dataset(out), open_dataset(gt_root)
    assert dst.num_frames == src.num_frames and dst.num_episodes == 2
    assert np.array_equal(_u8(dst[0][image_key("global")]), _u8(src[0][image_key("global")]))
    assert json.loads((out / "meta" / "hint_render.json").read_text())["frames"] == 7
    assert not (out / "meta" / render_mod.CHECKPOINT_FILE).exists()
    with pytest.raises(FileExistsError, match="other options"):
        (out / "meta" / "hint_render.json").unlink()
        (out / "meta" / render_mod.JOB_FILE).write_text("{}")
        render_dataset(gt_root, out, opts, progress=False)


KILLED_RENDER = """
import os, signal, sys
import hint.data.render as r
src, out = sys.argv[1:3]
real_checkpoint, real_frame = r._write_checkpoint, r.render_frame
r.FINALIZE_EVERY_S = 0.0  # the first episode is finalised (a checkpoint) ...

def checkpoint(*a):
    real_checkpoint(*a)
    r.FINALIZE_EVERY_S = 1e9  # ... the second is saved but never finalised

def frame(item, *a):
    if int(item["episode_index"]) == 2:  # killed in the third: no finalize, no cleanup
        os.kill(os.getpid(), signal.SIGKILL)
    return real_frame(item, *a)

r._write_checkpoint, r.render_frame = checkpoint, frame
r.render_dataset(src, out, r.RenderOptions(grid=2), progress=False)
"""


@pytest.mark.parametrize("use_videos", [False, True], ids=["images", "videos"])
def test_a_killed_render_rolls_back_to_its_last_checkpoint(tmp_path, use_videos):
    """SIGKILL after an episode that was saved but not finalised (its files half written):
    the next run removes them, resumes after the checkpoint and gives the clean render."""
    import subprocess
    import sys

    labels = [[1, 2], [3, 4, 5], [6, 1]]
    src = write_gt_dataset(tmp_path / "in", use_videos=use_videos, labels=labels)
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-c", KILLED_RENDER, str(src), str(out)])
    assert run.returncode == -9  # really killed
    state = json.loads((out / "meta" / render_mod.CHECKPOINT_FILE).read_text())
    assert state["episodes"] == 1
    assert any(f not in state["files"] for f in dataset_files(out))  # written after it
    render_dataset(src, out, RenderOptions(grid=2), progress=False)
    clean = render_dataset(src, tmp_path / "clean", RenderOptions(grid=2), progress=False)
    # killed inside the first episode, before any checkpoint: rendered again from scratch
    first = tmp_path / "first"
    script = KILLED_RENDER.replace("== 2:  # killed", "== 0:  # killed")
    assert subprocess.run([sys.executable, "-c", script, str(src), str(first)]).returncode == -9
    assert not (first / "meta" / render_mod.CHECKPOINT_FILE).exists()
    render_dataset(src, first, RenderOptions(grid=2), progress=False)
    assert open_dataset(first).num_frames == 7
    got, want = open_dataset(out), open_dataset(clean)
    assert (got.num_episodes, got.num_frames) == (3, 7)
    assert_same_frames(got, want)


def test_clear_errors(gt_root):
    with pytest.raises(ValueError, match="outside the input"):
        render_dataset(gt_root, gt_root / "x", progress=False)
    with pytest.raises(ValueError, match="nothing to render"):
        RenderOptions(highlight=False, prior=False)
    with pytest.raises(DatasetSchemaError, match=r"hint\.mask\.left_wrist"):
        render_mod._views(hint_features(), BIMANUAL)  # images and labels, no ground truth


def test_cli_data_render(gt_root, tmp_path, capsys):
    from hint.cli import main

    out = tmp_path / "cli"
    assert (
        main(["data", "render", "--in", str(gt_root), "--out", str(out), "--prior", "--grid", "2"])
        == 0
    )
    assert "rendered prior (grid 2x2)" in capsys.readouterr().out
    dst, src = open_dataset(out), open_dataset(gt_root)
    assert dst.features[prior_key("right_wrist")]["shape"] == (4,)
    # --prior alone leaves the images as they were
    assert np.array_equal(_u8(dst[0][image_key("global")]), _u8(src[0][image_key("global")]))
    assert main(["data", "render", "--in", str(gt_root), "--out", str(gt_root / "x")]) == 2
    assert "outside the input" in capsys.readouterr().err
    # --fixed-contour: the 3 px contour at every size (what pre-2026-12-18 policies saw)
    fixed = tmp_path / "fixed"
    argv = ["data", "render", "--in", str(gt_root), "--out", str(fixed), "--highlight"]
    assert main([*argv, "--fixed-contour"]) == 0
    style = json.loads((fixed / "meta" / "hint_render.json").read_text())["job"]["options"]
    assert style["style"]["contour_px"] == 3 and style["style"]["contour_reference"] is None


def test_render_jobs_compare_what_they_draw():
    """A prior-only render draws no highlight (its style is irrelevant); a highlighted
    render recorded before the contour scaled with the image was drawn at a fixed width."""
    new = {"source": "/d", "options": RenderOptions(highlight=False, grid=8).key()}
    old = json.loads(json.dumps(new))
    old["options"]["style"].pop("contour_reference")  # a marker from before the field
    assert render_mod.same_job(old, new)
    new_h = {"source": "/d", "options": RenderOptions(grid=8).key()}
    old_h = json.loads(json.dumps(new_h))
    old_h["options"]["style"].pop("contour_reference")
    assert not render_mod.same_job(old_h, new_h)  # fixed 3 px vs scaled: other pixels
    old_h["options"]["style"]["contour_reference"] = 224
    assert render_mod.same_job(old_h, new_h)


@pytest.mark.parametrize("use_videos", [False, True], ids=["images", "videos"])
def test_episode_items_match_dataset_items(tmp_path, use_videos):
    """The per-episode reader (one forward decode per view) gives what ``dataset[i]`` gives,
    pixel for pixel, with the cameras as uint8 HxWx3."""
    from hint.data.schema import episode_items

    ds = open_dataset(write_gt_dataset(tmp_path / "in", use_videos=use_videos))
    episodes = np.asarray(ds.hf_dataset.with_format("numpy")["episode_index"])
    for ep in np.unique(episodes):
        rows = np.flatnonzero(episodes == ep)
        items = episode_items(ds, rows)
        assert len(items) == len(rows)
        for row, item in zip(rows, items, strict=True):
            ref = ds[int(row)]
            assert set(item) == set(ref)
            for key, want in ref.items():
                if key.startswith("observation.images."):
                    assert item[key].dtype == np.uint8 and item[key].shape == (H, W, 3)
                    np.testing.assert_array_equal(item[key], _u8(want))
                elif key == "task":
                    assert item[key] == want
                else:
                    np.testing.assert_array_equal(np.asarray(item[key]), np.asarray(want))
    with pytest.raises(DatasetSchemaError, match="contiguously"):
        episode_items(ds, [0, 2])
    with pytest.raises(ValueError, match="one episode"):
        episode_items(ds, np.arange(len(ds)))
