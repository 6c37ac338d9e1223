"""Highlighting as a LeRobot processor step: intent injection for any LeRobot policy.

The pixel interface needs no access to the policy's internals, so it works for every
LeRobot policy through its preprocessor pipeline::

    step = HighlightStep()
    preprocessor.steps.insert(0, step)          # before normalisation
    ...
    step.set_masks({"global": mask})            # this control step's routed targets
    action = policy.select_action(preprocessor(observation))

Images are LeRobot's float (B,3,H,W) or (3,H,W) tensors in [0, 1]; masks are bool
(H,W) or (B,H,W) per view (numpy or torch). Views without a mask (not routed, no
target, low confidence) pass through unchanged. The pixels are those of
``hint.injection.highlight.highlight`` on the uint8 image, as written by
``hint data render``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry

from hint.data.schema import IMAGE_PREFIX
from hint.injection.highlight import (
    GREEN,
    PAPER_CONTOUR_REFERENCE,
    WHITE,
    HighlightStyle,
    highlight_torch,
)


@ProcessorStepRegistry.register("hint_highlight")
@dataclass
class HighlightStep(ObservationProcessorStep):
    color: tuple[int, int, int] = GREEN
    alpha: float = 0.32
    contour_px: int = 3
    contour_color: tuple[int, int, int] = WHITE
    # the contour thins on images smaller than this (HighlightStyle); None: fixed width
    contour_reference: int | None = PAPER_CONTOUR_REFERENCE
    _masks: dict = field(default_factory=dict, init=False, repr=False)

    def set_masks(self, masks: dict) -> None:
        """Masks for the next observations, by view name or image key (None: no highlight)."""
        out = {}
        for view, mask in masks.items():
            if mask is None:
                continue
            key = view if str(view).startswith(IMAGE_PREFIX) else IMAGE_PREFIX + str(view)
            t = torch.as_tensor(np.asarray(mask)) if not torch.is_tensor(mask) else mask
            if t.dtype != torch.bool:
                raise TypeError(f"mask for '{view}' must be bool, got {t.dtype}")
            out[key] = t
        self._masks = out

    def clear(self) -> None:
        self._masks = {}

    def reset(self) -> None:
        self.clear()

    def observation(self, observation):
        for key, mask in self._masks.items():
            if key not in observation:
                raise KeyError(f"highlight mask for '{key}', but the observation has no such image")
            img = observation[key]
            batched = img.ndim == 4
            x = img if batched else img[None]
            m = mask.to(x.device)
            m = m if m.ndim == 3 else m[None].expand(x.shape[0], *m.shape)
            if m.shape[-2:] != x.shape[-2:]:
                raise ValueError(
                    f"mask for '{key}' is {tuple(m.shape[-2:])}, the image is {tuple(x.shape[-2:])}"
                )
            width = self.style.contour_width(*x.shape[-2:])
            out = highlight_torch(x, m, self.color, self.alpha, width, self.contour_color)
            observation[key] = out if batched else out[0]
        return observation

    @property
    def style(self) -> HighlightStyle:
        return HighlightStyle(
            tuple(self.color),
            self.alpha,
            self.contour_px,
            tuple(self.contour_color),
            self.contour_reference,
        )

    def get_config(self) -> dict:
        return self.style.to_dict()

    def transform_features(self, features):
        return features  # same keys, shapes and dtypes
