"""What every HINT-Bench task provides: seeded variants with a plan, and judging."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hint.bench.scene import Placement

SPLITS = ("id", "ood")


@dataclass(frozen=True)
class Subtask:
    """One semantic step sigma_r of the reference plan (what the expert executes)."""

    index: int
    object: str  # entity to acquire
    goal: str  # entity to release it in / insert it into
    arm: str  # arm that executes it ("left" | "right")
    instruction: str  # e.g. "put the apple in the blue basket"
    dexterous: bool = False  # ends with a dexterous-contact (insertion) phase
    goal_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # release point relative to the goal
    goal_yaw: float | None = None  # required object yaw relative to the goal's (None: any)
    yaw_symmetry: float = 2 * np.pi  # the object looks the same rotated by this
    release_dz: float | None = None  # object base above the goal's top at release (None: default)


@dataclass(frozen=True)
class Variant:
    """A fully specified episode: scene layout, instruction and reference plan."""

    task: str
    split: str
    setting: str
    seed: int
    placements: tuple[Placement, ...]
    instruction: str
    plan: tuple[Subtask, ...]
    details: dict = field(default_factory=dict, hash=False, compare=False)

    def entity_names(self) -> list[str]:
        return [p.entity.name for p in self.placements]


class Task(Protocol):
    name: str
    settings: tuple[str, ...]

    def sample(self, seed: int, split: str, setting: str) -> Variant: ...


def check_split_setting(task: Task, split: str, setting: str | None) -> str:
    """Validate kwargs with a message that lists the allowed values."""
    if split not in SPLITS:
        raise ValueError(f"{task.name}: split must be one of {SPLITS}, got {split!r}")
    setting = setting or task.settings[0]
    if setting not in task.settings:
        raise ValueError(f"{task.name}: setting must be one of {task.settings}, got {setting!r}")
    return setting


def uses_ood_layout(split: str, setting: str, seed: int, stream: int) -> bool:
    """Whether the scene is laid out as the OOD split's. ``standard``: each split its own
    layout. ``both_layouts``: a fair coin per seed, from a stream of its own (``stream``:
    the task's), so that a scene drawn with its split's own layout is that seed's
    ``standard`` scene."""
    if setting != "both_layouts":
        return split == "ood"
    own = np.random.default_rng([seed, stream, 1]).random() < 0.5
    return (split == "ood") == own


def sample_positions(
    rng: np.random.Generator,
    n: int,
    regions: list[tuple[float, float, float, float]],
    min_dist: float,
    avoid=(),
    avoid_dist: float = 0.0,
    tries: int = 2000,
) -> list[np.ndarray]:
    """n xy points, point i uniform in regions[i % len], min_dist apart and avoid_dist from ``avoid``."""
    blocked = [np.asarray(a, dtype=float) for a in avoid]
    out: list[np.ndarray] = []
    for i in range(n):
        x0, x1, y0, y1 = regions[i % len(regions)]
        for _ in range(tries):
            p = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            if all(np.linalg.norm(p - q) >= min_dist for q in out) and all(
                np.linalg.norm(p - q) >= avoid_dist for q in blocked
            ):
                out.append(p)
                break
        else:
            raise RuntimeError("could not place entities without overlap; widen the regions")
    return out
