"""HINT-Bench for LeRobot: an ``EnvConfig`` registered as ``hint``.

    lerobot-eval --env.discover_packages_path=gym_hint \\
        --env.type=hint --env.task=Sorting-v0 --env.split=ood --env.setting=mixed \\
        --policy.path=... --eval.n_episodes=10

LeRobot imports the ``gym_hint`` package (which imports this module) through
``--env.discover_packages_path`` before it parses ``--env.type``; its automatic
third-party discovery only looks at distributions named ``lerobot_env_*``. The instruction reaches the policy as
``observation["task"]``: LeRobot's rollout asks every sub-env for
``task_description``, which HintBenchEnv returns.

Observation keys map to LeRobot features as ``pixels/<view>`` ->
``observation.images.<view>``, ``agent_pos`` -> ``observation.state``,
``effort`` -> ``observation.effort`` and ``ee_pose`` -> ``observation.ee_pose`` (passed through by LeRobot's
``preprocess_observation``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

import hint.bench  # noqa: F401  (registers the gymnasium ids)
from hint.bench.scene import VIEWS

ACTION_DIMS = {"joint": 14, "ee": 10}


@EnvConfig.register_subclass("hint")
@dataclass
class HintBenchEnvConfig(EnvConfig):
    task: str | None = "Sorting-v0"
    fps: int = 10
    split: str = "id"
    setting: str | None = None
    action_space: str = "joint"
    image_size: int = 224
    episode_length: int = 1200
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if self.action_space not in ACTION_DIMS:
            raise ValueError(
                f"env.action_space must be one of {sorted(ACTION_DIMS)}, got {self.action_space!r}"
            )
        if self.fps <= 0 or 500 % self.fps:
            raise ValueError(f"env.fps must divide the 500 Hz physics rate, got {self.fps}")
        s = self.image_size
        self.features = {
            "action": PolicyFeature(
                type=FeatureType.ACTION, shape=(ACTION_DIMS[self.action_space],)
            ),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(14,)),
            "effort": PolicyFeature(type=FeatureType.STATE, shape=(14,)),
            "ee_pose": PolicyFeature(type=FeatureType.STATE, shape=(10,)),
            **{
                f"pixels/{v}": PolicyFeature(type=FeatureType.VISUAL, shape=(s, s, 3))
                for v in VIEWS
            },
        }
        self.features_map = {
            "action": "action",
            "agent_pos": "observation.state",
            "effort": "observation.effort",
            "ee_pose": "observation.ee_pose",
            **{f"pixels/{v}": f"observation.images.{v}" for v in VIEWS},
        }

    @property
    def package_name(self) -> str:
        return "gym_hint"

    @property
    def gym_kwargs(self) -> dict:
        return {
            "split": self.split,
            "setting": self.setting,
            "action_space": self.action_space,
            "image_size": self.image_size,
            "control_hz": float(self.fps),
            "max_steps": self.episode_length,
        }
