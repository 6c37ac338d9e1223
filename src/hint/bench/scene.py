"""A compiled HINT-Bench scene: robot + entities + cameras, physics and rendering.

Offscreen rendering is kept cheap on CPUs (Mesa llvmpipe): shadows,
reflections and multisampling are off. Segmentation renders geom ids, which
map to entities through their body names (see ``entities.BODY_PREFIX``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from hint.bench.entities import BODY_PREFIX, Entity, add_entity
from hint.bench.ik import tool_yaw
from hint.bench.robot import ArmIndex, RobotSpec, fingers_to_gripper, gripper_to_fingers, index_arm
from hint.types import Box, View

VIEWS: tuple[View, ...] = (View.GLOBAL, View.LEFT_WRIST, View.RIGHT_WRIST)
PHYSICS_DT = 0.002  # 500 Hz
_GEOM_TYPE = int(mujoco.mjtObj.mjOBJ_GEOM)


@dataclass(frozen=True)
class CameraConfig:
    image_size: tuple[int, int] = (224, 224)  # (height, width)
    global_pos: tuple[float, float, float] = (0.0, 0.53, 0.8)
    global_fovy: float = 42.0


@dataclass(frozen=True)
class Placement:
    entity: Entity
    pos: tuple[float, float, float]
    yaw: float = 0.0


def build_spec(
    robot: RobotSpec, placements: Sequence[Placement], cameras: CameraConfig
) -> mujoco.MjSpec:
    spec = robot.load()
    spec.option.timestep = PHYSICS_DT
    # Elliptic friction cones with a high impedance ratio keep squeezed objects from slipping.
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    h, w = cameras.image_size
    spec.visual.global_.offwidth = max(w, 640)
    spec.visual.global_.offheight = max(h, 480)
    for light in spec.lights:
        light.castshadow = False
    for mat in spec.materials:
        mat.reflectance = 0.0
    # Overhead camera: looks straight down, image top = far side of the table.
    spec.worldbody.add_camera(
        name=str(View.GLOBAL),
        pos=list(cameras.global_pos),
        quat=[1, 0, 0, 0],
        fovy=cameras.global_fovy,
    )
    if robot.wrist_fovy is not None:
        for arm in robot.arms:
            spec.camera(arm.wrist_camera).fovy = robot.wrist_fovy
    for arm in robot.arms:
        spec.body(arm.ee_body).add_site(
            name=f"ee/{arm.side}", pos=list(arm.ee_offset), size=[0.005] * 3
        )
    for p in placements:
        add_entity(spec, p.entity, p.pos, p.yaw)
    return spec


class Scene:
    """Thin state holder around MjModel/MjData with HINT-Bench's observation helpers."""

    def __init__(
        self,
        robot: RobotSpec,
        placements: Sequence[Placement],
        cameras: CameraConfig = CameraConfig(),
    ):
        self.robot = robot
        self.cameras = cameras
        self.placements = list(placements)
        self.entities = {p.entity.name: p.entity for p in placements}
        self.model = build_spec(robot, placements, cameras).compile()
        self.data = mujoco.MjData(self.model)
        self.arms: dict[str, ArmIndex] = {a.side: index_arm(self.model, a) for a in robot.arms}
        self.view_cameras = {View.GLOBAL: str(View.GLOBAL)}
        for arm in robot.arms:
            self.view_cameras[View(f"{arm.side}_wrist")] = arm.wrist_camera
        self._geom_entity = self._map_geoms()
        self._renderer: mujoco.Renderer | None = None
        self.reset()

    # ------------------------------------------------------------------ setup
    def _map_geoms(self) -> np.ndarray:
        """geom id -> entity index (-1 for robot/table); entity index = order of placements."""
        names = [p.entity.name for p in self.placements]
        out = np.full(self.model.ngeom + 1, -1, dtype=np.int32)  # last slot: background (-1 id)
        for g in range(self.model.ngeom):
            body = mujoco.mj_id2name(
                self.model, mujoco.mjtObj.mjOBJ_BODY, self.model.geom_bodyid[g]
            )
            if body and body.startswith(BODY_PREFIX):
                out[g] = names.index(body[len(BODY_PREFIX) :])
        return out

    def entity_index(self, name: str) -> int:
        return [p.entity.name for p in self.placements].index(name)

    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        home = np.asarray(self.robot.home, dtype=float)
        k = 0
        for arm in self.robot.arms:
            idx = self.arms[arm.side]
            n = len(idx.qpos)
            self.data.qpos[idx.qpos] = home[k : k + n]
            self.data.qpos[idx.finger_qpos] = gripper_to_fingers(home[k + n], idx)
            k += n + 1
        self.data.ctrl[:] = 0.0
        self.apply_joint_action(self.joint_state())
        mujoco.mj_forward(self.model, self.data)

    # ---------------------------------------------------------------- control
    def apply_joint_action(self, action: np.ndarray) -> None:
        """Set actuator targets from a 14-D ALOHA action (per arm: 6 joints, gripper 0..1)."""
        action = np.asarray(action, dtype=float)
        k = 0
        for arm in self.robot.arms:
            idx = self.arms[arm.side]
            n = len(idx.actuators)
            self.data.ctrl[idx.actuators] = action[k : k + n]
            self.data.ctrl[idx.finger_actuators] = gripper_to_fingers(action[k + n], idx)
            k += n + 1

    def step_physics(self, n: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)

    # ------------------------------------------------------------ proprio/force
    def joint_state(self) -> np.ndarray:
        out = []
        for arm in self.robot.arms:
            idx = self.arms[arm.side]
            out.extend(self.data.qpos[idx.qpos])
            out.append(fingers_to_gripper(self.data.qpos[idx.finger_qpos], idx))
        return np.asarray(out, dtype=np.float32)

    def joint_effort(self) -> np.ndarray:
        """Actuator forces (N·m for joints, N for the gripper's first finger)."""
        out = []
        for arm in self.robot.arms:
            idx = self.arms[arm.side]
            out.extend(self.data.actuator_force[idx.actuators])
            out.append(self.data.actuator_force[idx.finger_actuators[0]])
        return np.asarray(out, dtype=np.float32)

    def entity_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and 3x3 rotation of an entity's body."""
        b = self.model.body(self.entities[name].body).id
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def entity_center(self, name: str) -> np.ndarray:
        """World position of an entity's centre of mass (robust to objects lying upside down)."""
        return self.data.xipos[self.model.body(self.entities[name].body).id].copy()

    def ee_pose(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        s = self.model.site(f"ee/{side}").id
        return self.data.site_xpos[s].copy(), self.data.site_xmat[s].reshape(3, 3).copy()

    def heading(self, side: str) -> float:
        """World yaw of an arm's base (the ``yaw`` 0 of ee actions)."""
        arm = next(a for a in self.robot.arms if a.side == side)
        R = self.data.xmat[self.model.body(arm.base_body).id].reshape(3, 3)
        return float(np.arctan2(R[1, 0], R[0, 0]))

    def ee_state(self) -> np.ndarray:
        """The measured end effector in the ee action layout: per arm x, y, z, yaw, gripper.

        What a policy acting in ``ee`` space can express its actions relative to; ``yaw``
        is read from the tool frame as if the gripper pointed down.
        """
        out = []
        for arm in self.robot.arms:
            xyz, R = self.ee_pose(arm.side)
            idx = self.arms[arm.side]
            grip = fingers_to_gripper(self.data.qpos[idx.finger_qpos], idx)
            out.extend([*xyz, tool_yaw(R, self.heading(arm.side)), grip])
        return np.asarray(out, dtype=np.float32)

    # -------------------------------------------------------------- rendering
    @property
    def renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            h, w = self.cameras.image_size
            self._renderer = mujoco.Renderer(self.model, height=h, width=w)
        return self._renderer

    def render(self, views: Sequence[View] = VIEWS, segmentation: bool = True):
        """RGB uint8 HxWx3 per view and, optionally, entity-index maps (int32 HxW, -1 = none)."""
        r = self.renderer
        rgb, seg = {}, {}
        # All RGB views first, then all segmentation views: switching the renderer
        # between modes once per observation instead of once per view.
        for v in views:
            r.update_scene(self.data, camera=self.view_cameras[View(v)])
            rgb[View(v)] = r.render().copy()
        if segmentation:
            r.enable_segmentation_rendering()
            try:
                for v in views:
                    r.update_scene(self.data, camera=self.view_cameras[View(v)])
                    ids = r.render()
                    # compare with a plain int: a pybind enum makes numpy loop over objects
                    geom = np.where(ids[..., 1] == _GEOM_TYPE, ids[..., 0], -1)
                    seg[View(v)] = self._geom_entity[geom]  # -1 indexes the background slot
            finally:
                r.disable_segmentation_rendering()
        return rgb, seg

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def mask_box(mask: np.ndarray) -> np.ndarray:
    """``Box.from_mask`` as the dataset's float32 xyxy column value; NaN when empty."""
    box = Box.from_mask(mask)
    return np.full(4, np.nan, np.float32) if box is None else np.array(box.as_xyxy(), np.float32)
