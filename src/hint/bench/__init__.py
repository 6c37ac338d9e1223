"""HINT-Bench: the paper's long-horizon tasks in MuJoCo, with experts and ground truth.

Importing this package registers the gymnasium ids ``hint/Sorting-v0`` (and the
same under the ``gym_hint/`` namespace that ``lerobot-eval --env.type=hint``
looks up), ``hint/Spelling-v0`` and ``hint/PegInsertion-v0``.
"""

import gymnasium as gym

ENV_IDS = {"Sorting-v0": "sorting", "Spelling-v0": "spelling", "PegInsertion-v0": "peg"}


def register_envs() -> None:
    for name, task in ENV_IDS.items():
        for ns in ("hint", "gym_hint"):
            env_id = f"{ns}/{name}"
            if env_id not in gym.registry:
                gym.register(
                    env_id, entry_point="hint.bench.env:HintBenchEnv", kwargs={"task": task}
                )


register_envs()
