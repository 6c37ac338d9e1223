"""`hint bench reproduce`: the experiment's commands, the resumable stage runner and
the generated results file."""

import dataclasses
import json
import sys
from pathlib import Path

import pytest

from hint.bench.reproduce import (
    EXPERIMENT,
    Command,
    ReproduceArgs,
    commands,
    parse_router_data,
    read_log,
    reproduce,
    reusable,
    run_stage,
    take_over,
)
from hint.bench.results import augmentation, target_rows, write_results
from hint.cli import main

sys.path.insert(0, str(Path(__file__).parents[1] / "eval"))
from eval_records import record

# the recipe with a router of sorting's own, for tests that run the sorting task alone (the
# recipe's router trains on all three tasks' sets)
SORTING_ROUTER = dataclasses.replace(EXPERIMENT, router_data=(("sorting", "easy"),))


def _arg(argv, flag):
    return argv[argv.index(flag) + 1]


def _args_after(argv, flag):
    i = argv.index(flag) + 1
    out = []
    while i < len(argv) and not argv[i].startswith("--"):
        out.append(argv[i])
        i += 1
    return out


def test_base_and_hint_train_on_the_same_episodes_with_the_same_budget(tmp_path):
    cmds = commands(EXPERIMENT, tmp_path, ["sorting", "spelling", "peg"], jobs=2)
    train = {c.key: c.argv for c in cmds if c.stage == "train"}
    assert set(train) == {
        "train-sorting_base",
        "train-sorting_hint",
        "train-spelling_base",
        "train-spelling_hint",
        "train-spelling_attention",
        "train-spelling_highlight",
        "train-peg_base",
        "train-peg_hint",
    }
    base, hint = train["train-sorting_base"], train["train-sorting_hint"]
    # every collected set of the task, in the recipe's order, each as its variant's render
    sets = [d.name("sorting") for d in EXPERIMENT.plan("sorting").data]
    assert sets[:2] == ["sorting_id_easy", "sorting_id_mixed"]
    strip = [Path(d).name.rsplit(".", 1) for d in _args_after(base, "--dataset")]
    assert strip == [[s, "prior"] for s in sets]
    strip = [Path(d).name.rsplit(".", 1) for d in _args_after(hint, "--dataset")]
    assert strip == [[s, "hint"] for s in sets]
    # backbone-matched: the same budget and training options for both variants
    flags = (
        "--steps",
        "--batch",
        "--lr",
        "--action-space",
        "--threads",
        "--keypoints",
        "--target-loss",
    )
    for flag in (*flags, "--state-noise"):
        assert _arg(base, flag) == _arg(hint, flag) is not None
    assert "--relative-actions" in base and "--relative-actions" in hint
    # the recipe draws frames uniformly; a recovery weight reaches every variant alike
    assert "--recovery-weight" not in base
    weighted = dataclasses.replace(EXPERIMENT, recovery_weight=4.0, recovery_frames=8)
    for c in commands(weighted, tmp_path, ["sorting"], jobs=2):
        if c.stage == "train":
            assert _arg(c.argv, "--recovery-weight") == "4.0"
            assert _arg(c.argv, "--recovery-frames") == "8"
    # every render a training run reads is produced by the render stage, from a collected set
    rendered = {_arg(c.argv, "--out") for c in cmds if c.stage == "render"}
    collected = {_arg(c.argv, "--out") for c in cmds if c.stage == "collect"}
    for argv in train.values():
        assert set(_args_after(argv, "--dataset")) <= rendered
    for c in cmds:
        if c.stage == "render":
            assert _arg(c.argv, "--in") in collected


def test_eval_cells_seeds_and_ablations_follow_the_issue(tmp_path):
    cmds = commands(EXPERIMENT, tmp_path, ["sorting", "spelling", "peg"])
    evals = [c for c in cmds if c.stage == "eval"]
    cells = {
        (_arg(c.argv, "--task"), _arg(c.argv, "--split"), int(_arg(c.argv, "--episodes")))
        for c in evals
    }
    assert ("sorting", "id", 20) in cells and ("sorting", "ood", 10) in cells
    assert ("spelling", "ood", 10) in cells and ("peg", "id", 20) in cells
    sorting_settings = {
        (_arg(c.argv, "--split"), _arg(c.argv, "--setting"))
        for c in evals
        if _arg(c.argv, "--task") == "sorting"
    }
    assert sorting_settings == {("id", "easy"), ("id", "mixed"), ("ood", "mixed")}
    base = [c for c in evals if "--no-hint" in c.argv]
    assert all(c.argv[c.argv.index("--policy") + 1].count("_base/") for c in base)
    ablations = {
        (_arg(c.argv, "--ablation"), Path(_arg(c.argv, "--policy")).parts[-4])
        for c in evals
        if "--ablation" in c.argv
    }
    assert ablations == {
        ("no_highlight", "spelling_attention"),
        ("no_attention", "spelling_highlight"),
    }
    # evaluation scenes are not training scenes
    first = min(int(_arg(c.argv, "--seed")) for c in evals)
    specs = {d.name(p.task): d for p in EXPERIMENT.tasks for d in p.data}
    peg = specs["peg_id_both_layouts"]
    assert peg.noise(EXPERIMENT) != EXPERIMENT.action_noise  # peg's own, smaller
    for c in cmds:
        if c.stage == "collect":
            if "--seeds" in c.argv:  # a set picked by layout: the seeds tried, in order
                assert max(int(x) for x in _args_after(c.argv, "--seeds")) < first
            else:
                seed, n = int(_arg(c.argv, "--seed")), int(_arg(c.argv, "--episodes"))
                assert seed + n <= first
            # every set is collected with the recipe's recovery noise (or its own, where
            # its DataSpec names one), or none when it is off
            want = specs[c.key.removeprefix("collect-")].noise(EXPERIMENT)
            if any(want):
                noise = _args_after(c.argv, "--action-noise")[:3]
                assert [float(x) for x in noise] == list(want)
                tau = EXPERIMENT.action_noise_contact_tau
                if tau > 0:
                    assert float(_arg(c.argv, "--action-noise-contact-tau")) == tau
                else:
                    assert "--action-noise-contact-tau" not in c.argv
            else:
                assert "--action-noise" not in c.argv
    assert len({c.key for c in cmds}) == len(cmds)


def _script(tmp_path, body: str) -> list[str]:
    path = tmp_path / "fake_hint.py"
    path.write_text(body)
    return [sys.executable, str(path)]


