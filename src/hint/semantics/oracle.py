"""A ``SegmentationSource`` over recorded HINT-Bench ground truth.

A HINT-Bench dataset frame stores only the *active* target's mask per view
(``hint.mask.<view>``, packed) and its entity id (``hint.target``; names in
``meta/hint_entities.json``). ``RecordedSegmentation`` serves those masks to
``OracleGrounder`` / ``OracleTracker``: the active entity gets its mask, any
other entity is unknown (None), so a wrong commitment is never silently
boxed. The live simulator implements ``target_mask`` directly instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from hint.data.schema import TARGET_KEY, mask_key, unpack_mask
from hint.types import View


class RecordedSegmentation:
    def __init__(self, entities: Mapping[int, str], sizes: Mapping[View, tuple[int, int]]) -> None:
        self.entities = {int(k): v for k, v in entities.items()}
        self.sizes = dict(sizes)  # view -> (H, W) of that view's image column
        self._frame: Mapping[str, Any] | None = None

    def set_frame(self, frame: Mapping[str, Any]) -> None:
        """The dataset row of the current step (``dataset[i]``)."""
        self._frame = frame

    @property
    def active_entity(self) -> str | None:
        if self._frame is None:
            raise RuntimeError("RecordedSegmentation.set_frame(row) must be called first")
        target = int(np.asarray(self._frame[TARGET_KEY]).reshape(-1)[0])
        return self.entities.get(target)  # -1 (no target) or an unknown id -> None

    def target_mask(self, view: View, entity: str) -> np.ndarray | None:
        if entity != self.active_entity or view not in self.sizes:
            return None
        key = mask_key(view)
        if key not in self._frame:
            return None
        h, w = self.sizes[view]
        return unpack_mask(self._frame[key], h, w)
