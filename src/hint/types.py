"""Value types shared by every stage of the HINT loop.

They are small, immutable where possible, and carry no behaviour beyond
validation and trivial geometry, so that any stage can be tested on its own:

- ``Family`` / ``Pattern``: the manipulation-pattern vocabulary (which & when).
- ``View``: camera names, in the order policies and the router see them.
- ``Role`` / ``Commitment``: the Task Manager's semantic commitment (what).
- ``Box`` / ``TargetState`` / ``TargetSource``: where the committed target is in
  one view, and how that was obtained.
- ``Transition``: an accepted pattern change emitted by the gate.
- ``Observation``: one synchronized robot observation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum

import numpy as np

# what text a policy reads as its task: "episode", the human's instruction; "subtask", the
# Task Manager's prompt for the active subtask (the paper's fine-grained subtask prompts);
# "phase", the Task Manager's prompt for the active role of that subtask ("pick up the
# apple" on the reach, "put the apple in the blue basket" on the carry)
PLAN_PROMPTS = ("subtask", "phase")  # the kinds the Task Manager writes
PROMPTS = ("episode", *PLAN_PROMPTS)


def check_prompt(prompt: str) -> None:
    if prompt not in PROMPTS:
        raise ValueError(f"prompt must be one of {', '.join(PROMPTS)}, got {prompt!r}")


def prompt_from_plan(prompt: str) -> bool:
    """Whether the policy's text comes from the Task Manager (so it runs inside the agent)."""
    check_prompt(prompt)
    return prompt in PLAN_PROMPTS


class Family(IntEnum):
    """The four task-independent manipulation-pattern families.

    The integer value is the index into every progress vector (router heads,
    progress targets, gate inputs), so this order is part of the interface.
    """

    FREE_MOVE = 0
    PRE_CONTACT = 1
    TRANSPORT_CONTACT = 2
    DEXTEROUS_CONTACT = 3

    @property
    def slug(self) -> str:
        return self.name.lower()


class View(StrEnum):
    """Camera views. ``WRIST`` is the single wrist camera of a one-arm robot."""

    GLOBAL = "global"
    LEFT_WRIST = "left_wrist"
    RIGHT_WRIST = "right_wrist"
    WRIST = "wrist"


class Role(StrEnum):
    """What the committed target is for: the thing to acquire, or where it goes."""

    OBJECT = "object"
    GOAL = "goal"


@dataclass(frozen=True)
class Pattern:
    """One routed pattern label: a family resolved to the views that serve it.

    ``id`` is the integer stored in datasets (``hint.pattern``), 1-based.
    """

    id: int
    name: str
    family: Family
    views: tuple[View, ...]
    uses_effort: bool = False

    @property
    def role(self) -> Role:
        """Free move and pre-contact act on the object; contact phases on the goal."""
        if self.family in (Family.FREE_MOVE, Family.PRE_CONTACT):
            return Role.OBJECT
        return Role.GOAL


class TransitionReason(StrEnum):
    """Why the gate accepted a transition."""

    GATED = "gated"  # progress gate passed (old pattern nearly done, new one starting)
    PERSISTENCE = "persistence"  # candidate held for `persistence` frames
    UNGATED = "ungated"  # contact-side to contact-side: accepted at once
    ORACLE = "oracle"  # a ground-truth pattern source changed label (no gate)


@dataclass(frozen=True)
class Transition:
    """An accepted pattern change at ``frame`` (the gate's frame counter)."""

    from_label: int
    to_label: int
    frame: int
    reason: TransitionReason


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in pixel coordinates, ``x1 < x2`` and ``y1 < y2``."""

    x1: float
    y1: float
    x2: float
    y2: float

    def __post_init__(self) -> None:
        values = (self.x1, self.y1, self.x2, self.y2)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"Box coordinates must be finite, got {values}")
        if not (self.x1 < self.x2 and self.y1 < self.y2):
            raise ValueError(f"Box needs x1 < x2 and y1 < y2, got {values}")

    @property
    def width(self) -> float:
        return self.x2 - self.x1

    @property
    def height(self) -> float:
        return self.y2 - self.y1

    @property
    def area(self) -> float:
        return self.width * self.height

    def as_xyxy(self) -> tuple[float, float, float, float]:
        return (self.x1, self.y1, self.x2, self.y2)

    @classmethod
    def from_mask(cls, mask) -> Box | None:
        """Tight pixel box around a boolean HxW mask (x2/y2 exclusive), None when empty."""
        ys, xs = np.nonzero(mask)
        if xs.size == 0:
            return None
        return cls(float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))

    def iou(self, other: Box) -> float:
        ix = max(0.0, min(self.x2, other.x2) - max(self.x1, other.x1))
        iy = max(0.0, min(self.y2, other.y2) - max(self.y1, other.y1))
        inter = ix * iy
        return inter / (self.area + other.area - inter)


@dataclass(frozen=True)
class Commitment:
    """The Task Manager's output at a transition: (l_k, o_k*) plus bookkeeping."""

    instruction: str  # l_k, e.g. "pick up the apple"
    target: str  # o_k*, the phrase given to the grounder, e.g. "apple"
    role: Role
    subtask_index: int  # r_k, index into the plan


class TargetSource(StrEnum):
    """How a target state was produced this frame."""

    GROUNDED = "grounded"  # the grounder boxed it (transition or retry)
    TRACKED = "tracked"  # the tracker propagated it
    REGROUNDED = "regrounded"  # tracking confidence fell low; grounded again, same phrase
    HELD = "held"  # this frame failed (no detection, VLM error): last state kept


@dataclass(frozen=True, eq=False)
class TargetState:
    """Where the committed target is in one view at one frame.

    ``mask`` is a boolean HxW array (None when the backend only gives a box);
    ``confidence`` is in [0, 1]; a state without a box means "not found".
    """

    view: View
    box: Box | None
    confidence: float
    mask: np.ndarray | None = None
    source: TargetSource = TargetSource.GROUNDED

    def __post_init__(self) -> None:
        if not 0.0 <= self.confidence <= 1.0:
            raise ValueError(f"confidence must be in [0, 1], got {self.confidence}")
        if self.mask is not None and (self.mask.ndim != 2 or self.mask.dtype != np.bool_):
            raise ValueError(
                f"mask must be a boolean HxW array, got {self.mask.dtype} {self.mask.shape}"
            )

    @property
    def found(self) -> bool:
        return self.box is not None


@dataclass(frozen=True, eq=False)
class Observation:
    """One synchronized observation.

    ``images`` maps view -> uint8 HxWx3 RGB; ``state`` is proprioception
    (S,), ``effort`` joint effort (E,) or None on robots without it; ``task``
    is the natural-language instruction.
    """

    images: Mapping[View, np.ndarray]
    state: np.ndarray
    effort: np.ndarray | None = None
    task: str = ""
    timestamp: float = 0.0
    # the measured end effector in the ee action layout (HINT-Bench's ``ee_pose``), for
    # policies that act relative to it; None when the robot does not report it
    ee_pose: np.ndarray | None = None
    extras: Mapping[str, object] = field(default_factory=dict)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad field."""
        for view, image in self.images.items():
            if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
                raise ValueError(
                    f"image for view '{view}' must be uint8 HxWx3, got {image.dtype} {image.shape}"
                )
        for name, arr in (("state", self.state), ("effort", self.effort)):
            if arr is None:
                continue
            if arr.ndim != 1:
                raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} contains NaN or inf: {arr}")