def test_the_stage_runner_skips_finished_commands_and_names_a_failure(tmp_path):
    # a stand-in for the `hint` executable: it appends its argv to a file and fails on "bad"
    exe = _script(
        tmp_path,
        "import sys, pathlib\n"
        f"pathlib.Path({str(tmp_path / 'calls.txt')!r}).open('a').write(' '.join(sys.argv[1:]) + '\\n')\n"
        "sys.exit(3 if 'bad' in sys.argv else 0)\n",
    )
    out = tmp_path / "exp"
    cmds = [Command(f"c{i}", "train", "sorting", ("x", str(i)), threads=1) for i in range(3)]
    run_stage(cmds, out, jobs=2, hint_exe=exe, echo=lambda *_: None)
    assert sorted((tmp_path / "calls.txt").read_text().split("\n")[:-1]) == ["x 0", "x 1", "x 2"]
    run_stage(cmds, out, jobs=2, hint_exe=exe, echo=lambda *_: None)  # all done: nothing runs
    assert len((tmp_path / "calls.txt").read_text().splitlines()) == 3
    assert {r["key"] for r in read_log(out)} == {"c0", "c1", "c2"}
    bad = Command("b", "eval", "sorting", ("bad",))
    with pytest.raises(RuntimeError, match=r"failed: b \(see .*b\.log\).*rerun"):
        run_stage([bad], out, hint_exe=exe, echo=lambda *_: None)
    assert "$ hint bad" in (out / "log" / "b.log").read_text()
    assert not (out / "log" / "done" / "b.json").exists()
    # a recipe changed since a command finished: refused, naming both lines; nothing runs
    changed = Command("c1", "train", "sorting", ("x", "1", "--lr", "0.001"), threads=1)
    with pytest.raises(ValueError, match=r"(?s)c1\.json.*ran: hint x 1\n.*now: hint x 1 --lr"):
        run_stage([cmds[0], changed], out, hint_exe=exe, echo=lambda *_: None)
    assert len((tmp_path / "calls.txt").read_text().splitlines()) == 4  # 3 + the bad one


def test_finished_work_of_an_earlier_experiment_is_taken_over_not_rerun(tmp_path):
    """--reuse: a command that finished in the earlier folder with the same line (up to the
    folder) is hard-linked in and marked done; anything else still runs."""
    exe = _script(  # writes a file into its --out folder, logs its call
        tmp_path,
        "import sys, pathlib\n"
        f"pathlib.Path({str(tmp_path / 'calls.txt')!r}).open('a').write(' '.join(sys.argv[1:]) + '\\n')\n"
        "out = pathlib.Path(sys.argv[sys.argv.index('--out') + 1])\n"
        "out.mkdir(parents=True, exist_ok=True); (out / 'made.txt').write_text(sys.argv[1])\n",
    )

    def cmds(root, lr="0.01"):
        return [
            Command("collect-a", "collect", "sorting", ("collect", "--out", f"{root}/data/a")),
            Command(
                "train-a", "train", "sorting", ("train", "--lr", lr, "--out", f"{root}/runs/a")
            ),
            Command(
                "eval-a",
                "eval",
                "sorting",
                ("eval", "--policy", f"{root}/runs/a", "--out", f"{root}/eval"),
            ),
        ]

    earlier, out = tmp_path / "earlier", tmp_path / "now"
    with pytest.raises(ValueError, match="no finished commands there"):
        reusable(cmds(out), out, earlier)
    run_stage(cmds(earlier), earlier, hint_exe=exe, echo=lambda *_: None)
    with pytest.raises(ValueError, match="the experiment folder itself"):
        reusable(cmds(earlier), earlier, earlier)

    ours = cmds(out, lr="0.001")  # another learning rate: the policy is not the earlier one
    found = reusable(ours, out, earlier)
    assert found == {"collect-a": earlier / "data" / "a"}  # eval folders are never taken
    (out / "data" / "a").mkdir(parents=True)  # a partial run of our own is not overwritten
    with pytest.raises(ValueError, match="delete that folder"):
        take_over(ours, out, earlier, found, echo=lambda *_: None)
    (out / "data" / "a").rmdir()
    take_over(ours, out, earlier, found, echo=lambda *_: None)
    made, theirs = out / "data" / "a" / "made.txt", earlier / "data" / "a" / "made.txt"
    assert made.read_text() == "collect" and made.stat().st_ino == theirs.stat().st_ino
    rec = {r["key"]: r for r in read_log(out)}["collect-a"]
    assert f"reused from {earlier}" in rec["note"] and str(out) in rec["command"]
    assert reusable(ours, out, earlier) == {}  # now done here

    calls = len((tmp_path / "calls.txt").read_text().splitlines())
    run_stage(ours, out, hint_exe=exe, echo=lambda *_: None)  # only train and eval run
    ran = (tmp_path / "calls.txt").read_text().splitlines()[calls:]
    assert [line.split()[0] for line in ran] == ["train", "eval"]

    # a finished command whose output was deleted since: said, not silently rerun
    later = tmp_path / "later"
    (earlier / "runs" / "a" / "made.txt").unlink()
    (earlier / "runs" / "a").rmdir()
    with pytest.raises(ValueError, match=r"train-a as finished but its output .* is gone"):
        reusable(cmds(later), later, earlier)


def test_reuse_from_the_command_line(tmp_path, capsys):
    earlier, out = tmp_path / "earlier", tmp_path / "now"
    argv = ["bench", "reproduce", "--task", "peg", "--stage", "collect", "--dry-run"]
    (collect,) = [c for c in commands(EXPERIMENT, earlier, ("peg",)) if c.stage == "collect"]
    done = earlier / "log" / "done" / f"{collect.key}.json"
    done.parent.mkdir(parents=True)
    done.write_text(json.dumps({"command": collect.line}))
    (earlier / "data" / "peg_id_both_layouts").mkdir(parents=True)
    assert main([*argv, "--out", str(out), "--reuse", str(earlier)]) == 0
    printed = capsys.readouterr().out
    assert "1 reused from" in printed and "  (reused) hint bench collect" in printed
    assert not out.exists()  # a dry run takes nothing over
    assert main([*argv, "--out", str(out), "--reuse", str(tmp_path / "none")]) == 2
    assert "no finished commands there" in capsys.readouterr().err


def _results_folder(tmp_path, base_mixed, hint_mixed, hint_method=None):
    """An eval folder as `hint eval` leaves it: results.json written by write_report (the
    HINT rows named as the recipe names them unless `hint_method` says otherwise)."""
    from hint.eval.report import write_report

    hint_method = hint_method or EXPERIMENT.method("hint")
    recs = []
    for method, decisions in (("base", base_mixed), (hint_method, hint_mixed)):
        for seed, d in enumerate(decisions):
            credits = [float(d[0] and d[1]), float(d[2] and d[3])]
            recs.append(
                record(method=method, seed=seed, setting="mixed", decisions=d, credits=credits)
            )
        easy = [1, 1, 1, 1]
        recs.append(record(method=method, seed=9, setting="easy", decisions=easy))
        ood = [0, 0, 0, 0] if method == "base" else [1, 0, 0, 0]
        recs.append(
            record(
                method=method,
                seed=9,
                split="ood",
                setting="mixed",
                decisions=ood,
                credits=[0.0, 0.0],
            )
        )
    out = tmp_path / "exp"
    write_report(recs, out / "eval" / "sorting", plots=False)
    return out


