"""`hint eval` end to end: episodes -> trial records -> report, videos, re-report."""

import json

import av
import pytest

from hint.cli import main


def test_hint_eval_with_and_without_hint_into_one_report(tmp_path, capsys):
    out = tmp_path / "eval"
    common = [
        "eval",
        "--task",
        "sorting",
        "--episodes",
        "1",
        "--seed",
        "4",
        "--image-size",
        "48",
        "--max-steps",
        "70",
        "--planner",
        "oracle",
        "--out",
        str(out),
    ]
    assert main(common) == 0
    assert main([*common, "--no-hint", "--no-video"]) == 0
    printed = capsys.readouterr().out
    assert "report:" in printed and "videos:" in printed

    results = json.loads((out / "results.json").read_text())
    methods = {r["method"] for r in results["records"]}
    assert methods == {"hint", "base"}
    hint = next(r for r in results["records"] if r["method"] == "hint")
    assert hint["steps"] == 70 and len(hint["pattern_true"]) == 70
    assert hint["transitions"]
    # the first commitment names one of the plan's objects (the planner resolves phrases)
    assert hint["commitments"][0]["entity"] in {p["object"] for p in hint["plan"]}
    assert {t["kind"] for t in hint["timings"]} == {"reasoning", "tracking"}
    report = (out / "report.md").read_text()
    for needle in ("IS", "Sub.SR", "Full SR", "base", "hint", "privileged"):
        assert needle in report, needle
    assert sorted(p.name for p in (out / "plots").glob("*.png"))

    (video,) = (out / "videos").glob("*.mp4")
    with av.open(str(video)) as f:
        assert sum(1 for _ in f.decode(video=0)) == 70

    # a rerun of the same command reuses the finished episode
    assert main(common) == 0
    assert len(list((out / "trials").rglob("*.json"))) == 2

    # the base on subtask prompts runs inside the agent, unhighlighted, as its own method
    assert main([*common, "--no-hint", "--prompt", "subtask", "--no-video"]) == 0
    results = json.loads((out / "results.json").read_text())
    sub = next(r for r in results["records"] if r["method"] == "base@subtask-prompts")
    assert sub["commitments"] and {t["kind"] for t in sub["timings"]} == {"reasoning", "tracking"}
    first = sub["commitments"][0]
    assert first["prompt"].startswith("put the ") and first["prompt"] != sub["instruction"]
    assert len(list((out / "trials").rglob("*.json"))) == 3

    again = tmp_path / "again"
    assert main(["eval", "--rereport", str(out / "results.json"), "--out", str(again)]) == 0
    assert (again / "report.md").read_text().count("| hint") == report.count("| hint")


def test_hint_eval_rejects_contradictory_flags(tmp_path, capsys):
    code = main(["eval", "--no-hint", "--ablation", "no_highlight", "--out", str(tmp_path)])
    assert code == 2 and "--ablation needs HINT" in capsys.readouterr().err
    for extra in (["--no-hint"], []):  # the base, or the oracle router: nothing to restrict
        code = main(["eval", "--plan-patterns", *extra, "--out", str(tmp_path)])
        assert code == 2 and "--plan-patterns restricts a learned router" in capsys.readouterr().err


def test_plan_pattern_trials_are_a_method_of_their_own():
    from hint.eval.runner import EvalConfig

    cfg = EvalConfig(router="runs/router/checkpoint", plan_patterns=True)
    assert cfg.method == "hint@plan-patterns"
    assert EvalConfig(ablations=("no_highlight",), plan_patterns=True).method == (
        "hint/no_highlight@plan-patterns"
    )


def test_subtask_prompt_trials_are_a_method_of_their_own_and_run_the_base_in_the_agent():
    from hint.eval.runner import EvalConfig

    assert EvalConfig(prompt="subtask").method == "hint@subtask-prompts"
    base = EvalConfig(hint=False, prompt="subtask", router="r", plan_patterns=True)
    assert base.agent and base.method == "base@plan-patterns@subtask-prompts"
    phase = EvalConfig(hint=False, prompt="phase", router="r", plan_patterns=True)
    assert phase.agent and phase.method == "base@plan-patterns@phase-prompts"
    assert not EvalConfig(hint=False, plan_patterns=True).agent  # the plain base: no agent
    assert EvalConfig(hint=False).method == "base"
    with pytest.raises(ValueError, match="prompt"):
        EvalConfig(prompt="words")
    from hint.eval.runner import make_agent, make_env, make_policy

    cfg = EvalConfig(hint=False, prompt="subtask", image_size=48)
    env = make_env(cfg)
    agent = make_agent(cfg, env, make_policy(cfg, env))
    assert agent.config.prompt == "subtask"
    assert not agent.config.highlight and not agent.config.attention  # only the text changes
    env.close()


def test_a_policy_is_run_on_the_prompts_it_was_trained_on(tmp_path, capsys):
    from hint.eval.runner import EvalConfig, make_policy

    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "config.json").write_text(json.dumps({"type": "tiny_vla", "prompt": "subtask"}))
    with pytest.raises(ValueError, match=r"trained on subtask prompts.*--prompt subtask"):
        make_policy(EvalConfig(policy=str(ckpt), hint=False), env=None)
    # --plan-patterns is allowed for the base once the router runs for its prompts
    code = main(["eval", "--no-hint", "--plan-patterns", "--out", str(tmp_path)])
    assert code == 2 and "(or with --prompt subtask / phase)" in capsys.readouterr().err


def test_action_space_comes_from_the_checkpoint(tmp_path):
    from hint.eval.cli import policy_action_space

    (tmp_path / "config.json").write_text(json.dumps({"type": "tiny_vla", "action_space": "ee"}))
    assert policy_action_space(str(tmp_path)) == "ee"
    assert policy_action_space("expert") == "joint"


def test_a_missing_policy_folder_is_refused_and_crashed_trials_fail_the_command(
    tmp_path, capsys, monkeypatch
):
    """A policy path that does not exist is an error before any episode (it once crashed
    every trial and exited 0, so `hint bench reproduce` marked the cell done)."""
    missing = str(tmp_path / "runs" / "x" / "pretrained_model")
    code = main(["eval", "--policy", missing, "--out", str(tmp_path / "e")])
    assert code == 2 and "no such folder" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()
    # a trial that crashes is recorded, and the command says so with a non-zero exit
    import sys
    from pathlib import Path

    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    sys.modules.pop("test_robustness", None)
    argv = ["eval", "--task", "sorting", "--episodes", "2", "--seed", "0", "--image-size", "48"]
    argv += ["--max-steps", "20", "--planner", "oracle", "--no-video"]
    argv += ["--policy", "test_robustness:crashing_policy", "--out", str(tmp_path / "c")]
    assert main(argv) == 1
    assert "1 of 2 trials crashed (seed 1" in capsys.readouterr().err
    assert len(list((tmp_path / "c" / "trials").rglob("*.json"))) == 2
