import json

import pytest
from eval_records import record, routed_record, synthetic_suite

from hint.eval.report import aggregate, cell_of, load_results, rereport, write_report

META = {"policy": "expert (synthetic)", "device": "test CPU"}


@pytest.fixture(scope="module")
def suite():
    return synthetic_suite()


def test_tables_from_counts(suite):
    tables = aggregate(suite, META)
    assert tables["methods"] == ["base", "hint"]
    assert tables["cells"] == ["sorting/id/mixed", "spelling/ood", "peg/id"]
    by = {(g["method"], g["cell"]): g for g in tables["cells_table"]}
    hint_sort = by[("hint", "sorting/id/mixed")]["outcomes"]
    # 4 trials, the last one lost its second item: 7/8 credits, 3/4 full successes
    assert (hint_sort["SubSR"]["credited"], hint_sort["SubSR"]["opportunities"]) == (7, 8)
    assert (hint_sort["FullSR"]["credited"], hint_sort["FullSR"]["opportunities"]) == (3, 4)
    spell = by[("hint", "spelling/ood")]["outcomes"]["SubSR"]
    assert spell["credited"] == 11.5  # one face-down letter: a half credit
    # the crashed peg trial: a failed trial and zero on its 4 decisions / 2 subtasks
    peg = by[("hint", "peg/id")]
    assert peg["outcomes"]["trials"] == 5 and peg["outcomes"]["crashed"] == 1
    assert peg["outcomes"]["FullSR"]["opportunities"] == 5
    assert peg["outcomes"]["IS"]["opportunities"] == 5 * 4
    assert peg["failures"] == {
        "trials": 5,
        "success": 3,
        "reason": 0,
        "pick": 0,
        "place": 0,
        "contact": 1,
        "crashed": 1,
    }
    assert by[("hint", "sorting/id/mixed")]["failures"]["contact"] is None  # not applicable
    routing = by[("hint", "sorting/id/mixed")]["routing"]
    assert routing["switch"]["switch_sr"] == 1.0 and routing["switch"]["spurious_transitions"] == 0
    assert routing["gated"]["frame_accuracy"] < 1.0  # the gate lags one frame per boundary
    assert by[("base", "sorting/id/mixed")]["routing"] is None
    perception = by[("hint", "peg/id")]["perception"]
    assert perception["privileged"] is False and perception["calls"]["grounded"] > 0
    assert tables["crashed"][0]["error"].startswith("RuntimeError")
    assert set(tables["latency"]) == {"base", "hint"}


def test_report_markdown_and_results_roundtrip(suite, tmp_path):
    path = write_report(suite, tmp_path, META, plots=False)
    text = path.read_text()
    for heading in (
        "## IS / Sub.SR / Full SR",
        "## Event table",
        "## First-cause outcomes",
        "## Where grasped objects went",
        "## Routing",
        "## Perception",
        "## Latency",
        "## Crashed episodes",
    ):
        assert heading in text
    assert "| hint | Sub.SR | 7/8 (87.5%) | 11.5/12 (95.8%) | 7/10 (70.0%) |" in text
    assert "| hint | peg/id | 3/5 | 0 | 0 | 0 | 1 | 1 |" in text
    assert "| base | sorting/id/mixed | 1/4 | 0 | 3 | 0 | -- | 0 |" in text
    assert "simulator diverged at step 41" in text
    # the failed peg trial let its peg go outside the block: 7 of the 8 cycles in a goal
    assert "| hint | peg/id | 8 | 7 | 0 | 1 | 0 | 100.0 [64.6, 100.0] (7/7) |" in text
    assert "Privileged (oracle)" not in text
    # results.json is strict JSON and re-reports to the same tables
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["meta"] == META and len(data["records"]) == len(suite)
    meta, records = load_results(tmp_path / "results.json")
    assert meta == META and [r.as_dict() for r in records] == [r.as_dict() for r in suite]
    out2 = tmp_path / "again"
    text2 = rereport(tmp_path / "results.json", out2, plots=False).read_text()
    assert text2 == text
    assert json.loads((out2 / "results.json").read_text())["tables"] == data["tables"]


def test_privileged_perception_and_plots(tmp_path):
    records = [
        routed_record("peg", 0, method="hint/oracle"),
        routed_record("peg", 1, method="hint/oracle", success=False),
        record("peg", method="base", credits=[1.0, 0.0], video="videos/base_peg_0.mp4"),
    ]
    records[0].pattern_raw[:3] = [0, 0, 0]  # no router answer yet: drawn grey, counted as misses
    text = write_report(records, tmp_path, {"device": "test"}).read_text()
    assert "**Privileged (oracle) perception**" in text and "privileged (oracle)" in text
    for png in (
        "plots/metrics.png",
        "plots/latency.png",
        "plots/timeline_hint-oracle_peg-id_seed0.png",
    ):
        assert (tmp_path / png).stat().st_size > 5000
        assert f"]({png})" in text
    assert "[videos/base_peg_0.mp4](videos/base_peg_0.mp4)" in text
    assert "ours × policy" in text and "426 / 630" in text  # paper comparison for HINT runs


