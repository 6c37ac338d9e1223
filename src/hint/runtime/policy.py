"""What acts: the action policy behind the agent, as one small Protocol.

``ActionPolicy.act(PolicyInput) -> action`` is called at every control step
with the images the policy should see (highlighted on routed views when the
highlight is on) and, when it has an ``injector``, the step's attention priors
in its own patch geometry. Backends:

- ``LeRobotPolicy``: any LeRobot ``PreTrainedPolicy`` with its pre/post
  processors (``from_pretrained(path)`` loads a checkpoint folder written by
  ``lerobot-train``); the attention prior goes through
  ``hint.injection.train.attach`` (pi05, act, and whatever adapters exist).
- ``ExpertPolicy``: HINT-Bench's privileged scripted expert. It ignores the
  images, so it measures the loop and the judge, not intent-following.

``temporal_ensemble`` (ACT's temporal ensembling, for chunking policies with
relative actions): re-plan every step and execute, for the current step, the
weighted mean of what every still-live chunk predicted for it.
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hint.types import View


@dataclass(frozen=True, eq=False)
class PolicyInput:
    images: Mapping[View, np.ndarray]  # view -> uint8 HxWx3, as the policy should see them
    state: np.ndarray  # proprioception (S,)
    task: str  # the instruction
    priors: Mapping[str, np.ndarray] | None = None  # view -> prior in the policy's grid
    extras: Mapping[str, Any] = field(default_factory=dict)


def ensemble_weights(n: int, coeff: float) -> np.ndarray:
    """ACT's weights for ``n`` predictions of one step, oldest first: exp(-coeff * i),
    normalised (coeff > 0 favours the older, longer-considered plans; 0 is a plain mean)."""
    w = np.exp(-coeff * np.arange(n, dtype=np.float64))
    return w / w.sum()


def temporal_ensemble(
    preds: np.ndarray, coeff: float, angle_dims: Sequence[int] = ()
) -> np.ndarray:
    """(n, A) absolute predictions of the same step, oldest first -> (A,) their weighted
    mean; ``angle_dims`` (yaw) are averaged on the circle, so -pi and pi do not cancel."""
    preds = np.asarray(preds, np.float64)
    if preds.ndim != 2 or len(preds) == 0:
        raise ValueError(f"temporal_ensemble needs (n >= 1, A) predictions, got {preds.shape}")
    w = ensemble_weights(len(preds), coeff)
    out = w @ preds
    for d in angle_dims:
        out[d] = np.arctan2(w @ np.sin(preds[:, d]), w @ np.cos(preds[:, d]))
    return out.astype(np.float32)


def _yaw_dims(config) -> list[int]:
    """The action dims that are angles (yaw) of a relative-action tiny_vla, by the names
    its processors wrap them by."""
    from hint.policies.tiny_vla.processor_tiny_vla import action_names, yaw_dims

    return yaw_dims(action_names(config))


class ActionPolicy(Protocol):
    name: str
    injector: Any  # a hint.injection PolicyInjector, or None: no attention prior possible
    device: str

    def reset(self) -> None: ...

    def act(self, inp: PolicyInput) -> np.ndarray: ...


class ExpertPolicy:
    """The scripted expert of a live ``HintBenchEnv`` (privileged: reads the simulator)."""

    name = "expert"
    injector = None
    device = "cpu"

    def __init__(self, env, action_space: str | None = None):
        self.env = env
        self.kind = action_space or env.action_kind
        self._expert = None

    def reset(self) -> None:
        from hint.bench.expert import ScriptedExpert

        self._expert = ScriptedExpert(self.env.scene, self.env.variant, dt=self.env.dt)

    def act(self, inp: PolicyInput) -> np.ndarray:
        if self._expert is None:
            raise RuntimeError("ExpertPolicy.reset() must be called after env.reset()")
        step = self._expert.step()
        return step.action if self.kind == "joint" else step.ee_action


class LeRobotPolicy:
    """A LeRobot policy: env-style inputs -> preprocessor -> select_action -> postprocessor."""

    def __init__(
        self,
        policy,
        preprocessor,
        postprocessor,
        injector=None,
        name: str | None = None,
        temporal_ensemble: float | None = None,
    ):
        self.policy = policy.eval()
        self.preprocessor, self.postprocessor = preprocessor, postprocessor
        self.injector = injector
        self.name = name or getattr(policy, "name", type(policy).__name__)
        self.device = str(next(policy.parameters()).device)
        self._stack = contextlib.ExitStack()
        if injector is not None:
            self._stack.enter_context(injector)  # hooks installed once, for the whole run
        self.image_keys = tuple(policy.config.image_features)
        # inputs besides the cameras and the state (e.g. observation.ee_pose): from extras
        self.extra_keys = tuple(
            k
            for k in policy.config.input_features
            if k not in self.image_keys and k != "observation.state"
        )
        # what the policy's actions are, when its config says (tiny_vla: "joint" or "ee");
        # None for LeRobot policies that do not record it
        self.action_space = getattr(policy.config, "action_space", None)
        # relative actions (tiny_vla): execute several actions of each chunk, post-processed
        # once, so that all of them stay offsets from the pose the chunk was planned from
        self.chunk_steps = (
            int(policy.config.relative_action_steps)
            if getattr(policy.config, "relative_actions", False)
            else None
        )
        self._chunk: deque = deque()
        # temporal ensembling: re-plan every step, keep every chunk (absolute actions) with
        # the step it was planned at, execute the weighted mean of their predictions for now
        if temporal_ensemble is not None:
            if self.chunk_steps is None:
                raise ValueError(
                    "temporal_ensemble needs a chunking policy with relative actions "
                    "(tiny_vla trained with --relative-actions); this policy re-plans itself"
                )
            if not temporal_ensemble >= 0:
                raise ValueError(f"temporal_ensemble must be >= 0, got {temporal_ensemble}")
        self.temporal_ensemble = temporal_ensemble
        self._angle_dims = _yaw_dims(policy.config) if temporal_ensemble is not None else []
        self._plans: deque = deque()  # (step planned at, (chunk_size, A) absolute actions)
        self._step = 0

    @property
    def highlight_style(self):
        """The highlight its training images had. tiny_vla records it in its config (one
        without the record was trained before 2026-12-18, on the fixed 3 px contour); other
        policies (lerobot-train) record nothing, and get `hint data render`'s default."""
        from hint.injection.highlight import FIXED_CONTOUR_STYLE, HighlightStyle

        cfg = self.policy.config
        if not hasattr(cfg, "highlight_style"):
            return HighlightStyle()
        d = cfg.highlight_style
        return FIXED_CONTOUR_STYLE if d is None else HighlightStyle.from_dict(d)

    @classmethod
    def from_pretrained(cls, path: str, device: str = "cpu", attention: bool = True, **kw):
        """Load a ``lerobot-train`` checkpoint folder (``.../pretrained_model``)."""
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        import hint.policies.tiny_vla  # noqa: F401  registers the "tiny_vla" config type

        try:
            cfg = PreTrainedConfig.from_pretrained(path)
        except (OSError, FileNotFoundError) as e:
            raise FileNotFoundError(
                f"no LeRobot policy at {path!r} ({e}); pass the checkpoint's pretrained_model "
                "folder (config.json + model.safetensors)"
            ) from e
        cfg.device = device
        policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
        pre, post = make_pre_post_processors(
            cfg,
            pretrained_path=path,
            preprocessor_overrides={"device_processor": {"device": device}},
        )
        injector = None
        if attention:
            from hint.injection.train import attach

            try:
                injector = attach(policy)
            except ValueError:  # no adapter for this policy type: highlight only
                injector = None
        return cls(policy, pre, post, injector=injector, name=f"{cfg.type}:{path}", **kw)

    def close(self) -> None:
        self._stack.close()

    def reset(self) -> None:
        self.policy.reset()
        self._chunk.clear()
        self._plans.clear()
        self._step = 0

    def batch(self, inp: PolicyInput) -> dict:
        import torch

        batch: dict[str, Any] = {}
        for key in self.image_keys:
            view = key.removeprefix("observation.images.")
            if view not in inp.images:
                raise KeyError(
                    f"the policy needs camera '{key}' but the observation has views "
                    f"{sorted(map(str, inp.images))}"
                )
            img = torch.from_numpy(np.ascontiguousarray(inp.images[view]))
            batch[key] = img.permute(2, 0, 1)[None].float().div_(255.0)
        batch["observation.state"] = torch.from_numpy(np.asarray(inp.state, np.float32))[None]
        for key in self.extra_keys:
            if key not in inp.extras:
                raise KeyError(
                    f"the policy needs '{key}' but the observation has none (extras: "
                    f"{sorted(inp.extras)}); HINT-Bench envs give it as '{key.split('.')[-1]}'"
                )
            batch[key] = torch.from_numpy(np.asarray(inp.extras[key], np.float32))[None]
        batch["task"] = [inp.task]
        return batch

    def act(self, inp: PolicyInput) -> np.ndarray:
        if self.temporal_ensemble is not None:
            return self._act_ensembled(inp)
        if self.chunk_steps is not None and self._chunk:
            return self._chunk.popleft()
        plan = self.policy.select_action if self.chunk_steps is None else self._plan
        action = self._infer(inp, plan)
        if self.chunk_steps is None:
            return action.reshape(-1)
        self._chunk.extend(action[0])  # (steps, A): the postprocessor saw this frame's pose
        return self._chunk.popleft()

    def _act_ensembled(self, inp: PolicyInput) -> np.ndarray:
        chunk = self._infer(inp, self.policy.predict_action_chunk)[0]  # (chunk_size, A)
        self._plans.append((self._step, chunk))
        while self._step - self._plans[0][0] >= len(self._plans[0][1]):
            self._plans.popleft()  # that chunk predicted nothing for this step
        preds = np.stack([c[self._step - t] for t, c in self._plans])  # oldest first
        self._step += 1
        return temporal_ensemble(preds, self.temporal_ensemble, self._angle_dims)

    def _infer(self, inp: PolicyInput, plan) -> np.ndarray:
        """One forward pass through pre-processor, ``plan`` and post-processor (numpy out)."""
        import torch

        batch = self.preprocessor(self.batch(inp))
        with torch.inference_mode():
            if self.injector is not None and inp.priors is not None:
                with self.injector.step(inp.priors):
                    action = plan(batch)
            else:
                action = plan(batch)
        return self.postprocessor(action).detach().cpu().numpy().astype(np.float32)

    def _plan(self, batch):
        return self.policy.predict_action_chunk(batch)[:, : self.chunk_steps]
