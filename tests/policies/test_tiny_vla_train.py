"""tiny_vla training on small real LeRobot datasets with HINT ground truth, every variant."""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from hint.data.render import RenderOptions, render_dataset
from hint.data.schema import TARGET_XY_KEY, DatasetSchemaError
from hint.policies.tiny_vla.data import FrameCache, target_centres
from hint.policies.tiny_vla.train import TrainConfig, lr_factor, noisy_state, train_tiny_vla

sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
from test_render import write_gt_dataset

sys.path.insert(0, str(Path(__file__).parent))
from tiny_vla_helpers import SMALL_TRAIN

SMALL = SMALL_TRAIN


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("tinyvla")
    raw = write_gt_dataset(root / "raw")
    out = {"base": raw}
    for name, opts in {
        "highlight": RenderOptions(highlight=True, prior=False, grid=8),
        "attention": RenderOptions(highlight=False, prior=True, grid=8),
        "hint": RenderOptions(highlight=True, prior=True, grid=8),
    }.items():
        out[name] = render_dataset(raw, root / name, opts, progress=False)
    return out


@pytest.mark.parametrize("variant", ["base", "highlight", "attention", "hint"])
def test_each_variant_overfits_one_batch_and_saves_a_loadable_policy(datasets, variant, tmp_path):
    from hint.runtime.policy import LeRobotPolicy

    tc = TrainConfig(variant=variant, steps=40, overfit=True, lr=1e-2, **SMALL)
    m = train_tiny_vla(datasets[variant], tmp_path / "run", tc, progress=False)
    hist = torch.load(
        tmp_path / "run/checkpoints/last/training_state/optimizer.pt", weights_only=True
    )["history"]
    losses = [h[1] for h in hist]
    assert len(losses) == 40 and np.isfinite(losses).all()
    assert np.mean(losses[-5:]) < 0.75 * np.mean(losses[:5])  # it fits the batch
    if variant in ("attention", "hint"):
        assert m["prior_applied_calls"]["tiny_vla.vision.2"] > 0
        assert m["prior_applied_calls"]["tiny_vla.policy.2"] > 0
    else:
        assert m["prior_applied_calls"] == {}
    run = tmp_path / "run"
    assert (run / "loss.png").stat().st_size > 1000
    assert json.loads((run / "metrics.json").read_text())["variant"] == variant
    folder = run / "checkpoints" / "last" / "pretrained_model"
    assert {"config.json", "model.safetensors", "train_config.json"} <= {
        p.name for p in folder.iterdir()
    }
    loaded = LeRobotPolicy.from_pretrained(str(folder))
    assert loaded.policy.config.grid == 8 and loaded.injector is not None
    # the checkpoint says how its highlight was drawn, so deployment draws the same
    from hint.injection.highlight import FIXED_CONTOUR_STYLE, HighlightStyle

    recorded = json.loads((folder / "config.json").read_text())["highlight_style"]
    if variant in ("highlight", "hint"):
        assert recorded == HighlightStyle().to_dict()
        assert loaded.highlight_style == HighlightStyle()
    else:
        assert recorded is None and loaded.highlight_style == FIXED_CONTOUR_STYLE
    loaded.close()


def _history(run):
    path = run / "checkpoints/last/training_state/optimizer.pt"
    return torch.load(path, weights_only=True)["history"]


def test_resume_continues_from_the_saved_step_exactly(datasets, tmp_path, monkeypatch):
    from hint.policies.tiny_vla import train as train_mod

    tc = TrainConfig(variant="hint", steps=6, **(SMALL | {"save_every": 3}))
    full = train_tiny_vla(datasets["hint"], tmp_path / "full", tc, progress=False)
    real = train_mod._save_checkpoint

    def save_then_crash(out, step, *args):
        real(out, step, *args)
        raise KeyboardInterrupt  # killed right after the first checkpoint

    part = tmp_path / "part"
    monkeypatch.setattr(train_mod, "_save_checkpoint", save_then_crash)
    with pytest.raises(KeyboardInterrupt):
        train_tiny_vla(datasets["hint"], part, tc, progress=False)
    monkeypatch.setattr(train_mod, "_save_checkpoint", real)
    assert [h[0] for h in _history(part)] == [1, 2, 3]
    again = train_tiny_vla(datasets["hint"], part, tc, progress=False)
    assert again["resumed_from"] == 3 and again["steps"] == 6
    assert sorted(p.name for p in (part / "checkpoints").iterdir()) == ["000003", "000006", "last"]
    assert [h[0] for h in _history(part)] == [1, 2, 3, 4, 5, 6]
    # same batches, weights, optimiser and schedule: the same run as without the crash
    np.testing.assert_allclose(
        [h[1] for h in _history(part)], [h[1] for h in _history(tmp_path / "full")], rtol=1e-6
    )
    assert full["final_loss"] == pytest.approx(again["final_loss"], rel=1e-6)
    longer = train_tiny_vla(
        datasets["hint"], part, TrainConfig(**(tc.to_json() | {"steps": 8})), progress=False
    )
    assert longer["resumed_from"] == 6 and len(_history(part)) == 8
    # a rerun of the finished run trains nothing and keeps its record
    record = json.loads((part / "metrics.json").read_text())
    rerun = train_tiny_vla(
        datasets["hint"], part, TrainConfig(**(tc.to_json() | {"steps": 8})), progress=False
    )
    assert rerun["wrote_checkpoint"] is False and len(_history(part)) == 8
    assert json.loads((part / "metrics.json").read_text()) == record
    assert record["resumed_from"] == 6 and record["prior_applied_calls"]
    with pytest.raises(ValueError, match="other options"):
        train_tiny_vla(
            datasets["hint"], part, TrainConfig(**(tc.to_json() | {"lr": 5e-4})), progress=False
        )


@pytest.mark.parametrize(("variant", "render"), [("base", "attention"), ("highlight", "hint")])
def test_prior_free_variants_can_share_a_render_and_ignore_its_priors(
    datasets, variant, render, tmp_path
):
    tc = TrainConfig(variant=variant, steps=2, **SMALL)
    assert (
        train_tiny_vla(datasets[render], tmp_path, tc, progress=False)["prior_applied_calls"] == {}
    )


def test_bad_inputs_are_named(datasets, tmp_path):
    with pytest.raises(ValueError, match="unknown variant"):
        TrainConfig(variant="both")
    with pytest.raises(DatasetSchemaError, match=r"needs hint\.prior"):
        train_tiny_vla(datasets["base"], tmp_path / "a", TrainConfig(variant="attention", **SMALL))
    with pytest.raises(DatasetSchemaError, match="highlighted"):
        train_tiny_vla(datasets["hint"], tmp_path / "b", TrainConfig(variant="attention", **SMALL))
    with pytest.raises(DatasetSchemaError, match="raw ones"):
        train_tiny_vla(datasets["attention"], tmp_path / "c", TrainConfig(variant="hint", **SMALL))
    with pytest.raises(DatasetSchemaError, match="grid is 4x4"):
        train_tiny_vla(
            datasets["attention"],
            tmp_path / "d",
            TrainConfig(variant="attention", **(SMALL | {"patch_size": 12})),
        )
    with pytest.raises(ValueError, match="stores joint actions"):
        train_tiny_vla(
            datasets["base"],
            tmp_path / "e",
            TrainConfig(variant="base", action_space="ee", **SMALL),
        )


