import numpy as np
import pytest
import torch

from hint.bench.lerobot_env import HintBenchEnvConfig


def test_lerobot_makes_the_env_and_the_instruction_reaches_the_policy():
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import preprocess_observation

    assert EnvConfig.get_choice_class("hint") is HintBenchEnvConfig
    cfg = HintBenchEnvConfig(task="Sorting-v0", image_size=48, split="ood", setting="mixed")
    envs = make_env(cfg, n_envs=1)
    vec = envs["hint"][0]
    try:
        obs, _ = vec.reset(seed=[3])
        batch = preprocess_observation(obs)
        assert batch["observation.images.global"].shape == (1, 3, 48, 48)
        assert batch["observation.state"].shape == (1, 14)
        assert batch["observation.effort"].shape == (1, 14)
        # what lerobot-eval's rollout does to fill observation["task"]
        task = list(vec.call("task_description"))
        assert "plate" in task[0]
        action = np.asarray(vec.single_action_space.sample())[None]
        obs, *_ = vec.step(action)
        assert torch.isfinite(preprocess_observation(obs)["observation.state"]).all()
    finally:
        vec.close()


def test_features_follow_the_action_space_and_bad_values_fail():
    assert HintBenchEnvConfig(action_space="ee").features["action"].shape == (10,)
    assert HintBenchEnvConfig().features_map["pixels/left_wrist"] == "observation.images.left_wrist"
    with pytest.raises(ValueError, match="action_space"):
        HintBenchEnvConfig(action_space="torque")
    with pytest.raises(ValueError, match="fps"):
        HintBenchEnvConfig(fps=7)
