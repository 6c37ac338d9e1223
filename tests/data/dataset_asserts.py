"""Assertions on whole LeRobot datasets, shared by the data and bench tests."""

import numpy as np


def assert_same_frames(got, want) -> None:
    """Every item of dataset ``got`` equals ``want``'s, column by column."""
    for i in range(len(want)):
        a, b = got[i], want[i]
        for key in b:
            if key == "task":
                assert a[key] == b[key]
            else:
                np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)
