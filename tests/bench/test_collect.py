import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from hint.bench.collect import EPISODES_FILE, CollectConfig, collect
from hint.bench.expert import ExpertConfig
from hint.data.schema import ENTITIES_FILE, box_key, mask_key, unpack_mask, video_backend

sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
from dataset_asserts import assert_same_frames


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench") / "spell"
    cfg = CollectConfig(task="spelling", split="id", episodes=1, seed=0, image_size=64)
    summary = collect(root, cfg, progress=False)
    return root, cfg, summary


def test_dataset_round_trip_through_lerobot(collected):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, _, summary = collected
    assert summary["episodes"] == 1
    ds = LeRobotDataset("local/spell", root=root, video_backend=video_backend())
    assert ds.num_episodes == 1 and ds.num_frames > 100
    for key in ("observation.images.global", "observation.state", "observation.effort", "action"):
        assert key in ds.features
    hf = ds.hf_dataset.with_format("numpy")
    labels = np.asarray(hf["hint.pattern"]).reshape(-1)
    assert labels[0] == 1 and set(labels) <= {1, 2, 3, 6} and 6 in labels
    subtasks = np.asarray(hf["hint.subtask"]).reshape(-1)
    assert np.all(np.diff(subtasks) >= 0) and subtasks.max() == 3  # 3 letters, then "done"
    entities = json.loads((root / "meta" / ENTITIES_FILE).read_text())
    targets = {entities[str(t)] for t in np.asarray(hf["hint.target"]).reshape(-1) if t >= 0}
    word = json.loads((root / "meta" / EPISODES_FILE).read_text().splitlines()[0])["variant"][
        "plan"
    ]
    assert {s["object"] for s in word} | {s["goal"] for s in word} == targets

    # a frame where the target is visible overhead: the box is the mask's tight box
    boxes = np.asarray(hf[box_key("global")])
    row = int(np.flatnonzero(np.isfinite(boxes[:, 0]))[10])
    frame = ds[row]
    mask = unpack_mask(frame[mask_key("global")], 64, 64)
    ys, xs = np.nonzero(mask)
    np.testing.assert_allclose(boxes[row], [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1])
    assert frame["observation.images.global"].shape == (3, 64, 64)
    assert frame["task"].startswith(("Spell", "Use", "Put", "Arrange", "Write"))


@pytest.fixture(scope="module")
def collected_ee(collected, tmp_path_factory):
    _, cfg, _ = collected
    root = tmp_path_factory.mktemp("bench_ee") / "spell"
    collect(root, CollectConfig(**(cfg.__dict__ | {"action_space": "ee"})), progress=False)
    return root


def test_ee_action_space_stores_the_expert_ee_command(collected, collected_ee):
    from hint.bench.collect import action_space_of
    from hint.data.schema import open_dataset

    joint_root, cfg, _ = collected
    root = collected_ee
    ee, joint = open_dataset(root), open_dataset(joint_root)
    names = ee.features["action"]["names"]
    assert ee.features["action"]["shape"] == (10,) and names[:5] == [
        "left_x",
        "left_y",
        "left_z",
        "left_yaw",
        "left_gripper",
    ]
    assert action_space_of(ee.features) == "ee" and action_space_of(joint.features) == "joint"
    a_ee = np.asarray(ee.hf_dataset.with_format("numpy")["action"])
    a_joint = np.asarray(joint.hf_dataset.with_format("numpy")["action"])
    # the same seed, the same expert run: the grippers agree, the arm values are ee poses
    assert a_ee.shape == (a_joint.shape[0], 10)
    np.testing.assert_array_equal(a_ee[:, [4, 9]], a_joint[:, [6, 13]])
    assert np.all(np.abs(a_ee[:, [0, 1, 2, 5, 6, 7]]) < 2.0)  # metres in the workspace
    # the measured ee pose (both datasets have it) trails the ee command by one step
    assert ee.features["observation.ee_pose"]["names"] == names
    pose = np.asarray(ee.hf_dataset.with_format("numpy")["observation.ee_pose"])
    lag = np.abs(pose[1:, [0, 1, 2, 5, 6, 7]] - a_ee[:-1, [0, 1, 2, 5, 6, 7]])
    assert np.median(lag) < 0.005
    with pytest.raises(ValueError, match="stores ee actions"):
        collect(root, cfg, progress=False)