def test_schedule_warms_up_then_decays_to_the_floor():
    f = [lr_factor(s, 100, 10, 0.1) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(f[10:], f[11:], strict=False))  # noqa: RUF007
    assert lr_factor(100, 100, 10, 0.1) == pytest.approx(0.1)


def test_state_noise_perturbs_the_proprio_input_only_when_asked():
    state = torch.zeros(4096, 14)
    gen = torch.Generator().manual_seed(0)
    before = gen.get_state()
    assert noisy_state(state, 0.0, gen) is state  # off: untouched, and no random draw
    assert torch.equal(gen.get_state(), before)
    noisy = noisy_state(state, 0.5, gen)
    assert noisy.shape == state.shape and torch.equal(state, torch.zeros(4096, 14))
    assert noisy.std().item() == pytest.approx(0.5, rel=0.03)
    assert noisy.mean().abs().item() < 0.01
    with pytest.raises(ValueError, match="state_noise must be >= 0"):
        TrainConfig(state_noise=-0.1)


def test_target_centres_are_box_centres_in_unit_coordinates():
    boxes = np.array([[0, 0, 42, 28], [21, 14, 21, 14], [np.nan] * 4], np.float32)
    xy = target_centres(boxes, width=42, height=28)
    assert np.allclose(xy[:2], [[0.0, 0.0], [0.0, 0.0]]) and np.isnan(xy[2]).all()
    assert np.allclose(target_centres(np.array([0, 0, 0, 0.0]), 42, 28), [-1.0, -1.0])


def test_target_loss_reads_the_box_columns_and_trains_a_head_used_in_training_only(
    datasets, tmp_path
):
    from hint.data.schema import open_dataset
    from hint.runtime.policy import LeRobotPolicy

    tc = TrainConfig(
        variant="base", steps=30, overfit=True, lr=1e-2, target_loss_weight=1.0, **SMALL
    )
    train_tiny_vla(datasets["base"], tmp_path / "run", tc, progress=False)
    xy = np.load(tmp_path / "run/cache/target_xy.npy")
    hf = open_dataset(datasets["base"]).hf_dataset.with_format("numpy")
    box = np.asarray(hf["hint.box.global"], np.float32)
    assert xy.shape == (len(box), 3, 2) and np.isnan(xy[:, 2]).all()  # no right-wrist target
    assert np.allclose(xy[:, 0], target_centres(box, 42, 28))
    losses = [h[1] for h in _history(tmp_path / "run")]
    assert np.mean(losses[-5:]) < 0.75 * np.mean(losses[:5])
    folder = tmp_path / "run/checkpoints/last/pretrained_model"
    loaded = LeRobotPolicy.from_pretrained(str(folder))
    assert loaded.policy.config.target_loss_weight == 1.0
    assert loaded.policy.model.target_head is not None  # saved with the weights
    # the target loss is added only when a batch carries targets (training); acting needs none
    frames = FrameCache(tmp_path / "run/cache")
    raw, _ = frames.batch(np.arange(4), loaded.policy.config.chunk_size, False)
    target = raw.pop(TARGET_XY_KEY)
    batch = loaded.preprocessor(raw)
    plain, info = loaded.policy.forward(batch)
    total, info_t = loaded.policy.forward({**batch, TARGET_XY_KEY: target})
    assert "target_l1" not in info and info_t["target_l1"] > 0
    assert total.item() == pytest.approx(plain.item() + info_t["target_l1"], rel=1e-5)
    loaded.close()


def test_target_loss_without_box_columns_is_refused(tmp_path):
    from hint.data.synthetic import SynthConfig, write_synthetic_dataset

    ds = write_synthetic_dataset(
        tmp_path / "synth", SynthConfig(episodes=2), use_videos=False, progress=False
    )
    tc = TrainConfig(variant="base", steps=1, target_loss_weight=1.0, **SMALL)
    with pytest.raises(DatasetSchemaError, match=r"needs the hint\.box"):
        train_tiny_vla(ds, tmp_path / "run", tc, progress=False)
    tc = TrainConfig(variant="base", steps=1, keypoints=2, keypoint_target_weight=1.0, **SMALL)
    with pytest.raises(DatasetSchemaError, match=r"--keypoint-target-loss needs the hint\.box"):
        train_tiny_vla(ds, tmp_path / "run2", tc, progress=False)


def test_cli_trains_tiny_vla_and_keeps_the_lerobot_mode(datasets, tmp_path, capsys):
    from hint.cli import build_parser, main

    out = tmp_path / "cli"
    argv = ["train-policy", "--policy", "tiny_vla", "--dataset", str(datasets["attention"])]
    argv += ["--variant", "attention", "--out", str(out), "--steps", "2", "--batch", "2"]
    extra = ["--state-noise", "0.3", "--target-loss", "0.5", "--keypoints", "2", "--no-state"]
    extra += ["--keypoint-position-bias", "--reach-weight", "2", "--reach-frames", "3"]
    extra += [
        "--target-conditioning",
        "--keypoint-target-loss",
        "0.5",
        "--target-source",
        "keypoint",
    ]
    assert main([*argv, *extra]) == 0
    assert "tiny_vla attention: 2 steps" in capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert m["config"]["state_noise"] == 0.3 and m["config"]["target_loss_weight"] == 0.5
    assert m["config"]["keypoints"] == 2 and m["config"]["use_state"] is False
    assert m["config"]["keypoint_position_bias"] is True
    assert m["config"]["target_conditioning"] is True
    assert m["config"]["keypoint_target_weight"] == 0.5
    assert m["config"]["target_source"] == "keypoint"
    # the centres the gain acts on are standardised by the training targets
    from safetensors.torch import load_file

    xy = np.asarray(FrameCache(out / "cache").target_xy, np.float64).reshape(-1, 6)
    seen = ~np.isnan(xy).all(0)  # a view that never shows the target is left unscaled
    assert seen.any()
    w = load_file(out / "checkpoints/last/pretrained_model/model.safetensors")
    mean, std = w["model.target_centre_mean"].numpy(), w["model.target_centre_std"].numpy()
    assert np.allclose(mean[seen], np.nanmean(xy[:, seen], 0), atol=1e-5)
    assert np.allclose(std[seen], np.nanstd(xy[:, seen], 0), atol=1e-5)
    assert (mean[~seen] == 0).all() and (std[~seen] == 1).all()
    assert m["config"]["reach_weight"] == 2.0 and m["config"]["reach_frames"] == 3
    assert 0 < m["reach_share"] < 1
    assert m["config"]["batch_size"] == 2 and m["prior_applied_calls"]["tiny_vla.policy.3"] == 2
    assert (out / "checkpoints/last/pretrained_model/model.safetensors").is_file()
    # the lerobot-train mode parses as before
    args = build_parser().parse_args(["train-policy", "--alpha", "0.5", "--", "--policy.type=act"])
    assert args.policy is None and args.lerobot_args == ["--", "--policy.type=act"]
    capsys.readouterr()
    assert main(["train-policy", "--steps", "3", "--", "--policy.type=act"]) == 2
    assert "--steps need --policy tiny_vla" in capsys.readouterr().err
    assert main([*argv, "--", "--policy.type=act"]) == 2
    assert "no lerobot-train arguments" in capsys.readouterr().err
    assert main(["train-policy", "--policy", "tiny_vla", "--dataset", str(out)]) == 2
    assert "needs --variant --out" in capsys.readouterr().err
    # the recovery weight reaches the trainer (and is refused on sets without takeovers)
    again = [*argv[:-5], str(tmp_path / "cli2"), "--recovery-weight", "3"]
    assert main([*again, "--recovery-frames", "5"]) == 2
    assert "none of the datasets has any" in capsys.readouterr().err


