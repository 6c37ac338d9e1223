"""``Perception``: the one object the runtime calls for what & where.

    plan = perception.on_reset(instruction, images)              # once per episode
    states = perception.on_transition(pattern_label, images)      # accepted transition
    states = perception.on_frame(images)                          # every other step

Each call returns ``{view: TargetState}`` for the routed views (mask, box,
confidence, source = grounded | tracked | regrounded | held). Failures never
raise out of ``on_transition`` / ``on_frame``: the last commitment is kept, the
view is marked ``held``, the grounder is retried on the next frame, and
``failures`` counts what went wrong.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from hint.patterns.vocabulary import BIMANUAL, Vocabulary
from hint.semantics.grounder import Grounder, GroundingError
from hint.semantics.manager import Planner, TaskManager
from hint.semantics.plan import Plan, SceneFacts, Subtask
from hint.semantics.tracker import TargetTracking, Tracker, TrackingConfig
from hint.types import Commitment, Role, TargetState, View


class Placement(StrEnum):
    """Where a subtask's object is, as the global view shows it."""

    PLACED = "placed"  # seen at its goal
    ELSEWHERE = "elsewhere"  # seen away from its goal
    HIDDEN = "hidden"  # not seen: under the hand that let go, or in a hand
    UNKNOWN = "unknown"  # the goal not seen, or grounding failed


_AS_PLACED = {
    Placement.PLACED: True,
    Placement.ELSEWHERE: False,
    Placement.HIDDEN: False,
    Placement.UNKNOWN: None,
}


