"""hint.eval.metrics: the paper's numbers from their counts, Wilson properties, first cause.

(Named test_eval_metrics.py: tests/ has no __init__ files, and tests/patterns
already has a test_metrics.py.)
"""

import importlib.util

import pytest
from eval_records import PEG_PLAN, SORT_PLAN, SPELL_PLAN, commit, cycle, good_cycles, record
from hypothesis import given
from hypothesis import strategies as st

from hint.eval.metrics import (
    EventCount,
    first_cause,
    format_ci,
    full_sr,
    intention_score,
    subtask_sr,
    transitions_from_dicts,
    trial_pattern_sr,
    trial_switch_sr,
    wilson_interval,
)
from hint.types import TransitionReason

# Table "Full-task success rate with two-sided 95% confidence intervals" (supplement),
# every distinct (successes, n) in it: 20 sorting/peg, 15 spelling, 10 per OOD condition.
FULL_SR_CI_TABLE = [
    (0, 20, "0.0 [0.0, 16.1]"),  # Wall sorting ID
    (2, 15, "13.3 [3.7, 37.9]"),  # Wall / pi0.5 spelling ID
    (1, 20, "5.0 [0.9, 23.6]"),  # Wall / pi0.5 peg ID
    (2, 20, "10.0 [2.8, 30.1]"),  # pi0.5 sorting ID, Wall+HINT peg ID
    (8, 20, "40.0 [21.9, 61.3]"),  # Wall+HINT sorting ID, pi0.5+HINT peg ID
    (6, 15, "40.0 [19.8, 64.3]"),  # Wall+HINT spelling ID
    (12, 20, "60.0 [38.7, 78.1]"),  # pi0.5+HINT sorting ID
    (13, 15, "86.7 [62.1, 96.3]"),  # pi0.5+HINT spelling ID
    (0, 10, "0.0 [0.0, 27.8]"),  # base OOD rows
    (1, 10, "10.0 [1.8, 40.4]"),  # Wall peg OOD, Wall+HINT peg OOD
    (2, 10, "20.0 [5.7, 51.0]"),  # Wall+HINT sorting / spelling OOD
    (3, 10, "30.0 [10.8, 60.3]"),  # pi0.5+HINT every OOD task
]


@pytest.mark.parametrize(("k", "n", "text"), FULL_SR_CI_TABLE)
def test_full_sr_ci_rows_of_the_paper(k, n, text):
    assert format_ci(k, n) == text
    assert full_sr([1] * k + [0] * (n - k)) == pytest.approx(k / n)


# Table "Event-level semantic and subtask results": credited/opportunities (rate)
EVENT_TABLE = [
    (103, 113, "103/113 (91.2%)"),
    (38.5, 44, "38.5/44 (87.5%)"),
    (60, 60, "60/60 (100.0%)"),
    (46, 47, "46/47 (97.9%)"),
    (17, 46, "17/46 (37.0%)"),
    (11, 40, "11/40 (27.5%)"),
    (25.5, 44, "25.5/44 (58.0%)"),  # attention-only ablation Sub.SR (58.0% in the main table)
    (32.5, 44, "32.5/44 (73.9%)"),  # highlighting-only ablation Sub.SR
    (1234567.5, 2000000, "1234567.5/2000000 (61.7%)"),  # no exponent notation on big counts
]


@pytest.mark.parametrize(("credited", "n", "text"), EVENT_TABLE)
def test_event_table_entries(credited, n, text):
    assert str(EventCount(credited, n)) == text


def test_event_count_from_values_and_sum():
    # 38.5/44 as the paper's OOD spelling Sub.SR: 35 full credits, 7 halves, 2 zeros
    credits = [1.0] * 35 + [0.5] * 7 + [0.0] * 2
    ev = EventCount.of(credits)
    assert (ev.credited, ev.opportunities) == (38.5, 44)
    assert ev.rate == pytest.approx(subtask_sr(credits))
    assert str(EventCount(1, 2) + EventCount(0.5, 2)) == "1.5/4 (37.5%)"
    lo, hi = ev.ci()
    assert lo < ev.rate < hi
    with pytest.raises(ValueError, match=r"multiple of 0\.5"):
        EventCount(0.3, 2)
    with pytest.raises(ValueError, match="credited must be in"):
        EventCount(3, 2)


