"""Fixtures: tiny real LeRobot policies (see tiny_policies.py)."""

import pytest
import torch
from tiny_policies import build_act


@pytest.fixture(autouse=True, scope="package")
def _one_thread():
    """Tiny models gain nothing from threads; on a shared 2-core box they lose a lot."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def act_policy():
    return build_act()


@pytest.fixture(scope="module")
def pi05_policy():
    from tiny_policies import build_pi05

    return build_pi05()


@pytest.fixture(scope="session")
def wall_x_checkpoint(tmp_path_factory):
    """A random tiny Wall-X checkpoint directory (LeRobot loads it like a hub one)."""
    from tiny_policies import write_wall_x_checkpoint

    return write_wall_x_checkpoint(tmp_path_factory.mktemp("wall_x") / "ckpt")


@pytest.fixture(scope="module")
def wall_x_policy(wall_x_checkpoint):
    from tiny_policies import build_wall_x

    return build_wall_x(wall_x_checkpoint)
