import numpy as np
import pytest
import torch

from hint.injection.highlight import blend_table, contour, highlight, highlight_torch


def _disk(h, w, cy, cx, r):
    yy, xx = np.mgrid[:h, :w]
    return (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r


def test_formula_inside_mask_and_untouched_outside(rng):
    img = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    mask = _disk(40, 50, 20, 25, 9)
    out = highlight(img, mask, contour_px=0)
    expect = (1 - 0.32) * img.astype(np.float64) + 0.32 * np.array([0, 220, 120])
    assert np.abs(out[mask].astype(np.float64) - expect[mask]).max() <= 0.5 + 1e-6
    assert np.array_equal(out[~mask], img[~mask])
    assert out.dtype == np.uint8 and out.shape == img.shape


def test_contour_is_a_band_of_contour_px_on_the_inner_boundary():
    mask = np.zeros((30, 30), bool)
    mask[5:25, 8:22] = True  # 20 x 14 rectangle
    ring = contour(mask, 3)
    inner = np.zeros_like(mask)
    inner[8:22, 11:19] = True
    assert np.array_equal(ring, mask & ~inner)
    img = np.full((30, 30, 3), 10, np.uint8)
    out = highlight(img, mask)
    assert (out[ring] == 255).all()
    assert (out[inner] != 255).all()


def test_no_contour_along_the_image_edge():
    mask = np.zeros((20, 20), bool)
    mask[:10, :10] = True  # touches the top and left frame edges
    ring = contour(mask, 2)
    assert not ring[0, :7].any() and not ring[:7, 0].any()
    assert ring[9, 3] and ring[3, 8]


def test_empty_mask_returns_the_image_unchanged(rng):
    img = rng.integers(0, 256, (8, 9, 3), dtype=np.uint8)
    out = highlight(img, np.zeros((8, 9), bool))
    assert np.array_equal(out, img) and out is not img


def test_input_is_not_modified(rng):
    img = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    before = img.copy()
    highlight(img, _disk(16, 16, 8, 8, 5))
    assert np.array_equal(img, before)


def test_bad_inputs_have_clear_errors():
    img = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(TypeError, match="uint8"):
        highlight(img.astype(np.float32), np.zeros((8, 8), bool))
    with pytest.raises(ValueError, match="does not match"):
        highlight(img, np.zeros((8, 7), bool))
    with pytest.raises(TypeError, match="bool"):
        highlight(img, np.zeros((8, 8), np.uint8))
    with pytest.raises(ValueError, match="HxWx3"):
        highlight(np.zeros((8, 8), np.uint8), np.zeros((8, 8), bool))
    with pytest.raises(ValueError, match="alpha"):
        highlight(img, np.zeros((8, 8), bool), alpha=1.5)


def test_torch_batch_gives_the_same_pixels(rng):
    b, h, w = 3, 37, 45
    imgs = rng.integers(0, 256, (b, h, w, 3), dtype=np.uint8)
    masks = np.stack([_disk(h, w, 18, 22, 10), _disk(h, w, 0, 0, 14), np.zeros((h, w), bool)])
    expect = np.stack([highlight(imgs[i], masks[i]) for i in range(b)])
    x = torch.from_numpy(imgs).permute(0, 3, 1, 2).float() / 255.0
    got = highlight_torch(x, torch.from_numpy(masks))
    got_u8 = torch.round(got * 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()
    assert np.array_equal(got_u8, expect)
    # outside the masks the tensor is returned bit for bit
    outside = ~torch.from_numpy(masks)[:, None].expand_as(x)
    assert torch.equal(got[outside], x[outside])


def test_torch_table_agrees_for_every_level():
    levels = torch.arange(256, dtype=torch.float32).view(1, 1, 1, 256).expand(1, 3, 1, 256)
    got = highlight_torch(levels / 255.0, torch.ones(1, 1, 256, dtype=torch.bool), contour_px=0)
    got = torch.round(got[0, :, 0] * 255).to(torch.uint8).numpy()
    assert np.array_equal(got, blend_table())


def test_torch_bad_inputs():
    with pytest.raises(ValueError, match="does not match"):
        highlight_torch(torch.zeros(1, 3, 4, 4), torch.zeros(1, 4, 5, dtype=torch.bool))
    with pytest.raises(TypeError, match="float"):
        highlight_torch(torch.zeros(1, 3, 4, 4, dtype=torch.uint8), torch.zeros(1, 4, 4).bool())


def test_opencv_and_numpy_paths_agree(rng, monkeypatch):
    from hint.injection import highlight as hl

    imgs = rng.integers(0, 256, (4, 50, 60, 3), dtype=np.uint8)
    masks = [_disk(50, 60, 25, 30, 12), _disk(50, 60, 0, 59, 20), _disk(50, 60, 40, 10, 2)]
    masks.append(rng.random((50, 60)) > 0.5)  # ragged mask, many boundaries
    fast = [highlight(im, m) for im, m in zip(imgs, masks, strict=True)]
    rings = [contour(m, 3) for m in masks]
    monkeypatch.setattr(hl, "_cv2", None)
    monkeypatch.setattr(hl, "_TABLES", {})
    slow = [highlight(im, m) for im, m in zip(imgs, masks, strict=True)]
    assert all(np.array_equal(a, b) for a, b in zip(fast, slow, strict=True))
    assert all(np.array_equal(contour(m, 3), r) for m, r in zip(masks, rings, strict=True))


def test_contour_width_scales_below_the_papers_input_size(rng):
    from hint.injection.highlight import FIXED_CONTOUR_STYLE, HighlightStyle

    s = HighlightStyle()
    # the paper's 3 px at its 224 / 448 px inputs; thinner on smaller images, never 0
    assert [s.contour_width(n, n) for n in (448, 224, 150, 96, 28)] == [3, 3, 2, 1, 1]
    assert s.contour_width(96, 640) == 1  # the short side counts
    assert FIXED_CONTOUR_STYLE.contour_width(96, 96) == 3
    assert HighlightStyle(contour_px=0).contour_width(96, 96) == 0
    with pytest.raises(ValueError, match="contour_reference"):
        HighlightStyle(contour_reference=0)
    # apply() is highlight() at that width
    img = rng.integers(0, 256, (96, 96, 3), dtype=np.uint8)
    mask = np.zeros((96, 96), bool)
    mask[30:50, 20:45] = True
    assert np.array_equal(s.apply(img, mask), highlight(img, mask, contour_px=1))
    assert np.array_equal(FIXED_CONTOUR_STYLE.apply(img, mask), highlight(img, mask))
    # records: round trip, and a record from before contour_reference means a fixed width
    assert HighlightStyle.from_dict(s.to_dict()) == s
    legacy = {k: v for k, v in s.to_dict().items() if k != "contour_reference"}
    assert HighlightStyle.from_dict(legacy) == FIXED_CONTOUR_STYLE
    with pytest.raises(ValueError, match="unknown highlight style"):
        HighlightStyle.from_dict({"colour": [0, 0, 0]})