def test_proportions_and_their_errors():
    assert intention_score([1, 0, 1, 1]) == 0.75
    assert subtask_sr([1, 0.5, 0, 0.5]) == 0.5
    assert full_sr([True, False, False, False]) == 0.25
    with pytest.raises(ValueError, match="no values"):
        intention_score([])
    with pytest.raises(ValueError, match=r"intention_score.*0.5"):
        intention_score([1, 0.5])
    with pytest.raises(ValueError, match=r"subtask_sr.*0.7"):
        subtask_sr([0.7])
    with pytest.raises(ValueError, match="full_sr"):
        full_sr([2])


def test_wilson_errors_name_the_argument():
    with pytest.raises(ValueError, match="n must be a positive integer"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match="successes must be in"):
        wilson_interval(5, 4)
    with pytest.raises(ValueError, match="successes must be in"):
        wilson_interval(-1, 4)
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 4, confidence=1.0)


def test_wilson_on_half_integer_credit_sums():
    lo, hi = wilson_interval(38.5, 44)
    assert 0.0 < lo < 38.5 / 44 < hi < 1.0
    # a wider confidence gives a wider interval
    lo99, hi99 = wilson_interval(38.5, 44, confidence=0.99)
    assert lo99 < lo and hi99 > hi


@given(n=st.integers(1, 400), data=st.data())
def test_wilson_contains_p_and_is_symmetric(n, data):
    k = data.draw(st.integers(0, 2 * n)) / 2  # half-integer credit sums too
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    lo2, hi2 = wilson_interval(n - k, n)
    assert lo == pytest.approx(1 - hi2, abs=1e-12) and hi == pytest.approx(1 - lo2, abs=1e-12)


@given(n=st.integers(1, 300), data=st.data())
def test_wilson_monotone_in_successes(n, data):
    k = data.draw(st.integers(0, n - 1))
    lo1, hi1 = wilson_interval(k, n)
    lo2, hi2 = wilson_interval(k + 0.5, n)
    assert lo2 > lo1 and hi2 > hi1


# ---------------------------------------------------------------- first cause


def test_success_and_crash():
    assert first_cause(record("sorting")) == "success"
    crashed = record("sorting", credits=[], cycles=[], error="RuntimeError: boom")
    with pytest.raises(ValueError, match="crashed"):
        first_cause(crashed)


def test_sorting_first_causes_with_hint():
    c = [*good_cycles(SORT_PLAN)]
    # goal commitment for the apple names the red basket: reasoning
    bad_goal = [commit(0, 0, "apple", "object"), commit(10, 0, "red_basket", "goal")]
    r = record("sorting", commitments=bad_goal, credits=[0.0, 1.0])
    r.cycles[0]["place"] = "red_basket"
    assert first_cause(r) == "reason"
    # object commitment names a distractor: reasoning
    r = record("sorting", commitments=[commit(0, 0, "banana", "object")], credits=[0.0, 1.0])
    assert first_cause(r) == "reason"
    # right commitment, the policy took the banana: pick
    r = record("sorting", cycles=[cycle("banana", 8, 18, None), c[1]], credits=[0.0, 1.0])
    assert first_cause(r) == "pick"
    # right object and commitments, dropped outside any basket: place
    r = record("sorting", cycles=[cycle("apple", 8, 18, None), c[1]], credits=[0.0, 1.0])
    assert first_cause(r) == "place"
    # all judged cycles right, but the apple was knocked out later: place
    assert first_cause(record("sorting", credits=[0.0, 1.0])) == "place"
    # order does not matter in sorting: carrot first is still fine
    swapped = [cycle("carrot", 8, 18, "red_basket"), cycle("apple", 28, 38, "blue_basket")]
    commits = [
        commit(0, 0, "carrot", "object"),
        commit(10, 0, "red_basket", "goal"),
        commit(20, 1, "apple", "object"),
        commit(30, 1, "blue_basket", "goal"),
    ]
    assert first_cause(record("sorting", cycles=swapped, commitments=commits)) == "success"


