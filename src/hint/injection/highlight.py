"""Pixel-level visual semantic highlighting (paper Eq. highlight).

    I' = (1 - alpha * S) * I + alpha * S * c      inside the target mask S,
    plus an opaque contour of ``contour_px`` pixels on the inner mask boundary.

Two implementations give the same pixels:

- ``highlight``: one uint8 HxWx3 image and a bool HxW mask (numpy). The blend is
  defined by a per-channel table (float32 formula, rounded); OpenCV's SIMD
  ``addWeighted`` is used when it reproduces that table on all 256 levels
  (checked once per colour/opacity), else the table itself. Only the mask's
  bounding box is touched.
- ``highlight_torch``: a batch of float (B,3,H,W) images in [0, 1] (what LeRobot
  decodes) and bool (B,H,W) masks. Inside the mask it quantises to the uint8
  grid, applies the same float32 formula and rounds, so ``highlight_torch(I/255)
  * 255 == highlight(I)`` exactly: training renders offline to uint8 and
  deployment renders online, and the policy sees identical values.

The contour is the set of mask pixels within Chebyshev distance ``contour_px`` of a
non-mask pixel; the image border does not count as outside (a target cut by the
frame gets no contour along the frame edge).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

try:  # OpenCV (a LeRobot dependency) has SIMD lookup tables and erosion; numpy otherwise
    import cv2 as _cv2
except ImportError:  # pragma: no cover
    _cv2 = None

GREEN = (0, 220, 120)
WHITE = (255, 255, 255)


# The paper draws its 3 px contour on 224 and 448 px policy inputs.
PAPER_CONTOUR_REFERENCE = 224


@dataclass(frozen=True)
class HighlightStyle:
    """The paper's defaults (supplement: RGB (0,220,120), opacity 0.32, 3 px white contour).

    ``contour_px`` is the contour's width on an image whose short side is at least
    ``contour_reference`` px; a smaller image gets a proportionally thinner one (at least
    1 px), so that the "thin contour" stays thin: at 96 px a 3 px ring covers a whole
    HINT-Bench item and the highlight becomes a white blob, like a white plate
    (docs/injection.md). ``contour_reference=None``: ``contour_px`` at every size (how
    every render was drawn before 2026-12-18).
    """

    color: tuple[int, int, int] = GREEN
    alpha: float = 0.32
    contour_px: int = 3
    contour_color: tuple[int, int, int] = WHITE
    contour_reference: int | None = PAPER_CONTOUR_REFERENCE

    def __post_init__(self) -> None:
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {self.alpha}")
        if self.contour_px < 0:
            raise ValueError(f"contour_px must be >= 0, got {self.contour_px}")
        if self.contour_reference is not None and self.contour_reference < 1:
            raise ValueError(
                f"contour_reference must be None or >= 1, got {self.contour_reference}"
            )
        for name in ("color", "contour_color"):
            c = getattr(self, name)
            if len(c) != 3 or not all(0 <= int(v) <= 255 for v in c):
                raise ValueError(f"{name} must be 3 integers in 0..255, got {c}")

    def contour_width(self, height: int, width: int) -> int:
        """The contour width, in pixels, on a ``height`` x ``width`` image."""
        short = min(int(height), int(width))
        if self.contour_px == 0 or self.contour_reference is None:
            return self.contour_px
        if short >= self.contour_reference:
            return self.contour_px
        return max(1, round(self.contour_px * short / self.contour_reference))

    def apply(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``highlight`` in this style, the contour width set by the image's size."""
        width = self.contour_width(*image.shape[:2])
        return highlight(image, mask, self.color, self.alpha, width, self.contour_color)

    def to_dict(self) -> dict:
        """JSON-ready (lists for colours), as render markers and policy configs record it."""
        return {
            f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
            for f in fields(self)
        }

    @classmethod
    def from_dict(cls, d: dict) -> HighlightStyle:
        """Inverse of ``to_dict``; a record without ``contour_reference`` was written before
        the width scaled with the image, so its width was ``contour_px`` at every size."""
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown highlight style field(s) {sorted(unknown)}")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**{"contour_reference": None, **kw})


