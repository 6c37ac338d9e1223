"""HINT-Bench as a gymnasium environment.

Action spaces (``action_space=``):

- ``joint``: 14 absolute targets, per arm 6 joint angles (rad) then gripper
  opening in [0, 1] (0 closed, 1 open): the ALOHA convention LeRobot uses.
- ``ee``: 10 values, per arm grasp-point x, y, z (m, world), yaw (rad, about
  world z, 0 = the arm's forward heading) and gripper opening, gripper always
  pointing down; converted to joint targets by mink IK every step.

Observation: ``pixels`` {global, left_wrist, right_wrist} uint8 HxWx3,
``agent_pos`` (14: joints + gripper per arm), ``effort`` (14: actuator forces),
``ee_pose`` (10: the measured end effector in the ``ee`` action layout, per arm x, y,
z, yaw, gripper), ``task`` (the instruction). Policy rate 10 Hz, physics 500 Hz.
``info`` carries ``is_success``, ``hint_events`` (grasps and releases in this
step) and, when the episode ends, ``hint_score`` (decisions, credits, success).
"""

from __future__ import annotations

import functools
from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hint.bench.ik import EE_DIM_PER_ARM, EndEffectorIK, ee_action_to_targets, wrap_angle
from hint.bench.robot import ROBOTS, index_arm
from hint.bench.scene import PHYSICS_DT, VIEWS, CameraConfig, Scene
from hint.bench.scoring import EpisodeJudge
from hint.bench.tasks import TASKS

ACTION_SPACES = ("joint", "ee")
TASK_STRING_MAX = 512


def _ee_bounds(n_arms: int) -> tuple[np.ndarray, np.ndarray]:
    """The ee action space per arm: x, y, z (m, robot workspace), yaw (rad), gripper."""
    lo = np.tile(np.array([-0.45, 0.15, 0.0, -np.pi, 0.0], np.float32), n_arms)
    hi = np.tile(np.array([0.45, 0.95, 0.45, np.pi, 1.0], np.float32), n_arms)
    return lo, hi


@functools.cache
def _joint_action_bounds(robot: str) -> tuple[np.ndarray, np.ndarray]:
    """Actuator control ranges per arm joint, gripper in [0, 1] (one model compile per robot)."""
    spec = ROBOTS[robot]
    model = spec.load().compile()
    lo, hi = [], []
    for arm in spec.arms:
        r = model.actuator_ctrlrange[index_arm(model, arm).actuators]
        lo += [*r[:, 0], 0.0]
        hi += [*r[:, 1], 1.0]
    return np.array(lo, np.float32), np.array(hi, np.float32)


