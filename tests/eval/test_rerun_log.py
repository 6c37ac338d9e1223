import builtins
import importlib.util

import numpy as np
import pytest

from hint.eval import rerun_log
from hint.types import Box


def test_missing_rerun_says_how_to_install(monkeypatch):
    real_import = builtins.__import__

    def no_rerun(name, *args, **kwargs):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rerun)
    with pytest.raises(ImportError, match="pip install rerun-sdk"):
        rerun_log.RerunLog("x.rrd")


@pytest.mark.skipif(importlib.util.find_spec("rerun") is None, reason="rerun-sdk not installed")
def test_writes_a_recording(tmp_path):
    mask = np.zeros((24, 32), bool)
    mask[4:12, 8:20] = True
    path = tmp_path / "ep.rrd"
    with rerun_log.RerunLog(path) as log:
        for t in range(4):
            images = {v: np.full((24, 32, 3), 40 * t, np.uint8) for v in ("global", "left_wrist")}
            log.step(
                t,
                images,
                masks={"left_wrist": mask},
                boxes={"left_wrist": Box(8, 4, 20, 12), "global": None},
                pattern=2 if t else 1,
                pattern_raw=2,
                pattern_name="pre_contact_left" if t else "free_move",
                commitment="pick up the apple -> apple",
                routed={"left_wrist"},
            )
        # the runner's call with an agent step, and without HINT
        from types import SimpleNamespace

        from hint.types import Commitment, Role, TargetSource, TargetState, View

        state = TargetState(View.LEFT_WRIST, Box(8, 4, 20, 12), 0.8, mask, TargetSource.TRACKED)
        step = SimpleNamespace(
            label=2,
            raw_label=2,
            commitment=Commitment("pick up the apple", "apple", Role.OBJECT, 0),
            targets={View.LEFT_WRIST: state},
            routed=(View.LEFT_WRIST,),
        )
        log.add_frame(step, {"pixels": images}, None, 4)
        log.add_frame(None, {"pixels": images}, None, 5)
    assert path.stat().st_size > 4 * 2 * 24 * 32 * 3 // 2  # the images are in it
