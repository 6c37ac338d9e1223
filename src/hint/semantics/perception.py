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

import numpy as np

from hint.patterns.vocabulary import BIMANUAL, Vocabulary
from hint.semantics.grounder import Grounder, GroundingError
from hint.semantics.manager import Planner, TaskManager
from hint.semantics.plan import Plan, SceneFacts, Subtask
from hint.semantics.tracker import TargetTracking, Tracker, TrackingConfig
from hint.types import Commitment, Role, TargetState, View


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

    def __post_init__(self) -> None:
        self.manager = TaskManager(self.planner, self.vocab)
        self.machine = TargetTracking(self.grounder, self.tracker, self.tracking)
        self.commitment: Commitment | None = None
        self.states: dict[View, TargetState] = {}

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
        if the object is seen at its goal."""
        placed = None
        if self.verify_placement and images is not None and View.GLOBAL in images:
            global_image, seen = images[View.GLOBAL], {}  # one grounding per phrase per check
            placed = lambda index, sub: self.placed(global_image, index, sub, seen)  # noqa: E731
        commitment = self.manager.on_transition(pattern_label, placed=placed)
        self.commitment = commitment
        if commitment is None:
            self.machine.clear()
            self.states = {}
        return commitment

    def placed(
        self, image: np.ndarray, index: int, sub: Subtask, seen: dict | None = None
    ) -> bool | None:
        """Is ``sub``'s object at its goal in this global-view image? Its box centre inside
        the goal's box (widened by ``placement_margin``). An object not seen is not at its
        goal (a placed object lies open to the overhead view; one still in or under the
        gripper is hidden by it); ``None`` when the goal is not seen or grounding fails.
        ``seen`` keeps the groundings of one frame (several subtasks share a goal)."""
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
                    return None
            found = seen[key]
            if found is None:
                return None if role is Role.GOAL else False
            boxes.append(found.box.as_xyxy())
        (gx1, gy1, gx2, gy2), (ox1, oy1, ox2, oy2) = boxes
        cx, cy = (ox1 + ox2) / 2, (oy1 + oy2) / 2
        mx, my = self.placement_margin * (gx2 - gx1), self.placement_margin * (gy2 - gy1)
        return bool(gx1 - mx <= cx <= gx2 + mx and gy1 - my <= cy <= gy2 + my)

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
            "completed": list(self.manager.context.completed),
        }
