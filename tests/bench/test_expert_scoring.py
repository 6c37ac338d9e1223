import itertools

import numpy as np
import pytest

from hint.bench.experts_check import run_expert
from hint.bench.robot import ALOHA_VIPERX
from hint.bench.scene import Scene
from hint.bench.scoring import Cycle, EpisodeJudge, score_sorting
from hint.bench.tasks.sorting import SortingTask


@pytest.mark.parametrize(("split", "setting", "seed"), [("id", "easy", 0), ("ood", "mixed", 1)])
def test_expert_completes_sorting(split, setting, seed):
    result = run_expert("sorting", split, setting, seed)
    assert result["success"], result
    assert result["credits"] == [1.0] * 4 and result["IS"] == 1.0


def test_expert_labels_follow_the_pattern_grammar():
    from hint.bench.expert import ScriptedExpert

    v = SortingTask().sample(0, "id", "easy")
    sc = Scene(ALOHA_VIPERX, v.placements)
    ex = ScriptedExpert(sc, v)
    labels, targets = [], []
    for _ in range(40):  # the first subtask: free move, pre-contact, transport
        st = ex.step()
        sc.apply_joint_action(st.action)
        sc.step_physics(50)
        labels.append(st.label)
        targets.append(st.target)
    sc.close()
    runs = [labels[0]] + [b for a, b in itertools.pairwise(labels) if a != b]
    pre = 2 if v.plan[0].arm == "left" else 3
    assert runs[:3] == [1, pre, 6]
    first_transport = labels.index(6)
    assert set(targets[:first_transport]) == {v.plan[0].object}  # object before the grasp
    assert set(targets[first_transport:]) == {v.plan[0].goal}  # goal while carrying


def _place(scene, name, xy):
    """Teleport an item (freejoint) to rest at xy."""
    jnt = scene.model.joint(scene.entities[name].body + "/free")
    adr = jnt.qposadr[0]
    scene.data.qpos[adr : adr + 3] = [xy[0], xy[1], 0.012]
    scene.data.qpos[adr + 3 : adr + 7] = [1, 0, 0, 0]
    scene.data.qvel[jnt.dofadr[0] : jnt.dofadr[0] + 6] = 0


@pytest.fixture
def sorted_scene():
    v = SortingTask().sample(2, "id", "easy")
    sc = Scene(ALOHA_VIPERX, v.placements)
    yield v, sc
    sc.close()