@pytest.mark.slow
def test_lerobot_train_mode_also_trains_tiny_vla_with_the_prior(datasets, tmp_path):
    """`hint train-policy -- --policy.type=tiny_vla ...`: LeRobot's own trainer, prior on."""
    pytest.importorskip("accelerate")
    from hint.cli import main
    from hint.injection import train as train_mod
    from hint.runtime.policy import LeRobotPolicy

    seen, real = [], train_mod.train_policy
    monkey = pytest.MonkeyPatch()
    monkey.setattr(train_mod, "train_policy", lambda *a: seen.extend(real(*a)) or seen)
    args = ["--policy.type=tiny_vla", "--policy.dim_model=32", "--policy.n_heads=2"]
    args += ["--policy.dim_feedforward=64", "--policy.chunk_size=2", "--policy.n_action_steps=2"]
    args += ["--policy.device=cpu", "--policy.push_to_hub=false", "--dataset.repo_id=local/hint"]
    args += [f"--dataset.root={datasets['hint']}", "--dataset.video_backend=pyav"]
    args += [f"--output_dir={tmp_path / 'run'}", "--steps=2", "--batch_size=2", "--num_workers=0"]
    args += ["--wandb.enable=false", "--log_freq=1"]
    try:
        assert main(["train-policy", "--", *args]) == 0
    finally:
        monkey.undo()
    assert seen[0].applied == {
        "tiny_vla.vision.2": 1,
        "tiny_vla.policy.2": 1,
        "tiny_vla.policy.3": 1,
    }
    folder = tmp_path / "run/checkpoints/last/pretrained_model"
    LeRobotPolicy.from_pretrained(str(folder)).close()


def test_several_datasets_are_pooled_without_crossing_their_episodes(datasets, tmp_path):
    from hint.policies.tiny_vla.data import ConcatFrames, build_cache, inspect_dataset

    info = inspect_dataset(datasets["hint"])
    one = build_cache(info, tmp_path / "c0", 48, progress=False)
    two = ConcatFrames([one, build_cache(info, tmp_path / "c1", 48, progress=False)])
    n = len(one)
    assert len(two) == 2 * n
    # the last frame of the first copy and the first of the second: each pads in its own copy
    batch, priors = two.batch(np.array([n + 0, n - 1]), chunk=4, with_prior=True)
    ref_end, _ = one.batch(np.array([n - 1]), chunk=4, with_prior=True)
    ref_start, ref_p = one.batch(np.array([0]), chunk=4, with_prior=True)
    assert batch["action_is_pad"][0].tolist() == ref_end["action_is_pad"][0].tolist()
    torch.testing.assert_close(batch["action"][1], ref_start["action"][0])
    cam = one.cameras[0]
    torch.testing.assert_close(priors[cam][1], ref_p[cam][0])
    assert batch["task"] == [*ref_end["task"], *ref_start["task"]]

    tc = TrainConfig(variant="hint", steps=2, **SMALL)
    m = train_tiny_vla([datasets["hint"], datasets["hint"]], tmp_path / "run", tc, progress=False)
    assert m["frames"] == 2 * info.frames and len(m["dataset"]) == 2
    with pytest.raises(DatasetSchemaError, match="differ in highlighted"):
        train_tiny_vla(
            [datasets["attention"], datasets["hint"]], tmp_path / "x", tc, progress=False
        )


def test_datasets_highlighted_in_other_styles_are_not_pooled(datasets, tmp_path):
    from hint.injection.highlight import FIXED_CONTOUR_STYLE
    from hint.policies.tiny_vla.data import check_compatible, inspect_dataset

    opts = RenderOptions(highlight=True, prior=True, grid=8, style=FIXED_CONTOUR_STYLE)
    fixed = render_dataset(datasets["base"], tmp_path / "fixed", opts, progress=False)
    assert inspect_dataset(fixed).highlight_style == FIXED_CONTOUR_STYLE.to_dict()
    with pytest.raises(DatasetSchemaError, match="differ in highlight_style"):
        check_compatible([inspect_dataset(datasets["hint"]), inspect_dataset(fixed)])


# ------------------------------------------------------------------ relative ee actions


def test_ee_offsets_wrap_the_yaw_and_keep_the_gripper_absolute():
    from hint.policies.tiny_vla.processor_tiny_vla import to_ee_offsets

    names = ["left_x", "left_y", "left_z", "left_yaw", "left_gripper"]
    pose = torch.tensor([[0.1, 0.5, 0.2, 3.0, 0.3]])
    act = torch.tensor([[[0.15, 0.45, 0.1, -3.0, 0.9], [0.1, 0.5, 0.2, 3.0, 0.0]]])
    rel = to_ee_offsets(act, pose, names)
    want_yaw = (-3.0 - 3.0) + 2 * np.pi  # the short way round, not -6 rad
    assert torch.allclose(rel[0, 0], torch.tensor([0.05, -0.05, -0.1, want_yaw, 0.9]), atol=1e-6)
    assert torch.allclose(rel[0, 1], torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0]), atol=1e-6)


def test_relative_actions_need_ee_actions_and_replanning_every_step():
    from tiny_vla_helpers import small_config

    with pytest.raises(ValueError, match="needs the ee action space"):
        small_config(relative_actions=True, action_space="joint", n_action_steps=1)
    with pytest.raises(ValueError, match="n_action_steps 1"):
        small_config(
            relative_actions=True, action_space="ee", n_action_steps=2, relative_action_steps=2
        )
    with pytest.raises(ValueError, match="n_action_steps 1"):  # the trainer says so up front
        TrainConfig(relative_actions=True, n_action_steps=5)