def test_replaying_the_stored_ee_actions_reproduces_the_episode(collected_ee):
    """A policy acting in the ee space gets the expert's own motion from the expert's
    recorded actions: the env's IK path executes them as the collection did (to the IK's
    tolerance), so a closed-loop failure is the policy's, not the action interface's."""
    from hint.bench.env import HintBenchEnv
    from hint.data.schema import open_dataset

    hf = open_dataset(collected_ee).hf_dataset.with_format("numpy")
    actions, poses = np.asarray(hf["action"]), np.asarray(hf["observation.ee_pose"])
    record = json.loads((collected_ee / "meta" / EPISODES_FILE).read_text().splitlines()[0])
    env = HintBenchEnv(task="spelling", split="id", action_space="ee", image_size=64)
    obs, _ = env.reset(seed=record["seed"])
    drift = []
    try:
        for t, action in enumerate(actions):
            drift.append(np.abs(obs["ee_pose"] - poses[t])[[0, 1, 2, 5, 6, 7]].max())
            obs, *_ = env.step(action)
        score = env.judge.score().as_dict()
    finally:
        env.close()
    # the collection ran the expert's joint command, the replay its ee command through the
    # IK: the two agree to the IK's tolerance, far below a centimetre
    assert max(drift) < 1e-3, f"the replayed ee pose drifted {max(drift) * 1e3:.2f} mm"
    assert score["credits"] == record["score"]["credits"] and score["full_success"]


def test_rerun_resumes_without_rewriting(collected):
    root, cfg, _ = collected
    again = collect(root, cfg, progress=False)
    assert again["episodes"] == 1 and again["failed_this_run"] == 0
    assert len((root / "meta" / EPISODES_FILE).read_text().splitlines()) == 1


def test_refuses_to_mix_tasks_when_resuming(collected):
    root, _, _ = collected
    with pytest.raises(ValueError, match="would mix them"):
        collect(root, CollectConfig(task="sorting", episodes=2, image_size=64), progress=False)


def test_refuses_a_foreign_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not a HINT-Bench dataset"):
        collect(tmp_path, CollectConfig(episodes=1), progress=False)


def test_failed_first_runs_are_logged_once_the_dataset_exists(tmp_path, monkeypatch):
    import hint.bench.collect as collect_mod

    real, calls = collect_mod.record_episode, []

    def fail_first(env, seed, *rest):
        calls.append(seed)
        segments, success, info = real(env, seed, *rest)
        return segments, success and len(calls) > 1, info

    monkeypatch.setattr(collect_mod, "record_episode", fail_first)
    root = tmp_path / "ds"
    s = collect(
        root, CollectConfig(task="spelling", episodes=1, seed=4, image_size=48), progress=False
    )
    assert s == {"episodes": 1, "failed_this_run": 1, "root": str(root)}
    log = [json.loads(x) for x in (root / "meta" / EPISODES_FILE).read_text().splitlines()]
    assert [(r["seed"], r["written"]) for r in log] == [(4, False), (5, True)]


def test_an_explicit_seed_list_is_tried_in_order_once_each(tmp_path, monkeypatch, capsys):
    import hint.bench.collect as collect_mod

    real, calls = collect_mod.record_episode, []

    def fail_seed_7(env, seed, *rest):
        calls.append(seed)
        segments, success, info = real(env, seed, *rest)
        return segments, success and seed != 7, info  # 7 fails: skipped, not replaced by 8

    monkeypatch.setattr(collect_mod, "record_episode", fail_seed_7)
    root = tmp_path / "ds"
    cfg = CollectConfig(task="spelling", episodes=2, seeds=(7, 3), image_size=48)
    s = collect(root, cfg, progress=False)
    assert calls == [7, 3] and s["episodes"] == 1 and s["failed_this_run"] == 1
    assert "all 2 given seeds tried; 1 of the 2 episodes" in capsys.readouterr().out
    log = [json.loads(x) for x in (root / "meta" / EPISODES_FILE).read_text().splitlines()]
    assert [(r["seed"], r["written"]) for r in log] == [(7, False), (3, True)]
    # resuming with the same list tries nothing new; another list would mix scenes
    assert collect(root, cfg, progress=False)["failed_this_run"] == 0 and calls == [7, 3]
    with pytest.raises(ValueError, match="do not start the given list"):
        collect(root, CollectConfig(task="spelling", episodes=2, seeds=(3, 7), image_size=48))


def test_bad_seed_lists_are_refused():
    with pytest.raises(ValueError, match="empty"):
        CollectConfig(seeds=())
    with pytest.raises(ValueError, match="repeats a seed"):
        CollectConfig(seeds=(1, 2, 1))