def test_sorting_first_causes_without_hint():
    c = good_cycles(SORT_PLAN)
    # the base policy put the apple in the other basket: a wrong choice, reasoning
    r = record(
        "sorting",
        method="base",
        cycles=[cycle("apple", 8, 18, "red_basket"), c[1]],
        credits=[0.0, 1.0],
    )
    assert first_cause(r) == "reason"
    # it grasped a distractor: reasoning (no commitment to blame the policy against)
    r = record(
        "sorting", method="base", cycles=[cycle("banana", 8, 18, None), c[1]], credits=[0.0, 1.0]
    )
    assert first_cause(r) == "reason"
    # it grasped nothing for the second item: pick
    r = record("sorting", method="base", cycles=c[:1], credits=[1.0, 0.0])
    assert first_cause(r) == "pick"


def test_spelling_first_causes():
    # the Task Manager asks for A while C is next: reasoning
    commits = [commit(0, 0, "A", "object")]
    r = record("spelling", commitments=commits, credits=[0.0, 1.0, 1.0])
    assert first_cause(r) == "reason"
    # committed C, the policy grasped A: pick
    cyc = [cycle("A", 8, 18, "slot_1"), *good_cycles(SPELL_PLAN)[1:]]
    assert first_cause(record("spelling", cycles=cyc, credits=[0.0, 1.0, 1.0])) == "pick"
    # right slot but face-down (credit 0.5): place (orientation)
    assert first_cause(record("spelling", credits=[1.0, 0.5, 1.0])) == "place"
    # right letter, wrong slot with the right goal commitment: place (ordering)
    cyc = good_cycles(SPELL_PLAN)
    cyc[1]["place"] = "slot_2"
    assert first_cause(record("spelling", cycles=cyc, credits=[1.0, 0.5, 0.0])) == "place"
    # without HINT the same wrong slot is a wrong choice: reasoning
    assert (
        first_cause(record("spelling", method="base", cycles=cyc, credits=[1.0, 0.5, 0.0]))
        == "reason"
    )
    # the third letter never grasped, commitments right: pick
    r = record("spelling", cycles=good_cycles(SPELL_PLAN)[:2], credits=[1.0, 1.0, 0.0])
    assert first_cause(r) == "pick"
    # ... but the plan was declared done after two letters: reasoning
    commits = [c for c in record("spelling").commitments if c["subtask_index"] < 2]
    commits.append(commit(40, 2, None, "object"))
    r = record(
        "spelling", cycles=good_cycles(SPELL_PLAN)[:2], credits=[1.0, 1.0, 0.0], commitments=commits
    )
    assert first_cause(r) == "reason"


def test_peg_first_causes():
    cyc = good_cycles(PEG_PLAN)  # block 8..18, peg 28..38
    # block seated the wrong way round (credit 0.5): place (orientation), not contact
    assert first_cause(record("peg", credits=[0.5, 1.0])) == "place"
    # peg carried to the block and the dexterous-contact pattern reached, not inserted: contact
    pattern = [1] * 28 + [2] * 3 + [6] * 3 + [4] * 5 + [1] * 6
    cyc2 = [cyc[0], cycle("peg_square", 28, 38, None)]
    r = record("peg", cycles=cyc2, credits=[1.0, 0.0], pattern_true=pattern)
    assert first_cause(r) == "contact"
    # the same failure but the pattern stream never shows dexterous contact: place (transport)
    r = record("peg", cycles=cyc2, credits=[1.0, 0.0], pattern_true=[1] * 28 + [6] * 17)
    assert first_cause(r) == "place"
    # no pattern stream at all (base policy): taken as the insertion stage, contact
    r = record("peg", method="base", cycles=cyc2, credits=[1.0, 0.0])
    assert first_cause(r) == "contact"
    # the block never grasped: pick
    assert first_cause(record("peg", cycles=[], credits=[0.0, 0.0])) == "pick"
    # the goal commitment for the peg names the wrong block: reasoning
    commits = record("peg").commitments
    commits[3] = commit(30, 1, "block_blue", "goal")
    r = record("peg", cycles=cyc2, credits=[1.0, 0.0], commitments=commits)
    assert first_cause(r) == "reason"
    # insertion done, then the seated block got knocked askew: place (stage 1)
    assert first_cause(record("peg", credits=[0.0, 1.0])) == "place"


def test_first_cause_from_fields_and_bad_input():
    got = first_cause(
        task="sorting",
        plan=SORT_PLAN,
        cycles=good_cycles(SORT_PLAN)[:1],
        credits=[1.0, 0.0],
        full_success=False,
    )
    assert got == "pick"
    with pytest.raises(ValueError, match="missing"):
        first_cause(task="sorting", plan=SORT_PLAN)
    with pytest.raises(ValueError, match="2 credits for a 3-subtask plan"):
        first_cause(record("spelling", credits=[1.0, 0.0]))
    with pytest.raises(ValueError, match="unknown task"):
        r = record("sorting", credits=[0.0, 1.0])
        r.task = "stacking"
        first_cause(r)


