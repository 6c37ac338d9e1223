"""Fixtures: a small real tiny_vla (LeRobot config + policy), one torch thread."""

import pytest
import torch
from tiny_vla_helpers import small_config


@pytest.fixture(autouse=True, scope="package")
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def tiny_policy():
    from hint.policies.tiny_vla import TinyVLAPolicy

    torch.manual_seed(0)
    return TinyVLAPolicy(small_config()).eval()
