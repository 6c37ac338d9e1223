"""Attention prior for LeRobot's ``ACTPolicy``.

ACT's decoder queries are all action queries (one per chunk step). In each chosen
decoder layer, the cross-attention ``multihead_attn`` (``nn.MultiheadAttention``)
attends to the encoder output, whose tokens are laid out as::

    [latent, (robot state), (env state), cam_1 feature map (h*w), cam_2 ..., ]

in ``config.image_features`` order. The prior of a camera is its mask's patch
coverage on the ResNet feature grid (stride 32, or 16 with
``replace_final_stride_with_dilation``), row-major, matching the flattening
``(h w)`` in ``ACT.forward``.
"""

from __future__ import annotations

import math

import torch

from hint.injection.adapters.base import PolicyInjector
from hint.injection.bias import InjectionLayoutError, Site, explicit_layers


def feature_grid(height: int, width: int, dilation: bool = False) -> tuple[int, int]:
    """ResNet feature-map size: each stride-2 stage (conv1, maxpool, layer2-4) ceils h/2."""
    stages = 4 if dilation else 5
    h, w = height, width
    for _ in range(stages):
        h, w = math.ceil(h / 2), math.ceil(w / 2)
    return h, w


class ACTInjector(PolicyInjector):
    """Bias ACT's decoder cross-attention (action queries -> image feature tokens)."""

    def __init__(self, policy, layers=None, alpha: float = 1.0, skip_zero: bool = True):
        cfg = policy.config
        if not cfg.image_features:
            raise ValueError("this ACT policy has no image features to bias")
        self.policy = policy
        self.camera_keys = tuple(cfg.image_features)
        shapes = {tuple(f.shape[-2:]) for f in cfg.image_features.values()}
        if len(shapes) != 1:
            raise ValueError(f"ACT cameras have different sizes {shapes}; the adapter needs one")
        (h, w) = shapes.pop()
        self.grid = feature_grid(h, w, bool(cfg.replace_final_stride_with_dilation))
        self.tokens_per_view = self.grid[0] * self.grid[1]
        self.n_nonvisual = 1 + bool(cfg.robot_state_feature) + bool(cfg.env_state_feature)
        depth = len(policy.model.decoder.layers)
        self.layers = explicit_layers(
            range(1, depth + 1) if layers is None else layers, depth, "ACT decoder"
        )
        sites = [
            Site(
                policy.model.decoder.layers[i - 1].multihead_attn,
                f"act.decoder.{i}.cross_attn",
                self._resolve,
                kind="mha",
            )
            for i in self.layers
        ]
        super().__init__(sites, alpha=alpha, skip_zero=skip_zero)

    def _device(self):
        return next(self.policy.parameters()).device

    def _resolve(self, step, q_len, k_len, batch):
        n_img = len(self.camera_keys) * self.tokens_per_view
        if k_len != self.n_nonvisual + n_img:
            raise InjectionLayoutError(
                f"ACT cross-attention sees {k_len} keys; expected {self.n_nonvisual} non-visual + "
                f"{len(self.camera_keys)} cameras x {self.tokens_per_view} ({self.grid}) tokens. "
                "Are the images the size in the policy config?"
            )
        if self.skip(step):
            return None
        dev = self._device()
        bias = torch.cat(
            [
                torch.zeros(batch, self.n_nonvisual, device=dev),
                self.view_bias(step, self.camera_keys, batch, self.tokens_per_view, dev),
            ],
            dim=1,
        )
        return bias, torch.ones(q_len, dtype=torch.bool, device=dev)
