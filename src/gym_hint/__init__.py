"""Import shim for LeRobot: ``--env.type=hint`` makes LeRobot import ``gym_hint`` to find
``gym_hint/<task>`` ids. Importing it registers HINT-Bench's environments and the
``hint`` EnvConfig."""

import hint.bench
import hint.bench.lerobot_env  # noqa: F401  (registers EnvConfig "hint")
