"""Fine-grained subtask prompts (`--prompt subtask`): per-frame texts from the episodes'
plans, through a render and a takeover set's segments, into tiny_vla's training batches."""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from hint.bench.collect import CollectConfig, collect, read_episode_log
from hint.bench.prompts import episode_subtask_prompts
from hint.bench.takeover import Takeover
from hint.data.render import RenderOptions, render_dataset
from hint.data.schema import SUBTASK_KEY, DatasetSchemaError, open_dataset

sys.path.insert(0, str(Path(__file__).parent))
from test_takeover import build_ee_tiny_vla


@pytest.fixture(scope="module")
def taken(tmp_path_factory):
    """One sorting takeover episode written as several expert segments, and its render."""
    root = tmp_path_factory.mktemp("prompts")
    ckpt = build_ee_tiny_vla(root / "ckpt")
    base = dict(task="sorting", setting="mixed", episodes=1, seed=5, image_size=48)
    base |= dict(action_space="ee", max_steps=600)
    takeover = Takeover(str(ckpt), steps=(6, 6), switches=3, expert_steps=(15, 15))
    collect(root / "taken", CollectConfig(**base, takeover=takeover), progress=False)
    prior = RenderOptions(highlight=False, prior=True, grid=8)
    rendered = render_dataset(root / "taken", root / "taken.prior", prior, progress=False)
    return root, root / "taken", rendered


def test_every_segment_of_an_episode_gets_its_plan_in_the_task_managers_words(taken):
    _, raw, rendered = taken
    record = read_episode_log(raw)[0]
    assert len(record["segments"]) > 1
    plan = [s["instruction"] for s in record["variant"]["plan"]]  # the bench's own phrasing
    for root in (raw, rendered):  # a render reads its source's collect log
        prompts = episode_subtask_prompts(root)
        assert sorted(prompts) == list(range(len(record["segments"])))
        # sorting's grammar-planner phrasing is the bench's: "put the <item> in the <basket>"
        assert all(list(p) == plan for p in prompts.values())


def test_the_cache_gives_each_frame_the_prompt_of_its_subtask(taken, tmp_path):
    from hint.policies.tiny_vla.data import add_plan_prompts, build_cache, inspect_dataset

    _, raw, rendered = taken
    info = inspect_dataset(rendered)
    cache = build_cache(info, tmp_path / "cache", 48, progress=False)
    assert cache.subtask_prompts is None
    with pytest.raises(DatasetSchemaError, match="add_plan_prompts"):
        cache.batch(np.arange(4), 4, False, prompt="subtask")
    cache = add_plan_prompts(cache, info)
    plan = [s["instruction"] for s in read_episode_log(raw)[0]["variant"]["plan"]]
    subtask = np.asarray(open_dataset(rendered).hf_dataset.with_format("numpy")[SUBTASK_KEY])
    subtask = subtask.reshape(-1)
    assert subtask.max() == len(plan)  # the frames after the last place ("done")
    idx = np.arange(len(cache))
    batch, _ = cache.batch(idx, 4, False, prompt="subtask")
    expected = [plan[min(int(s), len(plan) - 1)] for s in subtask]
    assert batch["task"] == expected
    episode, _ = cache.batch(idx, 4, False)  # the default stays the episode's instruction
    assert set(episode["task"]) == {read_episode_log(raw)[0]["instruction"]}
    # written once: reopening the cache reads them back
    again = add_plan_prompts(build_cache(info, tmp_path / "cache", 48, progress=False), info)
    assert again.subtask_prompts == cache.subtask_prompts


def test_phase_prompts_switch_from_the_pick_to_the_place_where_the_target_becomes_the_goal(
    taken, tmp_path
):
    from hint.policies.tiny_vla.data import add_plan_prompts, build_cache, inspect_dataset

    _, raw, rendered = taken
    info = inspect_dataset(rendered)
    cache = build_cache(info, tmp_path / "cache", 48, progress=False)
    with pytest.raises(DatasetSchemaError, match="no phase prompts"):
        cache.batch(np.arange(4), 4, False, prompt="phase")
    cache = add_plan_prompts(cache, info, "phase")
    assert cache.subtask_prompts is None  # one kind does not stand in for the other
    plan = read_episode_log(raw)[0]["variant"]["plan"]
    ids = {n: int(i) for i, n in json.loads((raw / "meta/hint_entities.json").read_text()).items()}
    hf = open_dataset(rendered).hf_dataset.with_format("numpy")
    subtask = np.asarray(hf[SUBTASK_KEY]).reshape(-1)
    target = np.asarray(hf["hint.target"]).reshape(-1)
    batch, _ = cache.batch(np.arange(len(cache)), 4, False, prompt="phase")
    expected = []
    for s, t in zip(subtask.tolist(), target.tolist(), strict=True):
        sub = plan[min(s, len(plan) - 1)]
        placing = s >= len(plan) or t == ids[sub["goal"]]
        expected.append(sub["instruction"] if placing else f"pick up the {sub['object']}")
    assert batch["task"] == expected
    # both phases of the first subtask occur, the pick first
    first = [x for x, s in zip(expected, subtask.tolist(), strict=True) if s == 0]
    assert first[0] == f"pick up the {plan[0]['object']}" and first[-1] == plan[0]["instruction"]
    # both kinds live side by side in one cache
    both = add_plan_prompts(cache, info, "subtask")
    assert set(both.plan_prompts) == {"subtask", "phase"}
    again = build_cache(info, tmp_path / "cache", 48, progress=False)
    assert again.plan_prompts["phase"][0] == cache.plan_prompts["phase"][0]


