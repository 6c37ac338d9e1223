"""Scoring from simulator state only, for any policy (paper, supplement "Metrics").

Per episode: the semantic decisions y_i (the object first grasped in a
pick-release cycle, the receptacle it was released in), the subtask credits
s_j in {0, 0.5, 1} and full-trial success z. The judge watches contacts
between entities and each arm's fingers, so it needs nothing from the policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hint.bench.scene import Scene
from hint.bench.tasks.base import Variant

LIFT_MIN = 0.01  # m above its resting height before a touch counts as a grasp
RELEASE_STEPS = 3  # control steps without both fingers on it before an object counts as let go


@dataclass
class Cycle:
    """One grasp -> release of an object."""

    object: str
    arm: str
    t_grasp: int
    t_release: int | None = None
    place: str | None = None  # receptacle the object came to rest in (None: elsewhere)


@dataclass
class Score:
    decisions: list[int]  # y_i
    credits: list[float]  # s_j
    full_success: bool  # z
    cycles: list[dict] = field(default_factory=list)

    @property
    def intention_score(self) -> float:
        return float(np.mean(self.decisions)) if self.decisions else 0.0

    @property
    def subtask_success(self) -> float:
        return float(np.mean(self.credits)) if self.credits else 0.0

    def as_dict(self) -> dict:
        return {
            "decisions": self.decisions,
            "credits": self.credits,
            "full_success": self.full_success,
            "IS": self.intention_score,
            "SubSR": self.subtask_success,
            "cycles": self.cycles,
        }


CONTAINER_KINDS = ("receptacle", "slot", "fixture", "base")
INSERT_MIN_DEPTH = 0.008  # a peg counts as inserted once its base is this far below the block top
HOLE_TOLERANCE = 0.004  # peg reference point within this of the block's hole reference


def receptacle_at(scene: Scene, name: str) -> str | None:
    """The receptacle or slot whose footprint holds entity ``name`` (low enough to be in it)."""
    p = scene.entity_center(name)
    # blocks first: a peg inserted in a seated block is in the block, not the fixture
    for ent in sorted(scene.entities.values(), key=lambda e: e.kind != "base"):
        if ent.kind not in CONTAINER_KINDS:
            continue
        g = scene.entity_pose(ent.name)[0]
        if ent.kind == "base":  # a peg is "in" a block when it is inserted in its hole
            if name in scene.entities and scene.entities[name].kind == "peg":
                q = scene.entity_pose(name)[0]
                if (
                    np.linalg.norm(q[:2] - g[:2]) < HOLE_TOLERANCE
                    and q[2] < g[2] + ent.height - INSERT_MIN_DEPTH
                ):
                    return ent.name
            continue
        half = ent.attrs["half"]
        if abs(p[0] - g[0]) < half and abs(p[1] - g[1]) < half and p[2] < g[2] + ent.height + 0.04:
            return ent.name
    return None


class EpisodeJudge:
    """Watches one episode step by step; ``score()`` applies the task's rules."""

    def __init__(self, scene: Scene, variant: Variant):
        self.scene, self.variant = scene, variant
        m = scene.model
        self._fingers = {}
        for arm in scene.robot.arms:
            bodies = [m.jnt_bodyid[m.joint(j).id] for j in arm.fingers]
            self._fingers[arm.side] = set(bodies)
        self._entity_body = {m.body(ent.body).id: name for name, ent in scene.entities.items()}
        self._rest_z = {
            n: scene.entity_pose(n)[0][2] for n, e in scene.entities.items() if e.movable
        }
        self.cycles: list[Cycle] = []
        self._held: dict[str, Cycle] = {}
        self._lost: dict[str, int] = {}  # held entity -> control steps without a grip
        self.t = 0

    @property
    def holding(self) -> bool:
        """Some arm holds an entity right now."""
        return bool(self._held)

    def _touching(self) -> dict[str, set[str]]:
        """entity -> arms with every finger touching it."""
        m, d = self.scene.model, self.scene.data
        pairs: set[tuple[str, int]] = set()
        for c in d.contact[: d.ncon]:
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            for a, b in ((b1, b2), (b2, b1)):
                name = self._entity_body.get(a)
                if name is not None:
                    pairs.add((name, b))
        out: dict[str, set[str]] = {}
        for side, fingers in self._fingers.items():
            for name in self._rest_z:
                if all((name, f) in pairs for f in fingers):
                    out.setdefault(name, set()).add(side)
        return out

    def update(self) -> list[dict]:
        """Advance one control step; returns the events that happened in it."""
        events: list[dict] = []
        touching = self._touching()
        for name in self._rest_z:
            z = self.scene.entity_pose(name)[0][2]
            arms = touching.get(name, set())
            if name not in self._held and arms and z > self._rest_z[name] + LIFT_MIN:
                cyc = Cycle(object=name, arm=sorted(arms)[0], t_grasp=self.t)
                self._held[name] = cyc
                self.cycles.append(cyc)
                events.append({"type": "grasp", "object": name, "arm": cyc.arm, "t": self.t})
            elif name in self._held and not arms:
                # a finger slipping off for a step mid-carry is not a release
                self._lost[name] = self._lost.get(name, 0) + 1
                if self._lost[name] >= RELEASE_STEPS:
                    cyc = self._held.pop(name)
                    cyc.t_release = self.t - RELEASE_STEPS + 1
                    self._lost.pop(name)
                    events.append(
                        {"type": "release", "object": name, "arm": cyc.arm, "t": cyc.t_release}
                    )
            elif name in self._held:
                self._lost.pop(name, None)
        # a released object's place is where it rests (re-evaluated until grasped again)
        for cyc in self.cycles:
            if cyc.t_release is not None and cyc.object not in self._held:
                latest = max(c.t_grasp for c in self.cycles if c.object == cyc.object)
                if cyc.t_grasp == latest:
                    cyc.place = receptacle_at(self.scene, cyc.object)
        for name in self._rest_z:
            if name not in self._held and self.scene.entity_pose(name)[0][2] < 0.03:
                self._rest_z[name] = min(self._rest_z[name], self.scene.entity_pose(name)[0][2])
        self.t += 1
        return events

    def score(self) -> Score:
        return SCORERS[self.variant.task](self.scene, self.variant, self.cycles)