def test_target_conditioning_without_the_target_loss_is_refused_up_front():
    with pytest.raises(ValueError, match="--target-conditioning needs --target-loss"):
        TrainConfig(target_conditioning=True)
    kwargs = TrainConfig(target_conditioning=True, target_loss_weight=1.0).policy_kwargs()
    assert kwargs["target_conditioning"] is True


def test_keypoint_target_options_are_refused_up_front_without_what_they_need():
    with pytest.raises(ValueError, match="--keypoint-target-loss trains keypoint 0"):
        TrainConfig(keypoint_target_weight=1.0)
    with pytest.raises(ValueError, match="--target-source keypoint needs"):
        TrainConfig(target_source="keypoint", keypoints=4, keypoint_target_weight=1.0)
    kwargs = TrainConfig(
        keypoints=4,
        keypoint_target_weight=1.0,
        target_loss_weight=1.0,
        target_conditioning=True,
        target_source="keypoint",
    ).policy_kwargs()
    assert kwargs["keypoint_target_weight"] == 1.0 and kwargs["target_source"] == "keypoint"


def test_keypoint_position_bias_without_keypoints_is_refused_up_front():
    with pytest.raises(ValueError, match="needs --keypoints"):
        TrainConfig(keypoint_position_bias=True)
    assert TrainConfig(keypoint_position_bias=True, keypoints=4).policy_kwargs()[
        "keypoint_position_bias"
    ]


@pytest.fixture(scope="module")
def ee_dataset(tmp_path_factory):
    return write_gt_dataset(tmp_path_factory.mktemp("ee") / "raw", ee=True)


def test_waypoint_offsets_point_at_the_next_gripper_change():
    from hint.policies.tiny_vla.data import waypoint_offsets

    # one arm (x y z yaw gripper); episode 1 frames 0-3, episode 2 frames 4-5
    action = np.zeros((6, 5), np.float32)
    action[:, 0] = np.arange(6) * 0.1  # the commanded x
    action[:, 4] = [1, 1, 0, 0, 0, 1]  # closes at frame 2; frame 4 -> 5 opens
    ee = np.zeros((6, 5), np.float32)
    ee[:, 1] = 0.5  # the hand's y
    ends = np.array([4, 4, 4, 4, 6, 6])
    wp = waypoint_offsets(action, ee, ends)
    assert wp.shape == (6, 1, 3)
    np.testing.assert_allclose(wp[[0, 1], 0], [[0.2, -0.5, 0.0]] * 2)  # frame 2's command
    assert np.isnan(wp[[2, 3], 0]).all()  # no change later in episode 1
    np.testing.assert_allclose(wp[4, 0], [0.5, -0.5, 0.0])  # frame 5 opens
    assert np.isnan(wp[5, 0]).all()  # the episode's start is not a change (frame 4 vs 3)


@pytest.fixture(scope="module")
def gripper_dataset(tmp_path_factory):
    return write_gt_dataset(tmp_path_factory.mktemp("grip") / "raw", ee=True, grippers=True)


def test_waypoint_loss_trains_a_head_on_where_the_gripper_changes_next(
    gripper_dataset, ee_dataset, datasets, tmp_path
):
    from hint.data.schema import WAYPOINT_KEY
    from hint.policies.tiny_vla import TinyVLAPolicy

    tc = TrainConfig(variant="base", steps=2, waypoint_loss_weight=1.0, **SMALL)
    m = train_tiny_vla(gripper_dataset, tmp_path / "run", tc, progress=False)
    assert np.array(m["waypoint_std"]).shape == (2, 3)  # per arm x y z, metres
    assert np.all(np.array(m["waypoint_std"]) > 0)
    policy = TinyVLAPolicy.from_pretrained(tmp_path / "run/checkpoints/last/pretrained_model")
    assert policy.config.waypoint_loss_weight == 1.0 and policy.model.waypoint_head is not None
    # the loss takes the head's L1 where a target exists, NaN rows masked; it trains the head
    cache = FrameCache(tmp_path / "run" / "cache")
    raw, _ = cache.batch(np.arange(4), policy.config.chunk_size, False)
    raw.pop(TARGET_XY_KEY)
    from lerobot.policies.factory import make_pre_post_processors

    pre, _ = make_pre_post_processors(
        policy.config, pretrained_path=str(tmp_path / "run/checkpoints/last/pretrained_model")
    )
    batch = pre(raw)
    wp = torch.full((4, 2, 3), float("nan"))
    wp[:2] = 0.5
    policy.eval()  # no dropout: the two forwards see the same network
    plain, info0 = policy.forward(dict(batch))
    assert "waypoint_l1" not in info0
    loss, info = policy.forward(dict(batch) | {WAYPOINT_KEY: wp})
    assert np.isfinite(info["waypoint_l1"])
    assert float(loss.detach()) == pytest.approx(float(plain) + info["waypoint_l1"], rel=1e-5)
    loss.backward()
    assert policy.model.waypoint_head.weight.grad.abs().sum() > 0
    # refused: grippers that never change, joint actions
    with pytest.raises(DatasetSchemaError, match="never opens or closes"):
        train_tiny_vla(ee_dataset, tmp_path / "run2", tc, progress=False)
    with pytest.raises(DatasetSchemaError, match="needs ee actions"):
        train_tiny_vla(datasets["base"], tmp_path / "run3", tc, progress=False)
    with pytest.raises(ValueError, match="needs the ee action space"):
        dataclasses.replace(policy.config, action_space="joint")


