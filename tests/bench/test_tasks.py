import numpy as np
import pytest

from hint.bench.facts import scene_facts
from hint.bench.tasks.sorting import (
    FRUITS_ID,
    FRUITS_OOD,
    VEGETABLES_ID,
    VEGETABLES_OOD,
    SortingTask,
)


def _categories(variant):
    return {p.entity.attrs["category"] for p in variant.placements if p.entity.kind == "item"}


def test_same_seed_same_variant_other_seed_differs():
    t = SortingTask()
    a, b, c = t.sample(3, "id", "easy"), t.sample(3, "id", "easy"), t.sample(4, "id", "easy")
    assert a.instruction == b.instruction and a.plan == b.plan
    assert [p.pos for p in a.placements] == [p.pos for p in b.placements]
    assert [p.pos for p in a.placements] != [p.pos for p in c.placements]


def test_category_sets_and_ood_disjoint_from_id():
    assert len(FRUITS_ID) + len(VEGETABLES_ID) >= 8
    assert len(FRUITS_OOD) + len(VEGETABLES_OOD) >= 6
    assert not set(FRUITS_ID + VEGETABLES_ID) & set(FRUITS_OOD + VEGETABLES_OOD)
    t = SortingTask()
    for seed in range(20):
        assert _categories(t.sample(seed, "id", "mixed")) <= set(FRUITS_ID + VEGETABLES_ID)
        assert _categories(t.sample(seed, "ood", "mixed")) <= set(FRUITS_OOD + VEGETABLES_OOD)


def test_easy_mapping_fixed_mixed_mapping_varies_and_is_stated():
    t = SortingTask()
    easy = [t.sample(s, "id", "easy").details["mapping"] for s in range(20)]
    assert all(m == {"fruit": "blue", "vegetable": "red"} for m in easy)
    mixed = [t.sample(s, "id", "mixed") for s in range(20)]
    assert len({v.details["mapping"]["fruit"] for v in mixed}) == 2
    for v in mixed:
        assert v.details["mapping"]["fruit"] in v.instruction
    ood = [t.sample(s, "ood", "mixed") for s in range(20)]
    assert all(v.details["receptacle"] == "plate" for v in ood)
    assert {c for v in ood for c in v.details["mapping"].values()}.isdisjoint({"blue", "red"})


def test_plan_maps_every_item_to_its_group_receptacle():
    t = SortingTask()
    for seed in range(10):
        v = t.sample(seed, "ood", "mixed")
        ents = {p.entity.name: p.entity for p in v.placements}
        for sub in v.plan:
            group = ents[sub.object].attrs["group"]
            assert ents[sub.goal].attrs["colour"] == v.details["mapping"][group]
        items = [p for p in v.placements if p.entity.kind == "item"]
        xy = np.array([p.pos[:2] for p in items])
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
        assert d.min() >= 0.085  # no overlapping items


def test_plan_order_each_arm_front_most_first_arms_alternate():
    """The expert's order is one a policy can see: per side by y (front-most first), the
    arms taking turns while both have items; the planner's inventory follows it."""
    t = SortingTask()
    for seed in range(12):
        v = t.sample(seed, "id", "easy" if seed % 2 else "mixed")
        pos = {p.entity.name: p.pos for p in v.placements}
        for sub in v.plan:
            assert sub.arm == ("left" if pos[sub.object][0] < 0 else "right")
        for side in ("left", "right"):
            ys = [pos[s.object][1] for s in v.plan if s.arm == side]
            assert ys == sorted(ys), (seed, side)
        arms = [s.arm for s in v.plan]
        n = min(arms.count("left"), arms.count("right"))
        assert arms[: 2 * n] == ["left", "right"] * n, (seed, arms)
        cats = {p.entity.name: p.entity.attrs.get("category") for p in v.placements}
        assert list(scene_facts(v).items) == [cats[s.object].replace("_", " ") for s in v.plan]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"split": "test"}, "split must be one of"), ({"setting": "hard"}, "setting must be one of")],
)
def test_bad_kwargs(kwargs, match):
    args = {"seed": 0, "split": "id", "setting": "easy"} | kwargs
    with pytest.raises(ValueError, match=match):
        SortingTask().sample(**args)
    with pytest.raises(ValueError, match="n_items"):
        SortingTask(n_items=9)
