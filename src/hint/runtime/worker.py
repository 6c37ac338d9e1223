"""Asynchronous reasoning: ground a transition's commitment off the control loop.

One background thread runs the grounder on the routed views of the frame
where the transition was accepted. The loop keeps acting on the previous
commitment's tracked target and polls each step; when the job is done the
agent adopts it (the tracker starts on the transition frame's box and follows
it to the current frame). Only the newest job matters: a job overtaken by a
later transition is dropped when it finishes and counted in ``superseded``.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

from hint.semantics.grounder import GroundingError
from hint.types import Commitment, View


@dataclass(frozen=True, eq=False)
class ReasoningJob:
    commitment: Commitment
    routed: tuple[View, ...]
    images: dict  # view -> image of the transition frame
    t: int  # control step of the transition
    submitted: float  # perf_counter at submission


class ReasoningWorker:
    def __init__(self, grounder):
        self.grounder = grounder
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hint-reasoning")
        self._lock = threading.Lock()
        self._job: ReasoningJob | None = None
        self._future: Future | None = None
        self.superseded = 0
        self.failures: Counter[str] = Counter()  # grounder errors / VLM timeouts off-loop
        self.compute_ms: list[float] = []  # grounding time per adopted job (off the loop)
        self.latencies_ms: list[float] = []  # submission -> adopted by the loop, per job
        self.lag_steps: list[int] = []  # control steps from transition to adoption

    @property
    def busy(self) -> bool:
        return self._future is not None

    def _run(self, job: ReasoningJob) -> tuple[dict, float]:
        t0 = time.perf_counter()
        found = {}
        for view in job.routed:
            try:
                found[view] = self.grounder.ground(job.images[view], view, job.commitment)
            except GroundingError as e:
                from hint.semantics.tracker import failure_kind

                self.failures[failure_kind(e)] += 1
                found[view] = None
        return found, (time.perf_counter() - t0) * 1e3

    def submit(self, commitment: Commitment, routed, images, t: int) -> None:
        if self._future is not None:
            self.superseded += 1
            self._future.cancel()  # if it has not started; a running one is ignored when done
        job = ReasoningJob(
            commitment, tuple(routed), {v: images[v] for v in routed}, t, time.perf_counter()
        )
        self._job = job
        self._future = self._pool.submit(self._run, job)

    def poll(self, t: int | None = None) -> tuple[ReasoningJob, dict] | None:
        """The newest job's result once ready (then the worker is idle), else None."""
        fut = self._future
        if fut is None or not fut.done():
            return None
        job = self._job
        self._future, self._job = None, None
        found, compute_ms = fut.result()
        self.compute_ms.append(compute_ms)
        self.latencies_ms.append((time.perf_counter() - job.submitted) * 1e3)
        if t is not None:
            self.lag_steps.append(t - job.t)
        return job, found

    def wait(self, timeout: float | None = None) -> None:
        """Block until the current job finishes (tests, and the end of an episode)."""
        if self._future is not None:
            self._future.exception(timeout=timeout)

    def cancel(self) -> None:
        if self._future is not None:
            self._future.cancel()
        self._future, self._job = None, None

    def close(self) -> None:
        self.cancel()
        self._pool.shutdown(wait=True, cancel_futures=True)
