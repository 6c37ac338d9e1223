import numpy as np
import pytest
from eval_records import timings

from hint.eval.latency import (
    comparison_markdown,
    describe,
    frame_costs,
    latency_summary,
    module_stats,
    paper_comparison,
    step_latency_table,
    step_table_markdown,
)
from hint.eval.records import StepTiming


def paper_steps(grounder_ms: float, n_reason=2, n_track=8):
    """Steps with the paper's RTX 3090 module times and no overhead: total = path sum."""
    steps = []
    for _ in range(n_reason):
        ms = {"policy": 185.0, "router": 14.0, "grounder": grounder_ms}
        steps.append(StepTiming("reasoning", {**ms, "total": sum(ms.values())}))
    for _ in range(n_track):
        ms = {"policy": 185.0, "router": 14.0, "tracker": 43.0}
        steps.append(StepTiming("tracking", {**ms, "total": sum(ms.values())}))
    return steps


@pytest.mark.parametrize(
    ("grounder", "frame", "aux"), [(227.0, 426.0, 241.0), (431.0, 630.0, 445.0)]
)
def test_paper_accounting_reproduced(grounder, frame, aux):
    rows = {r["row"]: r for r in paper_comparison(paper_steps(grounder))}
    assert rows["reasoning frame"]["ours_ms"] == pytest.approx(frame)
    assert rows["tracking frame"]["ours_ms"] == pytest.approx(242.0)
    assert rows["auxiliary (reasoning)"]["ours_ms"] == pytest.approx(aux)
    assert rows["auxiliary (tracking)"]["ours_ms"] == pytest.approx(57.0)
    assert rows["tracking frame"]["ours_x_policy"] == pytest.approx(242 / 185)
    # the paper's own column: 426/630 over 185 is 2.30/3.41, tracking 1.31
    assert rows["reasoning frame"]["paper_x_policy"] == pytest.approx([426 / 185, 630 / 185])
    assert rows["reasoning frame"]["ours_x_policy"] == pytest.approx(frame / 185)
    text = comparison_markdown(list(rows.values()), device="test")
    assert "| reasoning frame |" in text and "426 / 630" in text and "2.30 / 3.41" in text


def test_module_stats_only_over_steps_where_the_module_ran():
    steps = timings(n_reason=3, n_track=20)
    stats = module_stats(steps)
    assert stats["grounder"]["n"] == 3 and stats["grounder"]["mean"] == pytest.approx(228.0)
    assert stats["tracker"]["n"] == 20 and stats["policy"]["n"] == 23
    pol = [t.ms["policy"] for t in steps]
    assert stats["policy"]["p99"] == pytest.approx(np.percentile(pol, 99))
    assert stats["policy"]["median"] == stats["policy"]["p50"] == pytest.approx(np.median(pol))


def test_frame_costs_measured_and_sum_of_modules():
    steps = timings(n_reason=3, n_track=20)  # totals carry 0.5 ms no module covers
    f = frame_costs(steps)
    tr = f["tracking"]
    assert tr["measured"]["mean"] == pytest.approx(tr["sum_of_modules"]["mean"] + 0.5)
    pol = np.mean([t.ms["policy"] for t in steps if t.kind == "tracking"])
    assert tr["aux_sum"]["mean"] == pytest.approx(14 + 43 + 1)
    assert tr["aux_measured"]["mean"] == pytest.approx(tr["measured"]["mean"] - pol)
    rs = f["reasoning"]  # planner and overhead are on the reasoning path
    assert rs["sum_of_modules"]["mean"] == pytest.approx(185 + 14 + 228 + 1 + 1)
    summary = latency_summary(steps)
    assert summary["steps"] == {"reasoning": 3, "tracking": 20, "base": 0}


def test_step_latency_table_sync_vs_async():
    sync = timings(n_reason=4, n_track=16)
    # async: the reasoning work happens in a worker, the control step only pays policy + router
    async_ = [
        StepTiming(t.kind, {**t.ms, "total": t.ms["policy"] + t.ms["router"] + 0.5}) for t in sync
    ]
    rows = step_latency_table({"sync": sync, "async": async_})
    got = {(r["run"], r["kind"]): r for r in rows}
    assert set(got) == {
        ("sync", "reasoning"),
        ("sync", "tracking"),
        ("async", "reasoning"),
        ("async", "tracking"),
    }
    assert got[("sync", "reasoning")]["p50"] > got[("async", "reasoning")]["p50"]
    assert got[("sync", "reasoning")]["p99"] >= got[("sync", "reasoning")]["p50"]
    text = step_table_markdown(rows)
    assert text.count("\n") == 1 + len(rows) and "| async | reasoning | 4 |" in text


def test_bad_timings_are_named():
    with pytest.raises(ValueError, match="step 1: kind 'thinking'"):
        module_stats([StepTiming("base", {"total": 1.0}), StepTiming("thinking", {"total": 1.0})])
    with pytest.raises(ValueError, match=r"unknown timing keys \['vlm'\]"):
        module_stats([StepTiming("base", {"vlm": 1.0})])
    with pytest.raises(ValueError, match="'policy' must be a finite number"):
        module_stats([StepTiming("base", {"policy": float("nan")})])
    with pytest.raises(ValueError, match="no 'total'"):
        frame_costs([StepTiming("base", {"policy": 3.0})])
    assert describe([])["n"] == 0 and np.isnan(describe([])["p99"])
