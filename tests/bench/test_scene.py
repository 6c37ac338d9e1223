import numpy as np
import pytest

from hint.bench.entities import basket_entity, item_entity
from hint.bench.ik import EndEffectorIK
from hint.bench.robot import ALOHA_VIPERX, ArmSpec, RobotSpec, index_arm
from hint.bench.scene import VIEWS, CameraConfig, Placement, Scene, mask_box


@pytest.fixture(scope="module")
def scene():
    sc = Scene(
        ALOHA_VIPERX,
        [
            Placement(basket_entity("blue_basket", "blue"), (0.0, 0.43, 0.0)),
            Placement(item_entity("apple", "apple", True), (-0.18, 0.55, 0.002), 0.3),
        ],
        CameraConfig(image_size=(96, 128)),
    )
    yield sc
    sc.close()


def test_robot_from_gym_aloha_and_dimensions(scene):
    assert scene.model.opt.timestep == pytest.approx(0.002)  # 500 Hz physics
    assert scene.joint_state().shape == (14,) and scene.joint_effort().shape == (14,)
    # home pose: both grippers open
    assert scene.joint_state()[6] == pytest.approx(1.0, abs=1e-3)
    assert scene.model.vis.quality.shadowsize == 0 and scene.model.vis.quality.offsamples == 0


def test_render_three_views_with_segmentation(scene):
    rgb, seg = scene.render()
    assert set(rgb) == set(VIEWS)
    for v in VIEWS:
        assert rgb[v].shape == (96, 128, 3) and rgb[v].dtype == np.uint8
        assert seg[v].shape == (96, 128)
    apple = seg["global"] == scene.entity_index("apple")
    assert apple.sum() > 5, "the overhead camera must see the apple"
    box = mask_box(apple)
    ys, xs = np.nonzero(apple)
    assert box[0] == xs.min() and box[3] == ys.max() + 1
    # the apple is red where the mask says it is
    assert rgb["global"][apple][:, 0].mean() > rgb["global"][apple][:, 2].mean() + 50
    assert np.isnan(mask_box(np.zeros((4, 4), bool))).all()


def test_ik_reaches_a_pose_and_the_arm_follows(scene):
    ik = EndEffectorIK(ALOHA_VIPERX)
    target = np.array([-0.2, 0.5, 0.12])
    q, err = ik.solve({"left": (target, 0.3), "right": (np.array([0.25, 0.5, 0.22]), 0.0)})
    assert err < 2e-3
    action = np.concatenate([np.append(q["left"], 1.0), np.append(q["right"], 1.0)])
    scene.apply_joint_action(action)
    scene.step_physics(500)
    pos, R = scene.ee_pose("left")
    assert np.linalg.norm(pos - target) < 0.01
    assert R[2, 0] == pytest.approx(-1.0, abs=0.02)  # gripper points down
    scene.reset()


def test_robot_spec_errors_name_the_problem():
    bad = RobotSpec(
        name="typo",
        arms=(ArmSpec("left", ("nope",), ("a", "b"), (0, 0), (0, 0), "c", "d", (0, 0, 0), "e"),),
        load=ALOHA_VIPERX.load,
        home=(0.0, 1.0),
    )
    with pytest.raises(ValueError, match="no joint 'nope'"):
        index_arm(Scene(ALOHA_VIPERX, []).model, bad.arms[0])
    with pytest.raises(KeyError, match="no arm 'middle'"):
        ALOHA_VIPERX.arm("middle")


def test_every_graspable_entity_fits_between_the_open_fingers():
    from hint.bench.entities import (
        ITEM_SHAPES,
        holed_block_entity,
        item_entity,
        letter_block_entity,
    )

    arm = ALOHA_VIPERX.arm("left")
    pad_face = 0.0224  # finger-frame y of the pad's inner face (robot._add_finger_pads)
    open_gap = 2 * (arm.finger_open[0] - pad_face)
    ents = [item_entity(c, c, True) for c in ITEM_SHAPES]
    ents += [letter_block_entity("b", "A", "yellow"), holed_block_entity("h", "red", "circular")]
    for e in ents:
        assert 0.015 < e.grasp_width < open_gap - 0.015, (e.name, e.grasp_width, open_gap)