def test_bad_input(tmp_path):
    with pytest.raises(ValueError, match="no trial records"):
        write_report([], tmp_path)
    with pytest.raises(TypeError, match="record 0 is a dict"):
        write_report([record().as_dict()], tmp_path)
    with pytest.raises(FileNotFoundError, match="no results file"):
        load_results(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text(json.dumps({"records": [{"task": "peg", "colour": 1}]}))
    with pytest.raises(ValueError, match=r"record 0: .*unknown fields \['colour'\]"):
        load_results(tmp_path / "bad.json")
    assert cell_of(record("spelling")) == "spelling/id"


def test_rereport_command_line(tmp_path, capsys):
    from hint.eval.report import main

    write_report([record("peg", credits=[1.0, 0.0])], tmp_path, {"device": "x"}, plots=False)
    assert main([str(tmp_path / "results.json"), "--out", str(tmp_path / "b"), "--no-plots"]) == 0
    assert capsys.readouterr().out.strip().endswith("report.md")
    assert "| hint | peg/id | 0/1 | 0 | 0 | 0 | 1 |" in (tmp_path / "b" / "report.md").read_text()


def test_mismatched_pattern_stream_is_named(tmp_path):
    r = routed_record("sorting", 2)
    r.pattern_raw = r.pattern_raw[:-1]
    with pytest.raises(
        ValueError, match=r"hint sorting/id/mixed seed 2: pattern_raw has \d+ steps"
    ):
        write_report([r], tmp_path, plots=False)


def test_a_cell_of_crashes_only():
    r = record("spelling", error="KeyError: 'left_wrist'", credits=[], cycles=[], decisions=[])
    r.full_success = False
    tables = aggregate([r])
    g = tables["cells_table"][0]
    assert (
        g["outcomes"]["FullSR"]["credited"] == 0 and g["outcomes"]["FullSR"]["opportunities"] == 1
    )
    assert g["outcomes"]["SubSR"]["opportunities"] == 3  # the plan's subtasks, all zero
    assert g["failures"]["crashed"] == 1 and g["failures"]["success"] == 0
    assert g["routing"] is None


def test_rereport_elsewhere_keeps_video_links(tmp_path):
    r = record("peg", credits=[1.0, 0.0], video="videos/peg_0.mp4")
    write_report([r], tmp_path / "run", plots=False)
    text = rereport(
        tmp_path / "run" / "results.json", tmp_path / "elsewhere", plots=False
    ).read_text()
    assert "[videos/peg_0.mp4](../run/videos/peg_0.mp4)" in text


def test_crashed_trial_without_a_plan_uses_its_variant():
    """The runner's failed-trial record has plan=[]: the denominators come from the
    re-sampled HINT-Bench variant (a pure function of task/split/setting/seed)."""
    from hint.bench.tasks import TASKS

    r = record("spelling", plan=[], error="RuntimeError: x", credits=[], cycles=[], decisions=[])
    r.full_success = False
    m = len(TASKS["spelling"]().sample(0, "id", None).plan)
    o = aggregate([r])["cells_table"][0]["outcomes"]
    assert o["SubSR"]["opportunities"] == m and o["IS"]["opportunities"] == 2 * m
    assert o["crashed_without_plan"] == 0


def test_a_cell_pooling_two_models_is_refused(tmp_path):
    a = record(seed=0, weights={"policy": "aaaa", "router": "rrrr"})
    b = record(seed=1, weights={"policy": "bbbb", "router": "rrrr"})
    old = record(seed=2)  # written before digests were recorded: cannot be checked, kept
    other_cell = record(seed=0, split="ood", weights={"policy": "bbbb", "router": "rrrr"})
    other_method = record(seed=1, method="base", weights={"policy": "cccc"})
    tables = aggregate([a, old, other_cell, other_method])  # one model per row of each cell
    assert [(r["method"], r["cell"]) for r in tables["cells_table"]] == [
        ("base", "sorting/id/mixed"),
        ("hint", "sorting/id/mixed"),
        ("hint", "sorting/ood/mixed"),
    ]
    with pytest.raises(
        ValueError,
        match=r"sorting/id/mixed hint: the trials come from different weights "
        r"\(policy aaaa, router rrrr \(seeds 0\); policy bbbb, router rrrr \(seeds 1\)\)",
    ):
        aggregate([a, b, old])
    with pytest.raises(ValueError, match="different weights"):
        write_report([a, b], tmp_path, plots=False)
    assert not (tmp_path / "report.md").exists()
