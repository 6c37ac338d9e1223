"""A tiny end-to-end training run on a LeRobotDataset written in the test."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from hint.data.schema import DatasetSchemaError, hint_features, open_dataset, read_episodes
from hint.patterns.dataset import RouterSamples, history_rows, load_router_frames
from hint.patterns.evaluate import evaluate_router
from hint.patterns.router import PatternRouter, RouterConfig
from hint.patterns.train import TrainConfig, class_weights, lr_at, split_episodes, train_router
from hint.patterns.vocabulary import BIMANUAL

SMALL = RouterConfig(image_size=(48, 64))


def test_split_is_by_episode_and_deterministic():
    train, val = split_episodes(list(range(20)), 0.1, seed=0)
    assert len(val) == 2 and not set(train) & set(val)
    assert sorted(train + val) == list(range(20))
    assert split_episodes(list(range(20)), 0.1, seed=0) == (train, val)
    assert split_episodes([3], 0.1) == ([3], [])


def test_schedule_and_weights():
    assert lr_at(0, 100, 10, 1e-3, 1e-6) == pytest.approx(1e-4)
    assert lr_at(9, 100, 10, 1e-3, 1e-6) == pytest.approx(1e-3)
    assert lr_at(100, 100, 10, 1e-3, 1e-6) == pytest.approx(1e-6)
    w = class_weights(np.array([1, 1, 1, 2]), 6, "inverse_frequency")
    assert w[0] < w[1] and w[2] == 0
    assert (w[np.array([1, 1, 1, 2]) - 1]).mean() == pytest.approx(1.0)


def test_frames_and_history_windows(synth_dataset, synth_frames, tmp_path):
    frames = synth_frames
    assert frames.images.shape == (synth_dataset.num_frames, 3, 3, 48, 64)
    assert frames.images.dtype == np.uint8
    hist = history_rows(frames, 12)
    start = frames.episode_rows(frames.episodes[1])[0]
    assert (hist[start] == start).all()  # frame 0 repeats itself
    assert hist[start + 3].tolist() == [start] * 9 + [start + 1, start + 2, start + 3]
    sample = RouterSamples(frames, np.array([start + 3]), 12)[0]
    assert sample["state"].shape == (12, 14) and 0 <= int(sample["label"]) < 6
    # a subset of episodes decodes only those, cached to a memory map and reused
    sub = load_router_frames(
        synth_dataset, BIMANUAL, (48, 64), cache=tmp_path / "c", episodes=[1, 4], progress=False
    )
    assert sub.episodes == [1, 4] and isinstance(sub.images, np.memmap)
    np.testing.assert_array_equal(
        sub.images[: len(frames.episode_rows(1))], frames.images[frames.episode_rows(1)]
    )
    stamp = (tmp_path / "c" / "images.npy").stat().st_mtime_ns
    again = load_router_frames(
        synth_dataset, BIMANUAL, (48, 64), cache=tmp_path / "c", episodes=[1, 4], progress=False
    )
    np.testing.assert_array_equal(again.images, sub.images)
    assert (tmp_path / "c" / "images.npy").stat().st_mtime_ns == stamp  # not re-decoded
    with pytest.raises(ValueError, match="not in the dataset"):
        load_router_frames(synth_dataset, BIMANUAL, episodes=[99], progress=False)


def test_tiny_training_run_beats_chance(synth_dataset, synth_frames, tmp_path):
    frames = synth_frames
    cfg = TrainConfig(
        epochs=2, warmup_epochs=1, lr=2e-3, min_lr=1e-4, batch_size=32, val_fraction=0.2, seed=0
    )
    result = train_router(synth_dataset, tmp_path, SMALL, cfg, frames=frames, progress=False)
    assert (tmp_path / "checkpoint" / "model.safetensors").is_file()
    assert (tmp_path / "loss.png").is_file()
    log = json.loads((tmp_path / "train_log.json").read_text())
    assert log["history"][-1]["loss"] < log["history"][0]["loss"]

    model = PatternRouter.from_pretrained(result.checkpoint)
    assert model.config.metadata["val_episodes"] == result.val_episodes
    # one set: its root and its own episode ids, as before joint training existed
    assert model.config.metadata["dataset"] == str(synth_dataset.root)
    assert model.config.metadata["datasets"][0]["val_episodes"] == result.val_episodes
    report = evaluate_router(model, frames, result.val_episodes, progress=False)
    val_labels = frames.labels[np.isin(frames.episode, result.val_episodes)]
    majority = np.bincount(val_labels).max() / len(val_labels)
    assert report["frame_accuracy"] > majority + 0.1, (report["frame_accuracy"], majority)
    assert report["switch"]["boundaries"] > 0
    assert 0.0 <= report["progress_mae"] < 0.5


def _write(root, frames_per_ep, *, nan_at=None, with_effort=True, labels=None):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = hint_features((16, 16), use_videos=False)
    if not with_effort:
        features.pop("observation.effort")
    ds = LeRobotDataset.create("local/bad", fps=10, features=features, root=root, use_videos=False)
    for t in range(frames_per_ep):
        frame = {k: np.zeros((16, 16, 3), np.uint8) for k in features if "images" in k}
        state = np.zeros(14, np.float32)
        if nan_at == t:
            state[3] = np.nan
        frame["observation.state"] = state
        if with_effort:
            frame["observation.effort"] = np.zeros(14, np.float32)
        frame["action"] = np.zeros(14, np.float32)
        frame["hint.pattern"] = np.array([labels[t] if labels else 1], np.int64)
        frame["task"] = "t"
        ds.add_frame(frame)
    ds.save_episode()
    ds.finalize()
    return open_dataset(root)


def test_bad_datasets_give_clear_errors(tmp_path):
    with pytest.raises(DatasetSchemaError, match="not a LeRobotDataset v3 folder"):
        open_dataset(tmp_path)
    ds = _write(tmp_path / "nan", 5, nan_at=2)
    with pytest.raises(
        DatasetSchemaError, match=r"episode 0: 'observation\.state' has NaN/inf at frame 2 dim 3"
    ):
        read_episodes(ds)
    ds = _write(tmp_path / "noeffort", 3, with_effort=False)
    with pytest.raises(DatasetSchemaError, match=r"missing \['observation.effort'\]"):
        load_router_frames(ds, BIMANUAL, progress=False)
    with pytest.raises(DatasetSchemaError, match=r"missing \['observation.effort'\]"):
        train_router(ds, tmp_path / "run", SMALL, progress=False)
    ds = _write(tmp_path / "badlabel", 3, labels=[1, 7, 1])
    with pytest.raises(ValueError, match="frame 1 has unknown pattern label 7"):
        read_episodes(ds)


def test_training_rejects_missing_cuda(synth_dataset, tmp_path):
    if torch.cuda.is_available():
        pytest.skip("machine has CUDA")
    with pytest.raises(RuntimeError, match="no CUDA device"):
        train_router(synth_dataset, tmp_path, SMALL, TrainConfig(device="cuda"), progress=False)


def test_one_router_trains_on_several_sets_each_split_on_its_own(
    synth_dataset, synth_frames, tmp_path
):
    """The paper's joint router: two data sets (a second synthetic one, 4 episodes, other
    seed) train one checkpoint; episode ids never collide, every set holds out episodes
    of its own, and `router eval` finds a set's held-out episodes by its folder."""
    from hint.data.synthetic import SynthConfig, write_synthetic_dataset
    from hint.patterns.dataset import StackedImages, concat_frames
    from hint.patterns.evaluate import held_out_episodes

    other_root = tmp_path / "other"
    write_synthetic_dataset(
        other_root,
        SynthConfig(episodes=4, image_size=(60, 80), seed=11),
        use_videos=False,
        progress=False,
    )
    other = open_dataset(other_root)
    a, b = synth_frames, load_router_frames(other, BIMANUAL, (48, 64), progress=False)
    joint, offsets = concat_frames([a, b])
    assert offsets == [0, 10] and isinstance(joint.images, StackedImages)
    assert joint.episodes == list(range(14)) and len(joint) == len(a) + len(b)
    row = len(a) + 5  # a row of the second set reads that set's frame
    np.testing.assert_array_equal(joint.images[row], b.images[5])
    np.testing.assert_array_equal(joint.images[-1], b.images[-1])
    assert joint.episode[row] == 10 + b.episode[5] and joint.frame[row] == b.frame[5]
    # a history window never reaches into the previous set's last episode
    assert history_rows(joint, 12)[len(a)].tolist() == [len(a)] * 12
    with pytest.raises(IndexError, match="out of range"):
        joint.images[len(joint)]

    cfg = TrainConfig(epochs=1, warmup_epochs=0, batch_size=32, val_fraction=0.25, max_steps=2)
    result = train_router(
        [synth_dataset, other], tmp_path / "run", SMALL, cfg, frames=[a, b], progress=False
    )
    meta = PatternRouter.from_pretrained(result.checkpoint).config.metadata
    sets = meta["datasets"]
    assert [s["root"] for s in sets] == [str(synth_dataset.root), str(other.root)]
    for s, n in zip(sets, (10, 4), strict=True):
        assert sorted(s["train_episodes"] + s["val_episodes"]) == list(range(n))
        assert s["val_episodes"]  # every set is validated
    assert result.val_episodes == sets[0]["val_episodes"] + [
        10 + e for e in sets[1]["val_episodes"]
    ]
    log = json.loads((tmp_path / "run" / "train_log.json").read_text())
    assert [d["frames"] for d in log["datasets"]] == [len(a), len(b)]
    assert log["train_frames"] + log["val_frames"] == len(a) + len(b)
    assert held_out_episodes(meta, other_root) == (sets[1]["val_episodes"], None)
    with pytest.raises(ValueError, match="holds out no episodes of it"):
        held_out_episodes(meta, tmp_path / "elsewhere")
    # a checkpoint of one set (or from before joint training: no "datasets") elsewhere
    legacy = {"dataset": str(other_root), "val_episodes": [2]}
    eps, note = held_out_episodes(legacy, tmp_path / "elsewhere")
    assert eps == [2] and "may not be held out here" in note
    assert held_out_episodes(legacy, other_root) == ([2], None)
    # sets of different robots cannot share a router
    small = _write(tmp_path / "small", 3)
    features = dict(small.features)
    features["observation.state"] = {**features["observation.state"], "shape": (6,)}
    odd = SimpleNamespace(root=tmp_path / "odd", features=features)  # checked before reading
    with pytest.raises(ValueError, match="differ in \\(state, effort\\) size"):
        train_router([small, odd], tmp_path / "bad", SMALL, cfg, progress=False)
    with pytest.raises(ValueError, match="1 sets of frames for 2 data sets"):
        train_router([synth_dataset, other], tmp_path / "x", SMALL, cfg, frames=a, progress=False)