def test_commitment_targets_may_be_phrases():
    plan = [dict(e, object_phrase=e["object"].replace("_", " ")) for e in PEG_PLAN]
    plan[0]["goal_aliases"] = ["the fixture"]
    commits = [
        commit(0, 0, "block red", "object"),
        commit(10, 0, "the fixture", "goal"),
        commit(20, 1, "peg square", "object"),
        commit(30, 1, "block_red", "goal"),
    ]
    assert first_cause(record("peg", plan=plan, commitments=commits)) == "success"


# ---------------------------------------------------------------- routing


def test_trial_pattern_and_switch_sr():
    true = [[1, 1, 1, 2, 2, 2, 6, 6], [1, 1, 3, 3]]
    raw = [[1, 1, 2, 2, 2, 2, 6, 6], [1, 1, 1, 3]]
    rep = trial_pattern_sr(true, raw)
    assert rep["frames"] == 12
    assert rep["pattern_sr"]["free_move"] == pytest.approx(4 / 5)
    assert rep["pattern_sr"]["pre_contact_right"] == pytest.approx(1 / 2)
    assert rep["frame_accuracy"] == pytest.approx(10 / 12)
    transitions = [
        [
            {"frame": 3, "from": 1, "to": 2, "reason": "gated"},
            {"frame": 7, "from": 2, "to": 6, "reason": "ungated"},
        ],
        [
            {"frame": 3, "from": 1, "to": 3, "reason": "persistence"},
            {"frame": 3, "from": 3, "to": 1, "reason": "gated"},  # nothing to match: spurious
        ],
    ]
    sw = trial_switch_sr(true, transitions, k=2)
    assert (sw["boundaries"], sw["switched"], sw["spurious_transitions"]) == (3, 3, 1)
    assert sw["accepted_by"] == {"gated": 2, "ungated": 1, "persistence": 1}
    assert sw["mean_abs_delay"] == pytest.approx(2 / 3)  # delays 0, 1, 1
    assert transitions_from_dicts(transitions[0])[0].reason is TransitionReason.GATED
    with pytest.raises(ValueError, match="lacks key 'reason'"):
        transitions_from_dicts([{"frame": 1, "from": 1, "to": 2}])
    with pytest.raises(ValueError, match="4 true pattern labels but 3"):
        trial_pattern_sr([[1, 1, 2, 2]], [[1, 1, 2]])


def test_switch_counts_only_with_the_right_target():
    from eval_records import routed_record

    from hint.eval.metrics import record_switch_events, records_switch_sr

    r = routed_record("spelling", 0)
    ok = records_switch_sr([r])
    assert ok["switched"] == ok["detected"] == ok["boundaries"] > 0
    # the Task Manager names the wrong letter at the second subtask's object transition
    second = next(c for c in r.commitments if c["subtask_index"] == 1 and c["role"] == "object")
    second["target"] = "T"
    events = record_switch_events(r)
    assert [s["target_ok"] for s in events].count(False) >= 1
    bad = records_switch_sr([r])
    assert bad["detected"] == ok["detected"] and bad["switched"] < ok["switched"]
    # without commitments the pattern-level detection is all there is
    r.commitments = []
    assert all(s["target_ok"] is None for s in record_switch_events(r))
    assert records_switch_sr([r])["switched"] == ok["detected"]


def test_commitments_follow_the_plan_progression():
    from hint.eval.metrics import commitments_ok

    # sorting in either order is fine; committing the same item at two positions is not
    swapped = [
        commit(0, 0, "carrot", "object"),
        commit(10, 0, "red_basket", "goal"),
        commit(20, 1, "apple", "object"),
        commit(30, 1, "blue_basket", "goal"),
        commit(40, 2, None, "object"),
    ]
    assert commitments_ok(record("sorting", commitments=swapped)) == [True] * 5
    twice = [*swapped[:2], commit(20, 1, "carrot", "object"), commit(30, 1, "red_basket", "goal")]
    assert commitments_ok(record("sorting", commitments=twice)) == [True, True, False, False]
    # spelling: position i must be plan[i]; "done" after two of three letters is wrong
    seq = [
        commit(0, 0, "C", "object"),
        commit(10, 0, "slot_0", "goal"),
        commit(20, 1, "T", "object"),
    ]
    seq.append(commit(30, 2, None, "object"))
    assert commitments_ok(record("spelling", commitments=seq)) == [True, True, False, False]


