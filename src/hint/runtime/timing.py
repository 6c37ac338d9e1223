"""Per-module wall-clock timing of one control step.

``StepClock.time("router")`` accumulates milliseconds under a module key (the
keys of ``hint.eval.records.TIMING_KEYS``). On CUDA, kernels run
asynchronously, so the clock synchronises the device before reading the time
at both ends of a block; otherwise a module would be charged for its
predecessor's queued work. A block timed inside another (the Task Manager's
placement check grounds inside the planner's block) is charged to its own key
only, so no millisecond is counted twice.
"""

from __future__ import annotations

import contextlib
import time


class StepClock:
    def __init__(self, cuda: bool = False):
        self.cuda = bool(cuda)
        self.ms: dict[str, float] = {}
        self._t0 = time.perf_counter()
        self._nested: list[float] = []  # per open block: ms of the blocks timed inside it

    @classmethod
    def for_device(cls, device: str | None) -> StepClock:
        return cls(cuda=str(device or "cpu").startswith("cuda"))

    def _sync(self) -> None:
        if self.cuda:
            import torch

            torch.cuda.synchronize()

    def start(self) -> None:
        """A new control step: clear the modules and restart the total."""
        self._sync()
        self.ms = {}
        self._t0 = time.perf_counter()

    @contextlib.contextmanager
    def time(self, key: str):
        self._sync()
        t0 = time.perf_counter()
        self._nested.append(0.0)
        try:
            yield
        finally:
            self._sync()
            elapsed = (time.perf_counter() - t0) * 1e3
            inner = self._nested.pop()
            self.ms[key] = self.ms.get(key, 0.0) + elapsed - inner
            if self._nested:
                self._nested[-1] += elapsed

    def add(self, key: str, ms: float) -> None:
        self.ms[key] = self.ms.get(key, 0.0) + float(ms)

    def stop(self) -> dict[str, float]:
        """Finish the step: ``total`` and ``overhead`` (total minus the timed models)."""
        self._sync()
        total = (time.perf_counter() - self._t0) * 1e3
        models = sum(v for k, v in self.ms.items() if k not in ("overhead", "total"))
        self.ms["total"] = total
        self.ms["overhead"] = self.ms.get("overhead", 0.0) + max(total - models, 0.0)
        return dict(self.ms)


class _Timed:
    """Forwards everything to ``inner``; subclasses time the model calls on ``clock``."""

    def __init__(self, inner, clock: StepClock, key: str):
        self.inner, self.clock, self.key = inner, clock, key

    @property
    def privileged(self) -> bool:
        return bool(getattr(self.inner, "privileged", False))

    def __getattr__(self, name):  # forget / clear / backend specifics
        return getattr(self.inner, name)


class TimedGrounder(_Timed):
    """Charges a grounder's calls to ``grounder`` on a clock."""

    def __init__(self, inner, clock: StepClock, key: str = "grounder"):
        super().__init__(inner, clock, key)

    def ground(self, image, view, commitment):
        with self.clock.time(self.key):
            return self.inner.ground(image, view, commitment)


class TimedTracker(_Timed):
    """Charges a tracker's start/update calls to ``tracker`` on a clock."""

    def __init__(self, inner, clock: StepClock, key: str = "tracker"):
        super().__init__(inner, clock, key)

    def start(self, view, image, box, target):
        with self.clock.time(self.key):
            return self.inner.start(view, image, box, target)

    def update(self, view, image):
        with self.clock.time(self.key):
            return self.inner.update(view, image)

    def forget(self, view) -> None:
        self.inner.forget(view)
