"""Asynchronous reasoning: the loop keeps acting while a slow grounder works."""

import time

import numpy as np
import pytest

from hint.eval.runner import EvalConfig, make_agent, make_env, make_policy
from hint.runtime.agent import HintAgent
from hint.semantics.perception import Perception
from hint.types import Role, View

DELAY_S = 0.25  # what a real grounder costs per call (Grounding DINO on a GPU: ~0.23 s)


class SlowGrounder:
    """A real (oracle) grounder that takes as long as a model would."""

    def __init__(self, inner, delay=DELAY_S):
        self.inner, self.delay = inner, delay
        self.privileged = inner.privileged

    def ground(self, image, view, commitment):
        time.sleep(self.delay)
        return self.inner.ground(image, view, commitment)


def _run(async_reasoning: bool, steps=40):
    cfg = EvalConfig(
        task="sorting", planner="oracle", image_size=64, async_reasoning=async_reasoning
    )
    env = make_env(cfg)
    obs, _ = env.reset(seed=0)
    base = make_agent(cfg, env, make_policy(cfg, env))
    p = base.perception
    slow = Perception(p.planner, SlowGrounder(p.grounder.inner), p.tracker.inner)
    agent = HintAgent(base.policy, base.router, slow, base.config)
    agent.reset(env.variant.instruction, obs)
    records = []
    for _ in range(steps):
        action, rec = agent.step(obs)
        records.append(rec)
        obs, *_ = env.step(action)
        time.sleep(0.02)  # the robot's own control period gives the worker time too
    agent.close()
    env.close()
    return agent, records


@pytest.fixture(scope="module")
def runs():
    return {mode: _run(mode) for mode in (False, True)}


def test_sync_reasoning_frames_pay_the_grounder(runs):
    _, recs = runs[False]
    reasoning = [r.timings["total"] for r in recs if r.kind == "reasoning"]
    assert reasoning and min(reasoning) >= DELAY_S * 1e3
    assert all(r.timings["total"] < DELAY_S * 1e3 for r in recs if r.kind == "tracking")


def test_async_reasoning_frames_cost_a_tracking_frame(runs):
    agent, recs = runs[True]
    reasoning = [r.timings["total"] for r in recs if r.kind == "reasoning"]
    assert len(reasoning) >= 2  # the first commitment and a transition
    # none waited for a grounding (that alone takes DELAY_S); the median, not the max, is
    # held to a tracking frame's cost, since one frame can be slow on a loaded machine
    assert max(reasoning) < DELAY_S * 1e3
    assert np.median(reasoning) < 0.4 * DELAY_S * 1e3
    assert "grounder" not in {k for r in recs for k in r.timings}  # never on the loop
    # results are adopted a few steps later, and every job was used
    w = agent.worker
    assert w.lag_steps and all(1 <= lag <= 20 for lag in w.lag_steps)
    assert all(c >= DELAY_S * 1e3 for c in w.compute_ms)


def test_async_acts_on_the_previous_target_until_the_new_one_is_ready(runs):
    _, recs = runs[True]
    first_transition = next(r for r in recs if r.transition is not None)
    t = first_transition.t
    assert first_transition.commitment.role is Role.OBJECT
    adopted = next(r for r in recs[t:] if not r.pending)
    pending = recs[t : adopted.t]
    assert pending and all(r.pending for r in pending)  # acted while grounding was in flight
    for r in pending:  # on the free-move target, still tracked in the global view
        assert set(r.targets) == {View.GLOBAL} and r.targets[View.GLOBAL].found
    wrist = first_transition.transition.to_label  # pre-contact: one wrist view
    (view,) = adopted.routed
    assert view in (View.LEFT_WRIST, View.RIGHT_WRIST) and wrist in (2, 3)
    assert adopted.targets[view].found  # the new routed view has its target
    assert np.isfinite(adopted.timings["total"])


def test_async_and_sync_commit_the_same_targets(runs):
    def commits(recs):
        out = []
        for r in recs:
            c = r.commitment
            key = None if c is None else (c.subtask_index, c.role, c.target)
            if not out or out[-1] != key:
                out.append(key)
        return out

    assert commits(runs[True][1]) == commits(runs[False][1])
