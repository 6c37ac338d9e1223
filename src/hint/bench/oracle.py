"""Privileged HINT-Bench ground truth for the closed loop: names, masks, patterns.

- ``PhraseResolver``: the grounder phrase of a plan ("apple", "red basket",
  "letter C block", "slot 2", "white circular peg", "circular hole of the red
  block") -> the scene entity it names. Oracle perception needs it; an unknown
  phrase resolves to None, so a wrong commitment is never silently boxed.
- ``LiveSegmentation``: ``SegmentationSource`` over the simulator's
  per-view entity segmentation (``HintBenchEnv(ground_truth=True)``).
- ``ScenePatternOracle``: the manipulation pattern from simulator state, for
  any policy (not only the expert): the report's ground-truth timeline and the
  ``oracle`` router. Rules, per control step:

    an arm holds an entity (judge: both fingers on it, lifted)
        -> dexterous_contact(arm) when it is a peg within ``insert_xy`` of a
           block's hole and below ``insert_z`` above the block top,
        -> transport_contact otherwise;
    else an arm's grasp point is within ``near_xy`` of a movable entity not
        resting in a receptacle, and lower than ``near_z`` above its top
        (just under the expert's approach height) -> pre_contact(arm);
    else free_move.

  On expert rollouts it agrees with the expert's by-construction labels on
  most frames (tests/bench/test_oracle.py measures it); the boundaries differ
  by a few frames because the judge needs the object lifted before it counts
  a grasp.
"""

from __future__ import annotations

import re

import numpy as np

from hint.bench.expert import DEX_LEFT, DEX_RIGHT, FREE, PRE_LEFT, PRE_RIGHT, TRANSPORT
from hint.bench.scoring import receptacle_at
from hint.bench.tasks.base import Variant
from hint.types import View


def _norm(phrase: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"[^a-z0-9 ]", " ", phrase.lower().replace("_", " "))).strip()


def entity_phrases(variant: Variant) -> dict[str, str]:
    """Every phrase the planners use for an entity of this variant -> its name."""
    out: dict[str, str] = {}
    for p in variant.placements:
        e, a = p.entity, p.entity.attrs
        names = [e.name]
        if e.kind == "item":
            names.append(str(a["category"]))
        elif e.kind == "receptacle":
            names.append(f"{a['colour']} {a['type']}")
        elif e.kind == "block":
            names += [
                f"letter {a['letter']} block",
                f"{a['letter']} block",
                f"letter {a['letter']}",
            ]
        elif e.kind == "slot":
            names += [f"slot {a['index'] + 1}", f"position {a['index'] + 1}"]
        elif e.kind == "fixture":
            names += ["block slot", "fixture"]
        elif e.kind == "base":
            names += [f"{a['colour']} block", f"{a['shape']} hole of the {a['colour']} block"]
        elif e.kind == "peg":
            names += [f"{a['colour']} {a['shape']} peg", f"{a['shape']} peg"]
        for n in names:
            out.setdefault(_norm(n), e.name)
    return out


class PhraseResolver:
    def __init__(self, variant: Variant):
        self.table = entity_phrases(variant)

    def __call__(self, phrase: str) -> str | None:
        return self.table.get(_norm(phrase))


class LiveSegmentation:
    """Masks of named entities from the environment's last rendered segmentation."""

    def __init__(self, env):
        if not env.ground_truth:
            raise ValueError("LiveSegmentation needs HintBenchEnv(ground_truth=True)")
        self.env = env

    def target_mask(self, view: View, entity: str | None) -> np.ndarray | None:
        names = self.env.variant.entity_names()
        seg = self.env.last_segmentation.get(view)
        if entity is None or entity not in names or seg is None:
            return None
        return seg == names.index(entity)


class ScenePatternOracle:
    """Ground-truth pattern label from the scene and the episode judge (see module doc)."""

    def __init__(
        self, near_xy: float = 0.05, near_z: float = 0.09, insert_xy: float = 0.015, insert_z=0.03
    ):
        self.near_xy, self.near_z = near_xy, near_z
        self.insert_xy, self.insert_z = insert_xy, insert_z

    def label(self, env) -> int:
        scene, judge = env.scene, env.judge
        pre = {"left": PRE_LEFT, "right": PRE_RIGHT}
        dex = {"left": DEX_LEFT, "right": DEX_RIGHT}
        for name, cycle in judge._held.items():
            ent = scene.entities[name]
            if ent.kind == "peg" and self._inserting(scene, name):
                return dex[cycle.arm]
            return TRANSPORT
        best: tuple[float, int] | None = None
        for arm in scene.robot.arms:
            p_ee = scene.ee_pose(arm.side)[0]
            for name, ent in scene.entities.items():
                # an object already resting in a receptacle is not what the arm goes for
                if not ent.movable or receptacle_at(scene, name) is not None:
                    continue
                q = scene.entity_pose(name)[0]
                d = float(np.linalg.norm(p_ee[:2] - q[:2]))
                near = d < self.near_xy and p_ee[2] < q[2] + ent.height + self.near_z
                if near and (best is None or d < best[0]):
                    best = (d, pre[arm.side])
        return FREE if best is None else best[1]

    def _inserting(self, scene, peg: str) -> bool:
        q = scene.entity_pose(peg)[0]
        for name, ent in scene.entities.items():
            if ent.kind != "base":
                continue
            g = scene.entity_pose(name)[0]
            if (
                np.linalg.norm(q[:2] - g[:2]) < self.insert_xy
                and q[2] < g[2] + ent.height + self.insert_z
            ):
                return True
        return False
