"""Semantic attention bias: a head-shared additive bias on keys (paper Eq.
visual_attention_injection and semantic_attention_bias).

    softmax(Z[i, :] + B[i, :]),   B[i, j] = g_layer * w_j   for selected query rows i

The engine knows nothing about a particular policy. An adapter gives it
*sites* (one per injected attention module) and, per step, the priors; a site
turns them into the key bias for the call it sees (which keys are which view's
patches, which query rows are action queries). The bias is added to the
additive attention mask that eager and SDPA attention already add to the
logits, in float32, and only where that mask allows attention, so padding and
causal structure are untouched.

Life cycle::

    with engine:                        # hooks installed once
        with engine.step(priors):       # this control step's priors
            policy.select_action(batch)
    # hooks removed; the policy is exactly as before

Layers are numbered 1..depth as in the paper (pi0.5 SigLIP "6, 12, 14-18, 20,
24", Gemma "15-18").
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch

# Additive-mask values at or below this count as "masked" (covers -inf, finfo.min,
# -1e9 and the -1e4 of fp16 code bases).
MASKED_BELOW = -1e4
SUPPORTED_IMPLEMENTATIONS = ("eager", "sdpa")


class UnsupportedAttentionError(RuntimeError):
    """The attention implementation gives no access to the pre-softmax logits."""


class InjectionLayoutError(ValueError):
    """The tokens an attention call sees do not match the layout the adapter derived."""


# ---------------------------------------------------------------- layer schedules


def explicit_layers(layers: Iterable[int], depth: int, where: str = "model") -> tuple[int, ...]:
    """Validate a 1-based layer list against a depth; sorted, unique."""
    out = tuple(sorted({int(x) for x in layers}))
    bad = [x for x in out if not 1 <= x <= depth]
    if bad:
        raise ValueError(
            f"injection layers {bad} are outside 1..{depth} for the {where} "
            f"({depth} layers; layers are numbered from 1 as in the paper)"
        )
    return out


def middle_concentrated(
    depth: int, dense: int = 5, center: float = 0.6, sparse_every: int = 6
) -> tuple[int, ...]:
    """A dense block of ``dense`` layers around ``center * depth`` plus every
    ``sparse_every``-th layer elsewhere (1-based). For SigLIP's 27 layers this
    gives 6, 12, 14-18, 24; the paper's list adds 20."""
    if depth < 1 or dense < 0 or sparse_every < 1:
        raise ValueError("depth >= 1, dense >= 0 and sparse_every >= 1 are required")
    mid = round(center * depth)
    lo = max(1, min(mid - dense // 2, depth - dense + 1))
    block = set(range(lo, min(lo + dense, depth + 1)))
    sparse = set(range(sparse_every, depth + 1, sparse_every))
    return tuple(sorted(block | sparse))


# ---------------------------------------------------------------- the math


def check_implementation(name: str | None, where: str) -> None:
    impl = name or "eager"
    if impl not in SUPPORTED_IMPLEMENTATIONS:
        raise UnsupportedAttentionError(
            f"{where} uses attn_implementation='{impl}', which computes softmax inside a fused "
            f"kernel and cannot take an additive key bias. Load the model with "
            f"attn_implementation='eager' or 'sdpa' to use the HINT attention prior "
            f"(highlighting alone works with any implementation)."
        )


def allowed_from_mask(mask: torch.Tensor | None, q_len: int, k_len: int) -> torch.Tensor | None:
    """Bool (..., Q, K) where the policy's mask lets a query attend, or None (everything)."""
    if mask is None:
        return None
    if mask.dtype == torch.bool:
        return mask
    return mask > MASKED_BELOW


def biased_mask(
    mask: torch.Tensor | None,
    key_bias: torch.Tensor,
    query_rows: torch.Tensor,
    q_len: int,
    k_len: int,
    causal: bool = False,
) -> torch.Tensor:
    """The additive float32 mask = mask + bias on allowed entries, (B, 1|H, Q|1, K).

    ``key_bias`` (B, K) is shared by all heads; ``query_rows`` (Q,) or (B, Q) bool
    selects the rows that get it (per sample when the action queries sit at different
    positions, e.g. after texts of different lengths). A bool mask (True = attend) becomes 0 / -inf. When every row
    is selected and there is no mask, the result is (B, 1, 1, K) and broadcasts over
    the queries (no Q x K tensor is built).
    """
    if key_bias.ndim != 2 or key_bias.shape[1] != k_len:
        raise InjectionLayoutError(
            f"key bias has shape {tuple(key_bias.shape)}; the attention call has {k_len} keys"
        )
    if query_rows.shape not in ((q_len,), (key_bias.shape[0], q_len)):
        raise InjectionLayoutError(
            f"query rows have shape {tuple(query_rows.shape)}, need ({q_len},) or "
            f"({key_bias.shape[0]}, {q_len})"
        )
    dev = key_bias.device
    bias = key_bias.to(torch.float32)[:, None, None, :]  # (B, 1, 1, K)
    if not bool(query_rows.all()):
        rows = query_rows.to(dev, torch.float32)
        rows = rows[:, None] if rows.ndim == 1 else rows[:, None, :, None]
        bias = bias * rows  # (B, 1, Q, K)
    if mask is None:
        if not causal:
            return bias
        keep = torch.ones(q_len, k_len, dtype=torch.bool, device=dev).tril(k_len - q_len)
        return torch.where(keep, bias, float("-inf"))
    if mask.ndim != 4 or mask.shape[-2:] != (q_len, k_len):
        raise InjectionLayoutError(
            f"attention mask has shape {tuple(mask.shape)}, expected (B, 1|H, {q_len}, {k_len})"
        )
    if mask.dtype == torch.bool:
        return torch.where(mask, bias, float("-inf"))
    base = mask.to(torch.float32)
    return torch.where(base > MASKED_BELOW, base + bias, base)


# ---------------------------------------------------------------- hooks


@dataclass
class Site:
    """One injected attention module.

    ``resolve(step, q_len, k_len, batch)`` returns ``(key_bias (B,K), query_rows (Q,) or (B,Q))``
    for this call, or None to leave it alone. ``kind`` picks how the mask reaches the
    module: ``"hf"`` (transformers attention, ``attention_mask`` argument) or
    ``"mha"`` (``torch.nn.MultiheadAttention``, ``attn_mask``).
    """

    module: torch.nn.Module
    name: str
    resolve: Callable[[Any, int, int, int], tuple[torch.Tensor, torch.Tensor] | None]
    kind: str = "hf"
    causal: bool = False


@dataclass
class Patch:
    """A temporary attribute replacement (a module-level function, a bound method)."""

    owner: Any
    attr: str
    make: Callable[[Callable], Callable]  # original -> replacement
    _had_own: bool = field(default=False, init=False)
    _original: Any = field(default=None, init=False)

    def apply(self) -> None:
        self._had_own = isinstance(self.owner, torch.nn.Module) and self.attr in vars(self.owner)
        self._original = getattr(self.owner, self.attr)
        setattr(self.owner, self.attr, self.make(self._original))

    def undo(self) -> None:
        if isinstance(self.owner, torch.nn.Module) and not self._had_own:
            delattr(self.owner, self.attr)  # back to the class attribute
        else:
            setattr(self.owner, self.attr, self._original)


class AttentionBiasEngine:
    """Installs the sites' pre-hooks (and patches) on enter, removes them on exit."""

    def __init__(self, sites: Sequence[Site], patches: Sequence[Patch] = ()):
        self.sites = list(sites)
        self.patches = list(patches)
        self._handles: list = []
        self._entered = False  # hooks and patches in place (an adapter may have only patches)
        self._step: Any = None
        self._in_forward: set[int] = set()  # modules whose forward is running
        self.applied: dict[str, int] = {}  # site name -> calls biased in this step

    # state ----------------------------------------------------------------
    @property
    def installed(self) -> bool:
        return self._entered

    @property
    def active_step(self) -> Any:
        return self._step

    @contextlib.contextmanager
    def step(self, step: Any):
        """Activate one control step's priors (whatever the adapter's resolvers read)."""
        if not self.installed:
            raise RuntimeError("enter the engine (`with engine:`) before activating a step")
        if self._step is not None:
            raise RuntimeError("a step is already active; steps do not nest")
        self._step = step
        self.applied = {}
        try:
            yield self
        finally:
            self._step = None

    def __enter__(self):
        if self.installed:
            raise RuntimeError("the injection hooks are already installed")
        try:
            for site in self.sites:
                self._handles.append(
                    site.module.register_forward_pre_hook(self._pre_hook(site), with_kwargs=True)
                )
                self._handles.append(
                    site.module.register_forward_hook(self._post_hook(site), always_call=True)
                )
            for p in self.patches:
                p.apply()
        except BaseException:
            self._remove()
            raise
        self._entered = True
        return self

    def __exit__(self, *exc) -> None:
        self._remove()

    def _remove(self) -> None:
        for h in self._handles:
            h.remove()
        self._handles.clear()
        for p in reversed(self.patches):
            if p._original is not None:
                p.undo()
                p._original = None
        self._step = None
        self._in_forward.clear()
        self._entered = False

    # the bias -------------------------------------------------------------
    def bias_for(
        self, site: Site, mask: torch.Tensor | None, q_len: int, k_len: int, batch: int
    ) -> torch.Tensor | None:
        """The new additive mask for one call of ``site``, or None (leave the call alone)."""
        if self._step is None:
            return None
        got = site.resolve(self._step, q_len, k_len, batch)
        if got is None:
            return None
        key_bias, rows = got
        self.applied[site.name] = self.applied.get(site.name, 0) + 1
        return biased_mask(mask, key_bias, rows, q_len, k_len, causal=site.causal)

    def _pre_hook(self, site: Site):
        def hook(module, args, kwargs):
            self._in_forward.add(id(module))
            if self._step is None:
                return None
            if site.kind == "mha":
                return self._mha(site, module, args, kwargs)
            return self._hf(site, module, args, kwargs)

        return hook

    def _post_hook(self, site: Site):
        def hook(module, args, *rest):
            self._in_forward.discard(id(module))

        return hook

    def _hf(self, site, module, args, kwargs):
        config = getattr(module, "config", None)
        impl = getattr(config, "_attn_implementation", None)
        check_implementation(impl, site.name)
        hidden = args[0] if args else kwargs["hidden_states"]
        positional = len(args) > 1
        mask = args[1] if positional else kwargs.get("attention_mask")
        q_len = hidden.shape[1]
        if mask is not None:
            k_len = mask.shape[-1]
        elif kwargs.get("past_key_values") is None:
            k_len = q_len
        else:
            raise InjectionLayoutError(f"{site.name}: no attention mask with a KV cache")
        new = self.bias_for(site, mask, q_len, k_len, hidden.shape[0])
        if new is None:
            return None
        if impl == "sdpa":
            new = new.to(hidden.dtype)  # SDPA wants the query dtype
        if positional:
            return (args[0], new, *args[2:]), kwargs
        return args, {**kwargs, "attention_mask": new}

    def _mha(self, site, module, args, kwargs):
        names = ("query", "key", "value")
        bound = dict(zip(names, args, strict=False)) | kwargs
        query, key = bound["query"], bound["key"]
        if not getattr(module, "batch_first", False):
            q_len, batch, k_len = query.shape[0], query.shape[1], key.shape[0]
        else:
            batch, q_len, k_len = query.shape[0], query.shape[1], key.shape[1]
        old = bound.get("attn_mask")
        if old is not None and old.ndim == 2:
            old = old[None, None]
        elif old is not None:
            old = old.view(batch, module.num_heads, q_len, k_len)
        new = self.bias_for(site, old, q_len, k_len, batch)
        if new is None:
            return None
        if bound.get("key_padding_mask") is not None:
            pad = bound.pop("key_padding_mask")
            pad = pad if pad.dtype == torch.bool else pad <= MASKED_BELOW
            new = new.masked_fill(pad[:, None, None, :], float("-inf"))
        heads = module.num_heads
        new = new.expand(batch, heads, q_len, k_len).reshape(batch * heads, q_len, k_len)
        bound["attn_mask"] = new.to(query.dtype)
        bound.pop("is_causal", None)
        return (), bound

    def in_forward(self, module: torch.nn.Module) -> bool:
        return id(module) in self._in_forward
