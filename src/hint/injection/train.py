"""Fine-tune a LeRobot policy with the HINT prior active in its forward pass.

The data side is ``hint data render``: highlighted images and
``hint.prior.<view>`` columns. The policy side is an injector in
"reading batches" mode: every ``policy.forward(batch)`` runs with the priors of
that batch. ``train_policy`` runs LeRobot's own ``lerobot-train`` with both in
place (``hint train-policy``), changing two things only:

- the policy ``make_policy`` returns gets an injector (``attach``), entered for
  the whole run;
- the preprocessor is wrapped so that the ``hint.prior.*`` columns reach the
  policy: LeRobot's batch -> transition conversion keeps only ``observation.*``,
  ``action``, ``*_is_pad`` and a fixed list of metadata keys, and would drop them.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from hint.injection.adapters.base import PRIOR_PREFIX, PolicyInjector


@dataclass(frozen=True)
class InjectionOptions:
    vision_layers: tuple[int, ...] | None = None  # None: the adapter's default (pi05: the paper's)
    decoder_layers: tuple[int, ...] | None = None
    alpha: float = 1.0


def attach(policy, opts: InjectionOptions | None = None) -> PolicyInjector:
    """The injector for a LeRobot policy instance (pi05, wall_x, act or tiny_vla)."""
    opts = opts or InjectionOptions()
    name = getattr(policy, "name", type(policy).__name__)
    if name == "pi05":
        from hint.injection.adapters.pi05 import GEMMA_LAYERS, SIGLIP_LAYERS, PI05Injector

        return PI05Injector(
            policy,
            vision_layers=SIGLIP_LAYERS if opts.vision_layers is None else opts.vision_layers,
            decoder_layers=GEMMA_LAYERS if opts.decoder_layers is None else opts.decoder_layers,
            alpha=opts.alpha,
        )
    if name == "wall_x":
        from hint.injection.adapters.wall_x import WallXInjector

        return WallXInjector(
            policy,
            vision_layers=opts.vision_layers,  # None: middle-concentrated for the model's depth
            decoder_layers=opts.decoder_layers,
            alpha=opts.alpha,
        )
    if name == "act":
        from hint.injection.adapters.act import ACTInjector

        if opts.vision_layers:
            raise ValueError("ACT has no vision transformer to inject into (ResNet backbone)")
        return ACTInjector(policy, layers=opts.decoder_layers, alpha=opts.alpha)
    if name == "tiny_vla":
        from hint.injection.adapters.tiny_vla import TinyVLAInjector

        return TinyVLAInjector(
            policy,
            vision_layers=opts.vision_layers,  # None: the config's vision_inject_layers
            policy_layers=opts.decoder_layers,  # None: the config's policy_inject_layers
            alpha=opts.alpha,
        )
    raise ValueError(
        f"no attention-prior adapter for policy type '{name}' (have: pi05, wall_x, act, tiny_vla). "
        "Any LeRobot "
        "policy can still train on highlighted images: `hint data render --highlight`."
    )


class KeepPriorColumns:
    """A preprocessor wrapper that carries ``hint.prior.*`` columns past the pipeline."""

    def __init__(self, preprocessor):
        self._inner = preprocessor

    def __call__(self, batch):
        priors = {k: v for k, v in batch.items() if k.startswith(PRIOR_PREFIX)}
        out = self._inner(batch)
        out.update(priors)  # the injector moves them to the policy's device
        return out

    def __getattr__(self, name):
        return getattr(self._inner, name)


def train_policy(lerobot_args: Sequence[str], opts: InjectionOptions | None = None) -> list:
    """Run ``lerobot-train`` (same arguments) with the prior active; returns the injectors."""
    import lerobot.scripts.lerobot_train as lt

    import hint.policies.tiny_vla  # noqa: F401  so --policy.type=tiny_vla parses too

    injectors: list[PolicyInjector] = []
    original_make_policy = lt.make_policy
    original_make_processors = lt.make_pre_post_processors

    with contextlib.ExitStack() as stack:

        def make_policy(*args, **kwargs):
            policy = original_make_policy(*args, **kwargs)
            injector = attach(policy, opts)
            stack.enter_context(injector.reading_batches(methods=("forward",)))
            injectors.append(injector)
            return policy

        def make_pre_post_processors(*args, **kwargs):
            pre, post = original_make_processors(*args, **kwargs)
            return KeepPriorColumns(pre), post

        argv = sys.argv
        lt.make_policy, lt.make_pre_post_processors = make_policy, make_pre_post_processors
        sys.argv = ["lerobot-train", *lerobot_args]
        try:
            lt.main()
        finally:
            sys.argv = argv
            lt.make_policy, lt.make_pre_post_processors = (
                original_make_policy,
                original_make_processors,
            )
    return injectors
