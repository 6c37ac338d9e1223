"""The transition gate: turns noisy per-frame router output into sparse events.

Rule (paper, supplement "Pattern Router"): a raw prediction different from the
current pattern is a *candidate*.

- If the candidate or the current pattern is free move (label 1), the
  candidate is accepted only when ``progress[family(current)] > hi`` and
  ``progress[family(candidate)] < lo`` (the old pattern is nearly done and
  the new one is just starting), or when the same candidate has been the raw
  prediction for ``persistence`` consecutive frames, this frame included.
- Transitions among contact-side labels (2..6 -> 2..6) are accepted at once.

The gate only schedules perception and subtask switches; actions stay
closed-loop every step.
"""

from __future__ import annotations

import numpy as np

from hint.patterns.vocabulary import BIMANUAL, FREE_MOVE_LABEL, Vocabulary
from hint.types import Transition, TransitionReason


class TransitionGate:
    def __init__(
        self,
        hi: float = 0.7,
        lo: float = 0.3,
        persistence: int = 5,
        vocab: Vocabulary = BIMANUAL,
    ) -> None:
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"need 0 <= lo <= hi <= 1, got lo={lo}, hi={hi}")
        if persistence < 1:
            raise ValueError(f"persistence must be >= 1 frame, got {persistence}")
        self.hi, self.lo, self.persistence, self.vocab = hi, lo, persistence, vocab
        self.reset()

    def reset(self, initial_label: int = FREE_MOVE_LABEL) -> None:
        self.vocab.pattern(initial_label)
        self._current = int(initial_label)
        self._candidate: int | None = None
        self._streak = 0
        self._frame = -1  # index of the last update() call

    @property
    def current(self) -> int:
        return self._current

    @property
    def frame(self) -> int:
        return self._frame

    def update(self, label: int, progress: np.ndarray) -> Transition | None:
        """Feed one frame's raw argmax label and 4-vector progress."""
        label = int(label)
        self.vocab.pattern(label)
        progress = np.asarray(progress, dtype=np.float64).reshape(-1)
        if progress.shape != (4,) or not np.all(np.isfinite(progress)):
            raise ValueError(f"progress must be 4 finite values, got {progress}")
        self._frame += 1

        if label == self._current:
            self._candidate, self._streak = None, 0
            return None
        if label == self._candidate:
            self._streak += 1
        else:
            self._candidate, self._streak = label, 1

        if FREE_MOVE_LABEL not in (label, self._current):
            return self._accept(label, TransitionReason.UNGATED)
        cur_p = progress[int(self.vocab.family(self._current))]
        new_p = progress[int(self.vocab.family(label))]
        if cur_p > self.hi and new_p < self.lo:
            return self._accept(label, TransitionReason.GATED)
        if self._streak >= self.persistence:
            return self._accept(label, TransitionReason.PERSISTENCE)
        return None

    def _accept(self, label: int, reason: TransitionReason) -> Transition:
        event = Transition(self._current, label, self._frame, reason)
        self._current, self._candidate, self._streak = label, None, 0
        return event


def run_gate(
    labels: np.ndarray,
    progress: np.ndarray,
    gate: TransitionGate | None = None,
    initial_label: int = FREE_MOVE_LABEL,
) -> tuple[np.ndarray, list[Transition]]:
    """Replay one episode of raw predictions (episodes start in free move);
    return the gated label per frame and the accepted events."""
    gate = gate or TransitionGate()
    gate.reset(initial_label)
    gated = np.empty(len(labels), dtype=np.int64)
    events: list[Transition] = []
    for t, (lab, prog) in enumerate(zip(labels, progress, strict=True)):
        event = gate.update(int(lab), prog)
        if event is not None:
            events.append(event)
        gated[t] = gate.current
    return gated, events
