"""Attention prior for LeRobot's ``WallXPolicy`` (Wall-OSS: Qwen2.5-VL + flow-matching head).

Two levels, as for pi0.5:

- Vision encoder: in each chosen block of the Qwen2.5-VL vision tower, every patch
  query gets its camera's prior on its keys. The tower packs all images of the
  batch into one sequence (sample-major, camera-minor, as
  ``_prepare_wall_x_image_inputs`` orders them), reorders each image's patches
  into 2x2 merge units and windows (``get_window_index``), and attends per chunk
  of ``cu_seqlens`` (one window, or one whole image in the full-attention blocks).
  The prior is permuted into that token order (``tower_order``) and each chunk's
  slice becomes the additive mask of that chunk's attention call.
- Action decoder: in each chosen LLM layer, the rows of the ``<|action|>`` tokens
  get the pooled prior (2x2 merge -> one value per LLM image token) on the keys of
  the ``<|image_pad|>`` tokens; other rows and keys are untouched.

Token layout, from the policy and the actual ``input_ids`` (not configured):
cameras present in the batch in ``config.image_features`` order (Wall-X drops
missing cameras from the prompt); the patch grid of a view from LeRobot's own
resize (``_wall_x_resize_dimensions``: longest side to ``RESOLUTION``, then
``smart_resize`` to multiples of 28; 96..448 px square cameras -> 252 px -> 18x18
patches, 9x9 LLM tokens; with ``RESOLUTION = 448``, the paper's 32x32 / 16x16);
image tokens where ``input_ids == config.image_token_id``, action queries where
``input_ids == <|action|>``, per sample.

Attention paths:

- Vision: Qwen's ``Qwen2_5_VLVisionAttention.forward`` calls the attention
  function from ``ALL_ATTENTION_FUNCTIONS.get_interface`` once per chunk with
  ``attention_mask=None``. While entered, the adapter puts a thin proxy in front of
  that registry in ``modeling_qwen2_5_vl`` only, whose functions add the chunk's
  bias as the mask for the injected blocks' calls (identified by module) and pass
  every other call through. LeRobot's packed ``varlen`` kernel (CUDA, bf16) takes
  no mask; an injected block with a non-zero prior takes Qwen's native per-chunk
  SDPA path instead (same math), the others keep varlen. Flash/flex are refused.
- LLM: eager (Wall-X requires it); forward pre-hooks on the chosen layers' attention
  modules bias the mask. Training ``forward`` and every step of the inference ODE
  (``predict`` re-runs the whole sequence per Euler step) go through the same path.
"""

from __future__ import annotations

import numpy as np
import torch

from hint.injection.adapters.base import PolicyInjector
from hint.injection.bias import (
    InjectionLayoutError,
    Patch,
    Site,
    biased_mask,
    check_implementation,
    explicit_layers,
    middle_concentrated,
)

# ---------------------------------------------------------------- geometry (pure)


