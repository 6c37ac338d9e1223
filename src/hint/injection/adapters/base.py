"""What every policy adapter shares: prior normalisation and the engine's life cycle."""

from __future__ import annotations

import contextlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from hint.data.schema import IMAGE_PREFIX
from hint.injection.bias import AttentionBiasEngine, Patch, Site

PRIOR_PREFIX = "hint.prior."  # the per-view prior columns of a rendered dataset


@dataclass(frozen=True)
class StepPriors:
    """One control step's priors: camera feature key -> float32 (1|B, N) tensor."""

    by_camera: dict[str, torch.Tensor]
    alpha: float = 1.0
    zero: bool = True  # no camera has a non-zero entry (or alpha is 0)


def camera_key(name: str) -> str:
    """'global' -> 'observation.images.global'; full feature keys pass through."""
    return name if name.startswith(IMAGE_PREFIX) else IMAGE_PREFIX + name


class PolicyInjector:
    """Attention-prior injection into one policy instance.

    ``with injector:`` installs the hooks once; ``with injector.step(priors):``
    activates one step's priors, given per camera (view name or feature key) as
    arrays of length ``tokens_per_view`` (or (B, tokens_per_view)). Cameras left
    out get zeros. An all-zero step changes nothing (not even rounding).
    """

    camera_keys: tuple[str, ...] = ()
    tokens_per_view: int = 0
    grid: tuple[int, int] = (0, 0)

    def __init__(
        self,
        sites: Sequence[Site],
        patches: Sequence[Patch] = (),
        alpha: float = 1.0,
        skip_zero: bool = True,
    ):
        self.alpha = float(alpha)
        # Skipping all-zero steps keeps bf16 policies bit-identical (the biased mask is
        # float32, which would change the logits' rounding even when adding zeros).
        self.skip_zero = skip_zero
        self.engine = AttentionBiasEngine(sites, patches)

    def __enter__(self):
        self.engine.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.engine.__exit__(*exc)

    @property
    def applied(self) -> dict[str, int]:
        """Site name -> number of attention calls biased in the current/last step."""
        return self.engine.applied

    def _device(self) -> torch.device:
        return torch.device("cpu")

    def make_step(self, priors: Mapping[str, object]) -> StepPriors:
        known = set(self.camera_keys)
        out: dict[str, torch.Tensor] = {}
        for name, value in priors.items():
            key = camera_key(str(name))
            if key not in known:
                raise KeyError(f"prior for '{name}': the policy's cameras are {list(known)}")
            if torch.is_tensor(value):
                t = value.detach().to(self._device(), torch.float32)
            else:
                t = torch.as_tensor(np.asarray(value, dtype=np.float32), device=self._device())
            t = t[None] if t.ndim == 1 else t
            if t.ndim != 2 or t.shape[1] != self.tokens_per_view:
                raise ValueError(
                    f"prior for '{name}' has shape {tuple(t.shape)}; this policy needs "
                    f"({self.tokens_per_view},) or (B, {self.tokens_per_view}) "
                    f"(a {self.grid[0]}x{self.grid[1]} patch grid)"
                )
            if not torch.isfinite(t).all():
                raise ValueError(f"prior for '{name}' has NaN/inf")
            out[key] = t
        zero = self.alpha == 0.0 or all(not bool(t.any()) for t in out.values())
        return StepPriors(out, self.alpha, zero)

    def skip(self, step: StepPriors) -> bool:
        return self.skip_zero and step.zero

    @contextlib.contextmanager
    def step(self, priors: Mapping[str, object]):
        with self.engine.step(self.make_step(priors)):
            yield self

    letterbox: tuple[int, int] | None = None  # the policy's padded input size, if it pads

    def priors_from_masks(
        self,
        masks: Mapping[str, object],
        routed: Sequence[str],
        confidences: Mapping[str, float] | None = None,
    ) -> dict[str, np.ndarray]:
        """Step priors from tracker masks, in this policy's geometry (grid, letterbox).

        ``masks``: view -> bool HxW mask or None; the routing rule of ``view_priors``
        applies (zeros for non-routed views and confidence < 0.5).
        """
        from hint.injection.prior import view_priors

        names = {key.removeprefix(IMAGE_PREFIX) for key in self.camera_keys}
        unknown = [v for v in masks if str(v).removeprefix(IMAGE_PREFIX) not in names]
        if unknown:
            raise KeyError(f"masks for {unknown}: the policy's cameras are {sorted(names)}")
        return view_priors(
            {str(v).removeprefix(IMAGE_PREFIX): m for v, m in masks.items()},
            [str(v).removeprefix(IMAGE_PREFIX) for v in routed],
            confidences,
            grid=self.grid,
            letterbox=self.letterbox,
        )

    def priors_from_batch(self, batch: Mapping[str, object]) -> dict[str, object]:
        """The ``hint.prior.<view>`` columns of a batch (what ``hint data render`` writes)."""
        out = {}
        for key in self.camera_keys:
            col = PRIOR_PREFIX + key.removeprefix(IMAGE_PREFIX)
            if col in batch:
                out[key] = batch[col]
        return out

    @contextlib.contextmanager
    def reading_batches(self, methods=("forward", "predict_action_chunk", "select_action")):
        """Make the policy take each call's priors from its batch (training with HINT).

        Inside, ``policy.forward(batch)`` (and the inference methods) run with the
        step priors found in ``batch['hint.prior.<view>']``; a batch without them runs
        unbiased. Installs the hooks too, so use it instead of ``with injector:``.
        """
        policy = self.policy
        patches = [Patch(policy, name, self._reading(name)) for name in methods]
        with self:
            for p in patches:
                p.apply()
            try:
                yield self
            finally:
                for p in reversed(patches):
                    p.undo()

    def _reading(self, name):
        def make(original):
            def call(batch, *args, **kwargs):
                if self.engine.active_step is not None:  # already inside a step
                    return original(batch, *args, **kwargs)
                with self.step(self.priors_from_batch(batch)):
                    return original(batch, *args, **kwargs)

            call.__name__ = name
            return call

        return make

    @staticmethod
    def view_bias(step: StepPriors, cameras: Sequence[str], batch: int, n: int, device):
        """(B, len(cameras) * n) key bias for image tokens in ``cameras`` order."""
        parts = []
        for key in cameras:
            t = step.by_camera.get(key)
            if t is None:
                parts.append(torch.zeros(batch, n, device=device))
            else:
                if t.shape[0] not in (1, batch):
                    raise ValueError(
                        f"prior for '{key}' has batch {t.shape[0]}, policy batch {batch}"
                    )
                parts.append(t.to(device).expand(batch, n))
        return torch.cat(parts, dim=1) * step.alpha
