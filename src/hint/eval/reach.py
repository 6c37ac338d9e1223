"""How close each plan item's arm came to it: the numbers behind a ``pick`` failure.

A pick failure can mean the arm never went to the item, went there but never came
down to grasp height, or came down and closed beside it. The videos show which; these
per-item numbers count it. ``ReachTracker`` follows, every control step, the end
effector of the arm the reference plan assigns to each item (HINT-Bench's measured
``ee_state``) and the item's position in the simulator (privileged, like the scoring):

- ``min_xy_mm``: the closest the gripper came to the item in x-y, over the episode;
- ``min_z_mm``: the lowest the gripper got (above the table) while within
  ``NEAR_MM`` of it in x-y (None: never that close). The scripted expert grasps at
  ``ExpertConfig.grasp_height`` (29 mm) and approaches at 10 cm above the item's top.

``reach_funnel`` turns a cell's records into counts for the report.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

NEAR_MM = 40.0  # "above the item": within 4 cm in x-y (long items are grasped off-centre)
DESCENDED_MM = 45.0  # "at grasp height": within 16 mm of the expert's 29 mm


def xy_distance_mm(ee_xy: np.ndarray, item_xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(ee_xy, float) - np.asarray(item_xy, float)) * 1000.0)


class ReachTracker:
    """Per plan item (object, arm): the closest x-y approach and the lowest height near it."""

    def __init__(self, items: Sequence[tuple[str, str]], sides: Sequence[str], ee_dim: int):
        self.items = [(str(o), str(a)) for o, a in items]
        self.col = {s: i * ee_dim for i, s in enumerate(sides)}
        self.min_xy = [np.inf] * len(self.items)
        self.min_z: list[float | None] = [None] * len(self.items)

    def update(self, ee_state: np.ndarray, positions: dict[str, np.ndarray]) -> None:
        """One step: ``ee_state`` in the ee layout (per arm x, y, z, ...), item positions."""
        ee = np.asarray(ee_state, float)
        for k, (obj, arm) in enumerate(self.items):
            if obj not in positions or arm not in self.col:
                continue
            c = self.col[arm]
            d = xy_distance_mm(ee[c : c + 2], np.asarray(positions[obj])[:2])
            self.min_xy[k] = min(self.min_xy[k], d)
            if d <= NEAR_MM:
                z = float(ee[c + 2]) * 1000.0
                self.min_z[k] = z if self.min_z[k] is None else min(self.min_z[k], z)

    def summary(self) -> list[dict]:
        return [
            {
                "object": obj,
                "arm": arm,
                "min_xy_mm": None if not np.isfinite(d) else round(d, 1),
                "min_z_mm": None if z is None else round(z, 1),
            }
            for (obj, arm), d, z in zip(self.items, self.min_xy, self.min_z, strict=True)
        ]


def reach_funnel(records: Sequence, item: int = 0) -> dict | None:
    """For plan item ``item`` over a cell's trials: how many had the arm above it, at grasp
    height there, and grasping it (a cycle on it); None when no record carries reach data
    (older records, or a crash)."""
    rows = [(r, r.reach[item]) for r in records if len(getattr(r, "reach", []) or []) > item]
    if not rows:
        return None
    near = [x for x in rows if x[1]["min_z_mm"] is not None]
    low = [x for x in near if x[1]["min_z_mm"] <= DESCENDED_MM]
    grasped = [r for r, x in rows if any(c.get("object") == x["object"] for c in r.cycles)]
    xy = [x["min_xy_mm"] for _, x in rows if x["min_xy_mm"] is not None]
    return {
        "trials": len(rows),
        "above": len(near),
        "descended": len(low),
        "grasped": len(grasped),
        "median_min_xy_mm": float(np.median(xy)) if xy else None,
    }
