"""How close each plan item's arm came to it: the numbers behind a ``pick`` failure.

A pick failure can mean the arm never went to the item, went there but never came
down to grasp height, or came down and closed beside it. The videos show which; these
per-item numbers count it. ``ReachTracker`` follows, every control step, the end
effector of the arm the reference plan assigns to each item (HINT-Bench's measured
``ee_state``) and the item's position in the simulator (privileged, like the scoring):

- ``min_xy_mm``: the closest the gripper came to the item in x-y, over the episode;
- ``min_z_mm``: the lowest the gripper got (above the table) while within
  ``NEAR_MM`` of it in x-y (None: never that close). The scripted expert approaches at
  10 cm above the item's top and grasps at ``grasp_mm``: the entity's ``grasp_z``
  (40 mm for a peg's holed block, 52 mm for a peg) or ``ExpertConfig.grasp_height``
  (29 mm: sorting's items, spelling's letter blocks);

and, for a ``place`` failure, where the item went relative to its plan goal (the
basket, plate or slot it belongs in):

- ``goal_min_xy_mm``: the closest the item's centre came to its goal's footprint in
  x-y (0: over it; goals without a footprint, like a peg's hole, by their centre);
- ``goal_end_xy_mm``: how far from it the item was when the episode ended.

An item carried to the wrong slot, dropped on the way or let go beside the goal reads
differently here. ``reach_funnel`` and ``place_funnel`` turn a cell's records into
counts for the report.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

NEAR_MM = 40.0  # "above the item": within 4 cm in x-y (long items are grasped off-centre)
DESCENT_MARGIN_MM = 16.0  # "at grasp height": within this of the expert's grasp height
DEFAULT_GRASP_MM = 29.0  # ExpertConfig.grasp_height; records written before grasp_mm


def xy_distance_mm(ee_xy: np.ndarray, item_xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(ee_xy, float) - np.asarray(item_xy, float)) * 1000.0)


def outside_mm(item_xy: np.ndarray, goal_xy: np.ndarray, half: float) -> float:
    """x-y distance from ``item_xy`` to the square of half-size ``half`` m around
    ``goal_xy`` (0 inside it; the distance to the centre when ``half`` is 0), in mm."""
    d = np.maximum(np.abs(np.asarray(item_xy, float) - np.asarray(goal_xy, float)) - half, 0.0)
    return float(np.linalg.norm(d) * 1000.0)


@dataclass
class _ItemReach:
    """One plan item's spec and what the tracker has seen of it so far."""

    object: str
    arm: str
    goal: str | None = None
    half: float = 0.0  # the goal's footprint half-size, m (0: its centre)
    grasp_mm: float = DEFAULT_GRASP_MM  # the expert's grasp height for it
    min_xy: float = np.inf
    min_z: float | None = None
    goal_min: float | None = None
    goal_end: float | None = None

    def see_goal(self, item_xy: np.ndarray, goal_xy: np.ndarray) -> None:
        g = outside_mm(item_xy, goal_xy, self.half)
        self.goal_end = g
        self.goal_min = g if self.goal_min is None else min(self.goal_min, g)

    def see_hand(self, hand: np.ndarray, item_xy: np.ndarray) -> None:
        """``hand``: the arm's x, y, z (m)."""
        d = xy_distance_mm(hand[:2], item_xy)
        self.min_xy = min(self.min_xy, d)
        if d <= NEAR_MM:
            z = float(hand[2]) * 1000.0
            self.min_z = z if self.min_z is None else min(self.min_z, z)