def test_results_file_reports_the_cells_and_checks_the_targets(tmp_path):
    out = _results_folder(
        tmp_path,
        base_mixed=[[1, 1, 1, 1], [0, 0, 0, 0], [1, 1, 0, 0], [0, 0, 1, 1]],  # 50%
        hint_mixed=[[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 0, 0]],  # 87.5%
    )
    dest = write_results(EXPERIMENT, out, tmp_path / "results.md", ["sorting"])
    text = dest.read_text()
    assert "### IS / Sub.SR / Full SR" in text and "sorting/id/mixed" in text
    assert "| sorting | id | easy | pending (25) | 0-24 |" in text
    assert "Not evaluated yet" not in text
    from hint.eval.report import aggregate, load_results

    meta, recs = load_results(out / "eval" / "sorting" / "results.json")
    rows = {r[0]: r for r in target_rows(EXPERIMENT, {"sorting": aggregate(recs, meta)})}
    assert rows["motor competence: base Sub.SR >= 60% on easy sorting"][2] == "met"
    assert rows["the shortcut: mixed sorting base IS near chance (50%)"][2] == "met"
    gap = rows["HINT IS >= base + 25 points on mixed sorting"]
    assert gap[2] == "met" and "+37.5 points" in gap[1]
    # 1/4 vs 0/4: above, but inside the intervals, and said so
    ood = rows["OOD: HINT IS above base on sorting/ood/mixed"]
    assert ood[1] == "base 0.0%, hint 25.0%" and ood[2] == "met, within noise (95% CIs overlap)"
    # recovery noise, when the recipe collects with it, is named in the training distribution
    clean = dataclasses.replace(EXPERIMENT, action_noise=(0.0, 0.0, 0.0))
    text = write_results(clean, out, tmp_path / "clean.md", ["sorting"]).read_text()
    assert "--action-noise" not in text and "recovery noise" not in text
    scaled = dataclasses.replace(
        EXPERIMENT, action_noise=(0.012, 0.003, 0.06), action_noise_contact_tau=0.0
    )
    text = write_results(scaled, out, tmp_path / "scaled.md", ["sorting"]).read_text()
    assert "recovery noise (`--action-noise 0.012 0.003 0.06`)" in text and "12 mm x-y" in text
    assert "0.3x while grasping" in text
    fading = dataclasses.replace(scaled, action_noise_contact_tau=0.3)
    text = write_results(fading, out, tmp_path / "fading.md", ["sorting"]).read_text()
    assert "`--action-noise 0.012 0.003 0.06 --action-noise-contact-tau 0.3`" in text
    assert "fading out with a 0.3 s time constant while grasping" in text
    # a set with its own noise is named with it; sorting alone has none
    assert "own recovery noise" not in text
    text = write_results(EXPERIMENT, out, tmp_path / "peg.md", ["sorting", "peg"]).read_text()
    assert (
        "`peg_id_both_layouts` is collected with its own recovery noise (`--action-noise 0.005"
        in text
    )
    # the expert's options are named where they change the demonstrations, and only then
    assert "(`--expert-square-grip`)" in text  # the recipe's
    plain = dataclasses.replace(EXPERIMENT, expert_square_grip=False)
    text = write_results(plain, out, tmp_path / "plain.md", ["sorting"]).read_text()
    assert "The scripted expert" not in text
    gripped = dataclasses.replace(EXPERIMENT, expert_square_grip=True, expert_align_s=0.5)
    text = write_results(gripped, out, tmp_path / "grip.md", ["sorting"]).read_text()
    assert "(`--expert-square-grip`)" in text and "(`--expert-align-s 0.5`)" in text
    assert "--expert-round-grip" not in text


def test_a_task_evaluated_elsewhere_is_reported_from_its_snapshot(tmp_path):
    """Sorting evaluated in one experiment folder, then that folder gone: a report from
    another folder (another task) still shows sorting's tables, from its snapshot."""
    import shutil

    from hint.bench.results import read_snapshot

    out = _results_folder(
        tmp_path,
        base_mixed=[[1, 1, 1, 1], [0, 0, 0, 0]],
        hint_mixed=[[1, 1, 1, 1], [1, 1, 1, 1]],
    )
    log = out / "log"
    log.mkdir()
    ran = {"key": "eval-x", "stage": "eval", "task": "sorting", "started": "2026-12-18 10:00:00"}
    ran |= {"command": f"hint eval --task sorting --out {out}/eval/sorting", "wall_s": 60, "rc": 0}
    (log / "commands.jsonl").write_text(json.dumps(ran) + "\n")
    (out / "notes.md").write_text("The router was trained elsewhere.\n")
    snaps = tmp_path / "snapshots"
    first = write_results(EXPERIMENT, out, tmp_path / "a.md", ["sorting"], snaps).read_text()
    snap = read_snapshot(snaps, "sorting")
    assert snap["out"] == str(out) and snap["trials"] == 8 and snap["log"] == [ran]
    shutil.rmtree(out)
    other = tmp_path / "other"
    second = write_results(EXPERIMENT, other, tmp_path / "b.md", ["spelling"], snaps).read_text()

    def section(text, start, end):
        return text[text.index(start) : text.index(end)]

    tables = section(first, "### IS / Sub.SR", "## The issue's targets")
    assert section(second, "### IS / Sub.SR", "## spelling") == tables
    assert "## spelling\n\nNot evaluated yet" in second
    assert f"| sorting | `{out}` |" in second  # where the sorting numbers come from
    assert "`hint eval --task sorting --out OUT/eval/sorting`" in second
    assert "OOD: HINT IS above base on sorting/ood/mixed" in second  # targets from the snapshot
    assert "The router was trained elsewhere." in second  # the notes travel with it
    # without snapshots only the folder's tasks are reported
    alone = write_results(EXPERIMENT, other, tmp_path / "c.md", ["spelling"]).read_text()
    assert "## sorting" not in alone
    # a report kept from before snapshots existed is pointed at, once its task has none
    (snaps / "peg-2026-12-01.md").write_text("old")
    text = write_results(EXPERIMENT, other, tmp_path / "d.md", ["spelling"], snaps).read_text()
    assert "## Earlier reports" in text and "peg-2026-12-01.md" in text
    (snaps / "sorting.json").write_text(json.dumps({"version": 0}))
    with pytest.raises(ValueError, match="not a version-1 task snapshot"):
        write_results(EXPERIMENT, other, tmp_path / "e.md", ["spelling"], snaps)


def test_dataset_seeds_are_the_written_episodes():
    from hint.bench.results import seed_ranges

    assert seed_ranges([3, 0, 1, 2, 5, 7, 8]) == "0-3, 5, 7-8"
    assert seed_ranges([24]) == "24"


def test_plan_patterns_reach_every_hint_row_and_the_report(tmp_path, capsys):
    assert EXPERIMENT.plan_patterns  # the recipe's
    exp, off = EXPERIMENT, dataclasses.replace(EXPERIMENT, plan_patterns=False)
    evals = [c for c in commands(exp, tmp_path, ["sorting", "spelling"]) if c.stage == "eval"]
    assert evals and all(
        ("--plan-patterns" in c.argv) == ("--no-hint" not in c.argv) for c in evals
    )
    assert exp.method("base") == "base" and exp.method("hint") == "hint@plan-patterns"
    assert exp.method("attention", "no_highlight") == "hint/no_highlight@plan-patterns"
    assert off.method("attention", "no_highlight") == "hint/no_highlight"
    assert not any("--plan-patterns" in c.argv for c in commands(off, tmp_path, ["sorting"]))
    argv = ["bench", "reproduce", "--out", str(tmp_path), "--task", "peg", "--stage", "eval"]
    assert main([*argv, "--dry-run"]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if "hint eval" in x]
    assert sum("--plan-patterns" in x for x in lines) == 2  # peg's two HINT rows
    assert main([*argv, "--no-plan-patterns", "--dry-run"]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if "hint eval" in x]
    assert len(lines) == 4 and not any("--plan-patterns" in x for x in lines)
    # the report reads the HINT rows under the name their trials carry
    out = _results_folder(
        tmp_path,
        base_mixed=[[1, 1, 1, 1], [0, 0, 0, 0]],
        hint_mixed=[[1, 1, 1, 1], [1, 1, 1, 1]],
    )
    from hint.eval.report import aggregate, load_results

    meta, recs = load_results(out / "eval" / "sorting" / "results.json")
    tables = {"sorting": aggregate(recs, meta)}
    gap = "HINT IS >= base + 25 points on mixed sorting"
    assert {r[0]: r for r in target_rows(exp, tables)}[gap][1] == "hint 100.0% (+50.0 points)"
    assert gap not in {r[0] for r in target_rows(off, tables)}  # no such trials
    text = write_results(exp, out, tmp_path / "r.md", ["sorting"]).read_text()
    assert "hint@plan-patterns 2 of 20" in text and "`--plan-patterns`" in text


