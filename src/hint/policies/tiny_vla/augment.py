"""Colour augmentation of training images (pure functions on a batch).

OOD items and letters differ from the training ones mostly in colour; the policies of
the first runs came above an unseen item and never went down to it. Jittering hue,
saturation, contrast and brightness in training is the usual remedy. One draw per
sample is applied to all of its camera views (one scene, one light), from the
training generator, so a resumed run draws what an uninterrupted one would.

The hue turn and the saturation scale are one 3x3 matrix in YIQ space (luma kept,
the chroma plane rotated and scaled), so the whole jitter is a matrix product, a
mean-preserving scale (contrast) and a gain (brightness).

On a highlighted image the jitter also turns the highlight's own colour, which the
closed loop always draws in one style. ``jitter_colors_under_highlight`` jitters only
the scene: it solves the blend for the scene under the highlight, jitters that and
draws the highlight again (``--keep-highlight``; docs/tiny_vla.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

# RGB -> YIQ (NTSC); its inverse is computed, so the round trip is exact to float
_RGB_TO_YIQ = torch.tensor(
    [[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]],
    dtype=torch.float64,
)
_YIQ_TO_RGB = torch.linalg.inv(_RGB_TO_YIQ)


def hue_saturation_matrices(hue_rad: torch.Tensor, saturation: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) RGB -> RGB matrices turning the hue by ``hue_rad`` and scaling the
    saturation by ``saturation`` (both (B,)); 0 and 1 give the identity."""
    c, s = torch.cos(hue_rad.double()) * saturation, torch.sin(hue_rad.double()) * saturation
    chroma = torch.zeros(len(hue_rad), 3, 3, dtype=torch.float64)
    chroma[:, 0, 0] = 1.0
    chroma[:, 1, 1], chroma[:, 1, 2] = c, -s
    chroma[:, 2, 1], chroma[:, 2, 2] = s, c
    return (_YIQ_TO_RGB @ chroma @ _RGB_TO_YIQ).float()


@dataclass(frozen=True)
class JitterDraw:
    """One batch's colour changes: a (B, 3, 3) hue/saturation matrix, (B,) contrast and
    brightness scales, and which samples keep their true colours ((B,) bool, None: none)."""

    matrix: torch.Tensor
    contrast: torch.Tensor
    brightness: torch.Tensor
    keep: torch.Tensor | None


def draw_jitter(
    batch: int, strength: float, hue_deg: float, gen: torch.Generator, prob: float = 1.0
) -> JitterDraw | None:
    """The random colour changes of ``jitter_colors`` for ``batch`` samples (None when
    the jitter is off; nothing is drawn then)."""
    if (strength == 0 and hue_deg == 0) or prob == 0:
        return None
    u = torch.rand(batch, 4, generator=gen, dtype=torch.float64) * 2 - 1  # U(-1, 1)
    keep = None
    if prob < 1:  # the kept samples pass through bit for bit
        keep = torch.rand(batch, generator=gen, dtype=torch.float64) >= prob
    hue = u[:, 0] * math.radians(hue_deg)
    saturation, contrast, brightness = (1 + strength * u[:, k] for k in (1, 2, 3))
    return JitterDraw(
        hue_saturation_matrices(hue, saturation), contrast.float(), brightness.float(), keep
    )


def apply_jitter(view: torch.Tensor, d: JitterDraw) -> torch.Tensor:
    """``view`` ((B, 3, H, W) in [0, 1]) with every sample's change applied (``d.keep``
    is not looked at: the callers pass the kept samples through themselves)."""
    b = view.shape[0]
    x = torch.einsum("bij,bjhw->bihw", d.matrix.to(view.device), view)
    grey = (x * _RGB_TO_YIQ[0].float().view(1, 3, 1, 1)).sum(1, keepdim=True)
    mean = grey.mean(dim=(2, 3), keepdim=True)
    x = (x - mean) * d.contrast.to(view.device).view(b, 1, 1, 1) + mean
    return (x * d.brightness.to(view.device).view(b, 1, 1, 1)).clamp_(0.0, 1.0)


def _pass_kept(d: JitterDraw, original: torch.Tensor, changed: torch.Tensor) -> torch.Tensor:
    if d.keep is None:
        return changed
    return torch.where(d.keep.to(original.device).view(-1, 1, 1, 1), original, changed)


