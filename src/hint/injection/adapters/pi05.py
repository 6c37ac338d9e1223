"""Attention prior for LeRobot's ``PI05Policy`` (PaliGemma + Gemma action expert).

Two levels (paper, "two complementary levels"):

- Vision encoder: in each chosen SigLIP layer, every patch query gets the prior of
  the camera being encoded added on its keys. ``embed_prefix`` encodes the
  cameras one ``embed_image`` call at a time; the adapter tags each call with its
  camera from the image tensor ``_preprocess_images`` produced for it.
- Action decoder: in each chosen Gemma layer, only the action-query rows get the
  token map (routed views' priors at their image tokens, zeros for language and
  action tokens) on their keys.

Token layout, from ``PI05Policy`` itself: ``_preprocess_images`` orders the
cameras present in the batch first (in ``config.image_features`` order) and the
missing ones after them (padded, and masked out of attention); each view gives
``(image_resolution / patch_size)**2`` tokens (256 for 224/14); the language
tokens follow; the suffix is ``chunk_size`` action tokens.

Paths covered:

- training ``forward``: prefix and suffix go through ``compute_layer_complete``,
  which calls ``modeling_gemma.eager_attention_forward`` directly with the
  PaliGemma layer's attention module; the adapter wraps that function for the
  duration of the context and biases the last ``chunk_size`` query rows.
- ``predict_action_chunk`` / ``select_action``: the prefix pass runs the PaliGemma
  layers (no action queries there, left alone) and each denoising step runs the
  expert layers, whose queries are all action tokens (biased through a forward
  pre-hook on the attention module).
"""

from __future__ import annotations

import torch

from hint.injection.adapters.base import PolicyInjector
from hint.injection.bias import (
    InjectionLayoutError,
    Patch,
    Site,
    biased_mask,
    explicit_layers,
)

SIGLIP_LAYERS = (6, 12, 14, 15, 16, 17, 18, 20, 24)  # paper, pi0.5 vision encoder (1-based)
GEMMA_LAYERS = (15, 16, 17, 18)  # paper, pi0.5 policy transformer (1-based)


