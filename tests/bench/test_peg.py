import mujoco
import numpy as np
import pytest

from hint.bench.entities import PEG_CLEARANCE, _hole_cells
from hint.bench.robot import ALOHA_VIPERX
from hint.bench.scene import Scene
from hint.bench.scoring import Cycle, score_peg
from hint.bench.tasks.peg import COLOURS_ID, COLOURS_OOD, SHAPE_OF_ID, PegInsertionTask


def test_variants_id_by_colour_ood_by_relation_with_new_pairs():
    t = PegInsertionTask()
    ids = [t.sample(s, "id") for s in range(12)]
    assert all(v.details["shapes"] == SHAPE_OF_ID and v.details["relation"] is None for v in ids)
    assert all(f"the {v.details['target']} block" in v.instruction for v in ids)
    oods = [t.sample(s, "ood") for s in range(20)]
    assert not set(COLOURS_ID) & set(COLOURS_OOD)
    assert {v.details["relation"] for v in oods} == {
        "above",
        "below",
        "to the left of",
        "to the right of",
    }
    assert all(v.details["relation"] in v.instruction for v in oods)
    assert len({tuple(sorted(v.details["shapes"].items())) for v in oods}) > 1
    for v in oods:  # the plan follows the relation: target and reference are neighbours
        seat, insert = v.plan
        assert seat.goal == "fixture" and insert.goal == seat.object and insert.dexterous
        assert insert.object == f"{v.details['shape']}_peg"
    a, b = t.sample(5, "ood"), t.sample(5, "ood")
    assert a.instruction == b.instruction and [p.pos for p in a.placements] == [
        p.pos for p in b.placements
    ]


def test_both_layouts_keeps_the_split_items_and_draws_either_layout():
    t = PegInsertionTask()
    layouts = set()
    for seed in range(12):
        for split, colours in (("id", COLOURS_ID), ("ood", COLOURS_OOD)):
            own, both = t.sample(seed, split), t.sample(seed, split, "both_layouts")
            assert own.details["layout"] == split
            blocks = [p for p in both.placements if p.entity.name.endswith("_block")]
            assert {p.entity.name.removesuffix("_block") for p in blocks} == set(colours)
            # the split's instruction kind: by colour in ID, by relation in OOD
            assert (both.details["relation"] is None) == (split == "id")
            fixture_y = next(p.pos[1] for p in both.placements if p.entity.name == "fixture")
            assert fixture_y == (0.40 if both.details["layout"] == "id" else 0.64)
            if both.details["layout"] == split:  # that seed's own scene, unchanged
                assert both.placements == own.placements
                assert both.instruction == own.instruction
            layouts.add((split, both.details["layout"]))
    assert len(layouts) == 4  # each split's items seen in both layouts


def test_the_block_arm_is_set_by_what_the_cameras_see():
    # a row's middle block sits within a 1 cm jitter of the centre line: always the left
    # arm's, never a coin flip on the jitter's sign; the side blocks go to their own side
    t, arms = PegInsertionTask(), {}
    for seed in range(60):
        for split in ("id", "ood"):
            v = t.sample(seed, split, "both_layouts")
            x = next(p.pos[0] for p in v.placements if p.entity.name == v.plan[0].object)
            kind = "middle" if abs(x) < 0.02 else "left side" if x < 0 else "right side"
            arms.setdefault(kind, set()).add(v.plan[0].arm)
    assert arms == {"middle": {"left"}, "left side": {"left"}, "right side": {"right"}}


@pytest.mark.parametrize("shape", ["circular", "rectangular", "l_shaped"])
def test_holes_are_cut_and_pegs_fit_with_the_clearance(shape):
    hole = _hole_cells(shape, 9)
    assert 5 <= hole.sum() <= 25 and not hole[0].any() and not hole[:, 0].any()  # walls all round
    with pytest.raises(ValueError, match="unknown peg shape"):
        _hole_cells("star", 9)
    assert 0.001 <= PEG_CLEARANCE <= 0.002


def _put(scene, name, xy, yaw=0.0, z=0.003):
    jnt = scene.model.joint(scene.entities[name].body + "/free")
    adr = jnt.qposadr[0]
    scene.data.qpos[adr : adr + 3] = [xy[0], xy[1], z]
    scene.data.qpos[adr + 3 : adr + 7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]


def test_peg_credits():
    v = PegInsertionTask().sample(0, "id")
    sc = Scene(ALOHA_VIPERX, v.placements)
    seat, insert = v.plan
    fx = next(p.pos for p in v.placements if p.entity.name == "fixture")
    _put(sc, seat.object, fx[:2])
    _put(sc, insert.object, fx[:2], z=0.003 + 0.012)  # peg base 12 mm into the 20 mm hole
    mujoco.mj_forward(sc.model, sc.data)
    cycles = [
        Cycle(seat.object, seat.arm, 0, 1, "fixture"),
        Cycle(insert.object, insert.arm, 2, 3, seat.object),
    ]
    s = score_peg(sc, v, cycles)
    assert s.credits == [1.0, 1.0] and s.full_success and s.decisions == [1, 1, 1, 1]

    _put(sc, seat.object, fx[:2], yaw=np.pi)  # seated, mark pointing the wrong way
    _put(sc, insert.object, (fx[0] + 0.1, fx[1]), z=0.0)  # peg left on the table
    mujoco.mj_forward(sc.model, sc.data)
    s = score_peg(sc, v, cycles)
    assert s.credits == [0.5, 0.0] and not s.full_success

    other = next(
        p.entity.name
        for p in v.placements
        if p.entity.kind == "base" and p.entity.name != seat.object
    )
    s = score_peg(sc, v, [Cycle(other, "left", 0, 1, "fixture")])
    assert s.decisions == [0, 0, 0, 0]
    sc.close()


@pytest.mark.parametrize(("split", "seed"), [("id", 2), ("ood", 3)])
def test_expert_seats_and_inserts(split, seed):
    from hint.bench.experts_check import run_expert

    r = run_expert("peg", split, None, seed)
    assert r["success"] and r["credits"] == [1.0, 1.0], r
