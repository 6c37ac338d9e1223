"""Vision pre-training on labelled HINT-Bench frames (real MuJoCo scenes, real expert)
and loading the encoder into tiny_vla training."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from hint.policies.tiny_vla.pretrain_vision import (
    BACKGROUND,
    ENCODER_PREFIXES,
    PretrainConfig,
    entity_classes,
    foreground_cross_entropy,
    load_encoder,
    patch_shares,
    pretrain_vision,
)

sys.path.insert(0, str(Path(__file__).parent))
from tiny_vla_helpers import SMALL_TRAIN

ENCODER_SIZES = {
    k: SMALL_TRAIN[k]
    for k in (
        "image_size",
        "patch_size",
        "stem_channels",
        "dim_model",
        "n_heads",
        "dim_feedforward",
        "n_vision_layers",
    )
}


def test_patch_shares_are_each_class_share_of_each_patch_row_major():
    cm = np.zeros((4, 4), np.int16)
    cm[0, 0] = 2  # one pixel of class 2 in the top-left 2x2 patch
    cm[2:, 2:] = 1  # the bottom-right patch is all class 1
    s = patch_shares(cm, 2, 3)
    assert s.shape == (4, 3)
    np.testing.assert_allclose(s.sum(-1), 1.0)
    np.testing.assert_allclose(s[0], [0.75, 0.0, 0.25])
    np.testing.assert_allclose(s[1], [1.0, 0.0, 0.0])  # top-right
    np.testing.assert_allclose(s[3], [0.0, 1.0, 0.0])  # bottom-right
    with pytest.raises(ValueError, match="does not split"):
        patch_shares(np.zeros((5, 5), np.int16), 2, 3)


def test_entity_classes_map_scene_indices_to_the_task_vocabulary():
    seg = np.array([[-1, 0], [1, 1]])
    out = entity_classes(seg, ["carrot", "blue_basket"], ["apple", "blue_basket", "carrot"])
    np.testing.assert_array_equal(out, [[0, 3], [2, 2]])  # 0: background, then 1 + vocab index


def test_foreground_loss_ignores_background_only_patches():
    logits = torch.zeros(1, 2, 3, requires_grad=True)
    only_bg = torch.tensor([[[1.0, 0, 0], [1.0, 0, 0]]])
    loss = foreground_cross_entropy(logits, only_bg, 0.05)
    assert float(loss.detach()) == 0.0
    loss.backward()  # still part of the graph
    mixed = torch.tensor([[[0.8, 0.2, 0.0], [1.0, 0, 0]]])
    # one patch kept, its foreground renormalised to class 1 alone: -log(1/2) with equal logits
    assert float(foreground_cross_entropy(logits, mixed, 0.05)) == pytest.approx(np.log(2))


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory):
    out = tmp_path_factory.mktemp("pretrain")
    cfg = PretrainConfig(
        episodes=2, every=4, max_steps=40, steps=30, batch_size=4, holdout=0.5, **ENCODER_SIZES
    )
    return out, pretrain_vision(out, cfg, progress=False)


def test_pretraining_writes_an_encoder_and_reports_held_out_accuracy(pretrained):
    out, record = pretrained
    with np.load(out / "frames.npz") as z:
        images, classes, episode = z["images"], z["classes"], z["episode"]
    assert images.shape[1:] == (3, 48, 48, 3) and classes.shape == images.shape[:-1]
    assert set(np.unique(episode)) == {0, 1}
    assert record["classes"][0] == BACKGROUND
    # the scenes' items and baskets are labelled, and fruit / vegetable groups exist
    seen = {record["classes"][c] for c in np.unique(classes) if c}
    assert {"blue_basket", "red_basket"} <= seen and len(seen) >= 4
    assert {"fruit", "vegetable"} <= set(record["groups"])
    h = record["held_out"]
    assert h["entity_patches"] > 0 and h["item_group_patches"] > 0
    assert 0.0 <= h["entity_patch_accuracy"] <= 1.0
    state = load_file(out / "vision.safetensors")
    assert state and all(k.startswith(ENCODER_PREFIXES) for k in state)
    assert (out / "loss.png").stat().st_size > 1000
    assert json.loads((out / "vision_config.json").read_text())["seeds"] == [50000, 50001]


def test_rerunning_reuses_the_frames_and_refuses_other_settings(pretrained, tmp_path):
    from hint.policies.tiny_vla.pretrain_vision import collect_frames

    out, _ = pretrained
    before = (out / "frames.npz").stat().st_mtime_ns
    cfg = PretrainConfig(episodes=2, every=4, max_steps=40, **ENCODER_SIZES)
    collect_frames(cfg, out, progress=False)
    assert (out / "frames.npz").stat().st_mtime_ns == before
    with pytest.raises(FileExistsError, match="other settings"):
        collect_frames(PretrainConfig(episodes=3, every=4, max_steps=40), out, progress=False)


def test_the_encoder_loads_into_a_matching_policy_and_refuses_a_mismatch(pretrained):
    from hint.policies.tiny_vla.modeling_tiny_vla import TinyVLA
    from hint.policies.tiny_vla.pretrain_vision import encoder_config

    out, record = pretrained
    cfg = PretrainConfig(**ENCODER_SIZES)
    model = TinyVLA(encoder_config(cfg, record["views"]))
    names = load_encoder(model, out)
    state = load_file(out / "vision.safetensors")
    assert names == sorted(state)
    for k, v in state.items():
        torch.testing.assert_close(model.state_dict()[k], v)
    wider = TinyVLA(
        encoder_config(
            PretrainConfig(**{**ENCODER_SIZES, "dim_model": 64}),
            ["global", "left_wrist", "right_wrist"],
        )
    )
    with pytest.raises(ValueError, match="does not fit"):
        load_encoder(wider, out)
    other_cams = TinyVLA(encoder_config(cfg, ["global", "right_wrist", "left_wrist"]))
    with pytest.raises(ValueError, match="cameras"):
        load_encoder(other_cams, out)
    with pytest.raises(FileNotFoundError, match="pretrain-vision"):
        load_encoder(model, out / "nothing")


def test_training_starts_from_the_encoder_and_a_zero_scale_keeps_it(pretrained, tmp_path):
    from hint.policies.tiny_vla.train import TrainConfig, train_tiny_vla

    sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
    from test_render import write_gt_dataset

    out, _ = pretrained
    raw = write_gt_dataset(tmp_path / "raw")
    tc = TrainConfig(
        variant="base", steps=3, vision_init=str(out), vision_lr_scale=0.0, **SMALL_TRAIN
    )
    train_tiny_vla(raw, tmp_path / "run", tc, progress=False)
    run = tmp_path / "run/checkpoints/last"
    raw_state = load_file(run / "training_state/model.safetensors")  # the raw weights
    ema_state = load_file(run / "pretrained_model/model.safetensors")
    init = load_file(out / "vision.safetensors")
    for k, v in init.items():
        torch.testing.assert_close(raw_state[f"model.{k}"], v)  # the encoder did not move
    # ... while the rest learnt (the EMA lags behind weights that moved)
    assert not torch.equal(
        raw_state["model.action_head.weight"], ema_state["model.action_head.weight"]
    )
    assert json.loads((tmp_path / "run/train_config.json").read_text())["vision_init"] == str(out)
    with pytest.raises(FileNotFoundError, match="pretrain-vision"):
        TrainConfig(vision_init=str(tmp_path / "missing"))


def test_the_committed_sorting_encoder_fits_the_default_policy():
    from hint.policies.tiny_vla.modeling_tiny_vla import TinyVLA
    from hint.policies.tiny_vla.pretrain_vision import encoder_config

    folder = Path(__file__).parents[2] / "checkpoints" / "vision" / "sorting"
    record = json.loads((folder / "vision_config.json").read_text())
    model = TinyVLA(encoder_config(PretrainConfig(), record["views"]))
    assert load_encoder(model, folder)  # the recipe's sizes (TinyVLAConfig defaults)
    assert record["seeds"][0] == 50000 and record["config"]["task"] == "sorting"


def test_the_cli_names_a_missing_encoder_and_refuses_frames_of_other_settings(
    pretrained, tmp_path, capsys
):
    from hint.cli import main

    argv = ["train-policy", "--policy", "tiny_vla", "--variant", "base", "--dataset"]
    argv += [str(tmp_path), "--out", str(tmp_path / "run"), "--vision-init"]
    assert main([*argv, str(tmp_path / "none")]) == 2
    assert "hint pretrain-vision" in capsys.readouterr().err
    out, _ = pretrained  # its frames were cut at 40 steps, which these settings do not ask
    assert main(["pretrain-vision", "--out", str(out), "--episodes", "2", "--every", "4"]) == 2
    assert "other settings" in capsys.readouterr().err


def test_patch_accuracy_can_leave_a_class_out_of_truth_and_guesses():
    from hint.policies.tiny_vla.pretrain_vision import patch_accuracy

    # one view, two patches; classes: background, fruit, object (a basket)
    table = np.array([[[[0.5, 0.1, 0.4], [1.0, 0.0, 0.0]]]], np.float32)
    logits = torch.tensor([[[0.0, 1.0, 3.0], [5.0, 0.0, 0.0]]])  # the basket wins the patch
    assert patch_accuracy(logits, table, 0.05) == (1.0, 1)  # the basket is its main entity
    # scoring fruit alone: the basket can neither be the truth nor the guess
    assert patch_accuracy(logits, table, 0.05, drop=2) == (1.0, 1)
    assert patch_accuracy(logits, table, 0.2, drop=2) == (0.0, 0)  # 10% fruit: not counted
