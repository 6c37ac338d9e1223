"""View-routed patch-level attention prior (paper Eq. patch_weight and token_map).

``w_j`` is the fraction of patch j's image-space support covered by the target
mask after the mask is mapped to the policy's input resolution. It is computed
exactly with area weights: every source pixel contributes the part of its area
that falls into each patch, so ``patch_prior`` equals an area (box-filter) resize
of the mask to the policy resolution followed by the mean over each patch, for any
source size. Two geometries:

- ``patch_prior(mask, grid)``: the view is stretched to the policy input (a plain
  resize, e.g. a 224x224 camera for pi0.5, or any policy that resizes).
- ``letterbox_prior(mask, grid, size)``: the geometry of LeRobot's
  ``resize_with_pad_torch`` (pi0.5 keeps the aspect ratio, scales by
  ``int(h / ratio)``, and pads the rest centred): padding patches get zero.

``view_priors`` applies the routing rule (zero for non-routed views and for
tracking confidence below 0.5) and ``token_map`` lays the per-view priors out
along a policy's key sequence.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence

import numpy as np

CONFIDENCE_THRESHOLD = 0.5  # tau_trk, the tracker's re-grounding threshold


def _grid_hw(grid) -> tuple[int, int]:
    gh, gw = (grid, grid) if np.isscalar(grid) else tuple(grid)
    if int(gh) < 1 or int(gw) < 1:
        raise ValueError(f"grid must be positive, got {grid}")
    return int(gh), int(gw)


def _check_mask(mask) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"mask must be 2-D HxW, got shape {mask.shape}")
    if mask.dtype != np.bool_ and not np.issubdtype(mask.dtype, np.floating):
        raise TypeError(f"mask must be bool (or float coverage in [0,1]), got {mask.dtype}")
    return mask


@functools.lru_cache(maxsize=64)
def area_weights(n_src: int, n_cells: int, start: float = 0.0, extent: float | None = None):
    """(n_cells, n_src) float32: the share of each cell covered by each source pixel.

    The ``n_src`` source pixels are laid over ``[start, start + extent)`` of a line of
    ``n_cells`` unit cells (the whole line by default); rows sum to the cell's
    covered fraction (1 inside the image, 0 in padding).
    """
    extent = float(n_cells) if extent is None else float(extent)
    edges = start + np.arange(n_src + 1, dtype=np.float64) * (extent / n_src)
    lo, hi = edges[:-1], edges[1:]
    cells = np.arange(n_cells, dtype=np.float64)[:, None]
    overlap = np.clip(np.minimum(hi, cells + 1) - np.maximum(lo, cells), 0.0, None)
    out = overlap.astype(np.float32)
    out.setflags(write=False)  # cached and shared
    return out


def _prior(mask: np.ndarray, wy: np.ndarray, wx: np.ndarray) -> np.ndarray:
    # only the mask's bounding box contributes: multiply that block of the weights
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return np.zeros(wy.shape[0] * wx.shape[0], dtype=np.float32)
    cols = np.flatnonzero(mask.any(axis=0))
    y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    m = mask[y0:y1, x0:x1].astype(np.float32)
    out = wy[:, y0:y1] @ m @ wx[:, x0:x1].T
    return np.clip(out, 0.0, 1.0).reshape(-1).astype(np.float32, copy=False)


def patch_prior(mask, grid=16) -> np.ndarray:
    """Fraction of each patch covered, row-major, float32 (grid*grid,).

    ``grid`` is the policy's patch grid (16 for 224/14, 32 for 448/14) or (rows, cols).
    """
    mask = _check_mask(mask)
    gh, gw = _grid_hw(grid)
    h, w = mask.shape
    return _prior(mask, area_weights(h, gh), area_weights(w, gw))


def letterbox_geometry(height: int, width: int, size: tuple[int, int]):
    """(resized_h, resized_w, pad_top, pad_left) of LeRobot's ``resize_with_pad_torch``."""
    out_h, out_w = size
    ratio = max(width / out_w, height / out_h)
    rh, rw = int(height / ratio), int(width / ratio)
    return rh, rw, (out_h - rh) // 2, (out_w - rw) // 2


def letterbox_prior(mask, grid=16, size: tuple[int, int] = (224, 224)) -> np.ndarray:
    """Patch prior in the letterboxed frame pi0.5 sees (padding patches are 0).

    An image already at ``size`` is not padded by LeRobot, and this equals ``patch_prior``.
    """
    mask = _check_mask(mask)
    gh, gw = _grid_hw(grid)
    h, w = mask.shape
    out_h, out_w = size
    if (h, w) == (out_h, out_w):
        return patch_prior(mask, (gh, gw))
    rh, rw, top, left = letterbox_geometry(h, w, size)
    # positions in units of patches: canvas pixel p lies in patch p * g / out
    wy = area_weights(h, gh, top * gh / out_h, rh * gh / out_h)
    wx = area_weights(w, gw, left * gw / out_w, rw * gw / out_w)
    return _prior(mask, wy, wx)


def view_priors(
    masks: Mapping[str, np.ndarray | None],
    routed: Sequence[str],
    confidences: Mapping[str, float] | None = None,
    grid=16,
    letterbox: tuple[int, int] | None = None,
    threshold: float = CONFIDENCE_THRESHOLD,
) -> dict[str, np.ndarray]:
    """Per-view priors with the routing rule applied.

    ``masks`` maps view -> bool mask (or None when the tracker has nothing);
    views not in ``routed``, with no mask, or with confidence < ``threshold`` get
    zeros. ``letterbox`` = the policy input size to use ``letterbox_prior``.
    """
    gh, gw = _grid_hw(grid)
    routed = {str(v) for v in routed}
    out = {}
    for view, mask in masks.items():
        view = str(view)
        conf = 1.0 if confidences is None else float(confidences.get(view, 0.0))
        if view not in routed or mask is None or not conf >= threshold:
            out[view] = np.zeros(gh * gw, dtype=np.float32)
        elif letterbox is not None:
            out[view] = letterbox_prior(mask, (gh, gw), letterbox)
        else:
            out[view] = patch_prior(mask, (gh, gw))
    return out


def token_map(
    priors: Mapping[str, np.ndarray],
    camera_order: Sequence[str],
    tokens_per_view: int,
    n_nonvisual: int = 0,
) -> np.ndarray:
    """Concat(w^{v1}, ..., w^{vn}, 0_{N_nv}) over the policy's camera order.

    Cameras missing from ``priors`` get zeros; a prior may be (N,) or batched (B, N)
    and the result is then (B, n*N + N_nv).
    """
    batch = None
    for v in camera_order:
        p = priors.get(v)
        if p is None:
            continue
        p = np.asarray(p, dtype=np.float32)
        if p.shape[-1] != tokens_per_view:
            raise ValueError(
                f"prior for '{v}' has {p.shape[-1]} entries; the policy has {tokens_per_view} "
                "tokens per view (check the grid)"
            )
        if p.ndim == 2:
            if batch is not None and p.shape[0] != batch:
                raise ValueError("priors have different batch sizes")
            batch = p.shape[0]
    lead = () if batch is None else (batch,)
    parts = []
    for v in camera_order:
        p = priors.get(v)
        if p is None:
            parts.append(np.zeros((*lead, tokens_per_view), dtype=np.float32))
        else:
            parts.append(np.broadcast_to(np.asarray(p, dtype=np.float32), (*lead, tokens_per_view)))
    parts.append(np.zeros((*lead, n_nonvisual), dtype=np.float32))
    return np.concatenate(parts, axis=-1)
