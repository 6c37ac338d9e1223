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
from hint.semantics.grounder import Grounder
from hint.semantics.manager import Planner, TaskManager
from hint.semantics.plan import Plan, SceneFacts
from hint.semantics.tracker import TargetTracking, Tracker, TrackingConfig
from hint.types import Commitment, TargetState, View


@dataclass
class Perception:
    planner: Planner
    grounder: Grounder
    tracker: Tracker
    vocab: Vocabulary = BIMANUAL
    tracking: TrackingConfig = field(default_factory=TrackingConfig)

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
        commitment = self.commit(pattern_label)
        if commitment is None:  # plan complete: nothing to highlight
            return {}
        self.states = self.machine.on_transition(
            commitment, self.vocab.routed_views(pattern_label), images
        )
        return self.states

    def commit(self, pattern_label: int) -> Commitment | None:
        """The Task Manager's half of a transition (no grounding): the new commitment."""
        commitment = self.manager.on_transition(pattern_label)
        self.commitment = commitment
        if commitment is None:
            self.machine.clear()
            self.states = {}
        return commitment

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
            "completed": list(self.manager.context.completed),
        }