class PI05Injector(PolicyInjector):
    """Vision-encoder and action-decoder attention prior for one ``PI05Policy``.

    ``vision_layers`` / ``decoder_layers``: 1-based layer numbers (``()`` disables a
    level). The defaults are the paper's and need the full-size model.
    """

    def __init__(
        self,
        policy,
        vision_layers=SIGLIP_LAYERS,
        decoder_layers=GEMMA_LAYERS,
        alpha: float = 1.0,
        skip_zero: bool = True,
    ):
        from transformers.models.gemma import modeling_gemma

        cfg = policy.config
        self.policy = policy
        self.camera_keys = tuple(cfg.image_features)
        pwe = policy.model.paligemma_with_expert
        vcfg = pwe.paligemma.config.vision_config
        side = cfg.image_resolution[0] // vcfg.patch_size
        self.grid = (side, side)
        self.letterbox = tuple(cfg.image_resolution)  # LeRobot pads other sizes to this
        self.tokens_per_view = side * side
        self.chunk_size = cfg.chunk_size
        vision = pwe.paligemma.model.vision_tower.vision_model.encoder.layers
        prefix = pwe.paligemma.model.language_model.layers
        expert = pwe.gemma_expert.model.layers
        self.vision_layers = explicit_layers(vision_layers, len(vision), "SigLIP vision encoder")
        self.decoder_layers = explicit_layers(decoder_layers, len(prefix), "Gemma decoder")
        self._order: tuple[str, ...] = self.camera_keys  # camera order of the current call
        self._images: dict[int, str] = {}  # data_ptr of a preprocessed image -> camera
        self._camera: str | None = None  # camera being encoded by SigLIP
        self._prefix_attn = {id(prefix[m - 1].self_attn): m for m in self.decoder_layers}
        self._cache_step, self._cache = None, {}

        sites = [
            Site(vision[r - 1].self_attn, f"pi05.siglip.{r}", self._resolve_vision)
            for r in self.vision_layers
        ]
        for m in self.decoder_layers:
            # prefix pass: no action queries in PaliGemma's own forward -> left alone
            sites.append(Site(prefix[m - 1].self_attn, f"pi05.prefix.{m}", _no_action_queries))
            sites.append(Site(expert[m - 1].self_attn, f"pi05.expert.{m}", self._resolve_decoder))
        patches = [
            Patch(policy, "_preprocess_images", self._wrap_preprocess),
            Patch(pwe, "embed_image", self._wrap_embed_image),
        ]
        if self.decoder_layers:
            patches.append(Patch(modeling_gemma, "eager_attention_forward", self._wrap_eager))
        super().__init__(sites, patches, alpha=alpha, skip_zero=skip_zero)

    def _device(self):
        return next(self.policy.parameters()).device

    # bookkeeping -------------------------------------------------------------
    def _wrap_preprocess(self, original):
        def preprocess(batch):
            images, masks = original(batch)
            present = [k for k in self.camera_keys if k in batch]
            missing = [k for k in self.camera_keys if k not in batch]
            self._order = tuple(present + missing)
            self._images = {
                img.data_ptr(): key for img, key in zip(images, self._order, strict=True)
            }
            return images, masks

        return preprocess

    def _wrap_embed_image(self, original):
        def embed_image(image):
            self._camera = self._images.get(image.data_ptr())
            try:
                return original(image)
            finally:
                self._camera = None

        return embed_image

    def _wrap_eager(self, original):
        engine = self.engine

        def eager_attention_forward(module, query, key, value, attention_mask, *args, **kwargs):
            # Only the direct call of the joint training pass; module forwards go via hooks.
            layer = self._prefix_attn.get(id(module))
            if (
                layer is not None
                and engine.active_step is not None
                and not engine.in_forward(module)
            ):
                q_len, k_len = query.shape[2], key.shape[2]
                got = self._resolve_joint(engine.active_step, q_len, k_len, query.shape[0])
                if got is not None:
                    name = f"pi05.joint.{layer}"
                    engine.applied[name] = engine.applied.get(name, 0) + 1
                    attention_mask = biased_mask(attention_mask, *got, q_len, k_len)
            return original(module, query, key, value, attention_mask, *args, **kwargs)

        return eager_attention_forward

    # resolvers ---------------------------------------------------------------
    def _resolve_vision(self, step, q_len, k_len, batch):
        if self.skip(step) or self._camera is None:
            return None
        prior = step.by_camera.get(self._camera)
        if prior is None or (self.skip_zero and not bool(prior.any())):
            return None  # this camera is not routed in this step
        if k_len != self.tokens_per_view:
            raise InjectionLayoutError(
                f"SigLIP sees {k_len} tokens, the adapter expects {self.tokens_per_view} "
                f"({self.grid[0]}x{self.grid[1]})"
            )
        dev = self._device()
        bias = self.view_bias(step, [self._camera], batch, self.tokens_per_view, dev)
        return bias, torch.ones(q_len, dtype=torch.bool, device=dev)

    def _key_bias(self, step, k_len, suffix, batch):
        # the same for every injected layer and denoising step of this step: build once
        if self._cache_step is not step:
            self._cache_step, self._cache = step, {}
        key = (self._order, k_len, suffix, batch)
        if key not in self._cache:
            self._cache[key] = self._build_key_bias(step, k_len, suffix, batch)
        return self._cache[key]

    def _build_key_bias(self, step, k_len, suffix, batch):
        n_img = len(self._order) * self.tokens_per_view
        if k_len < n_img + suffix:
            raise InjectionLayoutError(
                f"Gemma attention sees {k_len} keys; the layout needs {len(self._order)} views x "
                f"{self.tokens_per_view} image tokens + language + {suffix} action tokens"
            )
        dev = self._device()
        visual = self.view_bias(step, self._order, batch, self.tokens_per_view, dev)
        return torch.cat([visual, torch.zeros(batch, k_len - n_img, device=dev)], dim=1)

    def _resolve_decoder(self, step, q_len, k_len, batch):
        """Denoising step: the expert's queries are the action tokens."""
        if self.skip(step):
            return None
        if q_len != self.chunk_size:
            raise InjectionLayoutError(
                f"action expert sees {q_len} queries, config.chunk_size is {self.chunk_size}"
            )
        bias = self._key_bias(step, k_len, q_len, batch)
        return bias, torch.ones(q_len, dtype=torch.bool, device=bias.device)

    def _resolve_joint(self, step, q_len, k_len, batch):
        """Training pass: queries = prefix + suffix; the last chunk_size rows are actions."""
        if self.skip(step):
            return None
        bias = self._key_bias(step, k_len, self.chunk_size, batch)
        rows = torch.zeros(q_len, dtype=torch.bool, device=bias.device)
        rows[q_len - self.chunk_size :] = True
        return bias, rows


def _no_action_queries(step, q_len, k_len, batch):
    return None
