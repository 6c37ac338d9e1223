"""Pattern sources the agent can use: the learned router, or HINT-Bench's oracle.

Both give one ``hint.patterns.online.PatternStep`` per control step. The
oracle reads the simulator (``hint.bench.oracle.ScenePatternOracle``), so its
transitions are exact and need no gate; it is privileged and reports say so.
"""

from __future__ import annotations

import time

import numpy as np

from hint.patterns.online import PatternStep
from hint.patterns.vocabulary import BIMANUAL, FREE_MOVE_LABEL, Vocabulary
from hint.types import Observation, Transition, TransitionReason


class OraclePatternRouter:
    privileged = True

    def __init__(self, env, oracle=None, vocab: Vocabulary = BIMANUAL):
        from hint.bench.oracle import ScenePatternOracle

        self.env = env
        self.oracle = oracle or ScenePatternOracle()
        self.vocab = vocab
        self.reset()

    def reset(self) -> None:
        self._current = FREE_MOVE_LABEL
        self._frame = -1

    def step(self, obs: Observation) -> PatternStep:
        t0 = time.perf_counter()
        self._frame += 1
        label = self.oracle.label(self.env)
        transition = None
        if label != self._current:
            transition = Transition(self._current, label, self._frame, TransitionReason.ORACLE)
            self._current = label
        progress = np.zeros(4, dtype=np.float32)
        return PatternStep(
            raw_label=label,
            progress=progress,
            label=label,
            transition=transition,
            routed_views=self.vocab.routed_views(label),
            latency_ms=(time.perf_counter() - t0) * 1e3,
        )