def test_the_command_line_takes_a_seed_list(tmp_path, monkeypatch, capsys):
    import hint.bench.collect as collect_mod
    from hint.cli import main

    seen, workers_seen = [], []

    def fake_collect(out, cfg, progress=True, workers=1):  # records the config only
        seen.append(cfg)
        workers_seen.append(workers)
        return {"episodes": 0, "failed_this_run": 0, "root": str(out)}

    monkeypatch.setattr(collect_mod, "collect", fake_collect)
    out = str(tmp_path / "ds")
    assert main(["bench", "collect", "--task", "sorting", "--seeds", "5", "9", "--out", out]) == 0
    assert seen[-1].seeds == (5, 9) and seen[-1].episodes == 2  # every seed by default
    main(
        [
            "bench",
            "collect",
            "--task",
            "sorting",
            "--seeds",
            "5",
            "9",
            "--episodes",
            "1",
            "--out",
            out,
        ]
    )
    assert seen[-1].episodes == 1
    assert main(["bench", "collect", "--task", "sorting", "--out", out]) == 0
    assert seen[-1].seeds is None and seen[-1].episodes == 10 and workers_seen[-1] == 1
    assert main(["bench", "collect", "--task", "sorting", "--out", out, "--workers", "2"]) == 0
    assert workers_seen[-1] == 2
    with pytest.raises(SystemExit, match="--workers must be >= 1"):
        main(["bench", "collect", "--task", "sorting", "--out", out, "--workers", "0"])
    with pytest.raises(SystemExit):  # one or the other
        main(["bench", "collect", "--task", "sorting", "--seed", "3", "--seeds", "1", "--out", out])
    assert "not allowed with argument --seed" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="repeats a seed"):
        main(["bench", "collect", "--task", "sorting", "--seeds", "1", "1", "--out", out])


def test_parallel_workers_write_the_serial_episodes(collected, tmp_path, capfd):
    """Two simulation workers: the same seeds, records and frames as a serial collect
    (each run depends on its seed alone); the seed simulated ahead is not logged."""
    from hint.data.schema import open_dataset

    serial_root, cfg, _ = collected
    root = tmp_path / "par"
    capfd.readouterr()
    summary = collect(root, CollectConfig(**(cfg.__dict__ | {"episodes": 2})), False, workers=2)
    assert summary["episodes"] == 2
    # the workers close their renderers before EGL goes: no tracebacks at their exit
    assert "EGLError" not in capfd.readouterr().err
    log = [json.loads(x) for x in (root / "meta" / EPISODES_FILE).read_text().splitlines()]
    serial = [
        json.loads(x) for x in (serial_root / "meta" / EPISODES_FILE).read_text().splitlines()
    ]
    assert [r["seed"] for r in log] == [0, 1]
    assert log[0] == serial[0]
    got, want = open_dataset(root), open_dataset(serial_root)
    rows = np.flatnonzero(np.asarray(got.hf_dataset.with_format("numpy")["episode_index"]) == 0)
    assert len(rows) == len(want)
    for i in (0, len(want) // 2, len(want) - 1):
        a, b = got[int(rows[i])], want[i]
        for key in b:
            if key == "task":
                assert a[key] == b[key]
            elif key != "index":
                np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)
    with pytest.raises(ValueError, match="workers"):
        collect(tmp_path / "x", cfg, False, workers=0)


# The writer under test, not the expert: every seed gets the env reset to it (its log
# record is its own) and the frames of one real episode of seed 0, cut to 4 frames.
SHORT_RECORDER = """
import pickle
import hint.bench.collect as c

def short_recorder(episode_file):
    segments, info = pickle.loads(open(episode_file, "rb").read())

    def record(env, seed, *rest):
        env.reset(seed=seed)
        return [[dict(x) for x in f] for f in segments], True, info  # add_frame pops keys

    return record
"""

# A 3-episode collect killed with SIGKILL when asked for its call KILL_AT (0-based),
# finalising after every episode until the checkpoint of FINALIZE_UNTIL episodes.
KILLED_COLLECT = (
    SHORT_RECORDER
    + """
import os, signal, sys
root, episode_file, kill_at, finalize_until = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:])
recorded, real_checkpoint, calls = short_recorder(episode_file), c.checkpoint.write_checkpoint, []

def record(env, seed, *rest):
    calls.append(seed)
    if len(calls) == kill_at + 1:  # no finalize, no clean-up
        os.kill(os.getpid(), signal.SIGKILL)
    return recorded(env, seed, *rest)

def checkpoint(root, name, episodes, *rest):
    real_checkpoint(root, name, episodes, *rest)
    c.FINALIZE_EVERY_S = 0.0 if episodes < finalize_until else 1e9

c.record_episode, c.checkpoint.write_checkpoint = record, checkpoint
c.FINALIZE_EVERY_S = 0.0 if finalize_until > 0 else 1e9
c.collect(root, c.CollectConfig(task="spelling", episodes=3, seed=0, image_size=48), False)
"""
)