def test_a_prompt_shift_reads_a_nearby_frames_prompt_of_the_same_episode(taken, tmp_path):
    from hint.policies.tiny_vla.data import (
        ConcatFrames,
        add_plan_prompts,
        build_cache,
        inspect_dataset,
    )

    _, _, rendered = taken
    info = inspect_dataset(rendered)
    cache = add_plan_prompts(build_cache(info, tmp_path / "c", 48, progress=False), info, "phase")
    n = len(cache)
    exact, _ = cache.batch(np.arange(n), 4, False, prompt="phase")
    # the first frame whose phase differs from the one before it: a switch
    switch = next(i for i in range(1, n) if exact["task"][i] != exact["task"][i - 1])
    idx = np.array([switch, switch - 1, 0, n - 1])  # unsorted on purpose
    shift = np.array([-1, 1, -5, 7])
    batch, _ = cache.batch(idx, 4, False, prompt="phase", prompt_shift=shift)
    # the batch comes sorted by frame: 0, switch - 1, switch, n - 1
    assert batch["task"] == [
        exact["task"][0],  # clipped at the episode's first frame
        exact["task"][switch],  # one late: already the next phase's text
        exact["task"][switch - 1],  # one early: still the previous phase's
        exact["task"][n - 1],  # clipped at its last
    ]
    # two caches pooled: each sample keeps its own shift
    both = ConcatFrames([cache, cache])
    pooled, _ = both.batch(idx + n, 4, False, prompt="phase", prompt_shift=shift)
    assert pooled["task"] == batch["task"]
    with pytest.raises(ValueError, match="plan prompts"):
        cache.batch(idx, 4, False, prompt_shift=shift)


def test_shifted_frames_stay_inside_their_episode():
    from hint.policies.tiny_vla.data import episode_first_frames, shifted_frames

    ends = np.array([3, 3, 3, 7, 7, 7, 7])
    starts = episode_first_frames(ends)
    assert starts.tolist() == [0, 0, 0, 3, 3, 3, 3]
    idx = np.array([0, 2, 3, 5, 6])
    got = shifted_frames(idx, np.array([-2, 2, -1, 1, 3]), starts, ends)
    assert got.tolist() == [0, 2, 3, 6, 6]


def test_prompt_jitter_trains_and_is_refused_without_plan_prompts(taken, tmp_path):
    import torch

    from hint.policies.tiny_vla.train import TrainConfig, prompt_shifts, train_tiny_vla

    with pytest.raises(ValueError, match="--prompt subtask or phase"):
        TrainConfig(prompt_jitter=3)
    with pytest.raises(ValueError, match=">= 0"):
        TrainConfig(prompt="phase", prompt_jitter=-1)
    assert prompt_shifts(8, 0, torch.Generator()) is None
    draws = prompt_shifts(4000, 3, torch.Generator().manual_seed(0))
    assert set(draws.tolist()) == set(range(-3, 4))
    _, _, rendered = taken
    small = dict(image_size=48, patch_size=6, chunk_size=4, n_action_steps=2, dim_model=32)
    small |= dict(n_heads=2, dim_feedforward=64, stem_channels=8, n_vision_layers=1)
    small |= dict(n_policy_layers=1, batch_size=8, warmup_steps=1, save_every=1000)
    tc = TrainConfig(variant="base", steps=2, prompt="phase", prompt_jitter=4, **small)
    train_tiny_vla(rendered, tmp_path / "run", tc, progress=False)
    saved = json.loads((tmp_path / "run/train_config.json").read_text())
    assert saved["prompt_jitter"] == 4


def test_training_on_subtask_prompts_is_recorded_in_the_checkpoint(taken, tmp_path):
    from hint.policies.tiny_vla.train import TrainConfig, train_tiny_vla
    from hint.runtime.policy import LeRobotPolicy

    _, raw, rendered = taken
    small = dict(image_size=48, patch_size=6, chunk_size=4, n_action_steps=2, dim_model=32)
    small |= dict(n_heads=2, dim_feedforward=64, stem_channels=8, n_vision_layers=1)
    small |= dict(n_policy_layers=1, batch_size=8, warmup_steps=1, save_every=1000)
    tc = TrainConfig(variant="base", steps=2, prompt="subtask", **small)
    m = train_tiny_vla(rendered, tmp_path / "run", tc, progress=False)
    plan = [s["instruction"] for s in read_episode_log(raw)[0]["variant"]["plan"]]
    assert m["prompt"] == "subtask" and m["subtask_prompts"] == sorted(plan)
    folder = tmp_path / "run/checkpoints/last/pretrained_model"
    assert json.loads((folder / "config.json").read_text())["prompt"] == "subtask"
    LeRobotPolicy.from_pretrained(str(folder)).close()
    with pytest.raises(ValueError, match="prompt"):
        TrainConfig(prompt="words")


