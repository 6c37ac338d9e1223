"""Scripted experts with per-frame ground truth.

The expert reads privileged simulator state (entity poses) and drives the arms
through the same end-effector IK a policy using ``action_space="ee"`` gets.
Every subtask is a chain of moves, each labelled with its routed pattern and
active target, so the labels are exact by construction:

    free_move (1)          gripper open, to above the object        target: object
    pre_contact (2 | 3)    descend and close on the object           target: object
    transport_contact (6)  lift, carry, lower over the goal, release target: goal
    dexterous_contact (4|5) insertion moves for tasks that need them target: goal

A grasp that did not lift the object is retried (up to ``max_retries``) from a
fresh free move, so the labels stay truthful about what the arm is doing.

The expert plans from the arms' measured poses, so it can also take over an
episode mid-way (``resume_plan``: the subtasks not done yet, and the one whose
object an arm already holds, which then starts with the lift and carry). That is
how on-policy recovery data is collected (``hint.bench.takeover``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from hint.bench.ik import EndEffectorIK, tool_yaw, wrap_angle
from hint.bench.scene import Scene
from hint.bench.scoring import receptacle_at
from hint.bench.tasks.base import Subtask, Variant

FREE, PRE_LEFT, PRE_RIGHT, DEX_LEFT, DEX_RIGHT, TRANSPORT = 1, 2, 3, 4, 5, 6

Pose = tuple[np.ndarray, float]  # grasp-point xyz, yaw (see hint.bench.ik)


@dataclass(frozen=True)
class ExpertConfig:
    approach_height: float = 0.10  # above the object's top
    grasp_height: float = 0.029  # grasp point above the table (fingertips stay clear)
    carry_height: float = 0.17
    release_clearance: float = 0.012  # object base above the goal's top at release
    free_speed: float = 0.35  # m/s
    carry_speed: float = 0.28
    max_retries: int = 3
    # seconds spent above the object turning the wrist from the approach yaw (the one that
    # points along the arm, set by where the object lies) to the grasp yaw (set by how the
    # object is turned). 0: the free move turns it on the way, where the object is a few
    # pixels of the overhead view; > 0 turns it where the wrist camera shows the object
    align_s: float = 0.0
    # objects with attrs["grip_faces"] == 4 (square: peg's blocks, letter cubes, grapes) are
    # taken across whichever pair of faces lies nearest the approach yaw, a turn of at most
    # 45 degrees; False: always across the object's x axis, up to 90 degrees from the
    # approach yaw (and near 90 either way round, two scenes apart)
    square_grip: bool = False
    # objects with attrs["grip_faces"] == 0 (a round footprint: apple, orange, ...) are
    # taken at the approach yaw; False: across their x axis like the rest, a yaw set by how
    # the object happens to be turned, which its picture does not show
    round_grip: bool = False
    park: dict = field(
        default_factory=lambda: {"left": (-0.3, 0.5, 0.24), "right": (0.3, 0.5, 0.24)}, hash=False
    )

    def __post_init__(self) -> None:
        if not 0.0 <= self.align_s <= 3.0:
            raise ValueError(f"expert align_s must be between 0 and 3 seconds, got {self.align_s}")

    def options(self) -> dict:
        """The options that change what the expert demonstrates (a collect log records them;
        the rest are the expert's fixed geometry)."""
        return {
            "align_s": self.align_s,
            "square_grip": self.square_grip,
            "round_grip": self.round_grip,
        }


def grasp_z_of(entity, config: ExpertConfig) -> float:
    """Where the expert holds an entity: its grasp point this far above the entity's base
    (tall pegs and seated blocks are held higher than the default grasp height)."""
    return float(entity.attrs.get("grasp_z", config.grasp_height))


@dataclass
class Move:
    label: int
    subtask: int
    target: str | None
    poses: dict[str, Callable[[], Pose]]  # side -> end pose, evaluated when the move starts
    gripper: dict[str, tuple[float, float]]  # side -> (start, end) opening
    duration: float | Callable[[float], float]  # seconds, or f(distance)
    # at the end of the move: None = fine, else moves to run first (a retry)
    check: Callable[[], list[Move] | None] | None = None
    track: bool = False  # re-evaluate the end pose every step (closed-loop insertion)


def _wrap(a: float) -> float:
    return float(wrap_angle(a))


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


@dataclass
class ExpertStep:
    action: np.ndarray  # joint action (14)
    ee_action: np.ndarray  # ee action (10): per arm x, y, z, yaw, gripper
    label: int
    subtask: int
    target: str | None
    done: bool


class ScriptedExpert:
    """Pick-and-place (and insert) expert for any HINT-Bench variant."""

    def __init__(
        self,
        scene: Scene,
        variant: Variant,
        dt: float = 0.1,
        config: ExpertConfig = ExpertConfig(),
        plan: Sequence[Subtask] | None = None,
        held: int | None = None,
    ):
        """``plan``: the subtasks to execute (default: the variant's whole plan); ``held``:
        the index of the first of them when its arm already holds its object (a takeover)."""
        self.scene, self.variant, self.dt, self.cfg = scene, variant, dt, config
        plan = tuple(variant.plan if plan is None else plan)
        if held is not None and (not plan or plan[0].index != held):
            raise ValueError(f"held subtask {held} must be the first of the plan to execute")
        self.ik = EndEffectorIK(scene.robot)
        self.sides = tuple(a.side for a in scene.robot.arms)
        self.ik.sync({s: scene.data.qpos[scene.arms[s].qpos] for s in self.sides})
        # commanded pose per arm, starting from where the arms are
        self.cmd: dict[str, Pose] = {}
        for s in self.sides:
            xyz, R = scene.ee_pose(s)
            self.cmd[s] = (xyz, tool_yaw(R, self.ik.heading[s]))
        self.grip = {s: 1.0 for s in self.sides}
        if held is not None:
            self.grip[plan[0].arm] = 0.0
        self.queue: list[Move] = []
        self.retries: dict[int, int] = {}  # subtask -> grasps retried
        for i, sub in enumerate(plan):
            nxt = plan[i + 1] if i + 1 < len(plan) else None
            self.queue += self._subtask_moves(sub, nxt, held=i == 0 and held is not None)
        self._move: Move | None = None
        self._t = 0.0
        self._start: dict[str, Pose] = {}
        self._end: dict[str, Pose] = {}
        self._T = 1.0
        self.finished = False

    # ------------------------------------------------------------ geometry
    def _pos(self, name: str) -> np.ndarray:
        return self.scene.entity_pose(name)[0]

    def _natural_yaw(self, side: str, name: str) -> float:
        """The yaw pointing from the arm's base to the entity (where it is, not how it turns)."""
        pos = self.scene.entity_pose(name)[0]
        base = self.scene.data.xpos[self.scene.model.body(self.scene.robot.arm(side).base_body).id]
        return _wrap(np.arctan2(pos[1] - base[1], pos[0] - base[0]) - self.ik.heading[side])

    def _grasp_yaw(self, side: str, name: str) -> float:
        """Fingers close across the entity's x axis; pick the natural-looking of the two yaws
        (or of the four a square footprint allows; a round one is taken as it is approached)."""
        R = self.scene.entity_pose(name)[1]
        psi = np.arctan2(R[1, 0], R[0, 0])
        natural = self._natural_yaw(side, name)
        faces = self.scene.entities[name].attrs.get("grip_faces")
        if self.cfg.round_grip and faces == 0:
            return natural
        square = self.cfg.square_grip and faces == 4
        ks = (-1, 0, 1, 2) if square else (-1, 1)
        cands = [_wrap(psi - self.ik.heading[side] + k * np.pi / 2) for k in ks]
        return min(cands, key=lambda y: abs(_wrap(y - natural)))

    def _height(self, name: str) -> float:
        return self.scene.entities[name].height

    def _grasp_z(self, name: str) -> float:
        """Grasp point above the object's base (tall pegs and seated blocks are held higher)."""
        return grasp_z_of(self.scene.entities[name], self.cfg)

    def _yaw_of(self, name: str) -> float:
        R = self.scene.entity_pose(name)[1]
        return float(np.arctan2(R[1, 0], R[0, 0]))

    # -------------------------------------------------------------- plans
    def _park(self, side: str) -> Callable[[], Pose]:
        return lambda: (np.array(self.cfg.park[side], dtype=float), 0.0)

    def _subtask_moves(self, sub: Subtask, nxt: Subtask | None, held: bool = False) -> list[Move]:
        cfg, s, obj, goal = self.cfg, sub.arm, sub.object, sub.goal
        other = [x for x in self.sides if x != s]
        pre = PRE_LEFT if s == "left" else PRE_RIGHT
        dex = DEX_LEFT if s == "left" else DEX_RIGHT
        yaw_box: dict[str, float] = {}

        def above_obj() -> Pose:
            yaw_box["g"] = self._grasp_yaw(s, obj)
            p = self._pos(obj)
            xyz = np.array([p[0], p[1], p[2] + self._height(obj) + cfg.approach_height])
            return xyz, (self._natural_yaw(s, obj) if cfg.align_s > 0 else yaw_box["g"])

        def above_obj_aligned() -> Pose:
            return self.cmd[s][0], yaw_box["g"]

        def at_obj() -> Pose:
            p = self._pos(obj)
            return np.array([p[0], p[1], self._grasp_z(obj) + max(p[2] - 0.002, 0.0)]), yaw_box["g"]

        def note_grasp() -> None:
            """How the object sits in the hand: yaw and horizontal offset in the tool frame."""
            (p_ee, _), (_, yaw) = self.scene.ee_pose(s), self.cmd[s]
            theta = self.ik.heading[s] + yaw
            yaw_box["delta"] = _wrap(self._yaw_of(obj) - theta)
            d = self._pos(obj)[:2] - p_ee[:2]
            c, si = np.cos(-theta), np.sin(-theta)
            yaw_box["offset"] = np.array([c * d[0] - si * d[1], si * d[0] + c * d[1]])
            yaw_box["servo"] = np.zeros(2)

        def hold() -> Pose:
            return self.cmd[s]

        def lifted() -> Pose:
            xyz, yaw = self.cmd[s]
            return np.array([xyz[0], xyz[1], cfg.carry_height]), yaw

        def goal_point(dz: float, servo: bool = False) -> Callable[[], Pose]:
            def f() -> Pose:
                g = self._pos(goal) + np.asarray(sub.goal_offset)
                # the grasp point sits grasp_z above the object's base
                z = g[2] + self._height(goal) + self._grasp_z(obj) + dz
                yaw = yaw_box["g"]
                if sub.goal_yaw is not None and "delta" in yaw_box:
                    # object yaw wanted = goal yaw + goal_yaw (mod the shape's symmetry)
                    want = self._yaw_of(goal) + sub.goal_yaw - yaw_box["delta"] - self.ik.heading[s]
                    sym = sub.yaw_symmetry
                    k = np.round((self.cmd[s][1] - want) / sym)
                    yaw = _wrap(want + k * sym)
                xy = g[:2].copy()
                precise = sub.dexterous or sub.goal_yaw is not None
                if precise and "offset" in yaw_box:  # put the object, not the hand, on target
                    th = self.ik.heading[s] + yaw
                    c, si = np.cos(th), np.sin(th)
                    o = yaw_box["offset"]
                    xy -= np.array([c * o[0] - si * o[1], si * o[0] + c * o[1]])
                    if servo:  # privileged visual servoing on the object's measured position
                        yaw_box["servo"] += 0.4 * (g[:2] - self._pos(obj)[:2])
                        xy += yaw_box["servo"]
                return np.array([xy[0], xy[1], max(z, cfg.grasp_height)]), yaw

            return f

        def holding() -> bool:
            return self.holds(self.scene, s, obj)

        def retry(extra: list[Move]) -> list[Move] | None:
            if holding() or self.retries.get(sub.index, 0) >= cfg.max_retries:
                return None
            if receptacle_at(self.scene, obj) == goal:  # slipped, but into the goal: done
                return None
            self.retries[sub.index] = self.retries.get(sub.index, 0) + 1
            return pick() + extra

        def pick() -> list[Move]:
            return [
                Move(
                    FREE,
                    sub.index,
                    obj,
                    {s: above_obj},
                    {s: (1.0, 1.0)},
                    lambda d: max(0.8, d / cfg.free_speed),
                ),
                *(
                    [
                        Move(
                            pre,
                            sub.index,
                            obj,
                            {s: above_obj_aligned},
                            {s: (1.0, 1.0)},
                            cfg.align_s,
                        )
                    ]
                    if cfg.align_s > 0
                    else []
                ),
                Move(pre, sub.index, obj, {s: at_obj}, {s: (1.0, 1.0)}, 0.9),
                Move(
                    pre, sub.index, obj, {s: hold}, {s: (1.0, 0.0)}, 0.6, check=lambda: note_grasp()
                ),
                Move(
                    TRANSPORT,
                    sub.index,
                    goal,
                    {s: lifted},
                    {s: (0.0, 0.0)},
                    0.7,
                    check=lambda: retry([]),
                ),
            ]

        def carry() -> Move:
            # a dropped object is picked up again from wherever it fell
            return Move(
                TRANSPORT,
                sub.index,
                goal,
                {s: goal_point(0.06)},
                {s: (0.0, 0.0)},
                lambda d: max(1.2, d / cfg.carry_speed),
                check=lambda: retry([carry()]),
            )

        park_others = {o: self._park(o) for o in other}
        if held:  # taking over with the object in hand: lift it (parking the other arm), carry
            yaw_box["g"] = self.cmd[s][1]
            note_grasp()

            def lift_from_here() -> Pose:
                xyz, yaw = self.cmd[s]
                return np.array([xyz[0], xyz[1], max(xyz[2], cfg.carry_height)]), yaw

            first_pick = [
                Move(
                    TRANSPORT,
                    sub.index,
                    goal,
                    {s: lift_from_here, **park_others},
                    {s: (0.0, 0.0), **{o: (1.0, 1.0) for o in other}},
                    lambda d: max(0.7, d / cfg.carry_speed),
                    check=lambda: retry([]),
                )
            ]
        else:
            first_pick = pick()
            first_pick[0] = Move(
                FREE,
                sub.index,
                obj,
                {s: above_obj, **park_others},
                {s: (1.0, 1.0), **{o: (1.0, 1.0) for o in other}},
                lambda d: max(1.0, d / cfg.free_speed),
            )
        moves = [*first_pick, carry()]
        release = cfg.release_clearance if sub.release_dz is None else sub.release_dz
        if sub.dexterous:
            # align just above the hole, then insert slowly under closed-loop correction
            moves.append(
                Move(
                    TRANSPORT,
                    sub.index,
                    goal,
                    {s: goal_point(0.008, servo=True)},
                    {s: (0.0, 0.0)},
                    1.0,
                    track=True,
                )
            )
            moves.append(
                Move(
                    dex,
                    sub.index,
                    goal,
                    {s: goal_point(release, servo=True)},
                    {s: (0.0, 0.0)},
                    1.6,
                    track=True,
                )
            )
            moves.append(Move(dex, sub.index, goal, {s: hold}, {s: (0.0, 1.0)}, 0.5))
        else:
            moves.append(
                Move(TRANSPORT, sub.index, goal, {s: goal_point(release)}, {s: (0.0, 0.0)}, 0.6)
            )
            moves.append(Move(TRANSPORT, sub.index, goal, {s: hold}, {s: (0.0, 1.0)}, 0.4))

        def up() -> Pose:
            xyz, yaw = self.cmd[s]
            return np.array([xyz[0], xyz[1], xyz[2] + 0.07]), yaw

        if nxt is None:
            moves.append(Move(FREE, len(self.variant.plan), None, {s: up}, {s: (1.0, 1.0)}, 0.6))
            moves.append(
                Move(FREE, len(self.variant.plan), None, {s: self._park(s)}, {s: (1.0, 1.0)}, 1.2)
            )
        else:
            moves.append(Move(FREE, nxt.index, nxt.object, {s: up}, {s: (1.0, 1.0)}, 0.5))
        return moves

    # ------------------------------------------------------------ takeover
    @staticmethod
    def holds(scene: Scene, side: str, name: str) -> bool:
        """Arm ``side`` holds entity ``name`` up off the table (the retry check's rule)."""
        p, (e, _) = scene.entity_pose(name)[0], scene.ee_pose(side)
        return bool(p[2] > 0.03 and np.linalg.norm(p[:2] - e[:2]) < 0.04)

    # ----------------------------------------------------------------- run
    def _begin(self, move: Move) -> None:
        self._move, self._t = move, 0.0
        self._start = dict(self.cmd)
        self._end = {side: f() for side, f in move.poses.items()}
        dist = max(
            (np.linalg.norm(self._end[k][0] - self._start[k][0]) for k in self._end), default=0.0
        )
        self._T = move.duration(dist) if callable(move.duration) else float(move.duration)

    def step(self) -> ExpertStep:
        """The next control step: joint and ee actions plus ground truth."""
        if self._move is None or self._t >= self._T - 1e-9:
            if self._move is not None and self._move.check is not None:
                extra = self._move.check()
                if extra:
                    self.queue = extra + self.queue
            if not self.queue:
                self.finished = True
            else:
                self._begin(self.queue.pop(0))
        move = self._move
        assert move is not None
        self._t = min(self._t + self.dt, self._T)
        if move.track:
            self._end = {side: f() for side, f in move.poses.items()}
        a = _min_jerk(self._t / self._T)
        for side, (p1, y1) in self._end.items():
            p0, y0 = self._start[side]
            # plain (not shortest-way) interpolation of yaw: targets stay in (-pi, pi), and
            # turning through +-pi would drive the wrist-rotate joint into its limit
            self.cmd[side] = (p0 + a * (p1 - p0), y0 + a * (_wrap(y1) - y0))
        for side, (g0, g1) in move.gripper.items():
            self.grip[side] = g0 + a * (g1 - g0)
        joints, _ = self.ik.solve({s: self.cmd[s] for s in self.sides})
        action = np.concatenate([np.append(joints[s], self.grip[s]) for s in self.sides]).astype(
            np.float32
        )
        ee = np.concatenate(
            [[*self.cmd[s][0], self.cmd[s][1], self.grip[s]] for s in self.sides]
        ).astype(np.float32)
        done = self.finished or (
            not self.queue and self._t >= self._T - 1e-9 and move.check is None
        )
        return ExpertStep(action, ee, move.label, move.subtask, move.target, done)


def resume_plan(
    scene: Scene, variant: Variant, order_free: bool = False
) -> tuple[tuple[Subtask, ...], int | None]:
    """What is left of ``variant.plan`` in the scene as it is now, for an expert taking over.

    A subtask is done when its object lies in its goal. Returns the subtasks left, in plan
    order, and the index of the one whose object its arm holds (None: no arm holds one).
    With ``order_free`` (tasks whose subtasks may run in any order, like sorting) a held
    object's subtask moves to the front; otherwise it counts only when it is next, and an
    object held out of order is put down by the expert's next free move.
    """
    left = tuple(s for s in variant.plan if receptacle_at(scene, s.object) != s.goal)
    held = [s for s in left if ScriptedExpert.holds(scene, s.arm, s.object)]
    if not held or (not order_free and held[0] is not left[0]):
        return left, None
    first = held[0]
    return (first, *(s for s in left if s is not first)), first.index
