"""Pre/post processors of tiny_vla: LeRobot's default steps (rename, batch dim,
device, mean/std normalisation with the dataset stats; unnormalise, to CPU).

The instruction passes through as ``task`` (complementary data) and is embedded
inside the policy, so no tokenizer step is needed."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
    make_default_pre_post_processors,
)

from hint.policies.tiny_vla.configuration_tiny_vla import TinyVLAConfig


def make_tiny_vla_pre_post_processors(
    config: TinyVLAConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
