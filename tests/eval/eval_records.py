"""Hand-built TrialRecords for the eval tests (no simulator)."""

from __future__ import annotations

from hint.eval.records import StepTiming, TrialRecord

SORT_PLAN = [
    {"object": "apple", "goal": "blue_basket"},
    {"object": "carrot", "goal": "red_basket"},
]
SPELL_PLAN = [
    {"object": "C", "goal": "slot_0"},
    {"object": "A", "goal": "slot_1"},
    {"object": "T", "goal": "slot_2"},
]
PEG_PLAN = [
    {"object": "block_red", "goal": "fixture"},
    {"object": "peg_square", "goal": "block_red"},
]
PLANS = {"sorting": SORT_PLAN, "spelling": SPELL_PLAN, "peg": PEG_PLAN}


def cycle(obj, t_grasp, t_release, place, arm="left"):
    return {"object": obj, "arm": arm, "t_grasp": t_grasp, "t_release": t_release, "place": place}


def commit(frame, index, target, role):
    return {
        "frame": frame,
        "subtask_index": index,
        "target": target,
        "role": role,
        "instruction": f"{role} {target}",
    }


def good_commitments(plan, period=20):
    """Object commitment at the start of each 20-step slot, goal commitment 10 steps later."""
    out = []
    for i, e in enumerate(plan):
        out.append(commit(period * i, i, e["object"], "object"))
        out.append(commit(period * i + 10, i, e["goal"], "goal"))
    out.append(commit(period * len(plan), len(plan), None, "object"))
    return out


def good_cycles(plan, period=20):
    return [
        cycle(e["object"], period * i + 8, period * i + 18, e["goal"]) for i, e in enumerate(plan)
    ]


def record(task="sorting", *, method="hint", cycles=None, credits=None, commitments=None, **kw):
    plan = PLANS[task]
    cycles = good_cycles(plan) if cycles is None else cycles
    credits = [1.0] * len(plan) if credits is None else credits
    if commitments is None:
        commitments = good_commitments(plan) if method != "base" else []
    decisions = kw.pop("decisions", [1] * (2 * len(plan)))
    base = dict(
        task=task,
        split="id",
        setting="mixed" if task == "sorting" else None,
        seed=0,
        method=method,
        policy="expert",
        instruction="do it",
        plan=plan,
        decisions=decisions,
        credits=credits,
        full_success=all(c == 1.0 for c in credits),
        cycles=cycles,
        steps=20 * len(plan) + 5,
        commitments=commitments,
    )
    base.update(kw)
    return TrialRecord(**base)


def timings(n_reason=3, n_track=20, policy=185.0, kind_base=False):
    out = []
    for i in range(n_reason):
        ms = {
            "policy": policy,
            "router": 14.0,
            "grounder": 227.0 + i,
            "planner": 1.0,
            "overhead": 1.0,
        }
        ms["total"] = sum(ms.values()) + 0.5
        out.append(StepTiming("reasoning", ms))
    for i in range(n_track):
        ms = {"policy": policy + (i % 3), "router": 14.0, "tracker": 43.0, "overhead": 1.0}
        ms["total"] = sum(ms.values()) + 0.5
        out.append(StepTiming("tracking", ms))
    if kind_base:
        out = [
            StepTiming("base", {"policy": policy, "total": policy + 0.2}) for _ in range(n_track)
        ]
    return out
