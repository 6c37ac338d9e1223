import pytest

from hint.bench.seeds import first_object_xy, outside, seeds_with_first_object_outside
from hint.bench.tasks import SortingTask


def test_first_object_is_where_the_plan_starts():
    v = SortingTask().sample(3, "id", "easy")
    pos = {p.entity.name: p.pos for p in v.placements}
    x, y = first_object_xy(v)
    assert (x, y) == pytest.approx(pos[v.plan[0].object][:2])
    # the plan starts with the left arm's front-most item, so it lies in the left region
    assert -0.27 <= x <= -0.13 and v.plan[0].arm == "left"


def test_picked_seeds_are_the_first_ones_outside_the_band():
    band = (-0.24, -0.155)
    seeds = seeds_with_first_object_outside("sorting", "id", "mixed", band, 6, start=1200)
    task = SortingTask()
    xs = {s: first_object_xy(task.sample(s, "id", "mixed"))[0] for s in range(1200, seeds[-1] + 1)}
    assert list(seeds) == [s for s, x in xs.items() if outside(x, band)]
    assert len(seeds) == 6 and len(xs) > 6  # some scenes in between were inside the band
    # deterministic: the recipe's command line is the same every time
    assert seeds == seeds_with_first_object_outside("sorting", "id", "mixed", band, 6, start=1200)


def test_seed_picking_refuses_bad_input():
    with pytest.raises(ValueError, match="lo < hi"):
        seeds_with_first_object_outside("sorting", "id", "easy", (0.1, -0.1), 3)
    with pytest.raises(ValueError, match="unknown task"):
        seeds_with_first_object_outside("stacking", "id", None, (-0.2, -0.1), 3)
    with pytest.raises(ValueError, match="widen the band"):  # every first item is inside
        seeds_with_first_object_outside("sorting", "id", "easy", (-1.0, 1.0), 1, search=50)
