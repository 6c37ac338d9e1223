import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from runtime_fixtures import build_act_checkpoint


@pytest.fixture(scope="session")
def act_checkpoint(tmp_path_factory):
    return build_act_checkpoint(tmp_path_factory.mktemp("act") / "pretrained_model")
