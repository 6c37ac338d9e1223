"""Trackers (one state per camera) and the per-view tracking state machine.

``Tracker`` backends keep one memory per view: ``start`` initialises it from a
box, ``update`` propagates it to a new frame, ``forget`` drops it.
``TargetTracking`` is the paper's state machine on top of a grounder and a
tracker:

- only routed views are updated; other views keep their memory untouched;
- tracking confidence < threshold (0.5) re-grounds with the *same* phrase;
- a target-phrase change always starts a new state;
- a transition re-initialises a view when it was not routed before or the
  entity changed; otherwise the existing state carries on;
- a failure (no detection, grounder/VLM error) keeps the last state, marks it
  ``held`` and retries on the next frame; failures are counted by kind.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from hint.semantics.grounder import (
    Grounder,
    Grounding,
    GroundingError,
    OracleGrounder,
    SegmentationSource,
    mask_to_box,
)
from hint.types import Box, Commitment, TargetSource, TargetState, View


@dataclass(frozen=True, eq=False)
class Track:
    """A tracker's estimate for one view and frame."""

    mask: np.ndarray | None
    box: Box | None
    confidence: float


class TrackerError(RuntimeError):
    """The tracker failed on a frame (the view falls back to grounding)."""


class Tracker(Protocol):
    privileged: bool

    def start(self, view: View, image: np.ndarray, box: Box, target: str) -> Track: ...

    def update(self, view: View, image: np.ndarray) -> Track: ...

    def forget(self, view: View) -> None: ...


# ---------------------------------------------------------------- oracle (HINT-Bench)


class OracleTracker:
    """Follows the committed entity with the simulator's segmentation. Privileged."""

    privileged = True

    def __init__(
        self,
        source: SegmentationSource,
        entity_of: Mapping[str, str] | Callable[[str], str] | None = None,
    ) -> None:
        self._names = OracleGrounder(source, entity_of)  # same phrase -> entity mapping
        self.source = source
        self._entity: dict[View, str] = {}

    def _track(self, view: View) -> Track:
        mask = self.source.target_mask(view, self._entity[view])
        if mask is None:
            return Track(None, None, 0.0)
        mask = np.asarray(mask, dtype=bool)
        box = mask_to_box(mask)
        return Track(mask, box, 1.0 if box is not None else 0.0)

    def start(self, view: View, image: np.ndarray, box: Box, target: str) -> Track:
        self._entity[view] = self._names.entity(target)
        return self._track(view)

    def update(self, view: View, image: np.ndarray) -> Track:
        if view not in self._entity:
            raise TrackerError(f"no tracker state for {view}; start() it from a box first")
        return self._track(view)

    def forget(self, view: View) -> None:
        self._entity.pop(view, None)


# ---------------------------------------------------------------- the state machine


@dataclass
class ViewMemory:
    """One camera's tracking state for one target phrase."""

    phrase: str
    tracking: bool = False  # the tracker holds a live state for this phrase
    last: TargetState | None = None  # last good (non-held) estimate


@dataclass(frozen=True)
class TrackingConfig:
    threshold: float = 0.5  # tau_trk: below it, re-ground with the same phrase


@dataclass
class TargetTracking:
    grounder: Grounder
    tracker: Tracker
    config: TrackingConfig = field(default_factory=TrackingConfig)

    def __post_init__(self) -> None:
        self.memory: dict[View, ViewMemory] = {}
        self.routed: tuple[View, ...] = ()
        self.commitment: Commitment | None = None
        self.failures: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()  # grounding / tracking calls, for reports

    @property
    def privileged(self) -> bool:
        return bool(self.grounder.privileged or self.tracker.privileged)

    def reset(self) -> None:
        for view in list(self.memory):
            self.tracker.forget(view)
        self.memory.clear()
        self.routed = ()
        self.commitment = None
        self.failures.clear()
        self.counts.clear()
        forget = getattr(self.grounder, "clear", None)
        if forget is not None:
            forget()

    def clear(self) -> None:
        """No active commitment (plan finished): drop the routed set, keep memories."""
        self.commitment = None
        self.routed = ()

    def on_transition(
        self,
        commitment: Commitment,
        routed: tuple[View, ...],
        images: Mapping[View, np.ndarray],
    ) -> dict[View, TargetState]:
        """New pattern: (re)initialise the routed views that need it."""
        previous = self.routed
        self.commitment = commitment
        self.routed = tuple(routed)
        out = {}
        for view in self.routed:
            mem = self.memory.get(view)
            if mem is None or mem.phrase != commitment.target or view not in previous:
                # a new entity or a newly routed view starts a new state
                self.tracker.forget(view)
                self.memory[view] = mem = ViewMemory(commitment.target)
                out[view] = self._ground(view, images, TargetSource.GROUNDED)
            else:
                out[view] = self._step(view, images)
        return out

    def on_frame(self, images: Mapping[View, np.ndarray]) -> dict[View, TargetState]:
        """Between transitions: update routed views only."""
        if self.commitment is None:
            return {}
        return {view: self._step(view, images) for view in self.routed}

    # ------------------------------------------------------------ steps

    def _image(self, images: Mapping[View, np.ndarray], view: View) -> np.ndarray:
        if view not in images:
            raise KeyError(f"routed view {view} has no image this frame (got {list(images)})")
        return images[view]

    def _step(self, view: View, images: Mapping[View, np.ndarray]) -> TargetState:
        mem = self.memory[view]
        if not mem.tracking:  # last grounding failed: retry it
            return self._ground(view, images, TargetSource.GROUNDED)
        image = self._image(images, view)
        try:
            track = self.tracker.update(view, image)
        except TrackerError:
            self.failures["tracker_error"] += 1
            track = Track(None, None, 0.0)
        self.counts["tracked"] += 1
        if track.confidence < self.config.threshold or track.box is None:
            forget = getattr(self.grounder, "forget", None)
            if forget is not None:  # a cached box for this phrase is stale now
                forget(view, mem.phrase)
            return self._ground(view, images, TargetSource.REGROUNDED)
        state = TargetState(view, track.box, track.confidence, track.mask, TargetSource.TRACKED)
        mem.last = state
        return state

    def _ground(
        self, view: View, images: Mapping[View, np.ndarray], source: TargetSource
    ) -> TargetState:
        mem = self.memory[view]
        image = self._image(images, view)
        commitment = replace(self.commitment, target=mem.phrase)
        self.counts["grounded"] += 1
        try:
            found: Grounding | None = self.grounder.ground(image, view, commitment)
        except GroundingError:
            self.failures["grounder_error"] += 1
            found = None
        else:
            if found is None:
                self.failures["no_detection"] += 1
        if found is None:
            mem.tracking = False
            self.tracker.forget(view)
            return self._held(view)
        try:
            track = self.tracker.start(view, image, found.box, mem.phrase)
        except TrackerError:
            self.failures["tracker_error"] += 1
            track = Track(None, None, 0.0)
        mem.tracking = True
        mask = track.mask if track.mask is not None else found.mask
        state = TargetState(view, found.box, found.confidence, mask, source)
        mem.last = state
        return state

    def _held(self, view: View) -> TargetState:
        last = self.memory[view].last
        if last is None:
            return TargetState(view, None, 0.0, None, TargetSource.HELD)
        return TargetState(view, last.box, last.confidence, last.mask, TargetSource.HELD)
