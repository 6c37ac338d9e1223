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
    load_error_message,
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


class HoldTracker:
    """No tracking (the paper's "w/o tracking" ablation): hold the grounded box, and
    report confidence 0 every ``every``-th frame so the state machine re-grounds.

    With ``every=2`` the target is grounded on every second frame and held
    (unpropagated) in between.
    """

    privileged = False

    def __init__(self, every: int = 2) -> None:
        if every < 1:
            raise ValueError(f"every must be >= 1 frame, got {every}")
        self.every = every
        self._held: dict[View, tuple[Box, int]] = {}

    def start(self, view: View, image: np.ndarray, box: Box, target: str) -> Track:
        self._held[view] = (box, 0)
        return Track(None, box, 1.0)

    def update(self, view: View, image: np.ndarray) -> Track:
        if view not in self._held:
            raise TrackerError(f"no held box for {view}; start() it from a box first")
        box, age = self._held[view]
        age += 1
        self._held[view] = (box, age)
        if age >= self.every:  # grounded `every` frames ago: time to re-ground
            return Track(None, None, 0.0)
        return Track(None, box, 1.0)

    def forget(self, view: View) -> None:
        self._held.pop(view, None)


# ---------------------------------------------------------------- the state machine


@dataclass
class ViewMemory:
    """One camera's tracking state for one target phrase."""

    phrase: str
    tracking: bool = False  # the tracker holds a live state for this phrase
    last: TargetState | None = None  # last good (non-held) estimate


def failure_kind(err: GroundingError) -> str:
    """'vlm_timeout' when a VLM-backed grounder timed out, else 'grounder_error'."""
    from hint.semantics.vlm import VLMTimeout

    return "vlm_timeout" if isinstance(err.__cause__, VLMTimeout) else "grounder_error"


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
        # the last box the grounder found per (view, phrase) this episode (not a tracked or
        # held one: a tracker can drift onto an arm that covers its target). Goals do not
        # move, so the placement check falls back on it when the arm hides a goal
        self.last_grounded: dict[tuple[View, str], Box] = {}

    @property
    def privileged(self) -> bool:
        return bool(self.grounder.privileged or self.tracker.privileged)

    def remember(self, view: View, phrase: str, box: Box) -> None:
        """Record a box the grounder found (``last_grounded``)."""
        self.last_grounded[(view, phrase)] = box

    def reset(self) -> None:
        for view in list(self.memory):
            self.tracker.forget(view)
        self.memory.clear()
        self.routed = ()
        self.commitment = None
        self.failures.clear()
        self.counts.clear()
        self.last_grounded.clear()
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

    def adopt(
        self,
        commitment: Commitment,
        routed: tuple[View, ...],
        found: Mapping[View, Grounding | None],
        images_then: Mapping[View, np.ndarray],
        images_now: Mapping[View, np.ndarray],
    ) -> dict[View, TargetState]:
        """Take groundings computed elsewhere (a background worker) on ``images_then``.

        Each routed view starts a fresh track from its box on the frame the box was
        found in, then follows it to the current frame, so a slow grounder's box is
        not applied to a frame it was not computed on.
        """
        self.commitment = commitment
        self.routed = tuple(routed)
        out = {}
        for view in self.routed:
            self.tracker.forget(view)
            mem = self.memory[view] = ViewMemory(commitment.target)
            self.counts["grounded"] += 1
            g = found.get(view)
            if g is None:
                self.failures["no_detection"] += 1
                out[view] = self._held(view)
                continue
            self.remember(view, mem.phrase, g.box)
            try:
                self.tracker.start(view, self._image(images_then, view), g.box, mem.phrase)
                track = self.tracker.update(view, self._image(images_now, view))
                mem.tracking = True
            except TrackerError:
                self.failures["tracker_error"] += 1
                track = Track(g.mask, g.box, g.confidence)
            box = track.box if track.box is not None else g.box
            mask = track.mask if track.mask is not None else g.mask
            state = TargetState(view, box, g.confidence, mask, TargetSource.GROUNDED)
            mem.last = state
            out[view] = state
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
        except GroundingError as e:
            self.failures[failure_kind(e)] += 1
            found = None
        else:
            if found is None:
                self.failures["no_detection"] += 1
        if found is None:
            mem.tracking = False
            self.tracker.forget(view)
            return self._held(view)
        self.remember(view, mem.phrase, found.box)
        try:
            track = self.tracker.start(view, image, found.box, mem.phrase)
            mem.tracking = True
        except TrackerError:  # the box is still good this frame; start again next frame
            self.failures["tracker_error"] += 1
            track = Track(None, None, 0.0)
            mem.tracking = False
        mask = track.mask if track.mask is not None else found.mask
        state = TargetState(view, found.box, found.confidence, mask, source)
        if source is TargetSource.REGROUNDED:
            self.counts["regrounded"] += 1
        mem.last = state
        return state

    def _held(self, view: View) -> TargetState:
        self.counts["held"] += 1
        last = self.memory[view].last
        if last is None:
            return TargetState(view, None, 0.0, None, TargetSource.HELD)
        return TargetState(view, last.box, last.confidence, last.mask, TargetSource.HELD)


