"""Semantic grounders: (image of a routed view, commitment) -> box + confidence, or None.

Backends: ``GroundingDinoGrounder`` (open-vocabulary detection), ``QwenGrounder``
(the paper's prompt through any ``VLM``), ``OracleGrounder`` (HINT-Bench
segmentation; privileged, it reads the simulator's ground truth).
``ReusingGrounder`` reuses a resolved box while the target's identity is unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hint.semantics.parse import ParseError, parse_bbox_2d
from hint.semantics.plan import TaskFamily
from hint.semantics.vlm import VLM, VLMError
from hint.types import Box, Commitment, View


@dataclass(frozen=True, eq=False)
class Grounding:
    box: Box
    confidence: float
    mask: np.ndarray | None = None  # only backends that segment (the oracle) give one


class GroundingError(RuntimeError):
    """The grounder could not run (model error, VLM failure, unreadable output)."""


class GrounderUnavailable(GroundingError):
    """A model-backed grounder cannot be built (missing weights)."""


class Grounder(Protocol):
    privileged: bool  # True when it reads simulator ground truth

    def ground(self, image: np.ndarray, view: View, commitment: Commitment) -> Grounding | None: ...


def mask_to_box(mask: np.ndarray) -> Box | None:
    """Tight pixel box around a boolean mask (x2/y2 exclusive), None when empty."""
    return Box.from_mask(mask)


def load_error_message(backend: str, source: str, hub_id: str, err: Exception) -> str:
    """What to say when a model-backed backend cannot load its weights (grounders, trackers)."""
    return (
        f"{backend}: cannot load weights from {source!r} ({type(err).__name__}: {err}). "
        f"Download {hub_id} (e.g. `hf download {hub_id} --local-dir DIR`) "
        "(no network here: pass a local directory with the weights)."
    )


# ---------------------------------------------------------------- oracle (HINT-Bench)


class SegmentationSource(Protocol):
    """Ground-truth segmentation of the current frame (HINT-Bench implements this)."""

    def target_mask(self, view: View, entity: str) -> np.ndarray | None:
        """Boolean HxW mask of ``entity`` in ``view`` now; None when unknown."""
        ...


class OracleGrounder:
    """Box from the simulator's segmentation of the committed entity. Privileged."""

    privileged = True

    def __init__(
        self,
        source: SegmentationSource,
        entity_of: Mapping[str, str] | Callable[[str], str] | None = None,
    ) -> None:
        self.source = source
        self._entity_of = entity_of

    def entity(self, phrase: str) -> str:
        if self._entity_of is None:
            return phrase
        if callable(self._entity_of):
            return self._entity_of(phrase)
        return self._entity_of.get(phrase, phrase)

    def ground(self, image: np.ndarray, view: View, commitment: Commitment) -> Grounding | None:
        mask = self.source.target_mask(view, self.entity(commitment.target))
        if mask is None:
            return None
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != image.shape[:2]:
            raise GroundingError(
                f"oracle mask for {view} is {mask.shape}, the image is {image.shape[:2]}"
            )
        box = mask_to_box(mask)
        return None if box is None else Grounding(box, 1.0, mask)


# ---------------------------------------------------------------- Qwen through a VLM

QWEN_PROMPT = (
    "Locate exactly one visible object or region described as:\n"
    "'{target}'. Match the description as closely as possible.\n"
    "If partially visible or occluded, return a tight box around the best\n"
    "matching individual target. Do not box its container, holder, or a\n"
    "group of similar objects. Output JSON in the form\n"
    '[{{"bbox_2d":[x1,y1,x2,y2]}}], using coordinates normalized to\n'
    "0--1000. Output [] when no matching target is visible."
)
# the paper's Qwen coordinate-output budget (supplement, grounder settings)
QWEN_BOX_TOKENS: dict[TaskFamily, int] = {
    TaskFamily.SORTING: 16,
    TaskFamily.SPELLING: 16,
    TaskFamily.PEG: 64,
    TaskFamily.PICK_PLACE: 64,
}


@dataclass(frozen=True)
class QwenGrounderConfig:
    max_new_tokens: int = 64
    confidence: float = 1.0  # the VLM gives no score; a returned box counts as certain

    @classmethod
    def for_task(cls, family: TaskFamily) -> QwenGrounderConfig:
        return cls(max_new_tokens=QWEN_BOX_TOKENS[family])


class QwenGrounder:
    """The supplement's grounding prompt; first returned box, [] -> None."""

    privileged = False

    def __init__(self, vlm: VLM, config: QwenGrounderConfig | None = None) -> None:
        self.vlm = vlm
        self.config = config or QwenGrounderConfig()

    @staticmethod
    def prompt(target: str) -> str:
        return QWEN_PROMPT.format(target=target)

    def ground(self, image: np.ndarray, view: View, commitment: Commitment) -> Grounding | None:
        prompt = self.prompt(commitment.target)
        try:
            text = self.vlm.generate(prompt, [image], self.config.max_new_tokens)
        except VLMError as e:
            raise GroundingError(f"Qwen grounding of {commitment.target!r} in {view}: {e}") from e
        h, w = image.shape[:2]
        try:
            boxes = parse_bbox_2d(text, w, h)
        except ParseError as e:
            raise GroundingError(f"Qwen grounding output unreadable: {e}") from e
        return Grounding(boxes[0], self.config.confidence) if boxes else None


