"""The `hint` command end to end on a tiny synthetic dataset."""

import json

import pytest

from hint.cli import build_parser, main


def test_help_lists_only_working_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for command in ("demo", "data", "router"):
        assert command in out
    parser = build_parser()
    for argv in (
        ["router", "train", "--help"],
        ["router", "eval", "--help"],
        ["router", "annotate", "--help"],
        ["data", "synth", "--help"],
    ):
        with pytest.raises(SystemExit):
            parser.parse_args(argv)
    assert "paper" in capsys.readouterr().out  # train --help explains the recipe


def test_annotate_train_eval_from_the_command_line(synth_root, tmp_path, capsys):
    ann = tmp_path / "ann"
    assert (
        main(
            [
                "router",
                "annotate",
                "--dataset",
                str(synth_root),
                "--out",
                str(ann),
                "--write-dataset",
            ]
        )
        == 0
    )
    agreement = json.loads((ann / "agreement.json").read_text())
    assert agreement["frame_accuracy"] > 0.9
    segments = json.loads((ann / "segments.json").read_text())
    assert segments["vocabulary"] == "bimanual" and len(segments["episodes"]) == 10

    from hint.data.schema import open_dataset, read_episodes

    labelled = read_episodes(open_dataset(ann / "dataset"))
    assert sum(len(e) for e in labelled) == sum(
        len(e) for e in read_episodes(open_dataset(synth_root))
    )

    # manual segments file as labels: written back verbatim
    manual = tmp_path / "manual.json"
    manual.write_text(json.dumps(segments))
    assert (
        main(
            [
                "router",
                "annotate",
                "--dataset",
                str(synth_root),
                "--out",
                str(tmp_path / "m"),
                "--labels",
                str(manual),
            ]
        )
        == 0
    )
    assert json.loads((tmp_path / "m" / "agreement.json").read_text())["frame_accuracy"] == 1.0

    run = tmp_path / "run"
    assert (
        main(
            [
                "router",
                "train",
                "--dataset",
                str(ann / "dataset"),
                "--out",
                str(run),
                "--max-steps",
                "2",
                "--batch-size",
                "8",
                "--epochs",
                "1",
            ]
        )
        == 0
    )
    assert (run / "checkpoint" / "config.json").is_file()
    ev = tmp_path / "eval"
    assert (
        main(
            [
                "router",
                "eval",
                "--checkpoint",
                str(run / "checkpoint"),
                "--dataset",
                str(ann / "dataset"),
                "--out",
                str(ev),
                "--split",
                "all",
                "--k",
                "2",
            ]
        )
        == 0
    )
    metrics = json.loads((ev / "metrics.json").read_text())
    assert metrics["switch"]["k"] == 2 and metrics["episodes"] == 10
    assert len(metrics["confusion"]) == 6
    assert (ev / "confusion.png").stat().st_size > 1000
    assert (ev / "timeline.png").stat().st_size > 1000
    assert "Switch SR" in capsys.readouterr().out


def test_errors_are_reported_not_raised(tmp_path, capsys):
    assert main(["router", "train", "--dataset", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "not a LeRobotDataset v3 folder" in capsys.readouterr().err
    assert (
        main(
            [
                "router",
                "eval",
                "--checkpoint",
                str(tmp_path),
                "--dataset",
                str(tmp_path),
                "--out",
                str(tmp_path / "e"),
            ]
        )
        == 2
    )
    assert "not a router checkpoint" in capsys.readouterr().err
