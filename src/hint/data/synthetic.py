"""A small procedural bimanual pick-and-place world, written as a real
LeRobotDataset v3 with the HINT columns.

It exists so that the pattern layer can be trained, evaluated and annotated
end to end on any machine in seconds (tests, ``hint data synth``, the demo)
before HINT-Bench's MuJoCo scenes are available. It is not physics: the
end-effectors follow minimum-jerk paths through the phases of each subtask,
and every signal the router and the auto-annotator read is derived from that
motion the way it would be on a robot:

- ``observation.state`` (14): ALOHA layout, per arm 6 joints + gripper
  aperture; joints are a fixed smooth map of the end-effector pose.
- ``observation.effort`` (14): gravity + acceleration torques, grasp force on
  the gripper while holding, contact torques during dexterous contact, noise.
- ``observation.images.{global,left_wrist,right_wrist}``: an overhead view of
  the table and a zoomed view around each gripper with its fingers.
- ``hint.pattern`` (int64 1..6): the ground-truth routed label per frame.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from hint.data.schema import (
    EFFORT_KEY,
    PATTERN_KEY,
    STATE_KEY,
    hint_features,
    image_key,
)
from hint.types import View

ARMS = ("left", "right")
HOME = np.array([[0.28, 0.22, 1.0], [0.72, 0.22, 1.0]])
BASES = np.array([[0.12, -0.05], [0.88, -0.05]])
OBJECT_COLORS = np.array(
    [[220, 60, 50], [240, 200, 40], [90, 180, 70], [160, 80, 200], [250, 140, 30], [60, 120, 230]],
    dtype=np.uint8,
)
GOAL_COLORS = np.array([[40, 70, 200], [200, 40, 40], [230, 230, 230]], dtype=np.uint8)
TABLE = np.array([188, 170, 140], dtype=np.uint8)
OPEN, HELD = 1.0, 0.35


@dataclass(frozen=True)
class SynthConfig:
    episodes: int = 20
    subtasks: tuple[int, int] = (2, 3)  # min, max pick-and-place subtasks per episode
    dexterous_prob: float = 0.35  # chance a placement ends with dexterous contact
    image_size: tuple[int, int] = (96, 128)
    fps: int = 10
    noise: float = 0.02
    seed: int = 0


def _min_jerk(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n + 1)[1:, None]
    return a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)


@dataclass
class Episode:
    labels: np.ndarray  # (T,) int64
    ee: np.ndarray  # (T, 2, 3) xyz per arm
    aperture: np.ndarray  # (T, 2)
    holding: np.ndarray  # (T, 2) bool
    contact: np.ndarray  # (T, 2) bool, dexterous contact
    objects: np.ndarray  # (T, K, 2) object xy per frame
    object_colors: np.ndarray  # (K, 3)
    goals: np.ndarray  # (G, 2) goal centres
    goal_colors: np.ndarray  # (G, 3)
    task: str

    def __len__(self) -> int:
        return len(self.labels)


def simulate_episode(rng: np.random.Generator, cfg: SynthConfig) -> Episode:
    n_sub = int(rng.integers(cfg.subtasks[0], cfg.subtasks[1] + 1))
    n_obj = n_sub + 1  # one distractor
    objects = np.column_stack([rng.uniform(0.15, 0.85, n_obj), rng.uniform(0.3, 0.6, n_obj)])
    goals = np.array([[0.3, 0.85], [0.7, 0.85]]) + rng.uniform(-0.06, 0.06, (2, 2))
    obj_colors = OBJECT_COLORS[rng.permutation(len(OBJECT_COLORS))[:n_obj]]
    goal_colors = GOAL_COLORS[rng.permutation(len(GOAL_COLORS))[:2]]

    ee = [HOME.copy()]
    aper = [np.array([OPEN, OPEN])]
    labels: list[int] = []
    holding: list[np.ndarray] = []
    contact: list[np.ndarray] = []
    obj_track: list[np.ndarray] = []
    obj_pos = objects.copy()

    def run(
        arm: int,
        target: np.ndarray,
        n: int,
        label: int,
        ap: float,
        hold: int | None,
        dex: bool = False,
    ) -> None:
        start = ee[-1].copy()
        path = _min_jerk(start[arm], target, n)
        ap_path = np.linspace(aper[-1][arm], ap, n + 1)[1:]
        for k in range(n):
            cur = ee[-1].copy()
            cur[arm] = path[k]
            other = 1 - arm  # idle arm drifts back home
            cur[other] = cur[other] + 0.3 * (HOME[other] - cur[other])
            if dex:
                cur[arm, :2] += rng.normal(0, 0.004, 2)
            a = aper[-1].copy()
            a[arm] = ap_path[k]
            ee.append(cur)
            aper.append(a)
            labels.append(label)
            h = np.zeros(2, bool)
            c = np.zeros(2, bool)
            if hold is not None:
                h[arm] = True
                obj_pos[hold] = cur[arm, :2]
            c[arm] = dex
            holding.append(h)
            contact.append(c)
            obj_track.append(obj_pos.copy())

    order = rng.permutation(n_obj)[:n_sub]
    for i in order:
        arm = 0 if obj_pos[i, 0] < 0.5 else 1
        goal = goals[int(rng.integers(2))]
        above = np.array([*obj_pos[i], 0.9])
        run(arm, above, int(rng.integers(9, 15)), 1, OPEN, None)
        run(arm, np.array([*obj_pos[i], 0.05]), int(rng.integers(5, 9)), 2 + arm, HELD, None)
        dex = rng.random() < cfg.dexterous_prob
        place_z = 0.3 if dex else 0.1
        run(arm, np.array([*goal, place_z]), int(rng.integers(10, 16)), 6, HELD, i)
        if dex:
            run(arm, np.array([*goal, 0.02]), int(rng.integers(6, 10)), 4 + arm, HELD, i, dex=True)
        # release: the gripper opens during the first frames of the next free move
    run(0, HOME[0], int(rng.integers(6, 10)), 1, OPEN, None)
    verbs = ["Put", "Place", "Move"]
    task = f"{verbs[int(rng.integers(3))]} the {n_sub} items into their receptacles."
    return Episode(
        labels=np.asarray(labels, dtype=np.int64),
        ee=np.asarray(ee[1:]),
        aperture=np.asarray(aper[1:]),
        holding=np.asarray(holding),
        contact=np.asarray(contact),
        objects=np.asarray(obj_track),
        object_colors=obj_colors,
        goals=goals,
        goal_colors=goal_colors,
        task=task,
    )


# Fixed smooth map end-effector (x, y, z) -> 6 joint angles per arm.
_JOINT_W = np.random.default_rng(1234).normal(0, 0.8, (2, 6, 3))
_JOINT_B = np.random.default_rng(4321).normal(0, 0.3, (2, 6))


def proprio_and_effort(ep: Episode, rng: np.random.Generator, noise: float, fps: int):
    """State (T,14) and effort (T,14) in the ALOHA layout."""
    q = np.tanh(np.einsum("ajk,tak->taj", _JOINT_W, ep.ee)) + _JOINT_B  # (T, 2, 6)
    dt = 1.0 / fps
    vel = np.gradient(q, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    gravity = 0.6 * np.cos(q) * (1.0 + 0.8 * ep.holding[..., None])
    effort_arm = gravity + 0.02 * acc
    effort_arm += ep.contact[..., None] * rng.normal(1.5, 0.4, effort_arm.shape)
    grip = np.where(ep.holding, rng.normal(1.0, 0.08, ep.holding.shape), 0.0)
    state = np.concatenate([q, ep.aperture[..., None]], axis=-1)
    effort = np.concatenate([effort_arm, grip[..., None]], axis=-1)
    state += rng.normal(0, noise, state.shape)
    effort += rng.normal(0, noise * 2, effort.shape)
    return state.reshape(len(ep), 14).astype(np.float32), effort.reshape(len(ep), 14).astype(
        np.float32
    )


class _Canvas:
    def __init__(self, h: int, w: int) -> None:
        self.h, self.w = h, w
        self.ys, self.xs = np.mgrid[0:h, 0:w].astype(np.float32)
        self.img = np.empty((h, w, 3), np.uint8)

    def fill(self, color) -> None:
        self.img[:] = color

    def disc(self, cx, cy, r, color) -> None:
        m = (self.xs - cx) ** 2 + (self.ys - cy) ** 2 <= r * r
        self.img[m] = color

    def rect(self, x1, y1, x2, y2, color) -> None:
        m = (self.xs >= x1) & (self.xs <= x2) & (self.ys >= y1) & (self.ys <= y2)
        self.img[m] = color


def render_frame(ep: Episode, t: int, size: tuple[int, int]) -> dict[View, np.ndarray]:
    """The three camera images at frame ``t`` (uint8 HxWx3)."""
    h, w = size
    out: dict[View, np.ndarray] = {}
    cams = [(View.GLOBAL, None), (View.LEFT_WRIST, 0), (View.RIGHT_WRIST, 1)]
    for view, arm in cams:
        c = _Canvas(h, w)
        c.fill(TABLE)
        if arm is None:  # overhead: world [0,1]^2 -> image, y up
            scale, ox, oy = min(w, h), 0.0, 0.0

            def to_px(p, scale=scale, ox=ox, oy=oy):
                return (p[0] - ox) * scale + (w - min(w, h)) / 2, h - (p[1] - oy) * scale
        else:  # wrist: zoom around the gripper, closer => larger
            z = ep.ee[t, arm, 2]
            scale = min(w, h) * (1.2 / (z + 0.25))
            cx, cy = ep.ee[t, arm, :2]

            def to_px(p, scale=scale, cx=cx, cy=cy):
                return (p[0] - cx) * scale + w / 2, h * 0.45 - (p[1] - cy) * scale

        for g, col in zip(ep.goals, ep.goal_colors, strict=True):
            x1, y1 = to_px(g - 0.09)
            x2, y2 = to_px(g + 0.09)
            c.rect(min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2), col)
        for o, col in zip(ep.objects[t], ep.object_colors, strict=True):
            px, py = to_px(o)
            c.disc(px, py, 0.045 * scale, col)
        if arm is None:
            for a in range(2):
                px, py = to_px(ep.ee[t, a, :2])
                bx, by = to_px(BASES[a])
                for s in np.linspace(0, 1, 12):  # arm link
                    c.disc(bx + s * (px - bx), by + s * (py - by), 0.018 * scale, (60, 60, 60))
                size_px = 0.03 * scale * (0.7 + 0.5 * ep.ee[t, a, 2])
                gap = size_px * ep.aperture[t, a]
                c.rect(px - gap - size_px * 0.4, py - size_px, px - gap, py + size_px, (30, 30, 30))
                c.rect(px + gap, py - size_px, px + gap + size_px * 0.4, py + size_px, (30, 30, 30))
        else:  # fingers at the bottom of the wrist image
            gap = 0.22 * w * ep.aperture[t, arm]
            c.rect(w / 2 - gap - 0.08 * w, 0.7 * h, w / 2 - gap, h - 1, (40, 40, 40))
            c.rect(w / 2 + gap, 0.7 * h, w / 2 + gap + 0.08 * w, h - 1, (40, 40, 40))
        out[view] = c.img
    return out


def write_synthetic_dataset(
    root: str | Path,
    cfg: SynthConfig | None = None,
    repo_id: str = "local/hint-synthetic",
    overwrite: bool = False,
    use_videos: bool = True,
    progress: bool = True,
):
    """Generate ``cfg.episodes`` episodes and write them with LeRobot's API."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    cfg = cfg or SynthConfig()
    root = Path(root)
    if root.exists():
        if not overwrite:
            raise FileExistsError(
                f"'{root}' exists; pass overwrite=True (--overwrite) to replace it"
            )
        shutil.rmtree(root)
    rng = np.random.default_rng(cfg.seed)
    features = hint_features(image_size=cfg.image_size, use_videos=use_videos)
    ds = LeRobotDataset.create(
        repo_id,
        fps=cfg.fps,
        features=features,
        root=root,
        robot_type="synthetic_bimanual",
        use_videos=use_videos,
    )
    for _ in tqdm(range(cfg.episodes), desc="synthetic episodes", disable=not progress):
        ep = simulate_episode(rng, cfg)
        state, effort = proprio_and_effort(ep, rng, cfg.noise, cfg.fps)
        action = np.roll(state, -1, axis=0)
        action[-1] = state[-1]
        for t in range(len(ep)):
            frame = {image_key(v): img for v, img in render_frame(ep, t, cfg.image_size).items()}
            frame[STATE_KEY] = state[t]
            frame[EFFORT_KEY] = effort[t]
            frame["action"] = action[t]
            frame[PATTERN_KEY] = np.array([ep.labels[t]], dtype=np.int64)
            frame["task"] = ep.task
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return root