@pytest.fixture(scope="module")
def short_episode(tmp_path_factory):
    """One real spelling episode at 48 px, cut to 4 frames, pickled; and a clean
    3-episode collect of it."""
    import pickle

    import hint.bench.collect as collect_mod
    from hint.bench.action_noise import ActionNoise

    cfg = CollectConfig(task="spelling", episodes=3, seed=0, image_size=48)
    env = collect_mod._make_env(cfg)
    segments, _, info = collect_mod.record_episode(env, 0, "joint", ActionNoise(), None)
    env.close()
    path = tmp_path_factory.mktemp("short") / "episode.pkl"
    path.write_bytes(pickle.dumps(([f[:4] for f in segments], info)))
    scope: dict = {}
    exec(SHORT_RECORDER, scope)
    record = scope["short_recorder"](path)
    clean = path.parent / "clean"
    real = collect_mod.record_episode
    collect_mod.record_episode = record
    try:
        collect(clean, cfg, progress=False)
    finally:
        collect_mod.record_episode = real
    return path, record, cfg, clean


@pytest.mark.parametrize(
    "kill_at, finalize_until, kept",
    [(2, 1, 1), (1, -1, 0), (1, -1, 1)],
    ids=["after-a-finalize", "before-the-first", "reopened-before-its-first"],
)
def test_a_killed_collect_rolls_back_and_resumes(
    tmp_path, monkeypatch, short_episode, kill_at, finalize_until, kept
):
    """SIGKILL with episodes saved but not finalised: the next run rolls back to the
    last checkpoint (the one written when the dataset was created or reopened, if no
    finalize came after), resumes, and gives the dataset and log of a clean collect."""
    import subprocess
    import sys

    import hint.bench.collect as collect_mod
    from hint.data.checkpoint import dataset_files
    from hint.data.schema import open_dataset

    episode_file, record, cfg, clean = short_episode
    monkeypatch.setattr(collect_mod, "record_episode", record)
    root = tmp_path / "killed"
    if kept == 1 and finalize_until < 0:  # a finished one-episode dataset, reopened
        collect(root, CollectConfig(**(cfg.__dict__ | {"episodes": 1})), progress=False)
        assert not (root / "meta" / collect_mod.CHECKPOINT_FILE).exists()
    args = [str(root), str(episode_file), str(kill_at), str(finalize_until)]
    assert subprocess.run([sys.executable, "-c", KILLED_COLLECT, *args]).returncode == -9
    state = json.loads((root / "meta" / collect_mod.CHECKPOINT_FILE).read_text())
    assert state["episodes"] == kept
    assert any(f not in state["files"] for f in dataset_files(root))  # written after it
    assert collect(root, cfg, progress=False)["episodes"] == 3
    assert not (root / "meta" / collect_mod.CHECKPOINT_FILE).exists()
    log, want_log = ((r / "meta" / EPISODES_FILE).read_text().splitlines() for r in (root, clean))
    assert log == want_log
    got, want = open_dataset(root), open_dataset(clean)
    assert (got.num_episodes, got.num_frames) == (want.num_episodes, want.num_frames) == (3, 12)
    assert_same_frames(got, want)


def test_expert_align_is_logged_and_never_mixed(tmp_path):
    root = tmp_path / "peg"
    cfg = CollectConfig(task="peg", episodes=1, image_size=32, expert=ExpertConfig(align_s=0.5))
    collect(root, cfg, progress=False)
    (rec,) = [json.loads(x) for x in (root / "meta" / EPISODES_FILE).read_text().splitlines()]
    assert rec["expert"] == {"align_s": 0.5, "square_grip": False, "round_grip": False}
    assert rec["written"]
    with pytest.raises(ValueError, match=r"expert \{'align_s': 0.5.*would mix them"):
        collect(root, CollectConfig(task="peg", episodes=2, image_size=32), progress=False)
    square = CollectConfig(
        task="peg", episodes=2, image_size=32, expert=ExpertConfig(align_s=0.5, square_grip=True)
    )
    with pytest.raises(ValueError, match=r"'square_grip': True.*would mix them"):
        collect(root, square, progress=False)
    round_ = dataclasses.replace(square, expert=ExpertConfig(align_s=0.5, round_grip=True))
    with pytest.raises(ValueError, match=r"'round_grip': True.*would mix them"):
        collect(root, round_, progress=False)
    with pytest.raises(ValueError, match="between 0 and 3 seconds"):
        CollectConfig(task="peg", expert=ExpertConfig(align_s=-1.0))