def test_relative_actions_train_on_offsets_and_act_in_world_coordinates(ee_dataset, tmp_path):
    from hint.data.schema import EE_POSE_KEY, open_dataset
    from hint.policies.tiny_vla.processor_tiny_vla import EEPoseRelativeActionsStep
    from hint.runtime.policy import LeRobotPolicy, PolicyInput

    small = SMALL | {"n_action_steps": 1, "relative_action_steps": 3}
    tc = TrainConfig(
        variant="base", steps=30, overfit=True, lr=1e-2, relative_actions=True, **small
    )
    train_tiny_vla(ee_dataset, tmp_path / "run", tc, progress=False)
    losses = [h[1] for h in _history(tmp_path / "run")]
    assert np.mean(losses[-5:]) < 0.75 * np.mean(losses[:5])

    loaded = LeRobotPolicy.from_pretrained(str(tmp_path / "run/checkpoints/last/pretrained_model"))
    cfg = loaded.policy.config
    assert cfg.relative_actions and cfg.proprio_keys == ("observation.state", EE_POSE_KEY)
    assert any(isinstance(s, EEPoseRelativeActionsStep) for s in loaded.preprocessor.steps)
    # the saved normalisation is that of the offsets (the dataset's actions are poses
    # +- 2 cm around observation.ee_pose), not that of the world positions
    action_std = loaded.postprocessor.steps[0]._tensor_stats["action"]["std"]
    hf = open_dataset(ee_dataset).hf_dataset.with_format("numpy")
    world_std = np.asarray(hf["action"]).std(0)
    assert (action_std[[0, 1, 2]].numpy() < 0.5 * world_std[[0, 1, 2]]).all()

    frame = {k: np.asarray(v) for k, v in hf[0].items()}
    views = {
        c: (np.random.default_rng(0).integers(0, 255, (28, 42, 3))).astype(np.uint8)
        for c in ("global", "left_wrist", "right_wrist")
    }
    pose = frame[EE_POSE_KEY]
    inp = PolicyInput(
        views, frame["observation.state"], "sort the fruit", extras={EE_POSE_KEY: pose}
    )
    batch = loaded.batch(inp)
    with torch.inference_mode():
        norm = loaded.policy.predict_action_chunk(loaded.preprocessor(batch))
    chunk = loaded.postprocessor(norm).numpy()[0]
    # the runtime executes 3 actions of the chunk, all offsets from the pose it was planned
    # from, even when the arm has moved since (the observed pose changes every step)
    moved = pose.copy()
    moved[0] += 0.1
    later = PolicyInput(views, inp.state, inp.task, extras={EE_POSE_KEY: moved})
    loaded.reset()
    acts = [loaded.act(inp), loaded.act(later), loaded.act(later), loaded.act(later)]
    np.testing.assert_allclose(np.stack(acts[:3]), chunk[:3], atol=1e-5)
    assert not np.allclose(acts[3], chunk[3], atol=1e-3)  # re-planned from the moved pose
    # the same chunk against a pose 10 cm further right: it moves with the arm, 1:1 in x
    loaded.preprocessor({**batch, EE_POSE_KEY: torch.from_numpy(moved)[None]})  # new reference
    shifted = loaded.postprocessor(norm).numpy()[0]
    assert shifted[0, 0] == pytest.approx(chunk[0, 0] + 0.1, abs=1e-5)
    assert shifted[0, 4] == pytest.approx(chunk[0, 4], abs=1e-6)  # the gripper is absolute
    loaded.reset()
    with pytest.raises(KeyError, match=r"observation\.ee_pose"):
        loaded.act(PolicyInput(views, frame["observation.state"], "sort the fruit"))
    loaded.close()

    # temporal ensembling: every step re-plans; step k executes the mean of what each live
    # chunk predicted for step k (here uniform, coefficient 0), each against its own pose
    ens = LeRobotPolicy.from_pretrained(
        str(tmp_path / "run/checkpoints/last/pretrained_model"), temporal_ensemble=0.0
    )
    with torch.inference_mode():
        norm_later = ens.policy.predict_action_chunk(ens.preprocessor(ens.batch(later)))
    chunk_later = ens.postprocessor(norm_later).numpy()[0]
    ens.reset()
    first, second = ens.act(inp), ens.act(later)
    np.testing.assert_allclose(first, chunk[0], atol=1e-5)
    want = (chunk[1] + chunk_later[0]) / 2
    np.testing.assert_allclose(second[:3], want[:3], atol=1e-5)
    np.testing.assert_allclose(second[4], want[4], atol=1e-5)
    for _ in range(cfg.chunk_size + 2):  # old chunks drop out once they have no prediction
        ens.act(later)
    assert len(ens._plans) == cfg.chunk_size
    ens.close()


def test_periodic_l1_counts_the_yaw_around_its_circle():
    from hint.policies.tiny_vla.modeling_tiny_vla import periodic_l1

    period = torch.tensor([0.0, 2.0])  # dim 0 plain, dim 1 periodic with period 2
    target = torch.zeros(4, 2)
    pred = torch.tensor([[2.0, 2.0], [0.5, 0.5], [1.5, 1.5], [-1.9, -1.9]], requires_grad=True)
    err = periodic_l1(pred, target, period)
    torch.testing.assert_close(err[:, 0], torch.tensor([2.0, 0.5, 1.5, 1.9]))  # unchanged
    torch.testing.assert_close(err[:, 1], torch.tensor([0.0, 0.5, 0.5, 0.1]))  # the short way
    err[:, 1].sum().backward()
    assert pred.grad[:, 1].tolist() == [0.0, 1.0, -1.0, 1.0]  # descent: to the nearest turn
    torch.testing.assert_close(periodic_l1(pred, target, None), (pred - target).abs())
    from tiny_vla_helpers import small_config

    with pytest.raises(ValueError, match=r"symmetric_gripper .* needs the ee action space"):
        small_config(symmetric_gripper=True, action_space="joint")
    with pytest.raises(ValueError, match="and the l1 head"):
        small_config(symmetric_gripper=True, action_space="ee", action_head="flow")


def test_symmetric_gripper_trains_with_half_a_turn_of_yaw_per_arm(ee_dataset, tmp_path):
    from hint.policies.tiny_vla import TinyVLAPolicy
    from hint.policies.tiny_vla.processor_tiny_vla import action_names, yaw_dims

    small = SMALL | {"n_action_steps": 1, "relative_action_steps": 3}
    tc = TrainConfig(variant="base", steps=2, relative_actions=True, **small)
    sym = TrainConfig(**(tc.to_json() | {"symmetric_gripper": True}))
    for name, c in (("plain", tc), ("sym", sym)):
        train_tiny_vla(ee_dataset, tmp_path / name, c, progress=False)
    loaded = TinyVLAPolicy.from_pretrained(tmp_path / "sym/checkpoints/last/pretrained_model")
    assert loaded.config.symmetric_gripper
    names = action_names(loaded.config)
    period = loaded.model.action_period
    yaw = yaw_dims(names)
    assert len(yaw) == 2 and (period[yaw] > 0).all()
    assert (period[[i for i in range(len(names)) if i not in yaw]] == 0).all()
    plain = TinyVLAPolicy.from_pretrained(tmp_path / "plain/checkpoints/last/pretrained_model")
    assert plain.model.action_period is None and not plain.config.symmetric_gripper
    # half a turn in normalised units is pi over the yaw offsets' std the normaliser saved
    from safetensors.torch import load_file

    ckpt = tmp_path / "sym/checkpoints/last/pretrained_model"
    stats = load_file(
        next(ckpt.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))
    )
    torch.testing.assert_close(period[yaw], np.pi / stats["action.std"][yaw])


def test_relative_actions_without_the_ee_pose_column_are_refused(datasets, tmp_path):
    small = SMALL | {"n_action_steps": 1, "relative_action_steps": 2}
    tc = TrainConfig(variant="base", steps=1, relative_actions=True, **small)
    with pytest.raises(DatasetSchemaError, match=r"observation\.ee_pose"):
        train_tiny_vla(datasets["base"], tmp_path / "run", tc, progress=False)