def test_subtask_prompts_reach_every_train_and_eval_command(tmp_path, capsys):
    assert EXPERIMENT.prompt == "episode"  # the recipe's
    sub = dataclasses.replace(EXPERIMENT, prompt="subtask")
    cmds = commands(sub, tmp_path, ["sorting"])
    trains = [c for c in cmds if c.stage == "train"]
    evals = [c for c in cmds if c.stage == "eval"]
    assert trains and all(c.argv[-2:] == ("--prompt", "subtask") for c in trains)
    # every row, the base's too, runs under the plan-restricted router with the prompts
    assert evals and all({"--prompt", "--plan-patterns"} <= set(c.argv) for c in evals)
    assert sub.method("base") == "base@plan-patterns@subtask-prompts"
    assert sub.method("hint") == "hint@plan-patterns@subtask-prompts"
    assert not any("--prompt" in c.argv for c in commands(EXPERIMENT, tmp_path, ["sorting"]))
    phase = dataclasses.replace(EXPERIMENT, prompt="phase")
    assert phase.routed("base") and phase.method("base") == "base@plan-patterns@phase-prompts"
    assert all(
        c.argv[-2:] == ("--prompt", "phase")
        for c in commands(phase, tmp_path, ["sorting"])
        if c.stage == "train"
    )
    argv = ["bench", "reproduce", "--out", str(tmp_path), "--task", "peg", "--stage", "train"]
    assert main([*argv, "--prompt", "subtask", "--dry-run"]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if "hint train-policy" in x]
    assert len(lines) == 2 and all("--prompt subtask" in x for x in lines)
    # the report reads the base rows under the name their trials carry
    out = _results_folder(tmp_path, base_mixed=[[1, 1, 1, 1]], hint_mixed=[[1, 1, 1, 1]])
    text = write_results(sub, out, tmp_path / "r.md", ["sorting"]).read_text()
    assert "fine-grained subtask prompts" in text
    with pytest.raises(ValueError, match="prompt"):
        dataclasses.replace(EXPERIMENT, prompt="words")


def test_results_name_the_seeds_a_set_really_holds(tmp_path):
    from hint.bench.collect import EPISODES_FILE

    meta = tmp_path / "out" / "data" / "sorting_id_easy" / "meta"
    meta.mkdir(parents=True)
    recs = [{"seed": s, "written": s != 24} for s in range(26)]  # seed 24: a failed expert run
    (meta / EPISODES_FILE).write_text("".join(json.dumps(r) + "\n" for r in recs))
    (meta / "info.json").write_text(json.dumps({"total_episodes": 25, "total_frames": 99}))
    text = write_results(EXPERIMENT, tmp_path / "out", tmp_path / "r.md", ["sorting"]).read_text()
    assert "| sorting | id | easy | 25 | 0-23, 25 | 99 |" in text


def _plain(exp):
    """The recipe without takeover sets or takeover policy."""
    tasks = tuple(
        dataclasses.replace(p, data=tuple(d for d in p.data if not d.takeover)) for p in exp.tasks
    )
    return dataclasses.replace(exp, tasks=tasks)


def _with_takeover(exp, *specs):
    """The recipe's two plain expert sets and exactly these on-policy sets (whatever else
    the recipe has): for each spec, 20 easy and 20 mixed sorting episodes."""
    from hint.bench.reproduce import DataSpec

    sorting = exp.plan("sorting")
    extra = tuple(
        DataSpec("id", setting, 20, seed + 200 * i, takeover=spec)
        for i, spec in enumerate(specs)
        for setting, seed in (("easy", 100), ("mixed", 1100))
    )
    plain = tuple(d for d in sorting.data if not d.takeover and not d.first_object_outside)
    plan = dataclasses.replace(sorting, data=plain + extra)
    tasks = tuple(plan if p.task == "sorting" else p for p in exp.tasks)
    return dataclasses.replace(exp, tasks=tasks)


def test_takeover_sets_are_collected_with_the_policy_and_trained_on_by_every_variant(tmp_path):
    from hint.bench.reproduce import TakeoverSpec

    ckpt = tmp_path / "rollout"
    ckpt.mkdir()
    spec = TakeoverSpec(str(ckpt), steps=(5, 40))
    exp = _with_takeover(SORTING_ROUTER, spec)
    cmds = commands(exp, tmp_path / "out", ["sorting"])
    col = {c.key: c for c in cmds if c.stage == "collect"}
    taken = {k: c for k, c in col.items() if k.endswith("_takeover")}
    assert set(taken) == {"collect-sorting_id_easy_takeover", "collect-sorting_id_mixed_takeover"}
    for c in taken.values():
        assert _arg(c.argv, "--takeover-policy") == str(ckpt)
        assert _args_after(c.argv, "--takeover-steps") == ["5", "40"]
    assert all("--takeover-policy" not in c.argv for k, c in col.items() if k not in taken)
    renders = {c.key for c in cmds if c.stage == "render"}
    assert {
        "render-sorting_id_easy_takeover.prior",
        "render-sorting_id_mixed_takeover.hint",
    } <= renders
    for c in (c for c in cmds if c.stage == "train"):
        names = [Path(d).name.rsplit(".", 1)[0] for d in _args_after(c.argv, "--dataset")]
        assert names[2:] == ["sorting_id_easy_takeover", "sorting_id_mixed_takeover"]
    # the router keeps training on the plain expert set of its setting
    router = next(c for c in cmds if c.stage == "router")
    assert _arg(router.argv, "--dataset").endswith("sorting_id_easy")
    # a relative policy path is the repository's (a committed checkpoint)
    rel = _with_takeover(EXPERIMENT, TakeoverSpec("checkpoints/tiny_vla_sorting_base"))
    recipe = next(c for c in commands(rel, tmp_path, ["sorting"]) if c.key in taken)
    assert Path(_arg(recipe.argv, "--takeover-policy")).is_dir()
    with pytest.raises(ValueError, match="takeover set 'takeover' has no policy"):
        commands(_with_takeover(EXPERIMENT, TakeoverSpec("")), tmp_path, ["sorting"])
    text = write_results(exp, tmp_path / "out", tmp_path / "r.md", ["sorting"]).read_text()
    assert "| sorting | id | easy (takeover) | pending (20) | 100-119 |" in text
    assert f"`--takeover-policy {ckpt} --takeover-steps 5 40`" in text
    plain = write_results(_plain(EXPERIMENT), tmp_path / "out", tmp_path / "p.md", ["sorting"])
    assert "--takeover-policy" not in plain.read_text()
    # several switches per episode: the flags reach the collect command and the results
    multi = _with_takeover(EXPERIMENT, dataclasses.replace(spec, switches=3, expert_steps=(15, 40)))
    for c in (c for c in commands(multi, tmp_path / "out", ["sorting"]) if c.key in taken):
        assert _arg(c.argv, "--takeover-switches") == "3"
        assert _args_after(c.argv, "--takeover-expert-steps") == ["15", "40"]
    assert all("--takeover-switches" not in c.argv for c in cmds)
    text = write_results(multi, tmp_path / "out", tmp_path / "m.md", ["sorting"]).read_text()
    assert "--takeover-switches 3 --takeover-expert-steps 15 40" in text
    assert "Each expert segment is its own dataset episode" in text


