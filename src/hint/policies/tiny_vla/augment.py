"""Colour augmentation of training images (pure functions on a batch).

OOD items and letters differ from the training ones mostly in colour; the policies of
the first runs came above an unseen item and never went down to it. Jittering hue,
saturation, contrast and brightness in training is the usual remedy. One draw per
sample is applied to all of its camera views (one scene, one light), from the
training generator, so a resumed run draws what an uninterrupted one would.

The hue turn and the saturation scale are one 3x3 matrix in YIQ space (luma kept,
the chroma plane rotated and scaled), so the whole jitter is a matrix product, a
mean-preserving scale (contrast) and a gain (brightness).
"""

from __future__ import annotations

import math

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
    if (strength == 0 and hue_deg == 0) or prob == 0:
        return views
    b = views[0].shape[0]
    u = torch.rand(b, 4, generator=gen, dtype=torch.float64) * 2 - 1  # U(-1, 1)
    keep = None
    if prob < 1:  # the kept samples pass through bit for bit
        keep = (torch.rand(b, generator=gen, dtype=torch.float64) >= prob).view(b, 1, 1, 1)
    hue = u[:, 0] * math.radians(hue_deg)
    saturation, contrast, brightness = (1 + strength * u[:, k] for k in (1, 2, 3))
    m = hue_saturation_matrices(hue, saturation)
    contrast, brightness = contrast.float().view(b, 1, 1, 1), brightness.float().view(b, 1, 1, 1)
    out = []
    for v in views:
        x = torch.einsum("bij,bjhw->bihw", m.to(v.device), v)
        grey = (x * _RGB_TO_YIQ[0].float().view(1, 3, 1, 1)).sum(1, keepdim=True)
        mean = grey.mean(dim=(2, 3), keepdim=True)
        x = (x - mean) * contrast.to(v.device) + mean
        x = (x * brightness.to(v.device)).clamp_(0.0, 1.0)
        out.append(x if keep is None else torch.where(keep.to(v.device), v, x))
    return out