def test_sorting_policy_takes_another_needed_item_than_committed():
    commits = [
        commit(0, 0, "apple", "object"),
        commit(10, 0, "blue_basket", "goal"),
        commit(20, 1, "apple", "object"),
        commit(30, 1, "blue_basket", "goal"),
    ]
    # HINT said apple, the policy took the carrot and put it in the blue basket: pick
    cyc = [cycle("carrot", 8, 18, "blue_basket"), cycle("apple", 28, 38, "blue_basket")]
    r = record("sorting", cycles=cyc, commitments=commits, credits=[1.0, 0.0])
    assert first_cause(r) == "pick"
    # the same deviation ending right (carrot in the red basket) is no error; the dropped
    # apple of the next cycle is the first cause
    cyc = [cycle("carrot", 8, 18, "red_basket"), cycle("apple", 28, 38, None)]
    r = record("sorting", cycles=cyc, commitments=commits, credits=[0.0, 1.0])
    assert first_cause(r) == "place"


def test_steps_without_a_prediction_are_misses():
    true = [[1, 1, 2, 2]]
    rep = trial_pattern_sr(true, [[0, 1, 2, 0]])  # the runner writes 0 when the router had none
    assert rep["no_prediction"] == 2
    assert rep["pattern_sr"]["free_move"] == 0.5 and rep["pattern_sr"]["pre_contact_left"] == 0.5
    assert rep["frame_accuracy"] == 0.5


def test_runner_commitment_format():
    """The runner's dicts: a None commitment (role None) before the first target, and
    ``entity`` holding the scene entity the grounding phrase resolves to."""
    from hint.eval.metrics import commitments_ok

    commits = [
        {"frame": 0, "subtask_index": None, "target": None, "role": None, "instruction": None},
        {**commit(1, 0, "white square peg", "object"), "entity": "block_red"},
    ]
    assert commitments_ok(record("peg", commitments=commits)) == [True, True]
    commits[1]["entity"] = "block_blue"
    assert commitments_ok(record("peg", commitments=commits)) == [True, False]
    # the peg block (stage 1) never grasped, and the commitment was right: pick
    commits[1]["entity"] = "block_red"
    r = record("peg", cycles=[], credits=[0.0, 0.0], commitments=commits)
    assert first_cause(r) == "pick"
    # plan declared done (role None, target None) after one stage of two: reason
    commits += [
        {**commit(5, 0, "fixture", "goal")},
        {"frame": 9, "subtask_index": None, "target": None, "role": None, "instruction": None},
    ]
    r = record("peg", cycles=good_cycles(PEG_PLAN)[:1], credits=[1.0, 0.0], commitments=commits)
    r.cycles[0].update(t_grasp=2, t_release=6)
    assert first_cause(r) == "reason"


def test_names_match_up_to_case_and_underscores():
    from hint.eval.metrics import norm_name

    assert norm_name("Blue_Basket") == norm_name("blue  basket") == "blue basket"
    commits = [
        commit(0, 0, "apple", "object"),
        commit(10, 0, "blue basket", "goal"),  # the grammar planner's phrase for blue_basket
        commit(20, 1, "carrot", "object"),
        commit(30, 1, "red basket", "goal"),
    ]
    assert first_cause(record("sorting", commitments=commits, credits=[1.0, 0.0])) == "place"


def test_hand_built_records_are_not_resolved_against_a_real_scene():
    from hint.eval.metrics import resolve_entities

    r = record("sorting", commitments=[commit(0, 0, "apple", "object")])
    assert resolve_entities(r) is False  # no bench resolver here, or not this record's scene
    assert "entity" not in r.commitments[0]