def test_language_norm_standardises_the_training_prompts_and_travels_with_the_checkpoint(
    taken, tmp_path
):
    import torch

    from hint.policies.tiny_vla import TinyVLAPolicy
    from hint.policies.tiny_vla.language import embed_tasks
    from hint.policies.tiny_vla.train import TrainConfig, train_tiny_vla

    _, raw, rendered = taken
    small = dict(image_size=48, patch_size=6, chunk_size=4, n_action_steps=2, dim_model=32)
    small |= dict(n_heads=2, dim_feedforward=64, stem_channels=8, n_vision_layers=1)
    small |= dict(n_policy_layers=1, batch_size=8, warmup_steps=1, save_every=1000)
    tc = TrainConfig(variant="base", steps=2, prompt="subtask", language_norm=True, **small)
    m = train_tiny_vla(rendered, tmp_path / "run", tc, progress=False)
    plan = sorted({s["instruction"] for s in read_episode_log(raw)[0]["variant"]["plan"]})
    assert m["language_norm"]["prompts"] == len(plan)
    folder = tmp_path / "run/checkpoints/last/pretrained_model"
    model = TinyVLAPolicy.from_pretrained(folder).model
    e = embed_tasks(plan)
    z = (e - model.lang_mean) / model.lang_scale
    torch.testing.assert_close(z.mean(0), torch.zeros(e.shape[1]), atol=1e-5, rtol=0)
    assert float(z.pow(2).mean()) == pytest.approx(1.0, rel=1e-4)  # unit RMS, one scale
    assert float(model.lang_scale) < 0.05  # the prompts differ by a small part of the vector
    # without the flag the model has no such buffers (checkpoints from before load as ever)
    plain = train_tiny_vla(
        rendered, tmp_path / "plain", TrainConfig(variant="base", steps=1, **small), False
    )
    assert plain["language_norm"] is None
    plain_model = TinyVLAPolicy.from_pretrained(
        tmp_path / "plain/checkpoints/last/pretrained_model"
    )
    assert plain_model.model.lang_mean is None


def test_training_on_word_piece_tokens_checks_the_prompts_and_records_the_count(taken, tmp_path):
    from hint.policies.tiny_vla import TinyVLAPolicy
    from hint.policies.tiny_vla.language import count_word_pieces
    from hint.policies.tiny_vla.train import TrainConfig, train_tiny_vla

    _, raw, rendered = taken
    small = dict(image_size=48, patch_size=6, chunk_size=4, n_action_steps=2, dim_model=32)
    small |= dict(n_heads=2, dim_feedforward=64, stem_channels=8, n_vision_layers=1)
    small |= dict(n_policy_layers=1, batch_size=8, warmup_steps=1, save_every=1000)
    longest = count_word_pieces(read_episode_log(raw)[0]["instruction"])
    short = TrainConfig(variant="base", steps=1, language_tokens=longest - 1, **small)
    with pytest.raises(ValueError, match=f"--language-tokens {longest}"):
        train_tiny_vla(rendered, tmp_path / "short", short, progress=False)
    assert not (tmp_path / "short/checkpoints").exists()  # refused before training
    tc = TrainConfig(variant="base", steps=2, language_tokens=longest, **small)
    m = train_tiny_vla(rendered, tmp_path / "run", tc, progress=False)
    assert m["language_tokens"] == longest
    folder = tmp_path / "run/checkpoints/last/pretrained_model"
    assert TinyVLAPolicy.from_pretrained(folder).config.prefix_tokens == longest + 1


def test_datasets_without_episode_plans_are_refused_with_the_reason(taken, tmp_path):
    _, raw, rendered = taken
    # a render whose source is gone: the plans went with the collect log
    moved = tmp_path / "moved"
    shutil.copytree(rendered, moved)
    marker = moved / "meta" / "hint_render.json"
    job = json.loads(marker.read_text())
    job["job"]["source"] = str(tmp_path / "gone")
    marker.write_text(json.dumps(job))
    with pytest.raises(DatasetSchemaError, match="no collect log"):
        episode_subtask_prompts(moved)
    plain = tmp_path / "plain"  # a dataset that is no bench collect at all
    shutil.copytree(raw, plain)
    (plain / "meta" / "hint_episodes.jsonl").unlink()
    with pytest.raises(DatasetSchemaError, match="no collect log"):
        episode_subtask_prompts(plain)
    # a log whose scene this version of the bench no longer samples for its seed
    edited = tmp_path / "edited"
    shutil.copytree(raw, edited)
    log = edited / "meta" / "hint_episodes.jsonl"
    recs = [json.loads(line) for line in log.read_text().splitlines()]
    recs[0]["instruction"] = "something else"
    log.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    with pytest.raises(DatasetSchemaError, match="another scene"):
        episode_subtask_prompts(edited)
