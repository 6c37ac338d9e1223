"""End-effector control through differential IK (mink) on a robot-only model.

An end-effector target per arm is (x, y, z, yaw, gripper): the grasp point in
world metres, the gripper pointing straight down, ``yaw`` the rotation about
world z relative to the arm's forward direction (0 = fingers close across the
arm's forward axis), gripper opening in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from hint.bench.robot import RobotSpec

EE_DIM_PER_ARM = 5  # x, y, z, yaw, gripper

# Gripper pointing down in the arm's own frame: tool x -> world -z, tool z -> forward.
_R_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class IKConfig:
    iterations: int = 30
    dt: float = 0.05
    damping: float = 1e-3
    position_tolerance: float = 5e-4
    orientation_tolerance: float = 5e-3
    posture_cost: float = 3e-2


class EndEffectorIK:
    """Solves joint targets for per-arm end-effector poses; warm-started from the last answer."""

    def __init__(self, robot: RobotSpec, config: IKConfig = IKConfig()):
        from hint.bench.scene import CameraConfig, build_spec

        self.robot = robot
        self.config = config
        self.model = build_spec(robot, [], CameraConfig()).compile()
        for arm in robot.arms:
            for joint, lo, hi in arm.ik_ranges:
                self.model.jnt_range[self.model.joint(joint).id] = (lo, hi)
        self.configuration = mink.Configuration(self.model)
        self.tasks = {
            arm.side: mink.FrameTask(
                f"ee/{arm.side}", "site", position_cost=1.0, orientation_cost=0.5
            )
            for arm in robot.arms
        }
        self.posture = mink.PostureTask(self.model, cost=config.posture_cost)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self._qadr = {
            arm.side: np.array([self.model.joint(j).qposadr[0] for j in arm.joints])
            for arm in robot.arms
        }
        data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, data)
        self.heading = {}
        for arm in robot.arms:
            R = data.xmat[self.model.body(arm.base_body).id].reshape(3, 3)
            self.heading[arm.side] = float(np.arctan2(R[1, 0], R[0, 0]))
        home = np.asarray(robot.home, dtype=float)
        q0 = self.configuration.q.copy()
        k = 0
        for arm in robot.arms:
            q0[self._qadr[arm.side]] = home[k : k + len(arm.joints)]
            k += len(arm.joints) + 1
        self.home_q = q0
        self.posture.set_target(q0)
        self.configuration.update(q0)

    def target_rotation(self, side: str, yaw: float) -> np.ndarray:
        return _rz(self.heading[side] + yaw) @ _R_DOWN

    def sync(self, arm_joints: dict[str, np.ndarray]) -> None:
        """Start the next solve from measured joint angles (per side)."""
        q = self.configuration.q.copy()
        for side, angles in arm_joints.items():
            q[self._qadr[side]] = angles
        self.configuration.update(q)

    def solve(
        self, targets: dict[str, tuple[np.ndarray, float]]
    ) -> tuple[dict[str, np.ndarray], float]:
        """targets: side -> (xyz, yaw). Returns joint angles per side and the final position error."""
        cfg = self.config
        for side, (xyz, yaw) in targets.items():
            pose = mink.SE3.from_rotation_and_translation(
                mink.SO3.from_matrix(self.target_rotation(side, yaw)), np.asarray(xyz, dtype=float)
            )
            self.tasks[side].set_target(pose)
        tasks = [self.tasks[s] for s in targets] + [self.posture]
        err = np.inf
        for _ in range(cfg.iterations):
            vel = mink.solve_ik(
                self.configuration, tasks, cfg.dt, "daqp", damping=cfg.damping, limits=self.limits
            )
            self.configuration.integrate_inplace(vel, cfg.dt)
            e = [self.tasks[s].compute_error(self.configuration) for s in targets]
            err = max(float(np.linalg.norm(x[:3])) for x in e)
            rot = max(float(np.linalg.norm(x[3:])) for x in e)
            if err < cfg.position_tolerance and rot < cfg.orientation_tolerance:
                break
        q = self.configuration.q
        return {s: q[self._qadr[s]].copy() for s in self.tasks}, err


def wrap_angle(a):
    """Angle(s) in radians -> [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def tool_yaw(R: np.ndarray, heading: float) -> float:
    """The ``yaw`` of an ee action that would give the tool rotation ``R`` (gripper down).

    For a gripper pointing down, ``R = Rz(heading + yaw) @ _R_DOWN``, so the tool y axis
    is ``Rz(heading + yaw) @ (0, 1, 0)``.
    """
    tool_y = R[:, 1]
    return float(wrap_angle(np.arctan2(-tool_y[0], tool_y[1]) - heading))


def ee_action_to_targets(action: np.ndarray, sides: tuple[str, ...]) -> dict[str, tuple]:
    """Split a flat ee action (per arm x, y, z, yaw, gripper) into per-side pieces."""
    action = np.asarray(action, dtype=float).reshape(len(sides), EE_DIM_PER_ARM)
    return {s: (a[:3], float(a[3]), float(a[4])) for s, a in zip(sides, action, strict=True)}
