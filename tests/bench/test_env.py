import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hint.bench  # noqa: F401  (registers the ids)
from hint.bench.env import HintBenchEnv


@pytest.fixture(scope="module")
def env():
    e = HintBenchEnv(task="sorting", image_size=64)
    yield e
    e.close()


def test_check_env_and_observation(env):
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=5)
    assert set(obs["pixels"]) == {"global", "left_wrist", "right_wrist"}
    assert obs["pixels"]["global"].shape == (64, 64, 3)
    assert obs["agent_pos"].shape == (14,) and obs["effort"].shape == (14,)
    assert "basket" in obs["task"] and info["hint_variant"]["seed"] == 5
    assert env.render().shape == (64, 192, 3)


def test_reset_is_deterministic(env):
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    np.testing.assert_array_equal(a["pixels"]["global"], b["pixels"]["global"])
    assert a["task"] == b["task"]


def test_registered_ids_and_ee_action_space():
    e = gym.make("hint/Sorting-v0", split="ood", setting="mixed", action_space="ee", image_size=48)
    for env_id, name in [
        ("gym_hint/Sorting-v0", "sorting"),
        ("hint/Spelling-v0", "spelling"),
        ("hint/PegInsertion-v0", "peg"),
    ]:
        assert gym.make(env_id, image_size=48).unwrapped.task_spec.name == name
    e.reset(seed=0)
    u = e.unwrapped
    target = np.array([-0.2, 0.5, 0.15, 0.0, 1.0, 0.25, 0.5, 0.22, 0.0, 1.0], np.float32)
    for _ in range(15):
        obs, _, _, _, info = e.step(target)
    assert np.linalg.norm(u.scene.ee_pose("left")[0] - target[:3]) < 0.015
    assert info["is_success"] is False
    # ee_pose is the measured end effector in the action's layout: where the target took it
    assert obs["ee_pose"].shape == (10,) and obs["ee_pose"] in u.observation_space["ee_pose"]
    np.testing.assert_allclose(
        obs["ee_pose"][[0, 1, 2, 5, 6, 7]], target[[0, 1, 2, 5, 6, 7]], atol=0.015
    )
    np.testing.assert_allclose(obs["ee_pose"][[3, 8]], 0.0, atol=0.03)  # yaw
    np.testing.assert_allclose(obs["ee_pose"][[4, 9]], 1.0, atol=0.05)  # open grippers
    # yaw is an angle: a target 2 pi round (a policy adding an offset) is the same target
    turned = target.copy()
    turned[3] = 0.3 + 2 * np.pi
    for _ in range(15):
        obs, *_ = e.step(turned)
    assert obs["ee_pose"][3] == pytest.approx(0.3, abs=0.03)
    with pytest.raises(ValueError, match="shape"):
        e.step(np.zeros(14, np.float32))
    with pytest.raises(ValueError, match="NaN"):
        e.step(np.full(10, np.nan, np.float32))
    e.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"task": "juggling"}, "unknown HINT-Bench task"),
        ({"split": "val"}, "split must be one of"),
        ({"setting": "hard"}, "setting must be one of"),
        ({"action_space": "torque"}, "action_space must be one of"),
        ({"image_size": 4}, "image_size"),
        ({"control_hz": 7.0}, "control_hz"),
    ],
)
def test_bad_kwargs_are_explained(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HintBenchEnv(**kwargs)