def tower_order(grid_h: int, grid_w: int, merge: int, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Row-major patch index of each token of one image inside the vision tower, and
    the window lengths (tokens).

    The image processor emits patches merge unit by merge unit (units row-major, the
    ``merge x merge`` patches of a unit row-major); the tower then visits units window
    by window (``window`` units a side, windows row-major, units row-major inside,
    windows clipped at the right/bottom edge), as ``get_window_index`` does.
    """
    if grid_h % merge or grid_w % merge:
        raise ValueError(f"patch grid {grid_h}x{grid_w} is not a multiple of the merge {merge}")
    uh, uw = grid_h // merge, grid_w // merge
    patches = np.arange(grid_h * grid_w).reshape(uh, merge, uw, merge)
    patches = patches.transpose(0, 2, 1, 3).reshape(uh * uw, merge * merge)  # unit -> patches
    units = np.arange(uh * uw).reshape(uh, uw)
    windows = [
        units[y : y + window, x : x + window].reshape(-1)
        for y in range(0, uh, window)
        for x in range(0, uw, window)
    ]
    order = np.concatenate(windows)
    lengths = np.array([w.size * merge * merge for w in windows])
    return patches[order].reshape(-1), lengths


def merge_pool(prior: torch.Tensor, grid: tuple[int, int], merge: int) -> torch.Tensor:
    """(B, gh*gw) patch prior -> (B, gh/m * gw/m) LLM-token prior, row-major.

    The mean of a merge unit's patch coverages is exactly the unit's coverage (equal
    areas), so this equals ``patch_prior(mask, grid // merge)``.
    """
    gh, gw = grid
    b = prior.shape[0]
    return prior.reshape(b, gh // merge, merge, gw // merge, merge).mean(dim=(2, 4)).reshape(b, -1)


def default_vision_layers(depth: int) -> tuple[int, ...]:
    """Dense middle block + sparse every 6th (bias.middle_concentrated), as pi0.5's SigLIP
    list comes from; Qwen2.5-VL's 32 blocks -> 6, 12, 17-21, 24, 30."""
    return middle_concentrated(depth)


def default_decoder_layers(depth: int) -> tuple[int, ...]:
    """A dense block of 4 layers around 0.6 * depth and nothing elsewhere, like pi0.5's
    four Gemma layers; a 36-layer Qwen2.5-VL-3B LLM -> 20-23."""
    return middle_concentrated(depth, dense=4, center=0.6, sparse_every=depth + 1)


# ---------------------------------------------------------------- the adapter


class _Layout:
    """Where the tokens of the current policy call are (set by ``preprocess_inputs``).

    ``error`` says why this call's tokens do not fit the adapter's grid; it is raised
    only when a prior is actually applied (an unbiased call runs as usual).
    """

    def __init__(self, cameras, input_ids, image_token_id, action_token_id, n_llm, grids, grid):
        self.cameras = tuple(cameras)
        self.batch = input_ids.shape[0]
        self.image = input_ids == image_token_id  # (B, L)
        self.action = input_ids == action_token_id  # (B, L)
        self.error = None
        want = torch.tensor([1, *grid])
        got = self.image.sum(dim=1)
        if grids is not None and not bool((grids.cpu() == want).all()):
            self.error = (
                f"the vision tower gets image grids {grids.tolist()}, the adapter expects "
                f"{want.tolist()} (are the cameras the size in the policy config?)"
            )
        elif bool((got != len(self.cameras) * n_llm).any()):
            self.error = (
                f"the prompt has {got.tolist()} image tokens per sample; the layout needs "
                f"{len(self.cameras)} cameras x {n_llm} tokens"
            )


class _VisionCall:
    def __init__(self, module, layer: int, cu_seqlens: torch.Tensor, key_bias, biased):
        self.module, self.layer = module, layer
        self.bounds = cu_seqlens.tolist()
        self.key_bias = key_bias  # (N_total,) float32 in tower order
        self.biased = biased  # (N_total,) bool: token belongs to an image with a prior
        self.chunk = 0


class WallXInjector(PolicyInjector):
    """Vision-tower and action-query attention prior for one LeRobot ``WallXPolicy``.

    ``vision_layers`` / ``decoder_layers``: 1-based block / LLM layer numbers; ``None``
    gives the middle-concentrated defaults for the model's depth, ``()`` disables a level.
    Priors are per camera on the view's patch grid (``self.grid``), row-major.
    """

    def __init__(
        self,
        policy,
        vision_layers=None,
        decoder_layers=None,
        alpha: float = 1.0,
        skip_zero: bool = True,
    ):
        from lerobot.policies.wall_x import modeling_wall_x
        from transformers.models.qwen2_5_vl import modeling_qwen2_5_vl

        cfg = policy.config
        self.policy = policy
        model = policy.model
        self.camera_keys = tuple(cfg.image_features)
        visual = model.visual
        vcfg = visual.config
        self.merge = int(vcfg.spatial_merge_size)
        patch = int(vcfg.patch_size)
        sizes = {
            modeling_wall_x._wall_x_resize_dimensions(*feat.shape[-2:])[2:]
            for feat in cfg.image_features.values()
        }
        if len(sizes) != 1:
            raise ValueError(
                f"Wall-X resizes these cameras to different sizes {sorted(sizes)}; the adapter "
                "needs one patch grid for all views"
            )
        self.input_size = sizes.pop()  # (H, W) the tower sees
        self.grid = (self.input_size[0] // patch, self.input_size[1] // patch)
        self.tokens_per_view = self.grid[0] * self.grid[1]
        self.llm_grid = (self.grid[0] // self.merge, self.grid[1] // self.merge)
        self.llm_tokens_per_view = self.llm_grid[0] * self.llm_grid[1]
        window = int(vcfg.window_size) // self.merge // patch
        order, _ = tower_order(*self.grid, self.merge, window)
        self.order = torch.as_tensor(order)

        decoder = model.model
        decoder = decoder.get_base_model() if hasattr(decoder, "get_base_model") else decoder
        llm = decoder.layers
        blocks = visual.blocks
        self.vision_layers = explicit_layers(
            default_vision_layers(len(blocks)) if vision_layers is None else vision_layers,
            len(blocks),
            "Qwen2.5-VL vision tower",
        )
        self.decoder_layers = explicit_layers(
            default_decoder_layers(len(llm)) if decoder_layers is None else decoder_layers,
            len(llm),
            "Wall-X LLM",
        )
        if self.decoder_layers and cfg.prediction_mode != "diffusion":
            raise ValueError(
                "the action-decoder prior needs Wall-X's flow ('diffusion') mode: in 'fast' mode "
                "the actions are generated text tokens, there are no <|action|> queries. Use "
                "decoder_layers=() (vision level only)."
            )
        self.image_token_id = int(model.config.image_token_id)
        self.action_token_id = int(model.action_token_id_set["action_token_id"])
        self._layout: _Layout | None = None
        self._layout_version = 0  # bumped per policy call: keys the bias cache
        self._vision: _VisionCall | None = None
        self._cache_step, self._cache_version, self._cache = None, -1, {}

        sites = [
            Site(llm[m - 1].self_attn, f"wall_x.llm.{m}", self._resolve_decoder)
            for m in self.decoder_layers
        ]
        patches = [Patch(policy, "preprocess_inputs", self._wrap_preprocess)]
        if self.vision_layers:
            patches.append(
                Patch(modeling_qwen2_5_vl, "ALL_ATTENTION_FUNCTIONS", self._wrap_interface)
            )
        for r in self.vision_layers:
            attn = blocks[r - 1].attn
            patches.append(Patch(attn, "forward", self._wrap_vision_forward(attn, r)))
            if hasattr(attn, "_resolve_backend"):  # LeRobot's WallXVisionAttention (varlen)
                patches.append(Patch(attn, "_resolve_backend", self._wrap_backend))
        super().__init__(sites, patches, alpha=alpha, skip_zero=skip_zero)

    def _device(self):
        return next(self.policy.parameters()).device

    # bookkeeping -------------------------------------------------------------
    def _wrap_preprocess(self, original):
        def preprocess_inputs(batch, *args, **kwargs):
            inputs = original(batch, *args, **kwargs)
            cameras = [k for k in self.camera_keys if k in batch]  # Wall-X's img_keys
            self._layout = _Layout(
                cameras,
                inputs["input_ids"],
                self.image_token_id,
                self.action_token_id,
                self.llm_tokens_per_view,
                inputs.get("image_grid_thw"),
                self.grid,
            )
            self._layout_version += 1
            return inputs

        return preprocess_inputs

    def _layout_or_raise(self) -> _Layout:
        if self._layout is None:
            raise InjectionLayoutError(
                "no Wall-X token layout: call the policy (forward / predict_action_chunk / "
                "select_action) inside the injector, which reads it from preprocess_inputs"
            )
        if self._layout.error:
            raise InjectionLayoutError(self._layout.error)
        return self._layout

    def _priors(self, step, layout):
        """(B, n_cams, N) patch priors of the present cameras (alpha applied)."""
        dev = self._device()
        bias = self.view_bias(step, layout.cameras, layout.batch, self.tokens_per_view, dev)
        return bias.view(layout.batch, len(layout.cameras), self.tokens_per_view)

    def _cached(self, name, step, build):
        # the same for every injected layer and ODE step of one policy call: build once
        if self._cache_step is not step or self._cache_version != self._layout_version:
            self._cache_step, self._cache_version, self._cache = step, self._layout_version, {}
        if name not in self._cache:
            self._cache[name] = build()
        return self._cache[name]

    # vision level ------------------------------------------------------------
    def _vision_bias(self, step):
        """(N_total,) key bias in tower order, and which tokens' images have a prior."""
        layout = self._layout_or_raise()
        priors = self._priors(step, layout)  # (B, n_cams, N), images sample-major
        flat = priors.reshape(-1, self.tokens_per_view)
        tower = flat[:, self.order.to(flat.device)]
        has = flat.ne(0).any(dim=1, keepdim=True).expand_as(tower)
        if not self.skip_zero:
            has = torch.ones_like(has)
        return tower.reshape(-1), has.reshape(-1)

    def _vision_active(self) -> bool:
        step = self.engine.active_step
        return step is not None and not self.skip(step)

    def _wrap_vision_forward(self, module, layer):
        def make(original):
            def forward(hidden_states, cu_seqlens, *args, **kwargs):
                if not self._vision_active():
                    return original(hidden_states, cu_seqlens, *args, **kwargs)
                check_implementation(module.config._attn_implementation, f"wall_x.vision.{layer}")
                step = self.engine.active_step
                key_bias, biased = self._cached("vision", step, lambda: self._vision_bias(step))
                if key_bias.shape[0] != hidden_states.shape[0]:
                    raise InjectionLayoutError(
                        f"the vision tower sees {hidden_states.shape[0]} patches; the layout "
                        f"has {key_bias.shape[0]} ({len(self._layout.cameras)} cameras x batch "
                        f"{self._layout.batch} x {self.tokens_per_view})"
                    )
                self._vision = _VisionCall(module, layer, cu_seqlens, key_bias, biased)
                name = f"wall_x.vision.{layer}"
                self.engine.applied[name] = self.engine.applied.get(name, 0) + 1
                try:
                    return original(hidden_states, cu_seqlens, *args, **kwargs)
                finally:
                    self._vision = None

            return forward

        return make

    def _wrap_backend(self, original):
        def resolve(*args, **kwargs):
            # the packed varlen kernel takes no mask: biased blocks use Qwen's SDPA path
            if self._vision_active():
                return "sdpa"
            return original(*args, **kwargs)

        return resolve

    def _wrap_interface(self, registry):
        return _BiasingInterface(registry, self._wrap_attention)

    def _wrap_attention(self, fn, impl):
        def attention(module, query, key, value, attention_mask=None, **kwargs):
            call = self._vision
            if call is None or call.module is not module:
                return fn(module, query, key, value, attention_mask, **kwargs)
            lo, hi = call.bounds[call.chunk], call.bounds[call.chunk + 1]
            call.chunk += 1
            if hi - lo != query.shape[2]:
                raise InjectionLayoutError(
                    f"vision chunk of {query.shape[2]} tokens, cu_seqlens says {hi - lo}"
                )
            if attention_mask is None and not bool(call.biased[lo:hi].any()):
                return fn(module, query, key, value, attention_mask, **kwargs)  # no prior here
            n = hi - lo
            rows = torch.ones(n, dtype=torch.bool, device=query.device)
            mask = biased_mask(attention_mask, call.key_bias[lo:hi][None], rows, n, n)
            if impl == "sdpa":
                mask = mask.to(query.dtype)  # SDPA wants the query dtype
            return fn(module, query, key, value, mask, **kwargs)

        return attention

    # LLM level ---------------------------------------------------------------
    def _decoder_bias(self, step):
        layout = self._layout_or_raise()
        pooled = merge_pool(
            self._priors(step, layout).reshape(-1, self.tokens_per_view), self.grid, self.merge
        ).reshape(layout.batch, -1)  # (B, n_cams * n_llm), cameras in prompt order
        image = layout.image.to(pooled.device)
        bias = torch.zeros(image.shape, dtype=torch.float32, device=pooled.device)
        bias[image] = pooled.reshape(-1)  # row-major over (sample, position) = prompt order
        return bias, layout.action.to(pooled.device)

    def _resolve_decoder(self, step, q_len, k_len, batch):
        if self.skip(step):
            return None
        bias, rows = self._cached("llm", step, lambda: self._decoder_bias(step))
        if (batch, q_len) != tuple(rows.shape) or k_len != q_len:
            raise InjectionLayoutError(
                f"Wall-X LLM attention sees batch {batch}, {q_len} queries, {k_len} keys; the "
                f"prompt has {tuple(rows.shape)} tokens (incremental decoding is not supported)"
            )
        return bias, rows


class _BiasingInterface:
    """``ALL_ATTENTION_FUNCTIONS`` as ``modeling_qwen2_5_vl`` sees it while injecting:
    the same functions, each wrapped to add the vision prior to the injected calls."""

    def __init__(self, inner, wrap):
        self._inner, self._wrap = inner, wrap
        self._wrapped: dict = {}

    def get_interface(self, attn_implementation, default):
        fn = self._inner.get_interface(attn_implementation, default)
        key = (fn, attn_implementation)
        if key not in self._wrapped:
            self._wrapped[key] = self._wrap(fn, attn_implementation or "eager")
        return self._wrapped[key]

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def __getitem__(self, key):
        return self._inner[key]

    def __contains__(self, key):
        return key in self._inner