def test_recovery_weights_mark_the_first_frames_of_each_episode():
    from hint.policies.tiny_vla.data import episode_positions, recovery_weights

    ends = np.array([3, 3, 3, 7, 7, 7, 7, 8])  # episodes of 3, 4 and 1 frames
    assert episode_positions(ends).tolist() == [0, 1, 2, 0, 1, 2, 3, 0]
    assert recovery_weights(ends, True, 2, 5.0).tolist() == [5, 5, 1, 5, 5, 1, 1, 5]
    assert recovery_weights(ends, False, 2, 5.0).tolist() == [1.0] * 8
    with pytest.raises(ValueError, match="recovery_weight must be > 0"):
        TrainConfig(recovery_weight=0.0)
    with pytest.raises(ValueError, match="recovery_frames >= 1"):
        TrainConfig(recovery_frames=0)


def test_reach_weights_mark_the_first_frames_of_each_free_move_run():
    from hint.policies.tiny_vla.data import reach_weights

    # two episodes; free_move (1) runs split by other labels and by the episode boundary
    labels = np.array([1, 1, 1, 2, 1, 1, 6, 1, 1, 1, 1])
    ends = np.array([8, 8, 8, 8, 8, 8, 8, 8, 11, 11, 11])
    assert reach_weights(labels, ends, 2, 3.0).tolist() == [3, 3, 1, 1, 3, 3, 1, 3, 3, 3, 1]
    assert reach_weights(labels[None].T, ends, 9, 3.0).tolist() == [
        3 if lab == 1 else 1 for lab in labels
    ]  # (N, 1) columns as LeRobot stores hint.pattern
    assert reach_weights(np.zeros(0, int), np.zeros(0, int), 2, 3.0).tolist() == []
    with pytest.raises(ValueError, match="reach_weight must be > 0"):
        TrainConfig(reach_weight=-1.0)
    with pytest.raises(ValueError, match="reach_frames >= 1"):
        TrainConfig(reach_frames=0)


def test_reach_weight_draws_the_reach_frames_more_often(datasets, tmp_path):
    import shutil

    from hint.data.schema import PATTERN_KEY, open_dataset
    from hint.policies.tiny_vla.data import reach_weights

    tc = TrainConfig(variant="hint", steps=2, reach_weight=4.0, reach_frames=2, **SMALL)
    m = train_tiny_vla(datasets["hint"], tmp_path / "run", tc, progress=False)
    cache = FrameCache(tmp_path / "run" / "cache")
    hf = open_dataset(datasets["hint"]).hf_dataset.with_format("numpy")
    labels = np.asarray(hf[PATTERN_KEY]).reshape(-1)
    assert np.array_equal(cache.pattern, labels)  # the cache keeps the labels
    w = reach_weights(labels, cache.episode_end, 2, 4.0)
    k = int((w == 4.0).sum())
    assert 0 < k < len(w)
    assert m["reach_share"] == pytest.approx(4.0 * k / (len(w) + 3.0 * k), abs=1e-4)
    assert m["recovery_share"] is None
    # a cache from before the labels gets them when reused
    (tmp_path / "run" / "cache" / "pattern.npy").unlink()
    tc2 = TrainConfig(variant="hint", steps=1, **SMALL)
    train_tiny_vla(
        datasets["hint"], tmp_path / "run2", tc2, cache=tmp_path / "run" / "cache", progress=False
    )
    assert np.array_equal(FrameCache(tmp_path / "run" / "cache").pattern, labels)
    # a dataset without hint.pattern cannot be weighted (refused before the cache is built)
    bare = tmp_path / "bare"
    shutil.copytree(datasets["hint"], bare)
    info = json.loads((bare / "meta" / "info.json").read_text())
    del info["features"][PATTERN_KEY]
    (bare / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetSchemaError, match="hint router annotate"):
        train_tiny_vla(bare, tmp_path / "run3", tc, progress=False)
    assert not (tmp_path / "run3" / "cache").exists()


def test_recovery_weight_without_takeover_sets_is_refused(datasets, tmp_path):
    from hint.policies.tiny_vla.data import inspect_dataset

    assert inspect_dataset(datasets["hint"]).takeover is False  # no collect log: not takeover
    tc = TrainConfig(variant="hint", steps=1, recovery_weight=3.0, **SMALL)
    with pytest.raises(DatasetSchemaError, match="none of the datasets has any"):
        train_tiny_vla(datasets["hint"], tmp_path / "run", tc, progress=False)


def test_a_cache_is_not_reused_for_a_dataset_re_rendered_in_another_style(datasets, tmp_path):
    import shutil

    from hint.policies.tiny_vla.data import build_cache, inspect_dataset

    data = shutil.copytree(datasets["hint"], tmp_path / "data")
    build_cache(inspect_dataset(data), tmp_path / "cache", 48, progress=False)
    meta_file = tmp_path / "cache" / "cache.json"
    assert json.loads(meta_file.read_text())["highlight_style"]["contour_reference"] == 224
    # the same folder re-rendered with the fixed 3 px contour: other pixels, same frames
    marker = data / "meta" / "hint_render.json"
    job = json.loads(marker.read_text())
    job["job"]["options"]["style"]["contour_reference"] = None
    marker.write_text(json.dumps(job))
    with pytest.raises(FileExistsError, match="differs in highlight_style"):
        build_cache(inspect_dataset(data), tmp_path / "cache", 48, progress=False)
    # a cache written before the key existed was built from a fixed-contour render
    meta = json.loads(meta_file.read_text())
    meta.pop("highlight_style")
    meta_file.write_text(json.dumps(meta))
    build_cache(inspect_dataset(data), tmp_path / "cache", 48, progress=False)  # reused
    job["job"]["options"]["style"]["contour_reference"] = 224
    marker.write_text(json.dumps(job))
    with pytest.raises(FileExistsError, match="differs in highlight_style"):
        build_cache(inspect_dataset(data), tmp_path / "cache", 48, progress=False)


def test_hue_and_saturation_matrices_keep_grey_and_luma():
    from hint.policies.tiny_vla.augment import hue_saturation_matrices

    eye = hue_saturation_matrices(torch.zeros(1), torch.ones(1))[0]
    torch.testing.assert_close(eye, torch.eye(3), atol=1e-6, rtol=0)
    turn = hue_saturation_matrices(torch.tensor([0.7, -0.7]), torch.ones(2))
    torch.testing.assert_close(turn[1] @ turn[0], torch.eye(3), atol=1e-5, rtol=0)  # undone
    grey = torch.full((3,), 0.4)
    torch.testing.assert_close(turn[0] @ grey, grey, atol=1e-6, rtol=0)  # no chroma to turn
    luma = torch.tensor([0.299, 0.587, 0.114])
    rgb = torch.tensor([0.9, 0.2, 0.1])
    assert float(luma @ (turn[0] @ rgb)) == pytest.approx(float(luma @ rgb), abs=1e-6)
    washed = hue_saturation_matrices(torch.zeros(1), torch.zeros(1))[0] @ rgb
    torch.testing.assert_close(washed, torch.full((3,), float(luma @ rgb)), atol=1e-5, rtol=0)


