"""Attention prior for ``hint.policies.tiny_vla`` (both HINT injection levels).

- **Vision level** (``vision_layers``, 1-based layers of the shared view encoder):
  the encoder runs on (B * V, N, d), sample-major and camera-minor; every patch
  query of view v gets view v's prior on its N keys.
- **Policy level** (``policy_layers``, 1-based layers of the policy transformer):
  keys are ``[lang (L), proprio, view_1 (N), ..., view_V (N), queries (chunk)]``
  (L = 1, or ``language_tokens``); only the ``chunk_size`` action-query rows get the
  token map ``[0 (L + 1), w^1, ..., w^V, 0...]`` (each view's prior on that view's tokens).

The patch grid is ``image_size / patch_size`` (8x8 by default), row-major, the
grid of ``hint data render --grid``; the views are stretched to ``image_size``
(no letterbox), so ``patch_prior(mask, grid)`` is the prior.
"""

from __future__ import annotations

import torch

from hint.injection.adapters.base import PolicyInjector
from hint.injection.bias import InjectionLayoutError, Site, explicit_layers


class TinyVLAInjector(PolicyInjector):
    """Bias tiny_vla's vision self-attention and its action-query rows."""

    def __init__(
        self,
        policy,
        vision_layers=None,
        policy_layers=None,
        alpha: float = 1.0,
        skip_zero: bool = True,
    ):
        cfg = policy.config
        self.policy = policy
        self.camera_keys = tuple(cfg.image_features)
        self.grid = (cfg.grid, cfg.grid)
        self.tokens_per_view = cfg.tokens_per_view
        self.chunk = cfg.chunk_size
        self.n_prefix = cfg.prefix_tokens
        model = policy.model
        vision_layers = cfg.vision_inject_layers if vision_layers is None else vision_layers
        policy_layers = cfg.policy_inject_layers if policy_layers is None else policy_layers
        self.vision_layers = explicit_layers(vision_layers, len(model.vision), "tiny_vla vision")
        self.policy_layers = explicit_layers(policy_layers, len(model.policy), "tiny_vla policy")
        sites = [
            Site(model.vision[i - 1].attn, f"tiny_vla.vision.{i}", self._resolve_vision, "mha")
            for i in self.vision_layers
        ] + [
            Site(model.policy[i - 1].attn, f"tiny_vla.policy.{i}", self._resolve_policy, "mha")
            for i in self.policy_layers
        ]
        super().__init__(sites, alpha=alpha, skip_zero=skip_zero)

    def _device(self):
        return next(self.policy.parameters()).device

    def _resolve_vision(self, step, q_len, k_len, batch):
        n, v = self.tokens_per_view, len(self.camera_keys)
        if k_len != n or batch % v:
            raise InjectionLayoutError(
                f"tiny_vla vision attention sees {batch} x {k_len} tokens; expected B x {v} "
                f"views of {n} ({self.grid[0]}x{self.grid[1]}) patches"
            )
        if self.skip(step):
            return None
        b = batch // v
        bias = self.view_bias(step, self.camera_keys, b, n, self._device()).reshape(b * v, n)
        return bias, torch.ones(q_len, dtype=torch.bool, device=bias.device)

    def _resolve_policy(self, step, q_len, k_len, batch):
        n_vis = len(self.camera_keys) * self.tokens_per_view
        if k_len != self.n_prefix + n_vis + self.chunk or q_len != k_len:
            raise InjectionLayoutError(
                f"tiny_vla policy attention sees {q_len}x{k_len} tokens; expected "
                f"{self.n_prefix} language and proprio + {n_vis} visual + {self.chunk} "
                "action queries"
            )
        if self.skip(step):
            return None
        dev = self._device()
        bias = torch.cat(
            [
                torch.zeros(batch, self.n_prefix, device=dev),
                self.view_bias(step, self.camera_keys, batch, self.tokens_per_view, dev),
                torch.zeros(batch, self.chunk, device=dev),
            ],
            dim=1,
        )
        rows = torch.zeros(q_len, dtype=torch.bool, device=dev)
        rows[-self.chunk :] = True
        return bias, rows
