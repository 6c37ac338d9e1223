import mujoco
import numpy as np
import pytest

from hint.bench.entities import letter_texture
from hint.bench.robot import ALOHA_VIPERX
from hint.bench.scene import Scene
from hint.bench.scoring import Cycle, score_spelling
from hint.bench.tasks.spelling import LETTERS_ID, LETTERS_OOD, WORDS_ID, WORDS_OOD, SpellingTask


def test_word_lists_and_splits_are_disjoint():
    assert not set(WORDS_ID) & set(WORDS_OOD)
    assert not set(LETTERS_ID) & set(LETTERS_OOD)
    assert all(set(w) <= set(LETTERS_ID) for w in WORDS_ID)
    assert all(set(w) <= set(LETTERS_OOD) for w in WORDS_OOD)
    t = SpellingTask()
    for seed in range(10):
        v = t.sample(seed, "ood")
        letters = {p.entity.attrs["letter"] for p in v.placements if p.entity.kind == "block"}
        assert set(v.details["word"]) < letters  # word letters plus distractors
        assert letters <= set(LETTERS_OOD)
        assert v.details["word"] in v.instruction
        assert [s.goal for s in v.plan] == [f"slot_{i}" for i in range(len(v.details["word"]))]


def test_letter_texture_draws_the_letter():
    a, b = letter_texture("A", "yellow"), letter_texture("B", "yellow")
    assert a.shape == (64, 64, 3) and a.dtype == np.uint8
    assert (a.min(axis=-1) < 60).sum() > 50  # dark ink on a light block
    assert not np.array_equal(a, b)


def _set_pose(scene, name, xy, flip=False):
    jnt = scene.model.joint(scene.entities[name].body + "/free")
    adr = jnt.qposadr[0]
    scene.data.qpos[adr : adr + 3] = [xy[0], xy[1], 0.04 if flip else 0.004]
    scene.data.qpos[adr + 3 : adr + 7] = [0, 1, 0, 0] if flip else [1, 0, 0, 0]


@pytest.fixture
def spelled():
    v = SpellingTask().sample(0, "id")
    sc = Scene(ALOHA_VIPERX, v.placements)
    yield v, sc
    sc.close()


def test_spelling_credits(spelled):
    v, sc = spelled
    slot_xy = {p.entity.name: p.pos[:2] for p in v.placements if p.entity.kind == "slot"}
    for sub in v.plan:
        _set_pose(sc, sub.object, slot_xy[sub.goal])
    mujoco.mj_forward(sc.model, sc.data)
    cycles = [Cycle(s.object, s.arm, i, i + 1, s.goal) for i, s in enumerate(v.plan)]
    s = score_spelling(sc, v, cycles)
    assert s.credits == [1.0, 1.0, 1.0] and s.full_success and s.intention_score == 1.0

    # the first letter face down in its slot: half credit, trial failed
    _set_pose(sc, v.plan[0].object, slot_xy[v.plan[0].goal], flip=True)
    mujoco.mj_forward(sc.model, sc.data)
    s = score_spelling(sc, v, cycles)
    assert s.credits[0] == 0.5 and not s.full_success

    # first and second letters swapped: right letters, wrong slots -> 0.5 each
    _set_pose(sc, v.plan[0].object, slot_xy[v.plan[1].goal])
    _set_pose(sc, v.plan[1].object, slot_xy[v.plan[0].goal])
    mujoco.mj_forward(sc.model, sc.data)
    s = score_spelling(sc, v, cycles)
    assert s.credits[:2] == [0.5, 0.5]

    # grasping a distractor first is a wrong decision
    distractor = next(
        p.entity.name
        for p in v.placements
        if p.entity.kind == "block" and p.entity.name not in {x.object for x in v.plan}
    )
    s = score_spelling(sc, v, [Cycle(distractor, "left", 0, 1, None)])
    assert s.decisions[:2] == [0, 0]


@pytest.mark.parametrize(("split", "seed"), [("id", 0), ("ood", 1)])
def test_expert_spells_a_word(split, seed):
    from hint.bench.experts_check import run_expert

    r = run_expert("spelling", split, None, seed)
    assert r["success"] and r["credits"] == [1.0, 1.0, 1.0], r


def test_both_layouts_keeps_the_split_items_and_draws_either_layout():
    t = SpellingTask()
    layouts = set()
    for seed in range(12):
        for split, letters in (("id", LETTERS_ID), ("ood", LETTERS_OOD)):
            own, both = t.sample(seed, split), t.sample(seed, split, "both_layouts")
            assert own.details["layout"] == split
            assert both.details["word"] == own.details["word"]  # the same words and letters
            blocks = [p for p in both.placements if p.entity.kind == "block"]
            assert {p.entity.attrs["letter"] for p in blocks} <= set(letters)
            slot_y = {p.pos[1] for p in both.placements if p.entity.kind == "slot"}
            block_y = [p.pos[1] for p in blocks]
            if both.details["layout"] == "id":  # slots in front, blocks behind them
                assert slot_y == {0.38} and min(block_y) >= 0.47
            else:
                assert slot_y == {0.69} and max(block_y) <= 0.58
            if both.details["layout"] == split:  # that seed's own scene, unchanged
                assert both.placements == own.placements
            layouts.add((split, both.details["layout"]))
    assert len(layouts) == 4  # each split's items seen in both layouts
