"""`hint demo` with the committed reference checkpoints (a short episode each way)."""

import json

import pytest

from hint.bench.reproduce import EXPERIMENT
from hint.cli import main
from hint.demo import POLICY, REPO_CHECKPOINTS, ROUTER, find_checkpoints, run_demo


def test_reference_checkpoints_are_committed_small_and_documented():
    root = find_checkpoints()
    assert root == REPO_CHECKPOINTS
    for name in (ROUTER, *POLICY.values()):
        weights = root / name / "model.safetensors"
        assert weights.stat().st_size <= 25 * 1024 * 1024, name  # the limit
        assert (root / name / "metrics.json").is_file(), name  # training metrics alongside
    cfg = json.loads((root / POLICY[True] / "config.json").read_text())
    assert cfg["type"] == "tiny_vla" and cfg["action_space"] == "ee"
    assert "hint bench reproduce" in (root / "README.md").read_text()


def test_missing_checkpoints_name_the_way_out(tmp_path):
    with pytest.raises(FileNotFoundError, match="hint bench reproduce"):
        find_checkpoints(tmp_path)
    assert main(["demo", "--checkpoints", str(tmp_path), "--out", str(tmp_path / "o")]) == 2


def test_demo_runs_hint_and_base_on_the_same_seed_into_one_report(tmp_path):
    out = tmp_path / "demo"
    lines = []
    for hint in (True, False):
        recs = run_demo(
            out, hint=hint, episodes=1, workers=1, max_steps=15, video=hint, echo=lines.append
        )
        assert len(recs) == 1 and recs[0].error is None, recs[0].error
        assert recs[0].steps == 15
    text = "\n".join(lines)
    assert "IS % [95% CI]" in text and "sorting/id/mixed" in text
    assert "hint demo --no-hint" in text
    report = (out / "report.md").read_text()
    assert "| base |" in report and f"| {EXPERIMENT.method('hint')} |" in report
    assert len(list((out / "videos").glob("*.mp4"))) == 1  # the HINT episode's
    results = json.loads((out / "results.json").read_text())
    assert {r["seed"] for r in results["records"]} == {20_000}
    # new base weights: the old base trial is named and left out, HINT's is reused
    import shutil

    from safetensors.torch import load_file, save_file

    new = tmp_path / "new_checkpoints"
    shutil.copytree(find_checkpoints(None), new)
    weights = new / POLICY[False] / "model.safetensors"
    tensors = load_file(weights)
    name = next(iter(tensors))
    save_file({**tensors, name: tensors[name] + 0.01}, weights)
    lines.clear()
    recs = run_demo(out, episodes=1, workers=1, max_steps=15, checkpoints=new, echo=lines.append)
    assert recs[0].error is None
    text = "\n".join(lines)
    assert "left out of the report: 1 base trial(s) run with other checkpoints" in text
    report = (out / "report.md").read_text()
    assert f"| {EXPERIMENT.method('hint')} |" in report and "| base |" not in report
    assert len(list((out / "trials").rglob("*.json"))) == 2  # nothing deleted