class HintBenchEnv(gym.Env):
    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str = "sorting",
        split: str = "id",
        setting: str | None = None,
        action_space: str = "joint",
        image_size: int | tuple[int, int] = 224,
        control_hz: float = 10.0,
        max_steps: int | None = None,
        robot: str = "aloha_viperx",
        render_mode: str | None = "rgb_array",
        ground_truth: bool = False,
    ):
        if task not in TASKS:
            raise ValueError(f"unknown HINT-Bench task {task!r}; choose one of {sorted(TASKS)}")
        if action_space not in ACTION_SPACES:
            raise ValueError(f"action_space must be one of {ACTION_SPACES}, got {action_space!r}")
        if robot not in ROBOTS:
            raise ValueError(f"unknown robot {robot!r}; choose one of {sorted(ROBOTS)}")
        size = (image_size, image_size) if isinstance(image_size, int) else tuple(image_size)
        if len(size) != 2 or min(size) < 16 or max(size) > 2048:
            raise ValueError(
                f"image_size must be an int or (height, width) in 16..2048, got {image_size!r}"
            )
        substeps = round(1.0 / (control_hz * PHYSICS_DT))
        if substeps < 1 or abs(substeps * PHYSICS_DT * control_hz - 1.0) > 1e-6:
            raise ValueError(f"control_hz must divide the 500 Hz physics rate, got {control_hz}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.task_spec = TASKS[task]()
        self.split = split
        self.setting = setting or self.task_spec.settings[0]
        self.task_spec.sample(
            0, split, self.setting
        )  # validates split/setting with a clear message
        self.action_kind = action_space
        self.robot = ROBOTS[robot]
        self.cameras = CameraConfig(image_size=size)
        self.substeps = substeps
        self.dt = 1.0 / control_hz
        self.max_steps = max_steps or int(120 * control_hz)
        self._max_episode_steps = self.max_steps  # what lerobot-eval's rollout reads
        self.render_mode = render_mode
        # also render segmentation each step (entity index maps in last_segmentation)
        self.ground_truth = ground_truth
        self.last_segmentation: dict = {}
        h, w = size
        n = self.robot.n_joints
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Dict(
                    {str(v): spaces.Box(0, 255, (h, w, 3), dtype=np.uint8) for v in VIEWS}
                ),
                "agent_pos": spaces.Box(-np.inf, np.inf, (n,), dtype=np.float32),
                "effort": spaces.Box(-np.inf, np.inf, (n,), dtype=np.float32),
                "ee_pose": spaces.Box(
                    -np.inf, np.inf, (EE_DIM_PER_ARM * len(self.robot.arms),), dtype=np.float32
                ),
                "task": spaces.Text(max_length=TASK_STRING_MAX, charset=_CHARSET),
            }
        )
        self.action_space = self._make_action_space()
        self.scene: Scene | None = None
        self.variant = None
        self.judge: EpisodeJudge | None = None
        self._ik: EndEffectorIK | None = None
        self._t = 0
        self._last_rgb: dict | None = None

    # ------------------------------------------------------------- spaces
    def _make_action_space(self) -> spaces.Box:
        sides = [a.side for a in self.robot.arms]
        if self.action_kind == "joint":
            lo, hi = _joint_action_bounds(self.robot.name)
            return spaces.Box(lo.copy(), hi.copy(), dtype=np.float32)
        return spaces.Box(*_ee_bounds(len(sides)), dtype=np.float32)

    # ---------------------------------------------------------------- api
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**31 - 1)) if seed is None else int(seed)
        self.variant = self.task_spec.sample(episode_seed, self.split, self.setting)
        if self.scene is not None:
            self.scene.close()
        self.scene = Scene(self.robot, self.variant.placements, self.cameras)
        self.scene.step_physics(50)  # let objects settle on the table
        self.judge = EpisodeJudge(self.scene, self.variant)
        self._ik = None
        self._t = 0
        return self.observe(), {"is_success": False, "hint_variant": self.variant_info()}

    def step(self, action):
        if self.scene is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"{self.action_kind} action must have shape {self.action_space.shape}, got {action.shape}"
            )
        if not np.all(np.isfinite(action)):
            raise ValueError("action contains NaN or inf")
        if self.action_kind == "ee":
            action = self.ee_to_joint(self.clip_ee(action))
        else:
            action = np.clip(action, self.action_space.low, self.action_space.high)
        self.scene.apply_joint_action(action)
        self.scene.step_physics(self.substeps)
        self._t += 1
        events = self.judge.update()
        score = self.judge.score()
        terminated = score.full_success and not self.judge.holding
        truncated = self._t >= self.max_steps
        info = {"is_success": bool(score.full_success), "hint_events": events}
        if terminated or truncated:
            info["hint_score"] = score.as_dict()
        # reward: fraction of subtask credit earned so far (Sub.SR of this episode)
        return self.observe(), float(score.subtask_success), terminated, truncated, info

    # LeRobot's rollout reads the language instruction from these (lerobot-eval)
    def task_description(self) -> str:
        return self.variant.instruction if self.variant is not None else ""

    @property
    def task(self) -> str:
        return self.task_description()

    def render(self):
        if self._last_rgb is None:
            return None
        return np.concatenate([self._last_rgb[v] for v in VIEWS], axis=1)

    def close(self):
        if self.scene is not None:
            self.scene.close()
            self.scene = None

    # ------------------------------------------------------------ helpers
    def clip_ee(self, action: np.ndarray) -> np.ndarray:
        """An ee action inside the ee action space (whatever this env's own action space is)."""
        action = np.asarray(action, dtype=np.float32).copy()
        # an angle, not a range: a policy adding offsets may pass pi
        action[3::EE_DIM_PER_ARM] = wrap_angle(action[3::EE_DIM_PER_ARM])
        return np.clip(action, *_ee_bounds(len(self.robot.arms)))

    def ee_to_joint(self, action: np.ndarray) -> np.ndarray:
        """The joint targets (14) for an ee action (10), solved from the measured joints."""
        sides = tuple(a.side for a in self.robot.arms)
        if self._ik is None:
            self._ik = EndEffectorIK(self.robot)
        sc = self.scene
        self._ik.sync({s: sc.data.qpos[sc.arms[s].qpos] for s in sides})
        targets = ee_action_to_targets(action, sides)
        joints, _ = self._ik.solve({s: (t[0], t[1]) for s, t in targets.items()})
        return np.concatenate([np.append(joints[s], targets[s][2]) for s in sides]).astype(
            np.float32
        )

    def observe(self):
        """Render and return the current observation (also stores segmentation if ground_truth)."""
        rgb, seg = self.scene.render(VIEWS, segmentation=self.ground_truth)
        self._last_rgb = rgb
        self.last_segmentation = seg
        return {
            "pixels": {str(v): rgb[v] for v in VIEWS},
            "agent_pos": self.scene.joint_state(),
            "effort": self.scene.joint_effort(),
            "ee_pose": self.scene.ee_state(),
            "task": self.variant.instruction,
        }

    def variant_info(self) -> dict:
        v = self.variant
        return {
            "task": v.task,
            "split": v.split,
            "setting": v.setting,
            "seed": v.seed,
            "instruction": v.instruction,
            "plan": [s.__dict__ for s in v.plan],
        }


_CHARSET = frozenset(
    "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 .,;:!?'\"-_()/&"
)
