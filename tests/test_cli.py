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


def _hint(*args) -> int:
    return main([str(a) for a in args])


def test_annotate_train_eval_from_the_command_line(synth_root, tmp_path, capsys):
    from hint.data.schema import open_dataset, read_episodes
    from hint.patterns.labels import Segment, segments_to_labels

    ann = tmp_path / "ann"
    assert (
        _hint("router", "annotate", "--dataset", synth_root, "--out", ann, "--write-dataset") == 0
    )
    agreement = json.loads((ann / "agreement.json").read_text())
    assert agreement["frame_accuracy"] > 0.9
    segments = json.loads((ann / "segments.json").read_text())
    assert segments["vocabulary"] == "bimanual" and len(segments["episodes"]) == 10
    labelled = read_episodes(open_dataset(ann / "dataset"))
    assert sum(map(len, labelled)) == sum(map(len, read_episodes(open_dataset(synth_root))))

    # manual segments: used as the reference and written back verbatim
    manual_segments = dict(segments["episodes"])
    manual_segments["0"] = [[0, 9, 1], [10, len(labelled[0]) - 1, 6]]  # differs from auto
    manual = tmp_path / "manual.json"
    manual.write_text(json.dumps({"vocabulary": "bimanual", "episodes": manual_segments}))
    out = tmp_path / "m"
    assert (
        _hint(
            "router",
            "annotate",
            "--dataset",
            synth_root,
            "--out",
            out,
            "--labels",
            manual,
            "--write-dataset",
        )
        == 0
    )
    assert json.loads((out / "agreement.json").read_text())["frame_accuracy"] < 1.0
    for ep in read_episodes(open_dataset(out / "dataset")):
        segs = [Segment.from_json(x) for x in manual_segments[str(ep.episode_index)]]
        assert ep.labels.tolist() == segments_to_labels(segs).tolist()

    bad = tmp_path / "bad.json"
    for content, message in (
        ("[1, 2]", "expected"),
        ('{"vocabulary": "single_arm", "episodes": {}}', "vocabulary"),
        ('{"episodes": {"0": [[0, 5, 9]]}}', "episode 0"),
        ("{not json", "cannot read"),
    ):
        bad.write_text(content)
        capsys.readouterr()
        assert (
            _hint(
                "router",
                "annotate",
                "--dataset",
                synth_root,
                "--out",
                tmp_path / "b",
                "--labels",
                bad,
            )
            == 2
        )
        assert message in capsys.readouterr().err

    run, ev = tmp_path / "run", tmp_path / "eval"
    assert (
        _hint(
            "router",
            "train",
            "--dataset",
            ann / "dataset",
            "--out",
            run,
            "--max-steps",
            2,
            "--batch-size",
            8,
            "--epochs",
            1,
            "--image-size",  # a sixth of the paper's pixels: the same code, 6x less compute
            48,
            64,
        )
        == 0
    )
    assert (run / "checkpoint" / "config.json").is_file()
    assert json.loads((run / "checkpoint" / "config.json").read_text())["image_size"] == [48, 64]
    assert (
        _hint(
            "router",
            "eval",
            "--checkpoint",
            run / "checkpoint",
            "--dataset",
            ann / "dataset",
            "--out",
            ev,
            "--split",
            "all",
            "--k",
            2,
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
    argv = ["router", "train", "--dataset", str(tmp_path), "--out", str(tmp_path / "o")]
    assert main([*argv, "--image-size", "8", "64"]) == 2
    assert "each >= 16" in capsys.readouterr().err