@pytest.mark.skipif(
    importlib.util.find_spec("hint.bench.oracle") is None,
    reason="needs hint.bench.oracle (runtime)",
)
def test_planner_phrases_resolve_to_the_episodes_entities():
    from hint.bench.tasks import TASKS
    from hint.eval.metrics import commitments_ok, resolve_entities

    spec = TASKS["sorting"]()
    v = spec.sample(3, "id", "mixed")
    plan = [{"object": s.object, "goal": s.goal} for s in v.plan]
    goal_phrase = {
        p.entity.name: f"{p.entity.attrs['colour']} {p.entity.attrs['type']}"
        for p in v.placements
        if p.entity.kind == "receptacle"
    }
    commits = []
    for i, s in enumerate(v.plan):
        commits.append(commit(20 * i, i, s.object, "object"))
        commits.append(commit(20 * i + 10, i, goal_phrase[s.goal], "goal"))
    r = record("sorting", plan=plan, seed=3, commitments=commits, credits=[1.0] * len(plan))
    assert resolve_entities(r)
    assert [c["entity"] for c in r.commitments[1::2]] == [s.goal for s in v.plan]
    assert all(commitments_ok(r))


def test_release_counts_split_where_grasped_objects_went():
    from hint.eval.metrics import release_counts

    wrong_then_right = record(
        method="base",
        cycles=[
            cycle("apple", 5, 9, "red_basket"),  # the other basket: a wrong choice
            cycle("apple", 12, 13, None),  # grasped again, slipped out at once
            cycle("apple", 15, 30, "blue_basket"),  # then its own basket
            cycle("carrot", 40, None, None),  # still in the hand at the end
        ],
    )
    crashed = record(method="base", error="RuntimeError: boom")  # its cycles are not counted
    counts = release_counts([wrong_then_right, record(method="base"), crashed])
    assert counts["cycles"] == 6  # 4 + the 2 of the clean trial
    assert (counts["own_goal"], counts["other_receptacle"]) == (3, 1)
    assert (counts["elsewhere"], counts["held"]) == (1, 1)
    choice = counts["choice"]
    assert (choice["credited"], choice["opportunities"], choice["rate"]) == (3, 4, 0.75)
    assert 0 < choice["ci95"][0] < 0.75 < choice["ci95"][1] < 1
    # no cycle at all (nothing grasped): no table row rather than a 0/0 rate
    assert release_counts([record(method="base", cycles=[])]) is None
    dropped_only = release_counts([record(method="base", cycles=[cycle("apple", 1, 5, None)])])
    assert dropped_only["choice"]["rate"] is None and dropped_only["choice"]["ci95"] == [None, None]


def test_nearest_goal_counts_expose_the_nearest_receptacle_shortcut():
    import numpy as np

    from hint.bench.tasks import TASKS
    from hint.eval.metrics import nearest_goal_counts, release_counts

    # a real HINT-Bench scene, and a "policy" that drops every item into the basket
    # nearest to where the item started, whatever its group
    v = TASKS["sorting"]().sample(3, "id", "easy")
    xy = {p.entity.name: np.asarray(p.pos[:2]) for p in v.placements}
    plan = [{"object": s.object, "goal": s.goal} for s in v.plan]
    baskets = sorted({s.goal for s in v.plan})
    assert len(baskets) == 2

    def nearest(obj):
        return min(baskets, key=lambda b: np.linalg.norm(xy[b] - xy[obj]))

    shortcut = [
        cycle(p["object"], 10 * i, 10 * i + 5, nearest(p["object"])) for i, p in enumerate(plan)
    ]
    rec = record(method="base", plan=plan, seed=3, setting="easy", cycles=shortcut)
    own_nearest = sum(nearest(p["object"]) == p["goal"] for p in plan)
    assert 0 < own_nearest < len(plan)  # this scene has both kinds of item
    counts = nearest_goal_counts([rec])
    assert counts["nearest"] == {"own_goal": own_nearest, "releases": own_nearest}
    assert counts["farther"] == {"own_goal": 0, "releases": len(plan) - own_nearest}
    assert release_counts([rec])["by_nearest"] == counts
    # following the instruction instead: right in both rows
    follow = [cycle(p["object"], 10 * i, 10 * i + 5, p["goal"]) for i, p in enumerate(plan)]
    counts = nearest_goal_counts(
        [record(method="base", plan=plan, seed=3, setting="easy", cycles=follow)]
    )
    assert counts["farther"] == {
        "own_goal": len(plan) - own_nearest,
        "releases": len(plan) - own_nearest,
    }
    # a hand-built plan that is not the seed's scene: no positions, no counts
    assert nearest_goal_counts([record(method="base", seed=3, setting="easy")]) is None