def test_color_jitter_changes_each_sample_once_for_all_its_views():
    from hint.policies.tiny_vla.augment import jitter_colors

    gen = torch.Generator().manual_seed(0)
    img = torch.rand(64, 3, 8, 8, generator=gen)
    before = gen.get_state()
    views = [img, img.clone()]
    assert jitter_colors(views, 0.0, 0.0, gen) is views  # off: untouched, and no random draw
    assert torch.equal(gen.get_state(), before)
    a, b = jitter_colors(views, 0.3, 40.0, gen)
    assert torch.equal(a, b)  # one draw per sample, the same for both views
    assert a.min() >= 0 and a.max() <= 1 and not torch.allclose(a, img)
    assert torch.equal(views[0], img)  # the input is not modified
    change = (a - img).abs().mean(dim=(1, 2, 3))
    assert change.std() > 0.01  # samples get different draws
    again = jitter_colors([img], 0.3, 40.0, torch.Generator().manual_seed(0).set_state(before))
    assert torch.equal(again[0], a)  # the generator alone decides
    bright = jitter_colors([torch.full((512, 3, 2, 2), 0.5)], 0.2, 0.0, gen)[0]
    gain = bright[:, 0, 0, 0] / 0.5  # grey: only the brightness gain moves it
    assert gain.min() >= 0.8 - 1e-6 and gain.max() <= 1.2 + 1e-6 and gain.std() > 0.08
    with pytest.raises(ValueError, match="color_jitter"):
        TrainConfig(color_jitter=1.0)
    with pytest.raises(ValueError, match="hue_jitter"):
        TrainConfig(hue_jitter=200)


def test_jitter_prob_leaves_the_other_samples_exact():
    from hint.policies.tiny_vla.augment import jitter_colors

    gen = torch.Generator().manual_seed(1)
    img = torch.rand(400, 3, 6, 6, generator=gen)
    before = gen.get_state()
    assert jitter_colors([img], 0.3, 40.0, gen, prob=0.0)[0] is img  # nothing drawn
    assert torch.equal(gen.get_state(), before)
    out = jitter_colors([img], 0.3, 40.0, gen, prob=0.25)[0]
    exact = (out == img).flatten(1).all(1)
    assert 0.65 < exact.float().mean() < 0.85  # about three quarters kept as they were
    changed = (out - img).abs().mean(dim=(1, 2, 3))[~exact]
    assert changed.min() > 1e-4  # the others are jittered as with prob 1
    again = jitter_colors([img], 0.3, 40.0, torch.Generator().set_state(before), prob=0.25)[0]
    assert torch.equal(again, out)  # seeded
    with pytest.raises(ValueError, match="jitter_prob"):
        TrainConfig(jitter_prob=1.5)


def test_training_with_color_jitter_is_seeded_and_differs_from_without(datasets, tmp_path):
    tc = TrainConfig(variant="hint", steps=3, **SMALL)
    jit = TrainConfig(**(tc.to_json() | {"color_jitter": 0.3, "hue_jitter": 30.0}))
    runs = [
        train_tiny_vla(datasets["hint"], tmp_path / name, c, progress=False)
        for name, c in (("plain", tc), ("jit1", jit), ("jit2", jit))
    ]
    losses = [[h[1] for h in _history(tmp_path / n)] for n in ("plain", "jit1", "jit2")]
    assert losses[1] == losses[2] and losses[1] != losses[0]
    assert runs[1]["config"]["color_jitter"] == 0.3 and runs[0]["config"]["hue_jitter"] == 0.0
    saved = json.loads((tmp_path / "jit1" / "train_config.json").read_text())
    assert (saved["color_jitter"], saved["hue_jitter"]) == (0.3, 30.0)


def test_random_shift_moves_each_view_and_its_target_by_whole_pixels():
    from hint.policies.tiny_vla.augment import shift_views

    gen = torch.Generator().manual_seed(3)
    size, pad = 24, 3
    views = [torch.zeros(50, 3, size, size) for _ in range(2)]
    for v in views:  # one bright pixel at (row 10, col 14) in every sample
        v[:, :, 10, 14] = 1.0
    centre = torch.tensor([(2 * 14 + 1) / size - 1.0, (2 * 10 + 1) / size - 1.0])
    xy = centre.expand(50, 2, 2).clone()
    xy[0, 1] = float("nan")  # a view without a target stays without one
    before = gen.get_state()
    assert shift_views(views, xy, 0, gen) == (views, xy)  # off: untouched, nothing drawn
    assert torch.equal(gen.get_state(), before)
    out, moved = shift_views(views, xy, pad, gen)
    assert torch.isnan(moved[0, 1]).all() and not torch.isnan(moved[1:]).any()
    rows, cols = [], []
    for k, v in enumerate(out):
        assert v.shape == views[k].shape and torch.equal(views[k].sum(), torch.tensor(150.0))
        for i in range(50):
            r, c = divmod(int(v[i, 0].flatten().argmax()), size)
            assert v[i, :, r, c].tolist() == [1.0, 1.0, 1.0] and float(v[i].sum()) == 3.0
            rows.append(r - 10)
            cols.append(c - 14)
            if not (i == 0 and k == 1):  # the label follows the pixel exactly
                want = torch.tensor([(2 * c + 1) / size - 1.0, (2 * r + 1) / size - 1.0])
                torch.testing.assert_close(moved[i, k], want)
    assert set(rows) == set(cols) == set(range(-pad, pad + 1))  # every shift in [-pad, pad]
    a, b = out[0][:, 0].flatten(1).argmax(1), out[1][:, 0].flatten(1).argmax(1)
    assert (a != b).any()  # each view draws its own shift
    again, _ = shift_views(views, xy, pad, torch.Generator().set_state(before))
    assert all(torch.equal(x, y) for x, y in zip(again, out, strict=True))  # seeded
    edge = torch.arange(size, dtype=torch.float32).expand(1, 3, size, size)  # a ramp in x
    (ramp,), _ = shift_views([edge], None, pad, torch.Generator().manual_seed(0))
    assert ramp.min() >= 0 and ramp.max() <= size - 1  # the border repeats the edge pixels
    with pytest.raises(ValueError, match="random_shift"):
        TrainConfig(random_shift=-1)


