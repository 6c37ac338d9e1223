"""On-policy recovery data: a learned policy drives, then the expert takes over.

Recovery noise (``hint.bench.action_noise``) shows the policy states beside the
expert's path; a cloned policy in closed loop drifts further and into states of
its own (hovering a centimetre off an item, closing beside it, carrying the
wrong item). DAgger's answer is to label the states the policy itself reaches.
The scripted expert plans from the arms' measured poses and the objects' poses,
so it can be started anywhere: ``Takeover`` lets a policy checkpoint drive each
episode for a random number of control steps, then a fresh ``ScriptedExpert``
finishes what is left of the plan (``hint.bench.expert.resume_plan``) and only
its frames are recorded, so every label is the expert's. The policy's steps are
not recorded (they have no expert label).

By default one switch per episode, at a step drawn uniformly from ``steps``
(seeded by the episode seed, so a rerun visits the same states). After a switch
the expert is back on its own path within about a second, so one switch gives
few off-path labels. ``switches=N`` alternates: the policy drives, the expert
records ``expert_steps`` (drawn) steps, the policy drives again from there, ...,
and after the N-th drive the expert finishes the task. Each expert segment is
its own dataset episode, so no action chunk reaches across the policy's
unrecorded steps (the chunk's tail is padded and masked at a segment's end).

The policy runs without HINT's interface (raw images, the episode instruction):
the base policy's states, which are the ones a base and a HINT policy trained
on these episodes must both recover from.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Takeover:
    policy: str | None = None  # a LeRobot checkpoint (pretrained_model folder); None: off
    steps: tuple[int, int] = (10, 150)  # the policy drives for lo..hi control steps
    switches: int = 1  # policy drives per episode; the expert finishes after the last
    expert_steps: tuple[int, int] = (20, 60)  # recorded expert steps between two drives

    def __post_init__(self) -> None:
        for name in ("steps", "expert_steps"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"takeover {name} must satisfy 0 <= lo <= hi, got {(lo, hi)}")
        if self.expert_steps[0] < 1:
            raise ValueError("takeover expert_steps must record at least 1 step (lo >= 1)")
        if self.switches < 1:
            raise ValueError(f"takeover switches must be >= 1, got {self.switches}")
        if self.policy is not None and not Path(self.policy).is_dir():
            raise FileNotFoundError(
                f"takeover policy {self.policy!r} is not a folder; pass a checkpoint's "
                "pretrained_model folder (config.json + model.safetensors)"
            )

    @property
    def enabled(self) -> bool:
        return self.policy is not None

    def schedule(self, seed: int) -> list[tuple[int, int | None]]:
        """The episode of ``seed`` (reproducible): per switch, (steps the policy drives,
        expert steps recorded after it); None for the last: the expert finishes."""
        rng = np.random.default_rng([seed, 0x7A4E])
        out: list[tuple[int, int | None]] = []
        (lo, hi), (elo, ehi) = self.steps, self.expert_steps
        for k in range(self.switches):
            drive = int(rng.integers(lo, hi + 1))
            last = k == self.switches - 1
            out.append((drive, None if last else int(rng.integers(elo, ehi + 1))))
        return out

    def switch_step(self, seed: int) -> int:
        """How many steps the policy drives first in the episode of ``seed``."""
        return self.schedule(seed)[0][0]

    @staticmethod
    def same_data(a: dict, b: dict) -> bool:
        """Two ``as_dict`` records make the same kind of episodes: both off, or the same
        weights and schedule (the checkpoint may have moved to another folder)."""
        if a.get("policy") is None or b.get("policy") is None:
            return a.get("policy") is None and b.get("policy") is None

        def kind(r: dict) -> tuple:  # logs from before switches existed made one switch
            return (r.get("weights"), r.get("steps"), r.get("switches", 1), r.get("expert_steps"))

        return kind(a) == kind(b)

    def as_dict(self) -> dict:
        """What a dataset records about it (the weights' digest: retrained = different data)."""
        if not self.enabled:
            return {"policy": None}
        from hint.eval.runner import checkpoint_digest

        out = {
            "policy": str(self.policy),
            "weights": checkpoint_digest(self.policy),
            "steps": list(self.steps),
        }
        if self.switches > 1:  # one switch keeps the record it had before switches existed
            out |= {"switches": self.switches, "expert_steps": list(self.expert_steps)}
        return out


class PolicyDriver:
    """Runs a takeover's LeRobot ee-action policy in a HINT-Bench env (any action space)."""

    def __init__(self, spec: Takeover, device: str = "cpu"):
        from hint.runtime.policy import LeRobotPolicy

        if not spec.enabled:
            raise ValueError("the takeover has no policy to drive with")
        self.spec, path = spec, spec.policy
        self.policy = LeRobotPolicy.from_pretrained(path, device=device, attention=False)
        if self.policy.action_space != "ee":
            raise ValueError(
                f"the takeover policy at {path} outputs {self.policy.action_space} actions; "
                "takeover collection needs an ee-action policy (train with --action-space ee)"
            )

    def drive(self, env, steps: int, obs: dict) -> tuple[dict, int]:
        """Let the policy act for up to ``steps`` steps from ``obs``; returns (obs, steps run)."""
        from hint.bench.scene import VIEWS
        from hint.runtime.agent import policy_extras, to_observation
        from hint.runtime.policy import PolicyInput

        self.policy.reset()
        ran = 0
        while ran < steps:
            o = to_observation(obs, VIEWS)
            ee = self.policy.act(PolicyInput(o.images, o.state, o.task, extras=policy_extras(o)))
            obs, _, terminated, truncated, _ = env.step(env.ee_to_joint(env.clip_ee(ee)))
            ran += 1
            if terminated or truncated:
                break
        return obs, ran

    def close(self) -> None:
        self.policy.close()