def test_takeover_rounds_keep_their_own_policy_and_sets(tmp_path):
    """A second round (another policy, several switches) adds its own sets beside the first
    round's, whose commands do not change: its data stay reusable."""
    from hint.bench.reproduce import (
        Paths,
        TakeoverSpec,
        _checkpoints_readme,
        takeover_drivers,
        takeover_specs,
    )

    first = TakeoverSpec("checkpoints/takeover/first", steps=(5, 40))
    second = TakeoverSpec("checkpoints/takeover/second", switches=4, name="takeover2")
    one = _with_takeover(EXPERIMENT, first)
    two = _with_takeover(EXPERIMENT, first, second)
    col1 = {c.key: c.argv for c in commands(one, tmp_path / "out", ["sorting"])}
    col2 = {c.key: c.argv for c in commands(two, tmp_path / "out", ["sorting"])}
    added = {k for k in col2 if k not in col1}
    assert {k for k in added if k.startswith("collect")} == {
        "collect-sorting_id_easy_takeover2",
        "collect-sorting_id_mixed_takeover2",
    }
    assert all(col2[k] == v for k, v in col1.items() if not k.startswith("train"))
    for k in ("collect-sorting_id_easy_takeover", "collect-sorting_id_easy_takeover2"):
        policy = "first" if k.endswith("takeover") else "second"
        assert Path(_arg(col2[k], "--takeover-policy")).name == policy
    assert _arg(col2["collect-sorting_id_mixed_takeover2"], "--takeover-switches") == "4"
    assert "--takeover-switches" not in col2["collect-sorting_id_mixed_takeover"]
    names = [Path(d).name for d in _args_after(col2["train-sorting_base"], "--dataset")]
    assert names[-2:] == ["sorting_id_easy_takeover2.prior", "sorting_id_mixed_takeover2.prior"]
    with pytest.raises(ValueError, match="several data sets are named sorting_id_easy_takeover"):
        commands(
            _with_takeover(EXPERIMENT, first, dataclasses.replace(second, name="takeover")),
            tmp_path,
            ["sorting"],
        )
    assert takeover_specs(two) == [first, second]  # each once, though each has two sets
    assert takeover_drivers(two) == [
        Path("checkpoints/takeover/first"),
        Path("checkpoints/takeover/second"),
    ]
    readme = _checkpoints_readme(two, Paths(tmp_path / "out"), [])
    assert "`takeover/first/` is not written" in readme
    assert "`takeover/second/` is not written" in readme
    text = write_results(two, tmp_path / "out", tmp_path / "r.md", ["sorting"]).read_text()
    assert "| sorting | id | mixed (takeover2) | pending (20) | 1300-1319 |" in text
    assert text.count("Sets marked `takeover` are") == 1  # once, though it has two sets
    assert text.count("Sets marked `takeover2` are") == 1
    assert (
        "Sets marked `takeover` are on-policy recovery episodes (`--takeover-policy "
        "checkpoints/takeover/first --takeover-steps 5 40`)" in text
    )
    assert (
        "Sets marked `takeover2` are on-policy recovery episodes (`--takeover-policy "
        "checkpoints/takeover/second --takeover-steps 10 150 --takeover-switches 4" in text
    )