def score_sorting(scene: Scene, variant: Variant, cycles: list[Cycle]) -> Score:
    """Sorting: per item, binary credit for ending in its group's receptacle.

    Decisions, per pick-release cycle (up to one per required subtask): the
    object is an item not yet in its right receptacle; it was released into
    the right one. Missing cycles count as wrong decisions.
    """
    goal_of = {s.object: s.goal for s in variant.plan}
    sorted_already: set[str] = set()
    decisions: list[int] = []
    for cyc in cycles[: len(variant.plan)]:
        decisions.append(int(cyc.object in goal_of and cyc.object not in sorted_already))
        right = cyc.object in goal_of and cyc.place == goal_of[cyc.object]
        decisions.append(int(right))
        if right:
            sorted_already.add(cyc.object)
    decisions += [0] * (2 * len(variant.plan) - len(decisions))
    credits = [float(receptacle_at(scene, obj) == goal) for obj, goal in goal_of.items()]
    return Score(
        decisions=decisions,
        credits=credits,
        full_success=all(c == 1.0 for c in credits),
        cycles=[c.__dict__.copy() for c in cycles],
    )


def face_up(scene: Scene, name: str, tol: float = 0.9) -> bool:
    """The entity's top face (+z of its frame) points up."""
    return bool(scene.entity_pose(name)[1][2, 2] > tol)


def score_spelling(scene: Scene, variant: Variant, cycles: list[Cycle]) -> Score:
    """Spelling: per slot, 1 for the right letter face-up in it, 0.5 for the right letter
    face-down there or placed in another slot, else 0. Decisions per cycle: the block
    grasped is the next letter still missing; it was released in that letter's slot."""
    goal_of = {s.object: s.goal for s in variant.plan}
    credits = []
    for sub in variant.plan:
        where = receptacle_at(scene, sub.object)
        if where == sub.goal:
            credits.append(1.0 if face_up(scene, sub.object) else 0.5)
        elif where is not None and where.startswith("slot_"):
            credits.append(0.5)
        else:
            credits.append(0.0)
    decisions: list[int] = []
    placed: set[str] = set()
    for cyc in cycles[: len(variant.plan)]:
        needed = next((s.object for s in variant.plan if s.object not in placed), None)
        decisions.append(int(cyc.object == needed))
        right = cyc.object in goal_of and cyc.place == goal_of[cyc.object]
        decisions.append(int(right))
        if right:
            placed.add(cyc.object)
    decisions += [0] * (2 * len(variant.plan) - len(decisions))
    return Score(
        decisions=decisions,
        credits=credits,
        full_success=all(c == 1.0 for c in credits),
        cycles=[c.__dict__.copy() for c in cycles],
    )


def _yaw(scene: Scene, name: str) -> float:
    R = scene.entity_pose(name)[1]
    return float(np.arctan2(R[1, 0], R[0, 0]))


SEAT_TOLERANCE = 0.009  # per axis: the pocket leaves 8 mm of play around the block
SEAT_YAW_TOLERANCE = 0.35  # rad between the block's and the fixture's marks


def seated(scene: Scene, block: str, fixture: str = "fixture") -> tuple[bool, bool]:
    """(the block sits in the fixture pocket, and with its mark aligned)."""
    b, f = scene.entity_pose(block)[0], scene.entity_pose(fixture)[0]
    inside = bool(
        np.abs(b[:2] - f[:2]).max() < SEAT_TOLERANCE
        and b[2] < f[2] + 0.012
        and face_up(scene, block)
    )
    d = (_yaw(scene, block) - _yaw(scene, fixture) + np.pi) % (2 * np.pi) - np.pi
    return inside, inside and abs(d) < SEAT_YAW_TOLERANCE


def score_peg(scene: Scene, variant: Variant, cycles: list[Cycle]) -> Score:
    """Peg insertion: stage 1 scores 1 for the named block seated with its mark aligned,
    0.5 for it seated the wrong way round; stage 2 scores 1 for the matching peg
    inserted into that block. Decisions: the block grasped first, where it went; the
    peg grasped next, where it went."""
    seat, insert = variant.plan
    inside, aligned = seated(scene, seat.object, seat.goal)
    credits = [1.0 if aligned else 0.5 if inside else 0.0]
    credits.append(float(receptacle_at(scene, insert.object) == insert.goal))
    decisions: list[int] = []
    for sub, cyc in zip(variant.plan, cycles[: len(variant.plan)], strict=False):
        decisions.append(int(cyc.object == sub.object))
        decisions.append(int(cyc.object == sub.object and cyc.place == sub.goal))
    decisions += [0] * (2 * len(variant.plan) - len(decisions))
    return Score(
        decisions=decisions,
        credits=credits,
        full_success=all(c == 1.0 for c in credits),
        cycles=[c.__dict__.copy() for c in cycles],
    )


SCORERS = {"sorting": score_sorting, "spelling": score_spelling, "peg": score_peg}
