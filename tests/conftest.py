import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
# Under pytest-xdist (`make test`) each worker process gets an equal share of the cores
# for torch and for the subprocesses it starts (set before torch is imported): two
# workers that each spin two threads on two cores run slower than one thread each.
# (Only in the workers: the controlling process, which starts them, sees no count.)
_workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _workers > 1:
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // _workers)))

from hint.data.synthetic import SynthConfig, write_synthetic_dataset  # noqa: E402

# native 60x80 frames, router input 48x64 in tests: every path really resizes
TINY = SynthConfig(episodes=10, image_size=(60, 80), seed=3)


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory):
    """A small synthetic LeRobotDataset v3 written with LeRobot's own writer."""
    root = tmp_path_factory.mktemp("data") / "synth"
    write_synthetic_dataset(root, TINY, progress=False)
    return root


@pytest.fixture(scope="session")
def synth_dataset(synth_root):
    from hint.data.schema import open_dataset

    return open_dataset(synth_root)


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def synth_frames(synth_dataset):
    """The fixture dataset decoded once at a small router resolution."""
    from hint.patterns.dataset import load_router_frames
    from hint.patterns.vocabulary import BIMANUAL

    return load_router_frames(synth_dataset, BIMANUAL, (48, 64), progress=False)
