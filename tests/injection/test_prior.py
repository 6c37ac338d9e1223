import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from hint.injection.prior import (
    letterbox_geometry,
    letterbox_prior,
    patch_prior,
    token_map,
    view_priors,
)


def test_exact_fractions_on_a_divisible_grid():
    mask = np.zeros((224, 224), bool)
    mask[0:14, 0:7] = True  # half of patch (0, 0)
    mask[14:28, 14:28] = True  # all of patch (1, 1)
    p = patch_prior(mask, 16)
    assert p.dtype == np.float32 and p.shape == (256,)
    assert p[0] == pytest.approx(0.5) and p[17] == pytest.approx(1.0)
    assert p.sum() == pytest.approx(1.5)


def test_448_gives_a_32x32_grid():
    mask = np.ones((448, 448), bool)
    p = patch_prior(mask, 32)
    assert p.shape == (1024,) and np.allclose(p, 1.0)


@settings(max_examples=25, deadline=None)
@given(
    h=st.integers(8, 60),
    w=st.integers(8, 60),
    g=st.sampled_from([2, 4, 7]),
    seed=st.integers(0, 99),
)
def test_equals_area_resize_then_patch_mean(h, w, g, seed):
    mask = np.random.default_rng(seed).random((h, w)) > 0.6
    # an area resize to an integer multiple of the source is a pixel repeat: reference
    big = np.kron(mask.astype(np.float64), np.ones((g, g)))  # (h*g, w*g)
    ref = big.reshape(g, h, g, w).mean(axis=(1, 3)).reshape(-1)
    assert np.allclose(patch_prior(mask, g), ref, atol=1e-5)


def test_matches_torch_area_resize_when_sizes_divide():
    mask = np.random.default_rng(1).random((112, 112)) > 0.5
    t = torch.from_numpy(mask).float()[None, None]
    up = F.interpolate(t, size=(224, 224), mode="area")
    ref = F.avg_pool2d(up, 14).reshape(-1).numpy()
    assert np.allclose(patch_prior(mask, 16), ref, atol=1e-6)


def test_letterbox_follows_lerobot_resize_with_pad():
    from lerobot.policies.common.vla_utils import resize_with_pad_torch

    h, w = 120, 200  # wide camera: padded top and bottom
    rh, rw, top, left = letterbox_geometry(h, w, (224, 224))
    ones = torch.ones(1, h, w, 3)
    canvas = resize_with_pad_torch(ones, 224, 224)[0, ..., 0]
    rows = torch.nonzero(canvas.sum(1) > 0).reshape(-1)
    assert (int(rows[0]), int(rows[-1]) + 1) == (top, top + rh) and (rw, left) == (224, 0)
    p = letterbox_prior(np.ones((h, w), bool), 16).reshape(16, 16)
    # the prior of a full mask is the letterboxed canvas' patch coverage
    ref = F.avg_pool2d(canvas[None, None], 14)[0, 0].numpy()
    assert np.allclose(p, ref, atol=1e-5)
    assert p[0].sum() == 0 and p[8].min() == pytest.approx(1.0)


def test_letterbox_is_plain_at_the_policy_size():
    mask = np.random.default_rng(2).random((224, 224)) > 0.5
    assert np.array_equal(letterbox_prior(mask, 16), patch_prior(mask, 16))


def test_view_priors_zero_for_unrouted_and_low_confidence():
    m = np.ones((28, 28), bool)
    out = view_priors(
        {"global": m, "left_wrist": m, "right_wrist": m},
        routed=["global", "left_wrist"],
        confidences={"global": 0.9, "left_wrist": 0.49, "right_wrist": 1.0},
        grid=2,
    )
    assert np.allclose(out["global"], 1.0)
    assert not out["left_wrist"].any() and not out["right_wrist"].any()
    assert view_priors({"global": None}, ["global"], grid=2)["global"].shape == (4,)


def test_token_map_order_and_nonvisual_zeros():
    pri = {"b": np.full(4, 0.5, np.float32), "a": np.ones(4, np.float32)}
    tm = token_map(pri, ["a", "c", "b"], 4, n_nonvisual=3)
    assert tm.shape == (15,)
    assert np.array_equal(tm, np.r_[np.ones(4), np.zeros(4), np.full(4, 0.5), np.zeros(3)])
    batched = token_map({"a": np.ones((2, 4))}, ["a", "b"], 4, 1)
    assert batched.shape == (2, 9)
    with pytest.raises(ValueError, match="tokens per view"):
        token_map({"a": np.ones(5)}, ["a"], 4)


def test_bad_masks():
    with pytest.raises(ValueError, match="2-D"):
        patch_prior(np.ones((2, 2, 2), bool))
    with pytest.raises(TypeError, match="bool"):
        patch_prior(np.ones((4, 4), np.int64))
