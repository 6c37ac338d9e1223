"""Pre/post processors of tiny_vla: LeRobot's default steps (rename, batch dim,
device, mean/std normalisation with the dataset stats; unnormalise, to CPU).

The instruction passes through as ``task`` (complementary data) and is embedded
inside the policy, so no tokenizer step is needed.

With ``relative_actions`` (``ee`` actions only), the pipelines are openpi's
raw -> relative -> normalise -> model -> unnormalise -> absolute: before
normalisation every action of the chunk becomes an offset from the measured end
effector (``observation.ee_pose``) of the frame the chunk is predicted from
(x, y, z and yaw; the gripper opening stays absolute), and after unnormalisation
LeRobot's ``AbsoluteActionsProcessorStep`` adds that pose back. Why: an absolute
world target needs the arm's position, which the policy would have to learn from
joint angles (forward kinematics) to the centimetre; an offset is what the wrist
camera shows directly, and it is small exactly where precision matters, just
before the grasp.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from lerobot.lerobot_types import TransitionKey
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    make_default_pre_post_processors,
)
from lerobot.processor.factory import (
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)
from lerobot.processor.relative_action_processor import (
    AbsoluteActionsProcessorStep,
    RelativeActionsProcessorStep,
    to_relative_actions,
)

from hint.data.schema import EE_FIELDS, EE_POSE_KEY, ee_action_names
from hint.policies.tiny_vla.configuration_tiny_vla import TinyVLAConfig

ABSOLUTE_FIELDS = ("gripper",)  # an opening command, not a displacement


def relative_mask(names: Sequence[str]) -> list[bool]:
    """Which action dims become offsets (all but the gripper openings)."""
    return [not any(n.endswith(f) for f in ABSOLUTE_FIELDS) for n in names]


def yaw_dims(names: Sequence[str]) -> list[int]:
    """Which action dims are angles (each arm's yaw): the ones wrapped, and scored
    modulo half a turn with ``symmetric_gripper``."""
    return [i for i, n in enumerate(names) if n.endswith("yaw")]


def wrap_angle(x: torch.Tensor) -> torch.Tensor:
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


def to_ee_offsets(actions: torch.Tensor, ee_pose: torch.Tensor, names: Sequence[str]):
    """(B, T, A) or (B, A) absolute ee actions -> offsets from ``ee_pose`` (B, A); yaw
    offsets wrapped to [-pi, pi) (the env wraps the absolute yaw it gets back)."""
    out = to_relative_actions(actions, ee_pose, relative_mask(names))
    yaw = yaw_dims(names)
    out[..., yaw] = wrap_angle(out[..., yaw])
    return out


@ProcessorStepRegistry.register("hint_ee_relative_actions")
@dataclass
class EEPoseRelativeActionsStep(RelativeActionsProcessorStep):
    """LeRobot's relative-actions step, referenced to ``observation.ee_pose`` instead of
    ``observation.state`` (the joint angles), with yaw offsets wrapped.

    A subclass so that LeRobot's loader reconnects its ``AbsoluteActionsProcessorStep``
    to it after ``from_pretrained``. The cached reference is the latest ee pose, so on
    LeRobot's ``select_action`` path the policy re-plans every step (``n_action_steps`` 1,
    checked by the config); hint's ``LeRobotPolicy`` post-processes a whole chunk at once
    instead and executes ``relative_action_steps`` of it.
    """

    def __call__(self, transition):
        obs = transition.get(TransitionKey.OBSERVATION) or {}
        ref = obs.get(EE_POSE_KEY)
        if ref is None:
            raise KeyError(
                f"tiny_vla with relative actions needs '{EE_POSE_KEY}' in every observation "
                "(HINT-Bench envs and datasets from `hint bench collect` have it)"
            )
        self._last_state = ref
        action = transition.get(TransitionKey.ACTION)
        if not self.enabled or action is None:
            return transition
        out = transition.copy()
        out[TransitionKey.ACTION] = to_ee_offsets(action, ref, self.action_names)
        return out

    def _build_mask(self, action_dim: int) -> list[bool]:
        return relative_mask(self.action_names)[:action_dim]


def action_names(config: TinyVLAConfig) -> list[str]:
    """The ee action dims' names (what the relative mask and the yaw wrap go by)."""
    n_arms = config.action_feature.shape[0] // len(EE_FIELDS)
    return ee_action_names(("left", "right") if n_arms == 2 else [f"arm{i}" for i in range(n_arms)])


def make_tiny_vla_pre_post_processors(
    config: TinyVLAConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    if not config.relative_actions:
        return make_default_pre_post_processors(
            config, dataset_stats, normalizer_device=config.device
        )
    s = make_default_policy_processor_steps(config, dataset_stats, normalizer_device=config.device)
    relative = EEPoseRelativeActionsStep(enabled=True, action_names=action_names(config))
    return make_policy_processor_pipelines(
        input_steps=[s.rename_observations, s.add_batch_dim, relative, s.to_device, s.normalize],
        output_steps=[
            s.unnormalize,
            AbsoluteActionsProcessorStep(enabled=True, relative_step=relative),
            s.to_cpu,
        ],
    )
