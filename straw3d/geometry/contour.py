"""Key-point distances to the fruit's centre and contour (paper, Sec. III-C, Fig. 4).

Pixel convention of docs/conventions.md: (u, v) with integer pixel centres, u = column, v = row.
"""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np

_STEP_PX = 0.25  # ray-marching step; the crossing is then refined linearly between two samples


@dataclass(frozen=True)
class ContourDistances:
    """Distances in pixels. ``dhat_* = d_* / d_*side``; ``d_tt`` = |tip - top|."""

    centre: tuple[float, float]
    d_top: float
    d_tip: float
    d_topside: float
    d_tipside: float
    dhat_top: float
    dhat_tip: float
    d_tt: float

    def to_dict(self) -> dict:
        return asdict(self)


def mask_centre(mask: np.ndarray) -> np.ndarray:
    """Centre of mass (u, v) of the fruit pixels (mask > 0)."""
    vs, us = np.nonzero(np.asarray(mask) > 0)
    if us.size == 0:
        raise ValueError("mask has no fruit pixels")
    return np.array([us.mean(), vs.mean()])


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    h, w = img.shape
    inside = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    uc, vc = np.clip(u, 0, w - 1), np.clip(v, 0, h - 1)
    u0, v0 = np.floor(uc).astype(int), np.floor(vc).astype(int)
    u1, v1 = np.minimum(u0 + 1, w - 1), np.minimum(v0 + 1, h - 1)
    a, b = uc - u0, vc - v0
    val = (img[v0, u0] * (1 - a) * (1 - b) + img[v0, u1] * a * (1 - b)
           + img[v1, u0] * (1 - a) * b + img[v1, u1] * a * b)
    return np.where(inside, val, 0.0)


def distance_to_contour(mask: np.ndarray, origin, direction) -> float:
    """Distance from ``origin`` to where the ray along ``direction`` first leaves the mask.

    The boundary is the 0.5 level of the bilinearly interpolated mask, so a pixelised disc of
    radius r (pixel centres within r are fruit) gives r to within a fraction of a pixel.
    """
    m = (np.asarray(mask) > 0).astype(float)
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    o = np.asarray(origin, dtype=float)
    s = np.arange(0.0, float(np.hypot(*m.shape)) + 2.0, _STEP_PX)
    vals = _bilinear(m, o[0] + s * d[0], o[1] + s * d[1])
    outside = np.nonzero(vals < 0.5)[0]
    if outside.size == 0:
        return float(s[-1])
    i = outside[0]
    if i == 0:
        return 0.0  # origin itself is outside the fruit (a strongly concave mask)
    f0, f1 = vals[i - 1], vals[i]
    return float(s[i - 1] + (f0 - 0.5) / (f0 - f1) * _STEP_PX)


def contour_distances(mask: np.ndarray, top_uv, tip_uv) -> ContourDistances:
    """d_top, d_tip, d_topside, d_tipside and their ratios d-hat (paper, Sec. III-C).

    d_side is measured along the straight line from the centre of mass through the key point,
    outwards. A key point at the centre (tip pointing at the camera) has d = 0, so d-hat = 0;
    its d_side is then taken along the other key point's line, reversed.
    """
    c = mask_centre(mask)
    top = np.asarray(top_uv, dtype=float)[:2]
    tip = np.asarray(tip_uv, dtype=float)[:2]
    out = {}
    for name, p, other in (("top", top, tip), ("tip", tip, top)):
        d = p - c
        dist = float(np.linalg.norm(d))
        if dist < 1e-6:
            d = c - other if np.linalg.norm(c - other) > 1e-6 else np.array([0.0, -1.0])
        side = distance_to_contour(mask, c, d)
        out[name] = (dist, side, dist / side if side > 0 else np.inf)
    return ContourDistances(
        centre=(float(c[0]), float(c[1])),
        d_top=out["top"][0], d_tip=out["tip"][0],
        d_topside=out["top"][1], d_tipside=out["tip"][1],
        dhat_top=out["top"][2], dhat_tip=out["tip"][2],
        d_tt=float(np.linalg.norm(tip - top)),
    )
