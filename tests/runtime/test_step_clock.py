"""StepClock: per-module milliseconds of one control step."""

import hint.runtime.timing as timing
from hint.runtime.timing import StepClock


class FakeTime:
    def __init__(self):
        self.now = 0.0

    def perf_counter(self):
        return self.now


def test_a_block_timed_inside_another_is_charged_to_its_own_key_only(monkeypatch):
    fake = FakeTime()
    monkeypatch.setattr(timing, "time", fake)
    clock = StepClock()
    clock.start()
    with clock.time("planner"):
        fake.now += 0.002  # the planner's own 2 ms
        with clock.time("grounder"):
            fake.now += 0.010  # a grounding inside the planner's decision
        fake.now += 0.001
    with clock.time("grounder"):
        fake.now += 0.004
    fake.now += 0.003  # untimed: overhead
    ms = clock.stop()
    assert round(ms["planner"], 6) == 3.0 and round(ms["grounder"], 6) == 14.0
    assert round(ms["total"], 6) == 20.0 and round(ms["overhead"], 6) == 3.0
