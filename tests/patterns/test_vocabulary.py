import numpy as np
import pytest

from hint.patterns.vocabulary import (
    BIMANUAL,
    FAMILIES,
    SINGLE_ARM,
    UnknownLabelError,
    family_of,
    get_vocabulary,
    routed_views,
    target_role,
)
from hint.types import Family, Role, View


def test_family_order_is_the_progress_vector_order():
    assert [f.slug for f in FAMILIES] == [
        "free_move",
        "pre_contact",
        "transport_contact",
        "dexterous_contact",
    ]


def test_bimanual_labels_match_the_paper():
    expected = {
        1: (Family.FREE_MOVE, (View.GLOBAL,), Role.OBJECT, False),
        2: (Family.PRE_CONTACT, (View.LEFT_WRIST,), Role.OBJECT, False),
        3: (Family.PRE_CONTACT, (View.RIGHT_WRIST,), Role.OBJECT, False),
        4: (Family.DEXTEROUS_CONTACT, (View.LEFT_WRIST,), Role.GOAL, True),
        5: (Family.DEXTEROUS_CONTACT, (View.RIGHT_WRIST,), Role.GOAL, True),
        6: (Family.TRANSPORT_CONTACT, (View.GLOBAL,), Role.GOAL, False),
    }
    assert BIMANUAL.ids == tuple(expected)
    for label, (fam, views, role, effort) in expected.items():
        assert family_of(label) is fam
        assert routed_views(label) == views
        assert target_role(label) is role
        assert BIMANUAL.uses_effort(label) is effort
        assert BIMANUAL.is_contact_side(label) is (label != 1)


def test_single_arm_mode_has_four_labels_one_per_family():
    assert SINGLE_ARM.num_labels == 4
    assert {SINGLE_ARM.family(i) for i in SINGLE_ARM.ids} == set(Family)
    assert SINGLE_ARM.routed_views(2) == (View.WRIST,)
    assert SINGLE_ARM.views == (View.GLOBAL, View.WRIST)
    assert get_vocabulary("single_arm") is SINGLE_ARM


def test_unknown_labels_are_rejected_with_the_vocabulary_listed():
    with pytest.raises(UnknownLabelError, match=r"1\.\.6"):
        BIMANUAL.pattern(7)
    with pytest.raises(UnknownLabelError, match="frame 2 has unknown pattern label 0"):
        BIMANUAL.validate_labels(np.array([1, 2, 0, 9]))
    with pytest.raises(UnknownLabelError, match="integers"):
        BIMANUAL.validate_labels(np.array([1.0, 2.5]))
    with pytest.raises(ValueError, match="unknown vocabulary"):
        get_vocabulary("trimanual")


def test_family_index_is_vectorised():
    np.testing.assert_array_equal(
        BIMANUAL.family_index(np.array([1, 2, 3, 4, 5, 6])), [0, 1, 1, 3, 3, 2]
    )