def test_training_with_random_shift_is_seeded_and_recorded(datasets, tmp_path):
    tc = TrainConfig(variant="hint", steps=2, **SMALL)
    shifted = TrainConfig(**(tc.to_json() | {"random_shift": 4}))
    for name, c in (("plain", tc), ("s1", shifted), ("s2", shifted)):
        train_tiny_vla(datasets["hint"], tmp_path / name, c, progress=False)
    losses = [[h[1] for h in _history(tmp_path / n)] for n in ("plain", "s1", "s2")]
    assert losses[1] == losses[2] and losses[1] != losses[0]
    saved = json.loads((tmp_path / "s1" / "train_config.json").read_text())
    assert saved["random_shift"] == 4


def _highlighted(gen, n=6, size=24):
    """Scenes, masks (one sample without any) and the scenes highlighted as deployment does."""
    from hint.injection.highlight import HighlightStyle, highlight_torch

    style = HighlightStyle()
    scene = torch.randint(0, 256, (n, 3, size, size), generator=gen).float() / 255.0
    yy, xx = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    masks = torch.stack([(yy - 8 - k) ** 2 + (xx - 12) ** 2 <= 25 for k in range(n)])
    masks[-1] = False
    width = style.contour_width(size, size)
    drawn = highlight_torch(scene, masks, style.color, style.alpha, width, style.contour_color)
    return style, scene, masks, drawn


def test_jitter_under_highlight_jitters_the_scene_and_redraws_the_highlight():
    from hint.injection.highlight import contour, highlight_torch
    from hint.policies.tiny_vla.augment import (
        apply_jitter,
        draw_jitter,
        jitter_colors,
        jitter_colors_under_highlight,
    )

    gen = torch.Generator().manual_seed(3)
    style, scene, masks, drawn = _highlighted(gen)
    state = gen.get_state()
    out = jitter_colors_under_highlight([drawn], [masks], style, 0.4, 45.0, gen)[0]
    # what it should be: the true scene jittered with the same draws, highlighted in style
    d = draw_jitter(len(scene), 0.4, 45.0, torch.Generator().set_state(state))
    width = style.contour_width(*scene.shape[-2:])
    want = highlight_torch(
        apply_jitter(scene, d), masks, style.color, style.alpha, width, style.contour_color
    )
    assert (out - want).abs().max() < 4 / 255  # the unblend is exact to the uint8 rounding
    ring = torch.from_numpy(np.stack([contour(m.numpy(), width) for m in masks]))
    white = torch.ones(3, 1)
    assert torch.equal(out.permute(1, 0, 2, 3)[:, ring], white.expand(3, int(ring.sum())))
    # plain jitter turns the contour away from white, which the closed loop never shows
    plain = jitter_colors([drawn], 0.4, 45.0, torch.Generator().set_state(state))[0]
    assert (plain.permute(1, 0, 2, 3)[:, ring] - 1).abs().max() > 0.05
    # without a highlight (the last sample) it is the plain jitter of the scene
    torch.testing.assert_close(out[-1], plain[-1], atol=1e-6, rtol=0)
    # kept samples pass through bit for bit; the generator alone decides
    again = jitter_colors_under_highlight(
        [drawn], [masks], style, 0.4, 45.0, torch.Generator().set_state(state), prob=0.5
    )[0]
    exact = (again == drawn).flatten(1).all(1)
    assert 0 < int(exact.sum()) < len(drawn)
    assert jitter_colors_under_highlight([drawn], [masks], style, 0.0, 0.0, gen)[0] is drawn


def test_drawn_masks_keep_only_the_routed_views():
    from hint.patterns.vocabulary import BIMANUAL
    from hint.policies.tiny_vla.data import drawn_masks

    views = [str(v) for v in BIMANUAL.views]
    labels = np.array(BIMANUAL.ids)
    packed = np.full((len(labels), len(views), 5), 255, np.uint8)
    out = drawn_masks(packed, labels, views)
    for row, label in enumerate(labels):
        routed = {str(v) for v in BIMANUAL.routed_views(int(label))}
        for k, v in enumerate(views):
            assert (out[row, k] == (255 if v in routed else 0)).all()
    assert (packed == 255).all()  # the input is not modified


def test_keep_highlight_needs_a_highlighted_variant_and_a_jitter():
    with pytest.raises(ValueError, match="highlighted variants"):
        TrainConfig(variant="base", keep_highlight=True, color_jitter=0.2)
    with pytest.raises(ValueError, match="--color-jitter"):
        TrainConfig(variant="hint", keep_highlight=True)
    TrainConfig(variant="highlight", keep_highlight=True, hue_jitter=10.0)


def test_training_with_keep_highlight_redraws_the_rendered_highlight(tmp_path, monkeypatch):
    import test_render

    from hint.data.schema import open_dataset, unpack_mask
    from hint.patterns.vocabulary import BIMANUAL
    from hint.policies.tiny_vla.data import build_cache, inspect_dataset

    monkeypatch.setattr(test_render, "H", 48)  # the policy's size: the masks are drawn at it
    monkeypatch.setattr(test_render, "W", 48)
    raw = write_gt_dataset(tmp_path / "raw")
    data = render_dataset(raw, tmp_path / "hint", RenderOptions(grid=8), progress=False)
    jit = TrainConfig(variant="hint", steps=3, color_jitter=0.3, hue_jitter=30.0, **SMALL)
    keep = TrainConfig(**(jit.to_json() | {"keep_highlight": True}))
    for name, c in (("jit", jit), ("keep1", keep), ("keep2", keep)):
        train_tiny_vla(data, tmp_path / name, c, cache=tmp_path / f"cache_{name}", progress=False)
    losses = {n: [h[1] for h in _history(tmp_path / n)] for n in ("jit", "keep1", "keep2")}
    assert losses["keep1"] == losses["keep2"] and losses["keep1"] != losses["jit"]
    assert json.loads((tmp_path / "keep1/train_config.json").read_text())["keep_highlight"]
    # the cache holds the masks where the render drew, and only there
    cache = FrameCache(tmp_path / "cache_keep1")
    assert FrameCache(tmp_path / "cache_jit").highlight_mask is None
    hf = open_dataset(raw).hf_dataset.with_format("numpy")
    batch, _ = cache.batch(np.arange(len(cache)), 1, False, with_masks=True)
    got = batch["hint.highlight_mask"]
    views = [c.removeprefix("observation.images.") for c in cache.cameras]
    for i in range(len(cache)):
        routed = {str(v) for v in BIMANUAL.routed_views(int(hf["hint.pattern"][i]))}
        for k, v in enumerate(views):
            want = unpack_mask(hf[f"hint.mask.{v}"][i], 48, 48) if v in routed else 0
            assert np.array_equal(got[i, k].numpy(), np.zeros((48, 48), bool) | want)
    # at another size than the dataset's the masks do not fit: a clear error
    small = TrainConfig(**(keep.to_json() | {"image_size": 24, "patch_size": 3}))
    with pytest.raises(DatasetSchemaError, match="at one size"):
        train_tiny_vla(data, tmp_path / "small", small, progress=False)
    assert build_cache(inspect_dataset(data), tmp_path / "cache_keep1", 48, progress=False)