# ---------------------------------------------------------------- Grounding DINO


@dataclass(frozen=True)
class GroundingDinoConfig:
    box_threshold: float = 0.25
    text_threshold: float = 0.20
    device: str = "cpu"

    @classmethod
    def for_task(cls, family: TaskFamily, device: str = "cpu") -> GroundingDinoConfig:
        box, text = DINO_THRESHOLDS.get(family, (0.25, 0.20))
        return cls(box, text, device)


# box / text thresholds of the paper's grounder settings
DINO_THRESHOLDS: dict[TaskFamily, tuple[float, float]] = {
    TaskFamily.SORTING: (0.22, 0.18),
    TaskFamily.SPELLING: (0.25, 0.20),
}
DINO_HUB_ID = "IDEA-Research/grounding-dino-tiny"  # Swin-T


def dino_prompt(phrase: str) -> str:
    """Grounding DINO expects lowercase phrases each ending in a period."""
    phrase = phrase.strip().lower().rstrip(".")
    return phrase + "."


class GroundingDinoGrounder:
    """Highest-scoring detection of the target phrase above the box/text thresholds."""

    privileged = False

    def __init__(self, model: Any, processor: Any, config: GroundingDinoConfig | None = None):
        self.config = config or GroundingDinoConfig()
        self.model = model.eval().to(self.config.device)
        self.processor = processor

    @classmethod
    def from_pretrained(
        cls, path_or_id: str = DINO_HUB_ID, config: GroundingDinoConfig | None = None
    ) -> GroundingDinoGrounder:
        from transformers import AutoProcessor, GroundingDinoForObjectDetection

        try:
            processor = AutoProcessor.from_pretrained(path_or_id)
            model = GroundingDinoForObjectDetection.from_pretrained(path_or_id)
        except (OSError, ValueError) as e:
            raise GrounderUnavailable(
                load_error_message("GroundingDinoGrounder", path_or_id, DINO_HUB_ID, e)
            ) from e
        return cls(model, processor, config)

    def detect(self, image: np.ndarray, phrase: str) -> list[tuple[Box, float]]:
        """All detections above the thresholds, best first."""
        import torch

        h, w = image.shape[:2]
        inputs = self.processor(images=image, text=dino_prompt(phrase), return_tensors="pt")
        inputs = inputs.to(self.config.device)
        with torch.inference_mode():
            outputs = self.model(**inputs)
        (result,) = self.processor.post_process_grounded_object_detection(
            outputs,
            inputs["input_ids"],
            threshold=self.config.box_threshold,
            text_threshold=self.config.text_threshold,
            target_sizes=[(h, w)],
        )
        found = []
        for score, xyxy in zip(result["scores"].tolist(), result["boxes"].tolist(), strict=True):
            x1, y1, x2, y2 = (float(v) for v in xyxy)
            x1, x2 = max(0.0, x1), min(float(w), x2)
            y1, y2 = max(0.0, y1), min(float(h), y2)
            if x1 < x2 and y1 < y2:
                found.append((Box(x1, y1, x2, y2), float(score)))
        return sorted(found, key=lambda d: -d[1])

    def ground(self, image: np.ndarray, view: View, commitment: Commitment) -> Grounding | None:
        try:
            found = self.detect(image, commitment.target)
        except (RuntimeError, ValueError) as e:
            raise GroundingError(f"Grounding DINO failed on {view}: {e}") from e
        if not found:
            return None
        box, score = found[0]
        return Grounding(box, min(max(score, 0.0), 1.0))


# ---------------------------------------------------------------- reuse


class ReusingGrounder:
    """Reuse a resolved box while (view, target phrase) is unchanged.

    Only for views whose geometry is fixed between calls (the static global
    camera by default): a wrist camera moves, so its boxes go stale at once.
    ``forget`` drops a cached box (the tracker lost it: it is stale).
    """

    def __init__(self, inner: Grounder, views: tuple[View, ...] = (View.GLOBAL,)) -> None:
        self.inner = inner
        self.views = views
        self.privileged = inner.privileged
        self._cache: dict[tuple[View, str], Grounding] = {}
        self.reused = 0

    def ground(self, image: np.ndarray, view: View, commitment: Commitment) -> Grounding | None:
        key = (view, commitment.target)
        if key in self._cache:
            self.reused += 1
            return self._cache[key]
        result = self.inner.ground(image, view, commitment)
        if result is not None and view in self.views:
            self._cache[key] = result
        return result

    def forget(self, view: View, phrase: str | None = None) -> None:
        for key in [k for k in self._cache if k[0] == view and phrase in (None, k[1])]:
            del self._cache[key]

    def clear(self) -> None:
        self._cache.clear()
