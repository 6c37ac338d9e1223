"""The closed loop: ``HintAgent`` and what it is built from.

- ``agent``: ``HintAgent``, ``AgentConfig`` (ablations), ``StepRecord``.
- ``policy``: the ``ActionPolicy`` Protocol; ``LeRobotPolicy``, ``ExpertPolicy``.
- ``router``: ``OraclePatternRouter`` (HINT-Bench ground truth); the learned
  router is ``hint.patterns.online.OnlinePatternRouter``.
- ``timing``: per-module step clock (CUDA-synchronised on GPU).
- ``worker``: asynchronous reasoning (grounding off the control loop).
"""

from hint.runtime.agent import ABLATIONS, AgentConfig, HintAgent, StepRecord
from hint.runtime.policy import ActionPolicy, ExpertPolicy, LeRobotPolicy, PolicyInput

__all__ = [
    "ABLATIONS",
    "ActionPolicy",
    "AgentConfig",
    "ExpertPolicy",
    "HintAgent",
    "LeRobotPolicy",
    "PolicyInput",
    "StepRecord",
]