class ReachTracker:
    """Per plan item (object, arm[, goal[, goal half-size m[, grasp height m]]]): the
    closest x-y approach and the lowest height near it, and the item's closest and last
    x-y distance to its goal's square footprint (to its centre when the half-size is
    None). The grasp height (default 29 mm) is what ``reach_funnel`` measures the
    descent against."""

    def __init__(self, items: Sequence[tuple], sides: Sequence[str], ee_dim: int):
        self.items = [
            _ItemReach(
                str(it[0]),
                str(it[1]),
                goal=str(it[2]) if len(it) > 2 and it[2] else None,
                half=float(it[3]) if len(it) > 3 and it[3] else 0.0,
                grasp_mm=float(it[4]) * 1000.0 if len(it) > 4 and it[4] else DEFAULT_GRASP_MM,
            )
            for it in items
        ]
        self.col = {s: i * ee_dim for i, s in enumerate(sides)}

    def names(self) -> set[str]:
        """The entities whose positions ``update`` needs."""
        return {it.object for it in self.items} | {it.goal for it in self.items if it.goal}

    def update(self, ee_state: np.ndarray, positions: dict[str, np.ndarray]) -> None:
        """One step: ``ee_state`` in the ee layout (per arm x, y, z, ...), entity positions."""
        ee = np.asarray(ee_state, float)
        for it in self.items:
            if it.object not in positions:
                continue
            item_xy = np.asarray(positions[it.object])[:2]
            if it.goal in positions:
                it.see_goal(item_xy, np.asarray(positions[it.goal])[:2])
            if it.arm in self.col:
                c = self.col[it.arm]
                it.see_hand(ee[c : c + 3], item_xy)

    def summary(self) -> list[dict]:
        def mm(v):
            return None if v is None or not np.isfinite(v) else round(float(v), 1)

        out = []
        for it in self.items:
            row = {
                "object": it.object,
                "arm": it.arm,
                "min_xy_mm": mm(it.min_xy),
                "min_z_mm": mm(it.min_z),
                "grasp_mm": mm(it.grasp_mm),
            }
            if it.goal is not None:
                row |= {
                    "goal": it.goal,
                    "goal_min_xy_mm": mm(it.goal_min),
                    "goal_end_xy_mm": mm(it.goal_end),
                }
            out.append(row)
        return out


def descended_below_mm(reach_row: dict) -> float:
    """The height (mm) under which a reach row's gripper counts as at grasp height."""
    return float(reach_row.get("grasp_mm") or DEFAULT_GRASP_MM) + DESCENT_MARGIN_MM


def reach_funnel(records: Sequence, item: int = 0) -> dict | None:
    """For plan item ``item`` over a cell's trials: how many had the arm above it, at grasp
    height there (within ``DESCENT_MARGIN_MM`` of the item's ``grasp_mm``; 29 mm for
    records written before it), and grasping it (a cycle on it); None when no record
    carries reach data (older records, or a crash)."""
    rows = [(r, r.reach[item]) for r in records if len(getattr(r, "reach", []) or []) > item]
    if not rows:
        return None
    near = [x for x in rows if x[1]["min_z_mm"] is not None]
    low = [x for x in near if x[1]["min_z_mm"] <= descended_below_mm(x[1])]
    grasped = [r for r, x in rows if any(c.get("object") == x["object"] for c in r.cycles)]
    xy = [x["min_xy_mm"] for _, x in rows if x["min_xy_mm"] is not None]
    return {
        "trials": len(rows),
        "above": len(near),
        "descended": len(low),
        "grasped": len(grasped),
        "median_min_xy_mm": float(np.median(xy)) if xy else None,
    }


BROUGHT_MM = 10.0  # "brought to its goal": the item's centre within 1 cm of its footprint


def place_funnel(records: Sequence, item: int = 0) -> dict | None:
    """For plan item ``item`` over the cell's trials that grasped it: how many brought it
    within ``BROUGHT_MM`` of its goal and how many placed it there (a cycle on it that
    rests in the goal), with the median closest and final distances; None when no
    record carries goal data (older records, tasks without goals)."""
    rows = [
        (r, r.reach[item])
        for r in records
        if len(getattr(r, "reach", []) or []) > item and r.reach[item].get("goal")
    ]
    if not rows:
        return None
    grasped = [(r, x) for r, x in rows if any(c.get("object") == x["object"] for c in r.cycles)]
    closest = [x["goal_min_xy_mm"] for _, x in grasped if x.get("goal_min_xy_mm") is not None]
    end = [x["goal_end_xy_mm"] for _, x in grasped if x.get("goal_end_xy_mm") is not None]
    placed = [
        r
        for r, x in grasped
        if any(c.get("object") == x["object"] and c.get("place") == x["goal"] for c in r.cycles)
    ]
    return {
        "trials": len(rows),
        "grasped": len(grasped),
        "brought": sum(1 for v in closest if v <= BROUGHT_MM),
        "placed": len(placed),
        "median_goal_min_xy_mm": float(np.median(closest)) if closest else None,
        "median_goal_end_xy_mm": float(np.median(end)) if end else None,
    }
