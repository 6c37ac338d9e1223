import numpy as np
import pytest

from hint.types import Box, Commitment, Observation, Role, TargetState, View


def test_box_geometry_and_validation():
    a = Box(0, 0, 10, 10)
    b = Box(5, 5, 15, 15)
    assert a.area == 100 and a.width == 10 and a.height == 10
    assert a.iou(b) == pytest.approx(25 / 175)
    assert a.as_xyxy() == (0, 0, 10, 10)
    with pytest.raises(ValueError, match="x1 < x2"):
        Box(10, 0, 10, 5)
    with pytest.raises(ValueError, match="finite"):
        Box(0, 0, float("nan"), 5)


def test_target_state_checks_mask_and_confidence():
    mask = np.zeros((4, 5), bool)
    s = TargetState(View.GLOBAL, Box(0, 0, 2, 2), 0.9, mask)
    assert s.found
    assert not TargetState(View.LEFT_WRIST, None, 0.0).found
    with pytest.raises(ValueError, match="confidence"):
        TargetState(View.GLOBAL, None, 1.5)
    with pytest.raises(ValueError, match="boolean"):
        TargetState(View.GLOBAL, None, 0.5, np.zeros((4, 5), np.uint8))


def test_observation_validate_names_the_bad_field():
    img = np.zeros((8, 8, 3), np.uint8)
    Observation({View.GLOBAL: img}, np.zeros(14), np.zeros(14), task="t").validate()
    with pytest.raises(ValueError, match="state contains NaN"):
        Observation({View.GLOBAL: img}, np.array([0.0, np.nan])).validate()
    with pytest.raises(ValueError, match="'left_wrist' must be uint8"):
        Observation({View.LEFT_WRIST: img.astype(float)}, np.zeros(2)).validate()


def test_views_and_roles_print_as_their_names():
    assert str(View.RIGHT_WRIST) == "right_wrist"
    c = Commitment("pick up the apple", "apple", Role.OBJECT, 0)
    assert f"{c.role}" == "object"
