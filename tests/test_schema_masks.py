import numpy as np
import pytest
import torch

from hint.data.schema import ground_truth_features, mask_key, pack_mask, unpack_mask


@pytest.mark.parametrize("shape", [(224, 224), (7, 5), (1, 1)])
def test_mask_pack_round_trip(shape):
    rng = np.random.default_rng(0)
    mask = rng.random(shape) > 0.6
    packed = pack_mask(mask)
    assert packed.dtype == np.uint8 and packed.shape == ((shape[0] * shape[1] + 7) // 8,)
    np.testing.assert_array_equal(unpack_mask(packed, *shape), mask)
    # LeRobot hands integer columns back as int64 torch tensors
    np.testing.assert_array_equal(unpack_mask(torch.from_numpy(packed).long(), *shape), mask)


def test_mask_errors_and_features():
    with pytest.raises(ValueError, match="2-D"):
        pack_mask(np.zeros((2, 2, 1), bool))
    with pytest.raises(ValueError, match="needs"):
        unpack_mask(np.zeros(3, np.uint8), 8, 8)
    feats = ground_truth_features((224, 224))
    assert feats[mask_key("global")]["shape"] == (6272,)
