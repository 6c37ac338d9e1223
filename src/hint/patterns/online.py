"""The pattern layer at run time: router + history buffer + gate, one call a step.

Keeps the last ``history`` state/effort vectors (repeating the first frame at
episode start, exactly as training windows do), preprocesses the camera
frames with the shared function, runs the router and feeds the gate.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import torch

from hint.patterns.gate import TransitionGate
from hint.patterns.router import PatternRouter, preprocess_images
from hint.types import Family, Observation, Transition, View


@dataclass(frozen=True)
class PatternStep:
    """What the pattern layer decided at one control step."""

    raw_label: int  # router argmax (over the allowed labels, if restricted), before the gate
    progress: np.ndarray  # (4,) per-family progress
    label: int  # gated pattern (the one perception follows)
    transition: Transition | None  # set on the step a transition is accepted
    routed_views: tuple[View, ...]
    latency_ms: float


class OnlinePatternRouter:
    def __init__(
        self, router: PatternRouter, gate: TransitionGate | None = None, device: str = "cpu"
    ) -> None:
        self.router = router.eval().to(device)
        self.device = device
        self.vocab = router.config.vocab
        self.gate = gate or TransitionGate(vocab=self.vocab)
        self.gate.vocab = self.vocab
        self._state: deque[np.ndarray] = deque(maxlen=router.config.history)
        self._effort: deque[np.ndarray] = deque(maxlen=router.config.history)
        self.allowed: frozenset[int] | None = None  # see restrict()
        self._blocked: torch.Tensor | None = None  # (num_labels,) bool, True: never chosen

    def restrict(self, families: Iterable[Family] | None) -> None:
        """From now on the router's argmax is taken over the labels of ``families`` only
        (``None``: every label), e.g. the families the current task's plan can pass
        through: a task without an insertion never routes to dexterous contact."""
        if families is None:
            self.allowed, self._blocked = None, None
            return
        families = frozenset(Family(f) for f in families)
        if Family.FREE_MOVE not in families:
            raise ValueError("a restriction must keep free_move (label 1: the gate relies on it)")
        self.allowed = frozenset(p.id for p in self.vocab.patterns if p.family in families)
        blocked = [p.id not in self.allowed for p in self.vocab.patterns]  # ids are 1..N
        self._blocked = torch.tensor(blocked, device=self.device)

    def reset(self) -> None:
        self._state.clear()
        self._effort.clear()
        self.gate.reset()

    def _push(self, buf: deque, x: np.ndarray) -> np.ndarray:
        if not buf:  # episode start: the window is the first frame repeated
            buf.extend([x] * buf.maxlen)
        else:
            buf.append(x)
        return np.stack(buf)

    @torch.inference_mode()
    def step(self, obs: Observation) -> PatternStep:
        obs.validate()
        cfg = self.router.config
        missing = [str(v) for v in cfg.views if v not in obs.images]
        if missing:
            raise ValueError(
                f"observation lacks camera views {missing}; the router needs {[str(v) for v in cfg.views]}"
            )
        if obs.effort is None:
            raise ValueError("the router needs joint effort (observation.effort)")
        for name, x, dim in (
            ("state", obs.state, cfg.state_dim),
            ("effort", obs.effort, cfg.effort_dim),
        ):
            if x.shape != (dim,):  # checked before it enters the history window
                raise ValueError(f"{name} must have shape ({dim},) for this router, got {x.shape}")
        t0 = time.perf_counter()
        frames = np.stack([obs.images[v].transpose(2, 0, 1) for v in cfg.views])
        images = preprocess_images(frames, cfg.image_size)[None].to(self.device)
        state = torch.from_numpy(self._push(self._state, obs.state.astype(np.float32)))
        effort = torch.from_numpy(self._push(self._effort, obs.effort.astype(np.float32)))
        logits, progress = self.router(
            images, state[None].to(self.device), effort[None].to(self.device)
        )
        if self._blocked is not None:  # labels outside the restriction can never win
            logits = logits.masked_fill(self._blocked, float("-inf"))
        raw = int(logits.argmax(-1).item()) + 1
        prog = progress[0].cpu().numpy()
        transition = self.gate.update(raw, prog)
        label = self.gate.current
        return PatternStep(
            raw_label=raw,
            progress=prog,
            label=label,
            transition=transition,
            routed_views=self.vocab.routed_views(label),
            latency_ms=(time.perf_counter() - t0) * 1e3,
        )
