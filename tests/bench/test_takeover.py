import json
import shutil

import numpy as np
import pytest
import torch

from hint.bench.expert import ScriptedExpert, resume_plan
from hint.bench.robot import ALOHA_VIPERX
from hint.bench.scene import Scene
from hint.bench.scoring import receptacle_at
from hint.bench.takeover import PolicyDriver, Takeover
from hint.bench.tasks.sorting import SortingTask

VIEWS = ("global", "left_wrist", "right_wrist")


def build_ee_tiny_vla(root, seed=0, action_space="ee"):
    """A random tiny_vla with relative ee actions saved with its processors (the recipe's
    policy, at test size); its offsets are a few mm, so it moves the arms a little."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    from hint.data.schema import EE_POSE_KEY
    from hint.policies.tiny_vla import TinyVLAConfig, TinyVLAPolicy
    from hint.policies.tiny_vla.processor_tiny_vla import make_tiny_vla_pre_post_processors

    ee = action_space == "ee"
    feats = {
        f"observation.images.{v}": PolicyFeature(FeatureType.VISUAL, (3, 48, 48)) for v in VIEWS
    }
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (14,))
    if ee:
        feats[EE_POSE_KEY] = PolicyFeature(FeatureType.STATE, (10,))
    cfg = TinyVLAConfig(
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (10 if ee else 14,))},
        image_size=48,
        patch_size=6,
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        stem_channels=8,
        chunk_size=4,
        n_action_steps=1,
        action_space=action_space,
        relative_actions=ee,
        relative_action_steps=2,
        device="cpu",
    )
    torch.manual_seed(seed)
    policy = TinyVLAPolicy(cfg)
    stats = {
        k: {"mean": np.zeros((3, 1, 1), np.float32), "std": np.ones((3, 1, 1), np.float32)}
        for k in cfg.image_features
    }
    for k, n in (("observation.state", 14), (EE_POSE_KEY, 10)):
        stats[k] = {"mean": np.zeros(n, np.float32), "std": np.ones(n, np.float32)}
    n = cfg.action_feature.shape[0]
    stats["action"] = {"mean": np.zeros(n, np.float32), "std": np.full(n, 0.003, np.float32)}
    pre, post = make_tiny_vla_pre_post_processors(cfg, dataset_stats=stats)
    for part in (policy, pre, post):
        part.save_pretrained(root)
    return root


def _place(scene, name, xyz):
    jnt = scene.model.joint(scene.entities[name].body + "/free")
    adr = jnt.qposadr[0]
    scene.data.qpos[adr : adr + 3] = xyz
    scene.data.qvel[jnt.dofadr[0] : jnt.dofadr[0] + 6] = 0


def _run(scene, expert, steps, until=None):
    for _ in range(steps):
        st = expert.step()
        scene.apply_joint_action(st.action)
        scene.step_physics(50)
        if st.done or (until is not None and until()):
            return True
    return False


@pytest.fixture
def scene_variant():
    v = SortingTask().sample(3, "id", "easy")
    sc = Scene(ALOHA_VIPERX, v.placements)
    sc.step_physics(50)
    yield sc, v
    sc.close()


def test_resume_plan_leaves_out_sorted_items(scene_variant):
    sc, v = scene_variant
    assert resume_plan(sc, v) == (v.plan, None)
    first = v.plan[0]
    g = sc.entity_pose(first.goal)[0]
    _place(sc, first.object, [g[0], g[1], g[2] + 0.03])
    sc.step_physics(200)
    assert receptacle_at(sc, first.object) == first.goal
    assert resume_plan(sc, v) == (v.plan[1:], None)


def test_expert_takes_over_with_an_item_in_hand_and_finishes_the_plan(scene_variant):
    sc, v = scene_variant
    second = v.plan[1]
    # someone (here: an expert told to do subtask 1 first) picks up the plan's second item
    picker = ScriptedExpert(sc, v, plan=[second])
    assert _run(sc, picker, 60, until=lambda: ScriptedExpert.holds(sc, second.arm, second.object))
    # sorting's items go in any order: the held one is finished first, without letting go
    left, held = resume_plan(sc, v, order_free=True)
    assert held == second.index and left[0] is second and set(left) == set(v.plan)
    # an ordered task would not skip ahead: the expert's next free move puts it down
    assert resume_plan(sc, v, order_free=False) == (v.plan, None)
    expert = ScriptedExpert(sc, v, plan=left, held=held)
    first = expert.step()
    assert first.label == 6 and first.target == second.goal  # lift and carry, gripper closed
    assert first.ee_action[4 if second.arm == "left" else 9] == 0.0
    assert _run(sc, expert, 500)
    assert [receptacle_at(sc, s.object) for s in v.plan] == [s.goal for s in v.plan]
    assert expert.retries == {}  # it kept the grasp it was handed


def test_held_must_be_the_first_subtask(scene_variant):
    sc, v = scene_variant
    with pytest.raises(ValueError, match="first of the plan"):
        ScriptedExpert(sc, v, plan=v.plan, held=v.plan[1].index)


@pytest.mark.parametrize(
    ("kw", "err", "match"),
    [
        (dict(policy=None, steps=(5, 2)), ValueError, "lo <= hi"),
        (dict(policy="/no/such/ckpt"), FileNotFoundError, "pretrained_model"),
        (dict(switches=0), ValueError, "switches must be >= 1"),
        (dict(switches=2, expert_steps=(0, 5)), ValueError, "at least 1 step"),
        (dict(switches=2, expert_steps=(9, 5)), ValueError, "expert_steps must satisfy"),
    ],
)
def test_bad_takeover_settings_are_refused(kw, err, match):
    with pytest.raises(err, match=match):
        Takeover(**kw)


def test_switch_step_is_seeded_and_in_range():
    t = Takeover(steps=(10, 20))
    draws = [t.switch_step(s) for s in range(200)]
    assert draws == [t.switch_step(s) for s in range(200)]
    assert min(draws) == 10 and max(draws) == 20


def test_a_multi_switch_schedule_alternates_and_keeps_the_first_drive():
    one, three = Takeover(steps=(10, 20)), Takeover(steps=(10, 20), switches=3)
    for seed in range(50):
        plan = three.schedule(seed)
        assert plan == three.schedule(seed) and len(plan) == 3
        # the first drive is the one-switch episode's, so both start from the same state
        assert plan[0][0] == one.switch_step(seed) and one.schedule(seed)[0][1] is None
        assert all(10 <= d <= 20 for d, _ in plan)
        assert all(20 <= r <= 60 for _, r in plan[:-1]) and plan[-1][1] is None
    # a one-switch record is the same as one logged before switches existed
    old = {"policy": "a", "weights": "w", "steps": [10, 20]}
    assert Takeover.same_data(old, {**old, "policy": "b"})
    assert not Takeover.same_data(old, {**old, "switches": 3, "expert_steps": [20, 60]})


def test_driver_refuses_a_joint_action_policy(tmp_path):
    build_ee_tiny_vla(tmp_path / "joint", action_space="joint")
    with pytest.raises(ValueError, match="ee-action policy"):
        PolicyDriver(Takeover(str(tmp_path / "joint")))


def test_takeover_collect_records_only_the_expert_after_the_policy(tmp_path):
    from hint.bench.collect import EPISODES_FILE, CollectConfig, collect
    from hint.data.schema import EE_POSE_KEY, open_dataset

    ckpt = build_ee_tiny_vla(tmp_path / "ckpt")
    base = dict(task="sorting", setting="easy", episodes=1, seed=5, image_size=48)
    base |= dict(action_space="ee", max_steps=600)
    takeover = Takeover(str(ckpt), steps=(6, 6))
    collect(tmp_path / "plain", CollectConfig(**base), progress=False)
    collect(tmp_path / "taken", CollectConfig(**base, takeover=takeover), progress=False)
    rec = json.loads((tmp_path / "taken" / "meta" / EPISODES_FILE).read_text().splitlines()[0])
    assert rec["written"] and rec["score"]["full_success"]
    assert rec["policy_prefix"] == {"steps": 6, "cycles": 0, "left": [0, 1, 2, 3], "held": None}
    assert rec["takeover"]["policy"] == str(ckpt) and len(rec["takeover"]["weights"]) == 16
    plain, taken = open_dataset(tmp_path / "plain"), open_dataset(tmp_path / "taken")
    assert len(taken) == rec["frames"] and rec["frames"] + 6 <= 600
    # the first recorded frame is where the policy left the arms, not the reset pose
    moved = taken[0][EE_POSE_KEY] - plain[0][EE_POSE_KEY]
    assert float(moved.abs().max()) > 1e-3
    # and the expert's first label plans from there: the hand's own pose, gripper open
    assert torch.allclose(
        taken[0]["action"][[0, 1, 5, 6]], taken[0][EE_POSE_KEY][[0, 1, 5, 6]], atol=0.02
    )
    # the same weights from another folder resume it; other weights would mix two policies
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(ckpt, elsewhere)
    more = CollectConfig(**(base | dict(episodes=1)), takeover=Takeover(str(elsewhere), (6, 6)))
    assert collect(tmp_path / "taken", more, progress=False)["episodes"] == 1
    other = build_ee_tiny_vla(tmp_path / "other", seed=1)
    again = CollectConfig(**(base | dict(episodes=2)), takeover=Takeover(str(other), (6, 6)))
    with pytest.raises(ValueError, match="takeover"):
        collect(tmp_path / "taken", again, progress=False)


def test_multi_switch_collect_writes_one_dataset_episode_per_expert_segment(tmp_path):
    from hint.bench.collect import CollectConfig, collect, read_episode_log
    from hint.data.schema import EE_POSE_KEY, open_dataset

    ckpt = build_ee_tiny_vla(tmp_path / "ckpt")
    base = dict(task="sorting", setting="easy", episodes=1, seed=5, image_size=48)
    base |= dict(action_space="ee", max_steps=600)
    takeover = Takeover(str(ckpt), steps=(6, 6), switches=3, expert_steps=(15, 15))
    root = tmp_path / "taken"
    assert collect(root, CollectConfig(**base, takeover=takeover), progress=False)["episodes"] == 1
    (rec,) = read_episode_log(root)
    assert rec["written"] and rec["score"]["full_success"]
    assert [d["steps"] for d in rec["policy_drives"]] == [6, 6, 6]
    assert rec["policy_prefix"] == rec["policy_drives"][0]
    assert rec["takeover"]["switches"] == 3 and rec["takeover"]["expert_steps"] == [15, 15]
    # two 15-step segments between the drives, then the expert to the end of the task
    segs = rec["segments"]
    assert segs[:2] == [15, 15] and len(segs) == 3 and sum(segs) == rec["frames"]
    ds = open_dataset(root)
    assert ds.meta.total_episodes == 3 and len(ds) == rec["frames"]
    # each segment starts where the policy left the arms, not where the expert stopped
    for k in (1, 2):
        start = int(ds.meta.episodes[k]["dataset_from_index"])
        jump = ds[start][EE_POSE_KEY] - ds[start - 1][EE_POSE_KEY]
        assert float(jump.abs().max()) > 1e-3
        assert int(ds[start]["episode_index"]) == k and int(ds[start]["frame_index"]) == 0
    # resuming counts rollouts (log) against dataset episodes (segments); a one-switch
    # takeover would mix two kinds of data
    more = CollectConfig(**(base | dict(episodes=2)), takeover=takeover)
    assert collect(root, more, progress=False)["episodes"] == 2
    log = read_episode_log(root)
    assert log[-1]["episode_index"] == 3
    assert open_dataset(root).meta.total_episodes == 3 + len(log[-1]["segments"])
    single = CollectConfig(**(base | dict(episodes=3)), takeover=Takeover(str(ckpt), (6, 6)))
    with pytest.raises(ValueError, match="takeover"):
        collect(root, single, progress=False)


def test_collect_cli_refuses_switches_without_a_policy(tmp_path):
    from hint.cli import main

    argv = ["bench", "collect", "--task", "sorting", "--episodes", "1", "--out", str(tmp_path)]
    with pytest.raises(SystemExit, match="needs --takeover-policy"):
        main([*argv, "--takeover-switches", "3"])
    with pytest.raises(SystemExit, match="expert_steps"):
        main([*argv, "--takeover-policy", str(tmp_path), "--takeover-switches", "2",
              "--takeover-expert-steps", "9", "5"])  # fmt: skip
    assert not any(tmp_path.iterdir())  # nothing written


def test_recovery_weighting_draws_the_first_frames_after_each_takeover_more_often(tmp_path):
    """`hint train-policy --recovery-weight`: a takeover set is recognised from its collect
    log (also through a render of it), and the first frames of each of its expert segments
    get the weight in training."""
    from hint.bench.collect import CollectConfig, collect, read_episode_log
    from hint.data.render import RenderOptions, render_dataset
    from hint.data.schema import DatasetSchemaError
    from hint.policies.tiny_vla.data import build_cache, inspect_dataset, recovery_weights
    from hint.policies.tiny_vla.train import TrainConfig, train_tiny_vla

    ckpt = build_ee_tiny_vla(tmp_path / "ckpt")
    base = dict(task="sorting", setting="easy", episodes=1, seed=5, image_size=48)
    base |= dict(action_space="ee", max_steps=600)
    takeover = Takeover(str(ckpt), steps=(6, 6), switches=3, expert_steps=(15, 15))
    taken = tmp_path / "taken"
    collect(taken, CollectConfig(**base, takeover=takeover), progress=False)
    segs = read_episode_log(taken)[0]["segments"]
    prior = RenderOptions(highlight=False, prior=True, grid=8)
    rendered = render_dataset(taken, tmp_path / "taken.prior", prior, progress=False)
    assert inspect_dataset(taken).takeover and inspect_dataset(rendered).takeover

    cache = build_cache(inspect_dataset(rendered), tmp_path / "cache", 48, progress=False)
    w = recovery_weights(cache.episode_end, True, 10, 4.0)
    # each segment's first 10 frames (the expert's answer to where the policy left the arms)
    heads = np.concatenate([np.arange(s) < 10 for s in segs])
    assert np.array_equal(w == 4.0, heads) and np.all(w[~heads] == 1.0)
    assert recovery_weights(cache.episode_end, False, 10, 4.0).tolist() == [1.0] * len(w)

    small = dict(image_size=48, patch_size=6, chunk_size=4, n_action_steps=2, dim_model=32)
    small |= dict(n_heads=2, dim_feedforward=64, stem_channels=8, n_vision_layers=1)
    small |= dict(n_policy_layers=1, batch_size=8, warmup_steps=1, save_every=1000)
    tc = TrainConfig(variant="base", steps=2, recovery_weight=4.0, **small)
    m = train_tiny_vla(rendered, tmp_path / "run", tc, cache=tmp_path / "cache", progress=False)
    k = int(heads.sum())
    assert m["recovery_share"] == pytest.approx(4.0 * k / (len(w) + 3.0 * k), abs=1e-4)
    # a render whose source (holding the collect log) is gone cannot be weighted
    shutil.move(taken, tmp_path / "moved")
    assert inspect_dataset(rendered).takeover is None
    with pytest.raises(DatasetSchemaError, match="cannot tell"):
        train_tiny_vla(rendered, tmp_path / "run2", tc, cache=tmp_path / "cache", progress=False)
