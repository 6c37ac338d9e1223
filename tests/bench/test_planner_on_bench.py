"""The offline grammar planner (issue: semantics) on every HINT-Bench instruction template."""

import pytest

from hint.bench.facts import scene_facts
from hint.bench.tasks import TASKS
from hint.bench.tasks.sorting import FRUITS_OOD, VEGETABLES_OOD


@pytest.fixture(scope="module")
def planner():
    from hint.semantics.planner import GrammarPlanner

    return GrammarPlanner()


def _variants(task, seeds=range(30)):
    t = TASKS[task]()
    return [
        t.sample(s, split, setting)
        for s in seeds
        for split in ("id", "ood")
        for setting in t.settings
    ]


def test_sorting_plans_send_every_item_to_its_receptacle(planner):
    for v in _variants("sorting"):
        plan = planner.plan(v.instruction, scene=scene_facts(v))
        goal_colour = {s.obj: s.goal.split()[0] for s in plan.subtasks}
        ents = {
            p.entity.attrs.get("category"): p.entity
            for p in v.placements
            if p.entity.kind == "item"
        }
        assert len(plan.subtasks) == len(ents), v.instruction
        for cat, ent in ents.items():
            want = v.details["mapping"][ent.attrs["group"]]
            assert goal_colour[cat.replace("_", " ")] == want, (v.instruction, cat)


def test_spelling_plans_spell_the_word_in_order(planner):
    for v in _variants("spelling"):
        plan = planner.plan(v.instruction, scene=scene_facts(v))
        letters = [s.attributes["letter"].upper() for s in plan.subtasks]
        assert "".join(letters) == v.details["word"], v.instruction


def test_peg_plans_pick_the_named_or_related_block_and_its_peg(planner):
    for v in _variants("peg"):
        plan = planner.plan(v.instruction, scene=scene_facts(v))
        assert plan.facts["selected_block_color"] == v.details["target"], v.instruction
        assert plan.facts["selected_peg_shape"] == v.details["shape"].replace("_", " ")


def test_embedding_categoriser_on_the_ood_categories(planner):
    """World knowledge for items the lexicon may not list: the MiniLM decision alone."""
    emb = planner.categorizer
    wrong = [n for n in FRUITS_OOD if emb.embedding_category(n.replace("_", " ")) != "fruit"]
    wrong += [
        n for n in VEGETABLES_OOD if emb.embedding_category(n.replace("_", " ")) != "vegetable"
    ]
    assert not wrong