def test_reproduce_dry_run_and_bad_input(tmp_path, capsys):
    assert main(["bench", "reproduce", "--out", str(tmp_path), "--task", "peg", "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "[train] 2 commands" in text and "hint eval --task peg --split ood" in text
    assert not (tmp_path / "log").exists()  # nothing ran
    # a repeated --stage adds stages (argparse would otherwise keep only the last)
    argv = ["bench", "reproduce", "--out", str(tmp_path), "--task", "peg", "--dry-run"]
    assert main([*argv, "--stage", "collect", "--stage", "render"]) == 0
    text = capsys.readouterr().out
    assert "[collect]" in text and "[render]" in text and "[train]" not in text
    # a finished command is marked as one a real run would skip
    done = tmp_path / "log" / "done" / "collect-peg_id_both_layouts.json"
    done.parent.mkdir(parents=True)
    done.write_text("{}")
    assert main([*argv, "--stage", "collect"]) == 0
    text = capsys.readouterr().out
    assert "[collect] 1 commands, 1 done" in text and "  (done) hint bench collect" in text
    done.write_text('{"command": "hint bench collect --episodes 3"}')  # the recipe changed
    assert main([*argv, "--stage", "collect"]) == 0
    assert "  (done with another command) hint bench collect" in capsys.readouterr().out
    assert main(["bench", "reproduce", "--out", str(tmp_path), "--task", "peg"]) == 2
    assert "another command line than the recipe's" in capsys.readouterr().err


def test_eval_marker_done_with_other_workers_counts_as_done(tmp_path, capsys):
    """--jobs sets the eval workers; a cell evaluated with --jobs 2 is the same cell for a
    later run with --jobs 1, while another trial count is not."""
    argv = ["bench", "reproduce", "--out", str(tmp_path), "--task", "peg", "--stage", "eval"]
    assert main([*argv, "--jobs", "2", "--dry-run"]) == 0
    line = next(
        x.strip()
        for x in capsys.readouterr().out.splitlines()
        if "--split id" in x and "no-hint" in x
    )
    assert "--workers 2" in line
    done = tmp_path / "log" / "done" / "eval-peg_id-base.json"
    done.parent.mkdir(parents=True)
    done.write_text(json.dumps({"command": line}))
    assert main([*argv, "--dry-run"]) == 0
    assert "  (done) " + line.replace("--workers 2", "--workers 1") in capsys.readouterr().out
    done.write_text(json.dumps({"command": line.replace("--episodes 20", "--episodes 5")}))
    assert main([*argv, "--dry-run"]) == 0
    assert "(done with another command)" in capsys.readouterr().out
    assert main(["bench", "reproduce", "--out", str(tmp_path), "--stage", "fly"]) == 2
    assert "unknown stage" in capsys.readouterr().err
    assert main(["bench", "reproduce", "--out", str(tmp_path), "--task", "cooking"]) == 2
    assert "no task 'cooking'" in capsys.readouterr().err
    done.unlink()  # a report refuses a finished command of another recipe (tested below)
    path = reproduce(
        ReproduceArgs(
            out=tmp_path,
            stages=("report",),
            tasks=("peg",),
            results=tmp_path / "r.md",
            snapshots=tmp_path / "snapshots",
        )
    )
    assert "Not evaluated yet" in path.read_text()


def test_export_copies_the_reference_checkpoints_with_their_metrics(tmp_path):
    """Two real 2-step tiny_vla runs and a router, exported as `hint demo` expects them."""
    import torch

    from hint.bench.reproduce import Paths, export_checkpoints
    from hint.data.render import RenderOptions, render_dataset
    from hint.demo import POLICY, ROUTER, find_checkpoints
    from hint.patterns.router import PatternRouter, RouterConfig
    from hint.policies.tiny_vla.train import TrainConfig, train_tiny_vla

    sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
    from test_render import write_gt_dataset

    out = tmp_path / "exp"
    p = Paths(out)
    raw = write_gt_dataset(tmp_path / "raw")
    sys.path.insert(0, str(Path(__file__).parents[1] / "policies"))
    from tiny_vla_helpers import SMALL_TRAIN

    small = SMALL_TRAIN | dict(batch_size=4, warmup_steps=1, steps=2)
    for variant, render in (("base", "prior"), ("hint", "hint")):
        opts = RenderOptions(highlight=render == "hint", prior=True, grid=8)
        data = render_dataset(raw, tmp_path / render, opts, progress=False)
        train_tiny_vla(
            data, p.run(f"sorting_{variant}"), TrainConfig(variant=variant, **small), progress=False
        )
    router = PatternRouter(RouterConfig(image_size=(48, 64)))
    router.save_pretrained(p.router)
    p.metrics("router").write_text(json.dumps({"history": [{"step": 1, "loss": 1.0}]}))
    (p.run("router") / "loss.png").write_bytes(b"png")

    dest = tmp_path / "checkpoints"
    written = export_checkpoints(EXPERIMENT, out, dest)
    assert {w.name for w in written} == {ROUTER, *POLICY.values()}
    assert find_checkpoints(dest) == dest  # what `hint demo` checks
    half = PatternRouter.from_pretrained(dest / ROUTER)
    assert half.config == router.config
    from safetensors.torch import load_file

    assert {
        v.dtype
        for v in load_file(dest / ROUTER / "model.safetensors").values()
        if v.is_floating_point()
    } == {torch.float16}
    m = json.loads((dest / POLICY[True] / "metrics.json").read_text())
    assert m["variant"] == "hint" and m["steps"] == 2
    assert (dest / POLICY[False] / "loss.png").stat().st_size > 1000
    readme = (dest / "README.md").read_text()
    assert "tiny_vla `hint` for sorting" in readme and "float16" in readme
    # a first export ends with the marker; what is written below it survives a new export
    from hint.bench.reproduce import HAND_WRITTEN_MARKER

    assert readme.rstrip().endswith(HAND_WRITTEN_MARKER)
    notes = f"{HAND_WRITTEN_MARKER}\n\n| `candidates/x/` | a probe |\n"
    (dest / "README.md").write_text(readme.replace(f"{HAND_WRITTEN_MARKER}\n", notes))
    export_checkpoints(EXPERIMENT, out, dest)
    again = (dest / "README.md").read_text()
    assert again.startswith("# Reference checkpoints") and again.endswith(notes)
    assert again.count(HAND_WRITTEN_MARKER) == 1 and again.count("tiny_vla `hint`") == 1
    # a recipe without takeover sets names no takeover policy
    readme = (export_checkpoints(_plain(EXPERIMENT), out, dest)[0].parent / "README.md").read_text()
    assert "takeover" not in readme
    # a recipe's takeover policy is a committed checkpoint the export leaves alone
    from hint.bench.reproduce import TakeoverSpec

    rel = _with_takeover(EXPERIMENT, TakeoverSpec("checkpoints/takeover/sorting_base"))
    readme = (export_checkpoints(rel, out, dest)[0].parent / "README.md").read_text()
    assert "`takeover/sorting_base/` is not written by the export" in readme
    # an experiment whose router is the committed one (OUT/runs/router/checkpoint links to
    # checkpoints/router): exporting leaves it in place, it does not delete its own source
    import shutil

    shutil.rmtree(p.router)
    p.router.symlink_to((dest / ROUTER).resolve(), target_is_directory=True)
    before = (dest / ROUTER / "model.safetensors").read_bytes()
    export_checkpoints(EXPERIMENT, out, dest)
    assert (dest / ROUTER / "model.safetensors").read_bytes() == before
    assert not list(dest.glob("*.export-tmp"))


def test_edge_sets_are_collected_from_scenes_picked_by_their_first_item(tmp_path):
    from hint.bench.reproduce import EDGE_SETS, FIRST_ITEM_BAND
    from hint.bench.seeds import first_object_xy, outside
    from hint.bench.tasks import SortingTask

    sorting = EXPERIMENT.plan("sorting")
    plan = dataclasses.replace(sorting, data=sorting.data + EDGE_SETS)
    exp = dataclasses.replace(SORTING_ROUTER, tasks=(plan,))
    edge = [d for d in exp.plan("sorting").data if d.first_object_outside]
    assert [d.name("sorting") for d in edge] == ["sorting_id_easy_edge", "sorting_id_mixed_edge"]
    cmds = commands(exp, tmp_path, ["sorting"], jobs=2)
    by_key = {c.key: c.argv for c in cmds}
    task = SortingTask()
    for d in edge:
        argv = by_key[f"collect-{d.name('sorting')}"]
        assert "--seed" not in argv and _arg(argv, "--episodes") == str(d.episodes)
        seeds = [int(s) for s in _args_after(argv, "--seeds")]
        assert len(seeds) == d.episodes + d.spare_seeds and seeds[0] >= d.seed
        for s in seeds:  # every scene has its first item at the region's edges
            assert outside(first_object_xy(task.sample(s, d.split, d.setting))[0], FIRST_ITEM_BAND)
        # and both variants train on it
        for variant in ("base", "hint"):
            sets = [
                Path(x).name for x in _args_after(by_key[f"train-sorting_{variant}"], "--dataset")
            ]
            assert f"{d.name('sorting')}.{'prior' if variant == 'base' else 'hint'}" in sets
    text = write_results(exp, tmp_path / "out", tmp_path / "r.md", ["sorting"]).read_text()
    assert "| sorting | id | easy (first item outside x [-0.24, -0.155] m) | pending (20) |" in text
    assert "picked from 200 on" in text


def test_the_progress_line_counts_the_ablation_rows(tmp_path):
    from hint.eval.report import write_report

    exp = dataclasses.replace(EXPERIMENT, plan_patterns=False)  # plain method names
    recs = [
        record(task="spelling", method=m, seed=s, split="ood")
        for m, n in (("base", 10), ("hint", 10), ("hint/no_highlight", 3))
        for s in range(n)
    ]
    out = tmp_path / "exp"
    write_report(recs, out / "eval" / "spelling", plots=False)
    text = write_results(exp, out, tmp_path / "r.md", ["spelling"]).read_text()
    assert (
        "spelling/ood: base 10, hint 10 of 10; spelling/ood: hint/no_highlight 3 of 10; "
        "spelling/ood: hint/no_attention 0 of 10." in text
    )


def test_colour_augmentation_reaches_every_variant_and_the_report(tmp_path, capsys):
    from hint.bench.results import read_snapshot, write_snapshot

    # the recipe jitters every variant and keeps the highlight of those that show one
    recipe = [c for c in commands(EXPERIMENT, tmp_path, ["spelling"]) if c.stage == "train"]
    for c in recipe:
        assert _arg(c.argv, "--color-jitter") == "0.4" and _arg(c.argv, "--hue-jitter") == "45"
    off = dataclasses.replace(EXPERIMENT, color_jitter=0.0, hue_jitter=0.0, keep_highlight=False)
    plain = [c for c in commands(off, tmp_path, ["spelling"]) if c.stage == "train"]
    assert all("--color-jitter" not in c.argv and "--hue-jitter" not in c.argv for c in plain)
    assert all("--keep-highlight" not in c.argv for c in plain)
    jitter = dataclasses.replace(off, color_jitter=0.3, hue_jitter=30.0)
    train = [c for c in commands(jitter, tmp_path, ["spelling"]) if c.stage == "train"]
    assert len(train) == 4  # base, hint and both ablation variants, alike
    for c in train:
        assert _arg(c.argv, "--color-jitter") == "0.3" and _arg(c.argv, "--hue-jitter") == "30"
    # from the command line, checked before anything runs
    argv = ["bench", "reproduce", "--out", str(tmp_path), "--task", "peg", "--stage", "train"]
    assert main([*argv, "--dry-run", "--color-jitter", "0.3", "--hue-jitter", "30"]) == 0
    text = capsys.readouterr().out
    assert text.count("--color-jitter 0.3 --hue-jitter 30") == 2
    assert main([*argv, "--color-jitter", "1.5"]) == 2
    assert "color jitter must be in [0, 1), got 1.5" in capsys.readouterr().err
    assert not (tmp_path / "log").exists()
    with pytest.raises(ValueError, match="hue jitter must be 0-180"):
        dataclasses.replace(EXPERIMENT, hue_jitter=200.0)
    # the share of jittered samples reaches the commands only when it is not all of them
    assert all("--jitter-prob" not in c.argv for c in train)
    half = dataclasses.replace(jitter, jitter_prob=0.5)
    for c in (c for c in commands(half, tmp_path, ["spelling"]) if c.stage == "train"):
        assert _arg(c.argv, "--jitter-prob") == "0.5"
    assert main([*argv, "--dry-run", "--color-jitter", "0.3", "--jitter-prob", "0.5"]) == 0
    assert (
        capsys.readouterr().out.count("--color-jitter 0.3 --hue-jitter 45 --jitter-prob 0.5") == 2
    )
    with pytest.raises(ValueError, match="jitter prob must be in"):
        dataclasses.replace(EXPERIMENT, jitter_prob=2.0)
    assert "on 50% of samples" in augmentation({"hue_jitter": 30.0, "jitter_prob": 0.5})
    # --keep-highlight reaches only the variants that show a highlight
    kept = dataclasses.replace(jitter, keep_highlight=True)
    for c in (c for c in commands(kept, tmp_path, ["spelling"]) if c.stage == "train"):
        variant = _arg(c.argv, "--variant")
        assert ("--keep-highlight" in c.argv) == (variant in ("hint", "highlight")), variant
    assert all("--keep-highlight" not in c.argv for c in train)
    assert main([*argv, "--dry-run", "--hue-jitter", "30", "--keep-highlight"]) == 0
    assert capsys.readouterr().out.count("--keep-highlight") == 1  # peg: hint, not base
    assert main([*argv, "--dry-run", "--no-keep-highlight"]) == 0
    assert "--keep-highlight" not in capsys.readouterr().out
    # no jitter, yet the highlight kept: refused, saying how to turn it off
    assert main([*argv, "--dry-run", "--color-jitter", "0", "--hue-jitter", "0"]) == 2
    assert "(--no-keep-highlight)" in capsys.readouterr().err
    assert (
        main(
            [*argv, "--dry-run", "--color-jitter", "0", "--hue-jitter", "0", "--no-keep-highlight"]
        )
        == 0
    )
    assert "jitter" not in capsys.readouterr().out
    with pytest.raises(ValueError, match="keep highlight changes the colour jitter"):
        dataclasses.replace(EXPERIMENT, color_jitter=0.0, hue_jitter=0.0)

    # the random shift reaches every variant's command alike, and the report's column
    assert all("--random-shift" not in c.argv for c in recipe)
    shifted = dataclasses.replace(EXPERIMENT, random_shift=4)
    for c in (c for c in commands(shifted, tmp_path, ["spelling"]) if c.stage == "train"):
        assert _arg(c.argv, "--random-shift") == "4"
    assert main([*argv, "--dry-run", "--random-shift", "4"]) == 0
    assert capsys.readouterr().out.count("--random-shift 4") == 2  # peg: base and hint
    with pytest.raises(ValueError, match="random shift must be 0-16 pixels"):
        dataclasses.replace(EXPERIMENT, random_shift=40)
    assert augmentation({"hue_jitter": 45.0, "random_shift": 4}) == "hue +-45 deg, shift +-4 px"
    # so does the symmetric gripper
    assert all("--symmetric-gripper" not in c.argv for c in recipe)
    sym = dataclasses.replace(EXPERIMENT, symmetric_gripper=True)
    assert all(
        "--symmetric-gripper" in c.argv
        for c in commands(sym, tmp_path, ["spelling"])
        if c.stage == "train"
    )
    assert main([*argv, "--dry-run", "--symmetric-gripper"]) == 0
    assert capsys.readouterr().out.count("--symmetric-gripper") == 2
    assert augmentation({"hue_jitter": 30.0, "keep_highlight": True}).endswith("highlight kept")
    assert augmentation({"jitter_prob": 0.5}) == "none"
    # the report names each run's augmentation (from its metrics) and the protocol's
    out = _results_folder(tmp_path, base_mixed=[[1, 1, 1, 1]], hint_mixed=[[1, 1, 1, 1]])
    for variant, config in (("base", {"color_jitter": 0.3, "hue_jitter": 30.0}), ("hint", {})):
        run = out / "runs" / f"sorting_{variant}"
        run.mkdir(parents=True)
        metrics = {"steps": 10, "batch_size": 4, "parameters": 1000, "first_loss": 1.0}
        metrics |= {"final_loss": 0.5, "prior_applied_calls": 0, "config": config}
        (run / "metrics.json").write_text(json.dumps(metrics))
    text = write_results(jitter, out, tmp_path / "r.md", ["sorting"]).read_text()
    assert (
        "| sorting | base | 10 | 4 | 1,000 | 1.000 -> 0.5000 | no | colour +-0.3, hue +-30 deg |"
        in text
    )
    assert "| sorting | hint | 10 | 4 | 1,000 | 1.000 -> 0.5000 | no | none |" in text
    assert "colour jitter 0.3 and hue jitter 30 deg" in text
    # the runs trained, yet their sets are not in the folder: gone, not "pending"
    assert "| sorting | id | easy | not in OUT (25 planned) | 0-24 |" in text
    assert "pending (25)" not in text
    assert (
        "colour jitter" not in write_results(off, out, tmp_path / "p.md", ["sorting"]).read_text()
    )
    text = write_results(EXPERIMENT, out, tmp_path / "k.md", ["sorting"]).read_text()
    assert "colour jitter 0.4 and hue jitter 45 deg (highlight kept in its true colours)" in text
    # a snapshot written before the column existed reads as runs without augmentation
    snaps = tmp_path / "snaps"
    write_results(EXPERIMENT, out, tmp_path / "s.md", ["sorting"], snaps)
    snap = read_snapshot(snaps, "sorting")
    snap["runs"] = [r[:7] for r in snap["runs"]]
    write_snapshot(snaps, snap)
    assert [r[7] for r in read_snapshot(snaps, "sorting")["runs"]] == ["none", "none"]


def test_a_joint_router_trains_on_every_listed_task_or_says_what_it_needs(tmp_path):
    plain = next(c for c in commands(SORTING_ROUTER, tmp_path, ["sorting"]) if c.stage == "router")
    assert _args_after(plain.argv, "--dataset") == [str(tmp_path / "data" / "sorting_id_easy")]
    joint = EXPERIMENT  # the recipe's: the paper's one router for all three tasks
    assert joint.router_data == (("sorting", "easy"), ("spelling", None), ("peg", None))
    cmds = commands(joint, tmp_path, ["sorting", "spelling", "peg"])
    router = next(c for c in cmds if c.stage == "router")
    names = ["sorting_id_easy", "spelling_id_both_layouts", "peg_id_both_layouts"]
    assert _args_after(router.argv, "--dataset") == [str(tmp_path / "data" / n) for n in names]
    assert router.task == "sorting" and router.key == "router"
    # each set the router reads is one the collect stage writes
    collected = {_arg(c.argv, "--out") for c in cmds if c.stage == "collect"}
    assert set(_args_after(router.argv, "--dataset")) <= collected
    # one task alone cannot train it: no command, and the stage says what to run instead
    assert not [c for c in commands(joint, tmp_path, ["sorting"]) if c.stage == "router"]
    said = []
    reproduce(
        ReproduceArgs(out=tmp_path, stages=("router",), tasks=("sorting",), dry_run=True),
        joint,
        echo=said.append,
    )
    assert said == [
        "[router] trains on sorting_id_easy, spelling_id_both_layouts, peg_id_both_layouts: "
        "run this stage with --task sorting spelling peg"
    ]
    # nor can its eval stage run before the router is there: it says what to run first
    with pytest.raises(
        ValueError,
        match=r"not there yet: run --stage router --task sorting "
        r"spelling peg first \(it trains on .*\), or give --router-data",
    ):
        reproduce(ReproduceArgs(out=tmp_path, stages=("eval",), tasks=("sorting",)), joint)
    text = write_results(joint, tmp_path, tmp_path / "r.md", ["spelling"], None).read_text()
    assert "trained on `sorting_id_easy`, `spelling_id_both_layouts`, `peg_id_both_layouts`" in text
    with pytest.raises(
        ValueError, match=r"peg has no plain expert set 'peg:easy'; its sets: peg:both_layouts$"
    ):
        commands(dataclasses.replace(EXPERIMENT, router_data=(("peg", "easy"),)), tmp_path, ["peg"])


def test_router_data_from_the_command_line(tmp_path, capsys):
    assert parse_router_data(["sorting:easy", "spelling", "peg"]) == (
        ("sorting", "easy"),
        ("spelling", None),
        ("peg", None),
    )
    argv = ["bench", "reproduce", "--out", str(tmp_path), "--stage", "router", "--dry-run"]
    assert main([*argv, "--router-data", "sorting:easy", "peg"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "router train" in x)
    assert _args_after(line.split(), "--dataset")[:2] == [
        str(tmp_path / "data" / "sorting_id_easy"),
        str(tmp_path / "data" / "peg_id_both_layouts"),
    ]
    assert "--max-steps" not in line.split()  # the recipe's: the whole epoch
    assert main([*argv, "--router-data", "sorting:easy", "peg", "--router-max-steps", "360"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "router train" in x)
    assert _arg(line.split(), "--max-steps") == "360"
    assert main([*argv, "--router-data", "sorting:easy", "peg", "--router-max-steps", "full"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "router train" in x)
    assert "--max-steps" not in line.split()
    with pytest.raises(SystemExit):  # argparse's own error and exit status
        main([*argv, "--router-max-steps", "many"])
    assert "'many': give a number of steps or `full`" in capsys.readouterr().err
    assert main([*argv, "--router-max-steps", "0"]) == 2
    assert "--router-max-steps 0: give at least 1" in capsys.readouterr().err
    for bad, message in (
        (["sorting"], "no plain expert set 'sorting'; its sets: sorting:easy sorting:mixed"),
        (["cooking"], "no task 'cooking'"),
        (["peg", "peg"], "names a set twice"),
        ([":easy"], "give TASK or TASK:SETTING"),
    ):
        assert main([*argv, "--router-data", *bad]) == 2
        assert message in capsys.readouterr().err
        assert not (tmp_path / "log").exists()  # refused before anything ran


def test_a_report_refuses_another_recipe_than_the_one_that_ran(tmp_path, capsys):
    """The report states the recipe it is given (the protocol names the augmentation and
    the router's sets), so it must be the recipe of the finished commands."""
    base = ["bench", "reproduce", "--out", str(tmp_path), "--task", "peg"]
    jitter = ["--color-jitter", "0.3"]
    assert main([*base, "--stage", "train", "--dry-run", *jitter]) == 0
    line = next(x.strip() for x in capsys.readouterr().out.splitlines() if "--variant base" in x)
    done = tmp_path / "log" / "done" / "train-peg_base.json"
    done.parent.mkdir(parents=True)
    done.write_text(json.dumps({"command": line}))  # trained with colour jitter
    report = [*base, "--stage", "report", "--results", str(tmp_path / "r.md")]
    report += ["--snapshots", "none"]
    assert main(report) == 2
    err = capsys.readouterr().err
    assert "ran: " + line in err and "give --stage report the options" in err
    assert not (tmp_path / "r.md").exists()
    assert main([*report, *jitter]) == 0
    assert "colour jitter 0.3" in (tmp_path / "r.md").read_text()


def test_data_setting_changes_the_demonstrations_not_the_cells(tmp_path, capsys):
    argv = ["bench", "reproduce", "--out", str(tmp_path), "--task", "spelling", "--dry-run"]
    assert main([*argv, "--data-setting", "spelling:both_layouts"]) == 0
    lines = [x.strip() for x in capsys.readouterr().out.splitlines()]
    collect = next(x.split() for x in lines if x.startswith("hint bench collect"))
    assert _arg(collect, "--setting") == "both_layouts"
    data = tmp_path / "data" / "spelling_id_both_layouts"
    assert _arg(collect, "--out") == str(data)
    trains = [x.split() for x in lines if x.startswith("hint train-policy")]
    assert len(trains) == 4  # base, hint and the two ablation variants, all on that set
    assert {_arg(t, "--dataset").rsplit(".", 1)[0] for t in trains} == {str(data)}
    evals = [x.split() for x in lines if x.startswith("hint eval")]
    assert evals and all("--setting" not in e for e in evals)  # scored on the recipe's cells
    for bad, message in (
        (["spelling"], "give TASK:SETTING"),
        (["spelling:wide"], "spelling settings are standard, both_layouts"),
        (["cooking:x"], "no task 'cooking'"),
        (["spelling:both_layouts", "spelling:standard"], "names spelling twice"),
    ):
        assert main([*argv, "--data-setting", *bad]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "log").exists()


def test_expert_align_reaches_every_collect_and_nothing_else(tmp_path, capsys):
    argv = ["bench", "reproduce", "--out", str(tmp_path), "--task", "peg", "--dry-run"]
    assert main(argv) == 0
    plain = [x.strip() for x in capsys.readouterr().out.splitlines() if x.strip()]
    assert main([*argv, "--expert-align-s", "0.5"]) == 0
    aligned = [x.strip() for x in capsys.readouterr().out.splitlines() if x.strip()]
    collects = [x.split() for x in aligned if x.startswith("hint bench collect")]
    assert collects and all(_arg(c, "--expert-align-s") == "0.5" for c in collects)
    others = [x for x in aligned if not x.startswith("hint bench collect")]
    assert others == [x for x in plain if not x.startswith("hint bench collect")]
    assert main([*argv, "--expert-square-grip"]) == 0
    square = [x.split() for x in capsys.readouterr().out.splitlines() if "bench collect" in x]
    assert square and all("--expert-square-grip" in c for c in square)
    assert main([*argv, "--expert-round-grip"]) == 0
    round_ = [x.split() for x in capsys.readouterr().out.splitlines() if "bench collect" in x]
    assert round_ and all("--expert-round-grip" in c for c in round_)
    assert main([*argv, "--expert-align-s", "5"]) == 2
    assert "expert align must be 0-3 seconds" in capsys.readouterr().err
