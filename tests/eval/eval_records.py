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


def pattern_stream(n_subtasks, dexterous_last=False, seg=(6, 5, 7)):
    """Ground truth per step: free_move, pre_contact_left, transport (+ dexterous on the last)."""
    labels = []
    for i in range(n_subtasks):
        labels += [1] * seg[0] + [2] * seg[1] + [6] * seg[2]
        if dexterous_last and i == n_subtasks - 1:
            labels += [4] * 5
    return labels + [1] * 4


def routed_record(task, seed, method="hint", success=True, **kw):
    """A record with routing, commitments, timings and perception counters filled."""
    import numpy as np

    rng = np.random.default_rng(seed)
    plan = PLANS[task]
    true = pattern_stream(len(plan), dexterous_last=task == "peg")
    raw = [x if rng.random() > 0.08 else int(rng.integers(1, 7)) for x in true]
    gated = [true[0], *true[:-1]]  # the gate lags one frame
    transitions = [
        {
            "frame": t + 1,
            "from": true[t - 1],
            "to": true[t],
            "reason": "gated" if true[t] in (1, 2, 3) or true[t - 1] == 1 else "ungated",
        }
        for t in range(1, len(true))
        if true[t] != true[t - 1]
    ]
    commitments = [commit(0, 0, plan[0]["object"], "object")]
    idx = 0
    for tr in transitions:
        role = "object" if tr["to"] in (1, 2, 3) else "goal"
        if role == "object" and commitments[-1]["role"] == "goal":
            idx += 1
        if role == commitments[-1]["role"]:
            continue
        target = None if idx >= len(plan) else plan[idx][role if role == "goal" else "object"]
        commitments.append(commit(tr["frame"], idx, target, role))
    # cycles: grasp at the first transport frame, release at its end
    cycles = []
    t = 0
    for e in plan:
        t0 = true.index(6, t)
        t1 = true.index(1, t0) - 1  # released as the next free move starts
        cycles.append(cycle(e["object"], t0, t1, e["goal"]))
        t = t1 + 1
    credits = [1.0] * len(plan)
    if not success:
        credits[-1] = 0.0 if task != "spelling" else 0.5
        if task == "peg":
            cycles[-1]["place"] = None
    steps = timings(n_reason=len(commitments), n_track=len(true) - len(commitments))
    for t in steps:  # some spread, as real timings have
        for k in t.ms:
            t.ms[k] *= float(rng.lognormal(0.0, 0.08))
    perception = {
        "privileged": method.endswith("oracle"),
        "failures": {
            "no_detection": int(rng.integers(0, 3)),
            "vlm_timeout": int(rng.integers(0, 2)),
        },
        "calls": {"grounded": len(commitments) + 1, "tracked": len(true) - len(commitments)},
    }
    return record(
        task,
        method=method,
        seed=seed,
        cycles=cycles,
        credits=credits,
        commitments=commitments,
        pattern_true=true,
        pattern_source="scene",
        pattern_raw=raw,
        pattern_gated=gated,
        transitions=transitions,
        timings=steps,
        perception=perception,
        steps=len(true),
        decisions=[1] * (2 * len(plan)),
        **kw,
    )


def synthetic_suite():
    """Base and HINT runs on three cells, some failures, one crash: a report's worth."""
    out = []
    for task, split in (("sorting", "id"), ("spelling", "ood"), ("peg", "id")):
        for seed in range(4):
            out.append(routed_record(task, seed, success=seed != 3, split=split))
            base = record(
                task,
                method="base",
                seed=seed,
                split=split,
                credits=[1.0] * len(PLANS[task])
                if seed == 0
                else [1.0] + [0.0] * (len(PLANS[task]) - 1),
                decisions=[1] * 2 * len(PLANS[task])
                if seed == 0
                else [1, 1] + [0] * (2 * len(PLANS[task]) - 2),
                cycles=good_cycles(PLANS[task])[:1] if seed else None,
                timings=timings(n_track=30, kind_base=True),
            )
            out.append(base)
    crashed = record(
        "peg", method="hint", seed=9, error="RuntimeError: simulator diverged at step 41"
    )
    crashed.decisions, crashed.credits, crashed.cycles, crashed.full_success = [], [], [], False
    out.append(crashed)
    return out
