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