def test_scoring_crafted_outcomes(sorted_scene):
    import mujoco

    v, sc = sorted_scene
    goal_xy = {p.entity.name: p.pos[:2] for p in v.placements if p.entity.kind == "receptacle"}
    for i, sub in enumerate(v.plan):
        g = goal_xy[sub.goal]
        _place(sc, sub.object, (g[0] + 0.03 * (i % 2) - 0.015, g[1] + 0.03 * (i // 2) - 0.015))
    mujoco.mj_forward(sc.model, sc.data)
    cycles = [Cycle(s.object, s.arm, t, t + 1, s.goal) for t, s in enumerate(v.plan)]
    full = score_sorting(sc, v, cycles)
    assert full.full_success and full.credits == [1.0] * 4 and full.intention_score == 1.0

    # one item in the other receptacle: its credit is 0, the trial fails, the decision is wrong
    wrong = v.plan[0]
    other = next(n for n in goal_xy if n != wrong.goal)
    _place(sc, wrong.object, goal_xy[other])
    mujoco.mj_forward(sc.model, sc.data)
    cycles[0].place = other
    s = score_sorting(sc, v, cycles)
    assert s.credits[0] == 0.0 and not s.full_success
    assert s.decisions[:2] == [1, 0]

    # grasping an item that is already sorted is a wrong object decision
    again = [cycles[1], Cycle(v.plan[1].object, "left", 9, 10, v.plan[1].goal)]
    assert score_sorting(sc, v, again).decisions[2] == 0
    # no cycles at all: every decision is wrong
    assert score_sorting(sc, v, []).decisions == [0] * 8


def test_judge_sees_grasp_and_release():
    v = SortingTask().sample(0, "id", "easy")
    from hint.bench.expert import ScriptedExpert

    sc = Scene(ALOHA_VIPERX, v.placements)
    judge = EpisodeJudge(sc, v)
    ex = ScriptedExpert(sc, v)
    events = []
    for _ in range(80):
        st = ex.step()
        sc.apply_joint_action(st.action)
        sc.step_physics(50)
        events += judge.update()
    sc.close()
    kinds = [(e["type"], e["object"]) for e in events]
    assert kinds[:2] == [("grasp", v.plan[0].object), ("release", v.plan[0].object)]
    assert judge.cycles[0].place == v.plan[0].goal
    assert np.isfinite(judge.score().intention_score)


def _first_pick(variant, config, steps=35):
    """The first arm's commanded yaw (degrees) and label per step, and the scene's end."""
    from hint.bench.expert import ScriptedExpert

    sc = Scene(ALOHA_VIPERX, variant.placements)
    sc.step_physics(50)
    ex = ScriptedExpert(sc, variant, config=config)
    k = 0 if variant.plan[0].arm == "left" else 5
    rows = []
    for _ in range(steps):
        st = ex.step()
        rows.append((st.label, float(np.degrees(st.ee_action[k + 3])), float(st.ee_action[k + 4])))
        sc.apply_joint_action(st.action)
        sc.step_physics(50)
    sc.close()
    return rows


def test_align_turns_the_wrist_above_the_object_not_during_the_reach():
    from hint.bench.expert import ExpertConfig
    from hint.bench.tasks.peg import PegInsertionTask

    v = PegInsertionTask().sample(10009, "id")  # grasp yaw 90 degrees from the approach's
    plain, aligned = _first_pick(v, ExpertConfig()), _first_pick(v, ExpertConfig(align_s=0.5))
    pre = 2 if v.plan[0].arm == "left" else 3

    def reach_end_and_close(rows):
        last_free = max(i for i, r in enumerate(rows) if r[0] == 1)
        close = next(i for i, r in enumerate(rows) if r[2] < 0.5)
        return rows[last_free][1], rows[close][1], close

    free_p, close_p, t_p = reach_end_and_close(plain)
    free_a, close_a, t_a = reach_end_and_close(aligned)
    assert close_a == pytest.approx(close_p, abs=0.5)  # the same grasp yaw ...
    assert free_p == pytest.approx(close_p, abs=2)  # ... reached on the way without align
    assert abs(free_a - close_a) > 60  # ... and above the block with it: a pre_contact turn
    turning = [r for r in aligned if r[0] == pre and abs(r[1] - close_a) > 5]
    assert len(turning) >= 2
    assert t_a - t_p == 5  # 0.5 s more at 10 control steps/s


def test_align_keeps_the_expert_succeeding():
    from hint.bench.expert import ExpertConfig

    for seed in (0, 1):
        r = run_expert("peg", "id", None, seed, config=ExpertConfig(align_s=0.5))
        assert r["success"], r


def test_square_grip_takes_the_faces_nearest_the_approach_and_still_seats():
    from hint.bench.expert import ExpertConfig, ScriptedExpert, _wrap
    from hint.bench.tasks.peg import PegInsertionTask

    task, turns = PegInsertionTask(), {False: [], True: []}
    for seed in range(10):
        v = task.sample(seed, "id")
        side, block = v.plan[0].arm, v.plan[0].object
        sc = Scene(ALOHA_VIPERX, v.placements)
        for square in (False, True):
            ex = ScriptedExpert(sc, v, config=ExpertConfig(square_grip=square))
            turn = _wrap(ex._grasp_yaw(side, block) - ex._natural_yaw(side, block))
            turns[square].append(abs(np.degrees(turn)))
        sc.close()
    # across the x axis the wrist turns up to 90 degrees from the approach, square at most 45
    assert max(turns[True]) <= 45 + 1e-6 < max(turns[False])
    assert np.median(turns[True]) < np.median(turns[False]) - 30
    # the seating allows for the grasp: the expert still completes both stages
    for seed in (0, 3):
        r = run_expert("peg", "id", None, seed, config=ExpertConfig(square_grip=True))
        assert r["success"], r
    # only square footprints: an elongated sorting item is still taken across its x axis
    from hint.bench.tasks.sorting import SortingTask

    v = SortingTask().sample(0, "id", "easy")
    sc = Scene(ALOHA_VIPERX, v.placements)
    side, item = next(
        (s.arm, s.object) for s in v.plan if sc.entities[s.object].attrs["grip_faces"] == 2
    )
    yaws = {
        sq: ScriptedExpert(sc, v, config=ExpertConfig(square_grip=sq))._grasp_yaw(side, item)
        for sq in (False, True)
    }
    sc.close()
    assert yaws[True] == yaws[False]
    # spelling's letter cubes too: the same near-90-degree turns, and the word still spelt
    from hint.bench.tasks.spelling import SpellingTask

    turns = {False: [], True: []}
    for seed in range(6):
        v = SpellingTask().sample(seed, "id", "both_layouts")
        sc = Scene(ALOHA_VIPERX, v.placements)
        for sub in v.plan:
            assert sc.entities[sub.object].attrs["grip_faces"] == 4
            for square in (False, True):
                ex = ScriptedExpert(sc, v, config=ExpertConfig(square_grip=square))
                turn = _wrap(
                    ex._grasp_yaw(sub.arm, sub.object) - ex._natural_yaw(sub.arm, sub.object)
                )
                turns[square].append(abs(np.degrees(turn)))
        sc.close()
    assert max(turns[True]) <= 45 + 1e-6 < max(turns[False])
    r = run_expert("spelling", "id", "both_layouts", 0, config=ExpertConfig(square_grip=True))
    assert r["success"], r


def test_round_grip_takes_round_items_at_the_approach_yaw_and_still_sorts():
    from hint.bench.entities import ITEM_SHAPES
    from hint.bench.expert import ExpertConfig, ScriptedExpert, _wrap
    from hint.bench.tasks.sorting import SortingTask

    task, turns = SortingTask(), {0: [], 2: []}
    for seed in range(6):
        v = task.sample(seed, "id", "easy")
        sc = Scene(ALOHA_VIPERX, v.placements)
        for sub in v.plan:
            faces = sc.entities[sub.object].attrs["grip_faces"]
            if faces == 4:
                continue
            yaw = {}
            for rnd in (False, True):
                ex = ScriptedExpert(sc, v, config=ExpertConfig(round_grip=rnd))
                yaw[rnd] = _wrap(
                    ex._grasp_yaw(sub.arm, sub.object) - ex._natural_yaw(sub.arm, sub.object)
                )
            if faces == 2:  # elongated: unchanged
                assert yaw[True] == yaw[False]
            else:  # round: no turn at all with the option, the item's own yaw without it
                assert abs(yaw[True]) < 1e-9
            turns[faces].append(abs(np.degrees(yaw[False])))
        sc.close()
    assert turns[0] and turns[2] and max(turns[0]) > 20  # the turn the option removes
    # a round item's colliding footprint is a circle about its axis (what makes any yaw grip)
    from hint.bench.entities import CYLINDER, ITEM_GRIP_FACES, SPHERE, item_entity

    for cat, faces in ITEM_GRIP_FACES.items():
        assert cat in ITEM_SHAPES
        if faces == 0:
            ent = item_entity(cat, cat, True)
            parts = [ent.collider] if ent.collider else [p for p in ent.parts if p.collide]
            assert all(p.type in (SPHERE, CYLINDER) and not any(p.euler) for p in parts), cat
            assert all(abs(p.pos[0]) + abs(p.pos[1]) < 1e-9 for p in parts), cat
    for seed in (0, 1):
        r = run_expert("sorting", "id", "easy", seed, config=ExpertConfig(round_grip=True))
        assert r["success"], r