# ---------------------------------------------------------------- SAM2 (transformers streaming)

SAM2_HUB_ID = "facebook/sam2.1-hiera-small"  # the paper's Hiera-S


@dataclass(frozen=True)
class Sam2TrackerConfig:
    window: int = 24  # frames of memory kept per camera (besides the conditioning frame)
    device: str = "cpu"
    mask_threshold: float = 0.0  # on mask logits


class Sam2Tracker:
    """SAM2.1 video propagation, one streaming session per camera.

    ``start`` opens a fresh session from a box (a new box always re-initialises);
    ``update`` streams one frame. Confidence is sigmoid(object_score_logits). The
    session keeps every frame and output by default, so each step prunes what
    fell out of the ``window``: old frames are set to None (not deleted, the
    session's frame counter is the dict's length) and old non-conditioning
    outputs are dropped, keeping memory flat over arbitrarily long episodes.
    """

    privileged = False

    def __init__(self, model, processor, config: Sam2TrackerConfig | None = None) -> None:
        self.config = config or Sam2TrackerConfig()
        if self.config.window < model.config.num_maskmem:
            raise ValueError(
                f"window {self.config.window} is shorter than the model's "
                f"{model.config.num_maskmem}-frame memory"
            )
        self.model = model.eval().to(self.config.device)
        self.processor = processor
        self._sessions: dict[View, object] = {}
        self._pruned: dict[View, int] = {}  # frames below this index are already pruned
        self.last_logit: dict[View, float] = {}

    @classmethod
    def from_pretrained(
        cls, path_or_id: str = SAM2_HUB_ID, config: Sam2TrackerConfig | None = None
    ) -> Sam2Tracker:
        from transformers import Sam2VideoModel, Sam2VideoProcessor

        try:
            processor = Sam2VideoProcessor.from_pretrained(path_or_id)
            model = Sam2VideoModel.from_pretrained(path_or_id)
        except (OSError, ValueError) as e:
            raise TrackerError(load_error_message("Sam2Tracker", path_or_id, SAM2_HUB_ID, e)) from e
        return cls(model, processor, config)

    def _pixels(self, image: np.ndarray):
        return self.processor(images=image, return_tensors="pt")["pixel_values"][0].to(
            self.config.device
        )

    def _result(self, view: View, out, height: int, width: int) -> Track:
        import torch

        logit = float(out.object_score_logits.reshape(-1)[0])
        self.last_logit[view] = logit
        masks = self.processor.post_process_masks(
            [out.pred_masks.cpu()],
            original_sizes=[[height, width]],
            mask_threshold=self.config.mask_threshold,
            binarize=True,
        )[0]
        mask = masks.reshape(-1, height, width)[0].numpy().astype(bool)
        confidence = float(torch.sigmoid(torch.tensor(logit)))
        return Track(mask, mask_to_box(mask), confidence)

    def start(self, view: View, image: np.ndarray, box: Box, target: str) -> Track:
        import torch

        self.forget(view)
        h, w = image.shape[:2]
        dev = self.config.device
        session = self.processor.init_video_session(
            inference_device=dev,
            inference_state_device=dev,
            video_storage_device=dev,
            max_vision_features_cache_size=1,
        )
        self.processor.add_inputs_to_inference_session(
            session,
            frame_idx=0,
            obj_ids=1,
            input_boxes=[[[box.x1, box.y1, box.x2, box.y2]]],
            original_size=(h, w),
        )
        with torch.inference_mode():
            out = self.model(inference_session=session, frame=self._pixels(image))
        self._sessions[view] = session
        self._pruned[view] = 0  # frame 0's pixels go too; its conditioning output stays
        return self._result(view, out, h, w)

    def update(self, view: View, image: np.ndarray) -> Track:
        import torch

        session = self._sessions.get(view)
        if session is None:
            raise TrackerError(f"no SAM2 session for {view}; start() it from a box first")
        h, w = image.shape[:2]
        try:
            with torch.inference_mode():
                out = self.model(inference_session=session, frame=self._pixels(image))
        except RuntimeError as e:
            raise TrackerError(f"SAM2 failed on {view}: {e}") from e
        self._prune(view, session, out.frame_idx)
        return self._result(view, out, h, w)

    def _prune(self, view: View, session, frame_idx: int) -> None:
        keep_from = frame_idx - self.config.window + 1
        for i in range(self._pruned[view], max(keep_from, self._pruned[view])):
            session.processed_frames[i] = None  # keep the key: len() is the frame counter
            for obj_idx in session.output_dict_per_obj:
                session.output_dict_per_obj[obj_idx]["non_cond_frame_outputs"].pop(i, None)
                session.frames_tracked_per_obj[obj_idx].pop(i, None)
        self._pruned[view] = max(keep_from, self._pruned[view])

    def session(self, view: View):
        return self._sessions.get(view)

    def forget(self, view: View) -> None:
        self._sessions.pop(view, None)
        self._pruned.pop(view, None)
        self.last_logit.pop(view, None)