def jitter_colors(
    views: list[torch.Tensor],
    strength: float,
    hue_deg: float,
    gen: torch.Generator,
    prob: float = 1.0,
) -> list[torch.Tensor]:
    """``views`` (each (B, 3, H, W), values in [0, 1]) with one random colour change per
    sample: hue turned by U(-hue_deg, hue_deg) degrees; saturation, contrast and
    brightness scaled by U(1 - strength, 1 + strength) each. Each sample is changed with
    probability ``prob`` and left exact otherwise (so training also sees the true colours,
    as the closed loop on ID scenes does). ``strength = hue_deg = 0`` or ``prob = 0``
    returns the views unchanged and draws nothing."""
    d = draw_jitter(views[0].shape[0], strength, hue_deg, gen, prob)
    if d is None:
        return views
    return [_pass_kept(d, v, apply_jitter(v, d)) for v in views]


def unblend_highlight(view: torch.Tensor, masks: torch.Tensor, style) -> torch.Tensor:
    """The scene under a drawn highlight: inside ``masks`` ((B, H, W) bool) the blend
    ``(1 - a) I + a c`` of ``style`` (a ``HighlightStyle``) solved for ``I`` (to within
    the uint8 rounding; the opaque contour's pixels come out near white, and are drawn
    over again anyway)."""
    a = float(style.alpha)
    if a >= 1:  # an opaque fill hides the scene: nothing to recover
        return view
    tint = a * torch.tensor(style.color, dtype=view.dtype, device=view.device).view(1, 3, 1, 1)
    scene = ((view - tint / 255.0) / (1.0 - a)).clamp(0.0, 1.0)
    return torch.where(masks[:, None], scene, view)


def jitter_colors_under_highlight(
    views: list[torch.Tensor],
    masks: list[torch.Tensor],
    style,
    strength: float,
    hue_deg: float,
    gen: torch.Generator,
    prob: float = 1.0,
) -> list[torch.Tensor]:
    """``jitter_colors`` for highlighted views that leaves the highlight in its true
    colours: the scene under each view's highlight (``masks``: (B, H, W) bool, where the
    highlight was drawn; empty where none was) is recovered, jittered and highlighted
    again in ``style`` (a ``HighlightStyle``), as the closed loop draws it. The same
    draws as ``jitter_colors`` (same generator, same order); kept samples pass through."""
    from hint.injection.highlight import highlight_torch

    d = draw_jitter(views[0].shape[0], strength, hue_deg, gen, prob)
    if d is None:
        return views
    out = []
    for v, m in zip(views, masks, strict=True):
        jittered = apply_jitter(unblend_highlight(v, m, style), d)
        width = style.contour_width(*v.shape[-2:])
        redrawn = highlight_torch(jittered, m, style.color, style.alpha, width, style.contour_color)
        out.append(_pass_kept(d, v, redrawn))
    return out


def shift_views(
    views: list[torch.Tensor],
    target_xy: torch.Tensor | None,
    pad: int,
    gen: torch.Generator,
) -> tuple[list[torch.Tensor], torch.Tensor | None]:
    """Random-shift augmentation (DrQ's, as Diffusion Policy's random crop): every view of
    every sample ((B, 3, H, W)) moved by its own whole number of pixels in
    [-pad, pad] along each axis, the border filled by repeating the edge pixels.

    With few scenes the encoder can fit where things sit in the image instead of where
    they sit against the hand; a shift keeps the hand-object offset and breaks the
    absolute position. ``target_xy`` ((B, V, 2) box centres in [-1, 1], NaN: none) moves
    with its view. ``pad = 0`` returns the inputs and draws nothing."""
    if pad == 0:
        return views, target_xy
    b, h, w = views[0].shape[0], views[0].shape[-2], views[0].shape[-1]
    offsets = torch.randint(0, 2 * pad + 1, (len(views), b, 2), generator=gen)
    rows, cols = torch.arange(h), torch.arange(w)
    batch = torch.arange(b)[:, None, None]
    out = []
    for v, off in zip(views, offsets, strict=True):
        padded = torch.nn.functional.pad(v, (pad, pad, pad, pad), mode="replicate")
        r = (rows[None, :] + off[:, 0:1])[:, :, None]  # (B, H, 1)
        c = (cols[None, :] + off[:, 1:2])[:, None, :]  # (B, 1, W)
        out.append(padded.permute(0, 2, 3, 1)[batch, r, c].permute(0, 3, 1, 2).contiguous())
    if target_xy is not None:
        # a pixel at p moves to p - (offset - pad): the centre by 2 (offset - pad) / size
        moved = (offsets - pad).permute(1, 0, 2).to(target_xy.dtype)  # (B, V, [dy, dx])
        scale = torch.tensor([2.0 / w, 2.0 / h], dtype=target_xy.dtype)
        target_xy = target_xy - moved.flip(-1) * scale
    return out, target_xy
