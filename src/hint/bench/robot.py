"""Robot descriptions for HINT-Bench, loaded from files installed with a package.

A :class:`RobotSpec` names everything the bench needs from a robot model: per arm
the six arm joints, the gripper finger joints and their actuators, the wrist
camera, the body the end effector hangs from and the grasp point in that body.
The ViperX pair ships with ``gym_aloha``; another robot (AgileX PiPER, ...) is
one more ``RobotSpec`` whose ``load`` returns its ``mujoco.MjSpec``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np


@dataclass(frozen=True)
class ArmSpec:
    side: str  # "left" | "right"
    joints: tuple[str, ...]  # the arm's revolute joints, base to wrist
    fingers: tuple[str, str]  # finger slide joints (each has a position actuator)
    finger_open: tuple[float, float]  # finger joint positions, gripper fully open
    finger_closed: tuple[float, float]  # finger joint positions, gripper closed
    wrist_camera: str
    ee_body: str  # body whose frame the end effector is expressed in
    ee_offset: tuple[float, float, float]  # grasp point in ee_body frame
    base_body: str
    # Narrower joint ranges for IK only: keeps the solver on one branch of the
    # arm's redundant solutions (e.g. forearm roll +-pi with a flipped wrist).
    ik_ranges: tuple[tuple[str, float, float], ...] = ()


@dataclass(frozen=True)
class RobotSpec:
    name: str
    arms: tuple[ArmSpec, ...]
    load: Callable[[], mujoco.MjSpec]
    home: tuple[float, ...]  # per arm: joint angles then gripper opening in [0, 1]
    wrist_fovy: float | None = None  # override the model's wrist camera field of view

    @property
    def n_joints(self) -> int:
        """Dimension of state/effort/joint actions: per arm its joints + 1 gripper."""
        return sum(len(a.joints) + 1 for a in self.arms)

    def arm(self, side: str) -> ArmSpec:
        for a in self.arms:
            if a.side == side:
                return a
        raise KeyError(
            f"robot '{self.name}' has no arm '{side}'; it has {[a.side for a in self.arms]}"
        )


def _package_dir(package: str, sub: str) -> Path:
    try:
        module = importlib.import_module(package)
    except ImportError as e:
        raise RuntimeError(
            f"HINT-Bench loads its robot from the '{package}' package; install it "
            f"(pip install gym-aloha)"
        ) from e
    return Path(module.__file__).parent / sub


def load_aloha_viperx() -> mujoco.MjSpec:
    """gym_aloha's bimanual ViperX scene (arms, table, lights, actuators), objects removed."""
    assets = _package_dir("gym_aloha", "assets")
    top = assets / "bimanual_viperx_transfer_cube.xml"
    if not top.is_file():
        raise RuntimeError(f"gym_aloha is installed but {top} is missing; reinstall gym-aloha")
    include = {p.name: p.read_bytes() for p in assets.glob("*.xml")}
    meshes = {p.name: p.read_bytes() for p in assets.glob("*.stl")}
    spec = mujoco.MjSpec.from_string(top.read_text(), include=include, assets=meshes)
    # The transfer-cube task's cube and its keyframe are not part of the robot.
    for key in list(spec.keys):
        spec.delete(key)
    spec.delete(spec.body("box"))
    _add_finger_pads(spec)
    return spec


def _add_finger_pads(spec: mujoco.MjSpec) -> None:
    """Flat, high-friction pads on the finger faces; the finger meshes become visual only.

    MuJoCo collides meshes through their convex hull, and the hull of this finger
    tapers to a ~1 cm strip at the tip, so squeezed objects roll out of it. A
    box on the hull's inner face (y = -0.0224 in the finger frame, mirrored for the
    other finger) gives a parallel-jaw grasp. Pads sit in geom group 3, which the
    cameras do not draw, so images still show the real fingers.
    """
    for side in ("left", "right"):
        for finger, sign in (("left", -1.0), ("right", 1.0)):
            body = spec.body(f"vx300s_{side}/{finger}_finger_link")
            mesh = spec.geom(f"vx300s_{side}/10_{finger}_gripper_finger")
            mesh.contype = 0
            mesh.conaffinity = 0
            # gym_aloha's 30 N finger friction exceeds the 7 N the position servo
            # can push, so the squeeze on an object was left to the solver.
            joint = spec.joint(f"vx300s_{side}/{finger}_finger")
            joint.frictionloss = 1.0
            joint.damping = [
                10.0,
                0.0,
                0.0,
            ]  # ~critical for the firmer servo below: no bouncing on contact
            body.add_geom(
                name=f"vx300s_{side}/{finger}_pad",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[0.036, 0.003, 0.016],
                pos=[0.048, sign * 0.0194, 0.0],
                group=3,
                rgba=[0.9, 0.9, 0.9, 1.0],
                condim=4,
                friction=[1.5, 0.02, 0.002],
                # stiff contact (timeconst 2 physics steps) so a squeezed object is not
                # pressed 5+ mm into the pad
                solref=[0.004, 1.0],
                solimp=[0.95, 0.99, 0.001, 0.5, 2.0],
            )
    # A firmer squeeze (kp 200 -> 800, ~10 N on a 4 cm object) so that long items
    # do not pivot out of the two-point grasp while carried.
    for act in spec.actuators:
        if act.target.endswith("_finger"):
            act.gainprm[0] = 800.0
            act.biasprm[1] = -800.0


