"""Recovery demonstrations: noise on the executed command, clean labels (DART-style).

A policy cloned from clean demonstrations only ever saw states on the expert's
path; a few millimetres off it in closed loop, it has no example of how to get
back (measured on HINT-Bench sorting: 1.3 mm open-loop grasp error on training
frames, yet no pick in closed loop). Collecting with ``ActionNoise`` executes
``expert command + n_t`` while the dataset's ``action`` stays the expert's
clean command, so the recorded frames visit states beside the path and their
labels lead back to it. ``n_t`` is an Ornstein-Uhlenbeck process per arm (x, y,
z, yaw), so the arm drifts over several steps as a policy's errors do, instead
of jittering around the path; the gripper is never perturbed.

While the expert descends and closes on an object or inserts (patterns 2-5),
only ``contact_scale`` of the noise is executed: the expert's gripper command
is timed, not state-conditioned, so a close recorded with the hand 1-2 cm off
the object would be a wrong label. The approach and the carry get all of it.

``contact_tau > 0`` replaces that scaling: during patterns 2-5 no new noise is
drawn and the offset the approach left relaxes to zero with that time constant.
Each descent then starts off the path, as a policy's does, and its clean labels
re-centre the hand before the timed close, which therefore still closes on the
object (0.3 s: about 5% of the offset is left after the 0.9 s descent).

Measured (HINT-Bench sorting, CPU reference policy; docs/bench.md): the scaled
variant made both tiny_vla policies worse (fourth run); the fading variant is the
experiment's recipe since the seventh run, where both did a little better than on
clean data (within noise).

``free_move_xy > 0`` gives the free moves (pattern 1: the reach to the next object)
their own, usually wider, x-y std; the carry and the release keep ``xy`` (with 3 cm
there too, the expert itself failed every easy sorting scene tried). The OU process relaxes to
the new std with its time constant, so a pattern change never makes the hand jump.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hint.bench.ik import EE_DIM_PER_ARM, wrap_angle
from hint.patterns.vocabulary import FREE_MOVE_LABEL

CONTACT_PATTERNS = frozenset({2, 3, 4, 5})  # pre_contact left/right, dexterous left/right


@dataclass(frozen=True)
class ActionNoise:
    """Stationary standard deviations of the executed-command offset, and its time constant."""

    xy: float = 0.0  # m, each of x and y
    z: float = 0.0  # m
    yaw: float = 0.0  # rad
    tau: float = 0.5  # s; correlation time of the OU process
    contact_scale: float = 0.3  # fraction executed during patterns 2-5 (see the module doc)
    contact_tau: float = 0.0  # s; > 0: the offset decays during patterns 2-5 instead
    free_move_xy: float = 0.0  # m; > 0: the x-y std while moving freely (pattern 1)

    def __post_init__(self) -> None:
        for name in ("xy", "z", "yaw", "free_move_xy"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"action noise {name} must be a finite std >= 0, got {v}")
        if not (np.isfinite(self.tau) and self.tau > 0):
            raise ValueError(f"action noise tau must be > 0 seconds, got {self.tau}")
        if not (np.isfinite(self.contact_tau) and self.contact_tau >= 0):
            raise ValueError(
                f"action noise contact_tau must be >= 0 seconds (0: off), got {self.contact_tau}"
            )
        if not 0 <= self.contact_scale <= 1:
            raise ValueError(
                f"action noise contact_scale must be in [0, 1], got {self.contact_scale}"
            )

    @property
    def enabled(self) -> bool:
        return self.xy > 0 or self.z > 0 or self.yaw > 0 or self.free_move_xy > 0

    def std(self, arms: int, pattern: int | None = None) -> np.ndarray:
        """Per-dimension std in the flat ee layout (x, y, z, yaw, gripper per arm), in
        ``pattern`` (``free_move_xy`` applies to free moves only)."""
        xy = self.free_move_xy if pattern == FREE_MOVE_LABEL and self.free_move_xy > 0 else self.xy
        per_arm = [xy, xy, self.z, self.yaw, 0.0]
        assert len(per_arm) == EE_DIM_PER_ARM
        return np.tile(per_arm, arms)

    def as_dict(self) -> dict:
        return asdict(self)


def ou_step(n: np.ndarray, std: np.ndarray, dt: float, tau: float, rng) -> np.ndarray:
    """One step of a zero-mean OU process whose stationary std is ``std``."""
    a = np.exp(-dt / tau)
    return a * n + np.sqrt(1.0 - a * a) * std * rng.standard_normal(n.shape)


class NoisyExecution:
    """Per-episode noise state: ``perturb(ee_command, pattern)`` -> the command to execute."""

    def __init__(self, noise: ActionNoise, arms: int, dt: float, seed: int, stream: int = 0):
        self.noise, self.dt = noise, dt
        self.std = noise.std(arms)
        self.free_std = noise.std(arms, FREE_MOVE_LABEL)
        # reproducible per episode seed; stream k > 0: the k-th expert segment of a takeover
        key = [seed, 0x0DA7] + ([stream] if stream else [])
        self.rng = np.random.default_rng(key)
        # start from the stationary distribution, so the first steps are as noisy as the rest
        # (an episode starts moving freely)
        self.n = self.free_std * self.rng.standard_normal(self.std.shape)

    def perturb(self, ee_command: np.ndarray, pattern: int) -> np.ndarray:
        contact, relax = pattern in CONTACT_PATTERNS, self.noise.contact_tau > 0
        scale = self.noise.contact_scale if contact and not relax else 1.0
        out = np.asarray(ee_command, dtype=np.float64) + scale * self.n
        out[3::EE_DIM_PER_ARM] = wrap_angle(out[3::EE_DIM_PER_ARM])
        if contact and relax:  # no new noise: the offset left by the approach fades out
            self.n = np.exp(-self.dt / self.noise.contact_tau) * self.n
        else:
            std = self.free_std if pattern == FREE_MOVE_LABEL else self.std
            self.n = ou_step(self.n, std, self.dt, self.noise.tau, self.rng)
        return out.astype(np.float32)
