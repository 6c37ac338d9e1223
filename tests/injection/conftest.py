"""Fixtures: tiny real LeRobot policies (see tiny_policies.py)."""

import pytest
from tiny_policies import build_act


@pytest.fixture(scope="module")
def act_policy():
    return build_act()


@pytest.fixture(scope="module")
def pi05_policy():
    from tiny_policies import build_pi05

    return build_pi05()
