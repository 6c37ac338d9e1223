"""Choosing variant seeds by scene layout, without simulating anything.

A task's ``sample(seed, ...)`` is a pure function of the seed, so the layout of a
scene (where each item lies, which one the plan picks first) is known before an
episode is collected. Demonstration sets can then be aimed at the layouts a
policy handles badly, e.g. first items at the edges of the item region, where
the reference sorting policy's grasps fail (docs/tiny_vla.md), while staying
reproducible: the seeds are a deterministic function of the criterion.
"""

from __future__ import annotations

from hint.bench.tasks import TASKS
from hint.bench.tasks.base import Variant


def first_object_xy(variant: Variant) -> tuple[float, float]:
    """Where the plan's first object lies on the table (x, y in metres)."""
    if not variant.plan:
        raise ValueError(f"{variant.task} seed {variant.seed}: the variant has an empty plan")
    name = variant.plan[0].object
    for p in variant.placements:
        if p.entity.name == name:
            return float(p.pos[0]), float(p.pos[1])
    raise ValueError(f"{variant.task} seed {variant.seed}: no placement for {name!r}")


def outside(x: float, band: tuple[float, float]) -> bool:
    lo, hi = band
    return x < lo or x > hi


def seeds_with_first_object_outside(
    task: str,
    split: str,
    setting: str | None,
    band: tuple[float, float],
    count: int,
    start: int = 0,
    search: int = 10_000,
) -> tuple[int, ...]:
    """The first ``count`` seeds from ``start`` on whose first object's x lies outside
    ``band`` = (lo, hi) metres."""
    lo, hi = band
    if lo >= hi:
        raise ValueError(f"band must be (lo, hi) with lo < hi, got {band}")
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose from {sorted(TASKS)}")
    spec = TASKS[task]()
    found: list[int] = []
    for seed in range(start, start + search):
        if outside(first_object_xy(spec.sample(seed, split, setting))[0], band):
            found.append(seed)
            if len(found) == count:
                return tuple(found)
    raise ValueError(
        f"only {len(found)} of {search} {task}/{split} seeds from {start} have their first "
        f"object outside x in {band}; widen the band or search further"
    )