# What every policy trained before the width scaled with the image saw.
FIXED_CONTOUR_STYLE = HighlightStyle(contour_reference=None)


def blend_table(color=GREEN, alpha: float = 0.32) -> np.ndarray:
    """(3, 256) uint8: the blended value of every input level, per channel (float32 math)."""
    levels = np.arange(256, dtype=np.float32)
    a = np.float32(alpha)
    keep = np.float32(1.0) - a
    table = np.empty((3, 256), dtype=np.uint8)
    for ch in range(3):
        tint = a * np.float32(color[ch])
        table[ch] = np.rint(levels * keep + tint).clip(0, 255).astype(np.uint8)
    return table


_TABLES: dict[tuple, tuple[np.ndarray, bool]] = {}


def _table(color, alpha) -> tuple[np.ndarray, bool]:
    """The blend table, and whether OpenCV's addWeighted reproduces it exactly.

    The blend is per channel and per value, so agreement on all 256 levels of each
    channel is agreement on every image; otherwise the table lookup is used.
    """
    key = (tuple(int(c) for c in color), float(alpha))
    if key not in _TABLES:
        table = blend_table(color, alpha)
        fast = False
        if _cv2 is not None:
            ramp = np.repeat(np.arange(256, dtype=np.uint8)[None, :, None], 3, axis=2)
            got = _cv2.addWeighted(ramp, 1.0 - alpha, _solid(ramp.shape, color), alpha, 0.0)
            fast = bool(np.array_equal(got[0].T, table))
        _TABLES[key] = (table, fast)
    return _TABLES[key]


_SOLIDS: dict[tuple, np.ndarray] = {}


def _solid(shape, color) -> np.ndarray:
    """A read-only HxWx3 image of one colour (a view of a cached, grown-on-demand one)."""
    key = tuple(int(c) for c in color)
    h, w = shape[:2]
    have = _SOLIDS.get(key)
    if have is None or have.shape[0] < h or have.shape[1] < w:
        hh, ww = (
            max(h, 0 if have is None else have.shape[0]),
            max(w, 0 if have is None else have.shape[1]),
        )
        have = np.empty((hh, ww, 3), dtype=np.uint8)
        have[...] = np.asarray(key, dtype=np.uint8)
        have.setflags(write=False)
        _SOLIDS[key] = have
    return have[:h, :w]


def _dilate_outside(mask: np.ndarray, r: int) -> np.ndarray:
    """Pixels within Chebyshev distance r of a False pixel (edge-replicated border)."""
    out = ~mask
    for axis in (0, 1):
        n = out.shape[axis]
        acc = out.copy()
        for s in range(1, min(r, n - 1) + 1):
            if axis == 0:
                acc[s:] |= out[:-s]
                acc[:-s] |= out[s:]
            else:
                acc[:, s:] |= out[:, :-s]
                acc[:, :-s] |= out[:, s:]
        out = acc
    return out


def contour(mask: np.ndarray, px: int) -> np.ndarray:
    """Inner boundary band of width ``px`` (bool HxW)."""
    if px == 0:
        return np.zeros_like(mask)
    if _cv2 is not None:
        # erosion by a (2px+1) square, replicated border == "not near an outside pixel"
        kernel = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
        inner = _cv2.erode(mask.view(np.uint8), kernel, borderType=_cv2.BORDER_REPLICATE)
        return mask & ~inner.view(bool)
    return mask & _dilate_outside(mask, px)


def _check(image: np.ndarray, mask: np.ndarray) -> None:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise TypeError(
            f"highlight expects a uint8 HxWx3 numpy image, got {type(image).__name__} "
            f"{getattr(image, 'dtype', '')}"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"highlight expects an HxWx3 image, got shape {image.shape}")
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
        raise TypeError(
            f"mask must be a bool numpy array, got {getattr(mask, 'dtype', type(mask))}"
        )
    if mask.shape != image.shape[:2]:
        raise ValueError(f"mask shape {mask.shape} does not match image size {image.shape[:2]}")