@dataclass
class Perception:
    planner: Planner
    grounder: Grounder
    tracker: Tracker
    vocab: Vocabulary = BIMANUAL
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    # ground object and goal in the global view when a goal phase ends, and keep the
    # subtask active unless the object is seen at its goal (see TaskManager.on_transition)
    verify_placement: bool = True
    # the goal box is widened by this fraction of its size on each side before the test:
    # at the transition the gripper still hides part of the object, so a placed object's
    # visible part can sit at the goal's edge; a miss beside the goal is well outside it
    placement_margin: float = 0.25
    # a cycle that closes with its object hidden in the global view completes on trust:
    # the hand that just let go still covers it, and keeping the subtask would send the
    # policy back to an object it cannot see while that hand keeps hiding it. The check
    # is repeated every ``recheck_every`` frames for ``recheck_frames`` frames: the object
    # seen away from its goal reopens the subtask; still hidden, the completion stands
    recheck_every: int = 3
    recheck_frames: int = 30

    def __post_init__(self) -> None:
        if self.recheck_every < 1 or self.recheck_frames < 0:
            raise ValueError(
                f"recheck_every must be >= 1 and recheck_frames >= 0 (got "
                f"{self.recheck_every}, {self.recheck_frames})"
            )
        self.manager = TaskManager(self.planner, self.vocab)
        self.machine = TargetTracking(self.grounder, self.tracker, self.tracking)
        self.commitment: Commitment | None = None
        self.states: dict[View, TargetState] = {}
        self._label: int | None = None  # the pattern of the phase now active
        self._rechecks: dict[int, int] = {}  # subtask completed on trust -> frames since
        self.rechecks: Counter[str] = Counter()  # trusted / confirmed / reopened / unresolved

    @property
    def privileged(self) -> bool:
        """True when ground-truth (oracle) backends are in use: say so in every report."""
        return self.machine.privileged

    @property
    def failures(self) -> Counter[str]:
        return self.machine.failures

    @property
    def routed(self) -> tuple[View, ...]:
        return self.machine.routed

    def on_reset(
        self,
        instruction: str,
        images: Mapping[View, np.ndarray],
        scene: SceneFacts | Sequence[str] | None = None,
    ) -> Plan:
        self.machine.reset()
        self.commitment = None
        self.states = {}
        self._label = None
        self._rechecks = {}
        self.rechecks = Counter()
        return self.manager.reset(instruction, images, scene)

    def on_transition(
        self, pattern_label: int, images: Mapping[View, np.ndarray]
    ) -> dict[View, TargetState]:
        commitment = self.commit(pattern_label, images)
        if commitment is None:  # plan complete: nothing to highlight
            return {}
        self.states = self.machine.on_transition(
            commitment, self.vocab.routed_views(pattern_label), images
        )
        return self.states

    def commit(
        self, pattern_label: int, images: Mapping[View, np.ndarray] | None = None
    ) -> Commitment | None:
        """The Task Manager's half of a transition (no target grounding): the new
        commitment. With ``images`` (and ``verify_placement``), a closed cycle counts only
        if the object is seen at its goal, or is hidden (then it is looked at again on the
        next frames, see ``recheck_frames``)."""
        placed = None
        self._label = pattern_label
        if self.verify_placement and images is not None and View.GLOBAL in images:
            global_image, seen = images[View.GLOBAL], {}  # one grounding per phrase per check
            active = self.manager.context.active

            def placed(index: int, sub: Subtask) -> bool | None:
                where = self.placement(global_image, index, sub, seen)
                if where is Placement.HIDDEN and index == active and self.recheck_frames:
                    self._rechecks[index] = 0
                    self.rechecks["trusted"] += 1
                    return None  # cannot tell yet: the cycle counts
                return _AS_PLACED[where]

        commitment = self.manager.on_transition(pattern_label, placed=placed)
        if self.manager.role is Role.GOAL:  # carrying again: trusted completions stand
            self._stop_rechecks()
        self.commitment = commitment
        if commitment is None:
            self.machine.clear()
            self.states = {}
        return commitment

    def placed(
        self, image: np.ndarray, index: int, sub: Subtask, seen: dict | None = None
    ) -> bool | None:
        """Is ``sub``'s object at its goal in this global-view image? True / False, or
        ``None`` when the goal is not seen or grounding fails. An object not seen counts as
        not at its goal (see ``placement``)."""
        return _AS_PLACED[self.placement(image, index, sub, seen)]

    def placement(
        self, image: np.ndarray, index: int, sub: Subtask, seen: dict | None = None
    ) -> Placement:
        """Where ``sub``'s object is in this global-view image: ``PLACED`` when its box
        centre lies inside the goal's box (widened by ``placement_margin``), ``ELSEWHERE``
        when seen outside it, ``HIDDEN`` when not seen (a placed object lies open to the
        overhead view, but a gripper above it or holding it hides it), ``UNKNOWN`` when
        grounding fails or the goal is neither seen now nor was seen before (a goal hidden
        now, e.g. under the arm that just stood over it, is taken where it was last
        grounded). ``seen`` keeps the groundings of one frame (several subtasks share a
        goal)."""
        seen = {} if seen is None else seen
        boxes = []
        for role in (Role.GOAL, Role.OBJECT):
            key = (role, sub.target(role))
            if key not in seen:
                c = Commitment(sub.instruction(role), sub.target(role), role, index)
                try:
                    seen[key] = self.grounder.ground(image, View.GLOBAL, c)
                except GroundingError:
                    self.machine.failures["placement_check"] += 1
                    return Placement.UNKNOWN
            found = seen[key]
            if role is Role.GOAL:  # hidden now (the arm over it): where it was last grounded
                if found is not None:
                    self.machine.remember(View.GLOBAL, key[1], found.box)
                elif (last := self.machine.last_grounded.get((View.GLOBAL, key[1]))) is not None:
                    boxes.append(last.as_xyxy())
                    continue
            if found is None:
                return Placement.UNKNOWN if role is Role.GOAL else Placement.HIDDEN
            boxes.append(found.box.as_xyxy())
        (gx1, gy1, gx2, gy2), (ox1, oy1, ox2, oy2) = boxes
        cx, cy = (ox1 + ox2) / 2, (oy1 + oy2) / 2
        mx, my = self.placement_margin * (gx2 - gx1), self.placement_margin * (gy2 - gy1)
        inside = gx1 - mx <= cx <= gx2 + mx and gy1 - my <= cy <= gy2 + my
        return Placement.PLACED if inside else Placement.ELSEWHERE

    def _look_again(self, images: Mapping[View, np.ndarray]) -> Commitment | None:
        """Repeat the placement check of subtasks completed on trust (every
        ``recheck_every`` frames, for ``recheck_frames``). Returns the new commitment when
        one is reopened: its object was seen away from its goal."""
        if not self._rechecks or View.GLOBAL not in images:
            return None
        image, seen = images[View.GLOBAL], {}
        for index in list(self._rechecks):
            age = self._rechecks[index] = self._rechecks[index] + 1
            if age % self.recheck_every and age < self.recheck_frames:
                continue
            where = self.placement(image, index, self.manager.context.plan.subtasks[index], seen)
            if where is Placement.ELSEWHERE:
                del self._rechecks[index]
                self.rechecks["reopened"] += 1
                return self.manager.reopen(index)
            if where is Placement.PLACED:
                del self._rechecks[index]
                self.rechecks["confirmed"] += 1
            elif age >= self.recheck_frames:
                del self._rechecks[index]
                self.rechecks["unresolved"] += 1
        return None

    def _stop_rechecks(self) -> None:
        if self._rechecks:
            self.rechecks["unresolved"] += len(self._rechecks)
            self._rechecks = {}

    def adopt(
        self,
        commitment: Commitment,
        routed: tuple[View, ...],
        found: Mapping[View, object],
        images_then: Mapping[View, np.ndarray],
        images_now: Mapping[View, np.ndarray],
    ) -> dict[View, TargetState]:
        """Groundings computed off the control loop (asynchronous reasoning)."""
        self.states = self.machine.adopt(commitment, routed, found, images_then, images_now)
        return self.states

    def on_frame(self, images: Mapping[View, np.ndarray]) -> dict[View, TargetState]:
        reopened = self._look_again(images) if self.verify_placement else None
        if reopened is not None:  # back to an object that was not at its goal after all
            self.commitment = reopened
            routed = self.vocab.routed_views(self._label)
            self.states = self.machine.on_transition(reopened, routed, images)
            return self.states
        self.states = self.machine.on_frame(images)
        return self.states

    def report(self) -> dict[str, object]:
        """Counters for logs and evaluation reports (includes the privileged flag)."""
        return {
            "privileged": self.privileged,
            "failures": dict(self.failures),
            "calls": {
                k: self.machine.counts.get(k, 0)
                for k in ("grounded", "tracked", "regrounded", "held")
            },
            "subtask": self.manager.context.active,
            "unplaced": self.manager.unplaced,
            "rechecks": dict(self.rechecks),
            "completed": list(self.manager.context.completed),
        }