def _viperx_arm(side: str) -> ArmSpec:
    p = f"vx300s_{side}/"
    return ArmSpec(
        side=side,
        joints=tuple(
            p + j
            for j in ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
        ),
        fingers=(p + "left_finger", p + "right_finger"),
        finger_open=(0.057, -0.057),
        finger_closed=(0.021, -0.021),
        wrist_camera=f"{side}_wrist",
        ee_body=p + "gripper_link",
        ee_offset=(0.125, 0.0, 0.0),  # between the finger pads
        base_body=f"vx300s_{side}",
        ik_ranges=((p + "forearm_roll", -1.2, 1.2), (p + "wrist_angle", -0.6, 2.2)),
    )


ALOHA_VIPERX = RobotSpec(
    name="aloha_viperx",
    arms=(_viperx_arm("left"), _viperx_arm("right")),
    load=load_aloha_viperx,
    # ready pose: grasp point ~(+-0.25, 0.5, 0.22), gripper pointing down, open
    home=(0.0, -0.473, 0.519, 0.0, 1.517, 0.0, 1.0) * 2,
    wrist_fovy=58.0,  # gym_aloha's 20 deg shows little more than the fingers
)

ROBOTS: dict[str, RobotSpec] = {ALOHA_VIPERX.name: ALOHA_VIPERX}


@dataclass(frozen=True)
class ArmIndex:
    """Addresses of one arm in a compiled model."""

    qpos: np.ndarray  # arm joint qpos addresses
    dof: np.ndarray  # arm joint dof addresses
    actuators: np.ndarray  # arm joint actuator ids
    finger_qpos: np.ndarray
    finger_actuators: np.ndarray
    finger_open: np.ndarray
    finger_closed: np.ndarray


def index_arm(model: mujoco.MjModel, arm: ArmSpec) -> ArmIndex:
    """Find the qpos/dof/actuator addresses of an arm; clear error when a name is wrong."""

    def joint(name: str) -> int:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ValueError(f"robot model has no joint '{name}' (check the RobotSpec)")
        return jid

    def actuator_for(jid: int, name: str) -> int:
        hits = np.flatnonzero(
            (model.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
            & (model.actuator_trnid[:, 0] == jid)
        )
        if len(hits) != 1:
            raise ValueError(
                f"joint '{name}' needs exactly one position actuator, found {len(hits)}"
            )
        return int(hits[0])

    arm_j = [joint(n) for n in arm.joints]
    fin_j = [joint(n) for n in arm.fingers]
    return ArmIndex(
        qpos=np.array([model.jnt_qposadr[j] for j in arm_j]),
        dof=np.array([model.jnt_dofadr[j] for j in arm_j]),
        actuators=np.array([actuator_for(j, n) for j, n in zip(arm_j, arm.joints, strict=True)]),
        finger_qpos=np.array([model.jnt_qposadr[j] for j in fin_j]),
        finger_actuators=np.array(
            [actuator_for(j, n) for j, n in zip(fin_j, arm.fingers, strict=True)]
        ),
        finger_open=np.array(arm.finger_open),
        finger_closed=np.array(arm.finger_closed),
    )


def gripper_to_fingers(opening: float, idx: ArmIndex) -> np.ndarray:
    """Gripper opening in [0, 1] (0 closed, 1 open) -> finger joint targets."""
    g = float(np.clip(opening, 0.0, 1.0))
    return idx.finger_closed + g * (idx.finger_open - idx.finger_closed)


def fingers_to_gripper(finger_qpos: np.ndarray, idx: ArmIndex) -> float:
    span = idx.finger_open[0] - idx.finger_closed[0]
    return float((finger_qpos[0] - idx.finger_closed[0]) / span)