def highlight(
    image: np.ndarray,
    mask: np.ndarray,
    color=GREEN,
    alpha: float = 0.32,
    contour_px: int = 3,
    contour_color=WHITE,
) -> np.ndarray:
    """Return a highlighted copy of ``image`` (uint8 HxWx3); an empty mask returns it unchanged."""
    _check(image, mask)
    HighlightStyle(tuple(color), alpha, contour_px, tuple(contour_color), None)
    out = image.copy()
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return out
    cols = np.flatnonzero(mask.any(axis=0))
    # Work on the bounding box grown by the contour width (the erosion needs the margin).
    m = contour_px
    y0, y1 = max(rows[0] - m, 0), min(rows[-1] + m + 1, mask.shape[0])
    x0, x1 = max(cols[0] - m, 0), min(cols[-1] + m + 1, mask.shape[1])
    sub_mask = np.ascontiguousarray(mask[y0:y1, x0:x1])
    sub = out[y0:y1, x0:x1]  # a view: written in place
    table, fast = _table(color, alpha)
    if fast:  # OpenCV SIMD blend (verified equal to the table) and masked copies
        blended = _cv2.addWeighted(sub, 1.0 - alpha, _solid(sub.shape, color), alpha, 0.0)
        _cv2.copyTo(blended, sub_mask.view(np.uint8), sub)
        if contour_px:
            ring = contour(sub_mask, contour_px).view(np.uint8)
            _cv2.copyTo(_solid(sub.shape, contour_color), ring, sub)
        return out
    pix = sub[sub_mask]  # (N, 3)
    for ch in range(3):
        pix[:, ch] = table[ch][pix[:, ch]]
    sub[sub_mask] = pix
    if contour_px:
        sub[contour(sub_mask, contour_px)] = np.asarray(contour_color, dtype=np.uint8)
    return out


def highlight_torch(
    images,
    masks,
    color=GREEN,
    alpha: float = 0.32,
    contour_px: int = 3,
    contour_color=WHITE,
):
    """Batched highlight of float (B,3,H,W) images in [0, 1] with bool (B,H,W) masks.

    Returns a new tensor; pixels outside the masks are returned untouched, pixels
    inside are on the uint8 grid (value/255) and equal ``highlight`` on ``round(255*x)``.
    """
    import torch
    import torch.nn.functional as F

    if not torch.is_tensor(images) or not images.is_floating_point():
        raise TypeError("highlight_torch expects a float tensor (B,3,H,W) in [0, 1]")
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValueError(f"highlight_torch expects (B,3,H,W) images, got {tuple(images.shape)}")
    if not torch.is_tensor(masks) or masks.dtype != torch.bool:
        raise TypeError("masks must be a bool tensor (B,H,W)")
    if masks.shape != (images.shape[0], *images.shape[2:]):
        raise ValueError(
            f"masks shape {tuple(masks.shape)} does not match images {tuple(images.shape)}"
        )
    HighlightStyle(tuple(color), alpha, contour_px, tuple(contour_color), None)
    x = images.to(torch.float32)
    levels = torch.round(x * 255.0).clamp(0, 255)
    a = torch.tensor(alpha, dtype=torch.float32)
    keep = torch.tensor(1.0, dtype=torch.float32) - a
    tint = a * torch.tensor(color, dtype=torch.float32).view(1, 3, 1, 1)
    blended = torch.round(levels * keep + tint).clamp(0, 255)
    m = masks[:, None]
    out = torch.where(m, blended / 255.0, x)
    if contour_px:
        # Dilate the outside with an edge-replicated square window, as the numpy path does.
        outside = (~masks)[:, None].to(torch.float32)
        k = 2 * contour_px + 1
        padded = F.pad(outside, (contour_px,) * 4, mode="replicate")
        near_outside = F.max_pool2d(padded, k, stride=1) > 0
        ring = m & near_outside
        edge = torch.tensor(contour_color, dtype=torch.float32).view(1, 3, 1, 1) / 255.0
        out = torch.where(ring, edge.expand_as(out), out)
    return out.to(images.dtype)
