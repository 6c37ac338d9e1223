import pytest

from hint.patterns.vocabulary import BIMANUAL
from hint.semantics.manager import StaticPlanner, TaskManager
from hint.semantics.parse import ParseError
from hint.semantics.plan import (
    ExecutionContext,
    TaskFamily,
    peg_instruction,
    peg_plan,
    pick_place_plan,
    sorting_plan,
    spelling_plan,
)
from hint.types import Role

GOALS = {"fruit": "blue basket", "vegetable": "red basket"}
OBJECTS = [{"label": "apple", "category": "fruit"}, {"label": "carrot", "category": "vegetable"}]
PEG = {
    "selected_block_color": "green",
    "selected_block_holes_top_to_bottom": ["circular", "l shaped"],
    "selected_peg_color": "yellow",
    "selected_peg_shape": "l shaped",
    "instruction": "x",
}


def test_builders_follow_the_supplement_schemas():
    p = sorting_plan("sort", OBJECTS, GOALS)
    assert [(s.obj, s.goal) for s in p.subtasks] == [
        ("apple", "blue basket"),
        ("carrot", "red basket"),
    ]
    s = spelling_plan("spell CAT", "CAT")
    assert [s.obj for s in s.subtasks] == ["letter C block", "letter A block", "letter T block"]
    assert s.subtasks[2].goal == "slot 3" and s.facts == {"word": "cat"}
    g = peg_plan(peg_instruction(PEG), PEG)
    assert [(x.obj, x.goal) for x in g.subtasks] == [
        ("green block", "block slot"),
        ("yellow l shaped peg", "l shaped hole of the green block"),
    ]
    assert "yellow l shaped peg" in peg_instruction(PEG)
    pp = pick_place_plan("x", {"steps": [{"object": "cup", "goal": "tray"}]})
    assert pp.family is TaskFamily.PICK_PLACE and len(pp) == 1


def test_builders_reject_invalid_payloads():
    with pytest.raises(ParseError, match="category"):
        sorting_plan("s", [{"label": "steak", "category": "meat"}], GOALS)
    with pytest.raises(ParseError):
        spelling_plan("s", "two words")
    with pytest.raises(ValueError, match="no hole"):
        peg_plan("p", {**PEG, "selected_peg_shape": "rectangular"})
    with pytest.raises(ParseError, match="missing key 'goal'"):
        pick_place_plan("x", {"steps": [{"object": "cup"}]})


def test_context_records_history():
    ctx = ExecutionContext(sorting_plan("s", OBJECTS, GOALS))
    ctx = ctx.complete_active()
    assert ctx.completed == (0,) and ctx.active == 1 and not ctx.done
    ctx = ctx.complete_active().complete_active()
    assert ctx.done and ctx.completed == (0, 1)
    with pytest.raises(IndexError):
        _ = ctx.subtask
    # a completion refuted later: pending again, and active once it is the first pending
    assert ctx.reopen(0) == ExecutionContext(ctx.plan, completed=(1,), active=0)
    assert ctx.reopen(1).active == 1 and ctx.reopen(1).completed == (0,)
    assert ctx.reopen(0).reopen(0) == ctx.reopen(0)  # not completed: unchanged


def _manager():
    m = TaskManager(StaticPlanner(sorting_plan("sort", OBJECTS, GOALS)), BIMANUAL)
    m.reset("sort", {})
    return m


def test_role_switch_and_subtask_completion_over_a_pattern_cycle():
    m = _manager()
    # labels: 1 free_move/global, 2 pre_contact/left, 4 dexterous/left, 6 transport/global
    seq = [(1, "apple", Role.OBJECT, 0), (2, "apple", Role.OBJECT, 0)]
    seq += [(6, "blue basket", Role.GOAL, 0), (4, "blue basket", Role.GOAL, 0)]
    seq += [(1, "carrot", Role.OBJECT, 1), (3, "carrot", Role.OBJECT, 1)]
    seq += [(6, "red basket", Role.GOAL, 1)]
    for label, target, role, index in seq:
        c = m.on_transition(label)
        assert (c.target, c.role, c.subtask_index) == (target, role, index), label
    assert c.instruction == "put the carrot in the red basket"
    assert m.context.completed == (0,)
    assert m.on_transition(1) is None and m.done
    assert m.context.completed == (0, 1)


def test_first_transition_into_a_goal_phase_keeps_the_first_subtask():
    m = _manager()
    assert m.on_transition(6).target == "blue basket"
    assert m.on_transition(2).target == "carrot"


def test_context_can_be_supplied_and_manager_needs_reset():
    m = _manager()
    restored = m.context.complete_active()
    c = m.on_transition(1, restored)
    assert c.target == "carrot" and c.instruction == "pick up the carrot"
    assert m.complete_subtask().done
    with pytest.raises(RuntimeError, match="reset"):
        TaskManager(StaticPlanner(restored.plan)).on_transition(1)
