"""The skin of a version-2 procedural berry: ripeness-stage colours and achene pits.

Strawberries ripen from the tip up: a "turning" berry is red at the tip and white or green at the
shoulders, a ripe one red all over with slightly paler shoulders. :data:`STAGES` gives, per stage,
the colour at the shoulders, at the tip and where along the fruit (0 = top, 1 = tip) one turns
into the other. The achenes sit in pits: the texture paints pit and seed, and a tangent-space
normal map (OpenGL convention, as Blender reads it) makes the pits catch the light. Every number
comes from the berry's generator and is recorded in its ``berry.yaml``.
"""

from __future__ import annotations

import numpy as np

# stage: (shoulder RGB, tip RGB, achene RGB, transition s (0 top .. 1 tip), ripe?)
STAGES = {
    "green": ((0.50, 0.66, 0.30), (0.56, 0.72, 0.36), (0.80, 0.84, 0.45), 0.50, False),
    "white": ((0.80, 0.86, 0.64), (0.93, 0.91, 0.80), (0.74, 0.78, 0.40), 0.55, False),
    "turning": ((0.90, 0.88, 0.72), (0.86, 0.32, 0.28), (0.78, 0.74, 0.38), 0.62, False),
    "pink": ((0.95, 0.66, 0.56), (0.88, 0.24, 0.22), (0.82, 0.70, 0.36), 0.40, False),
    "ripe": ((0.82, 0.16, 0.13), (0.74, 0.06, 0.09), (0.86, 0.72, 0.30), 0.20, True),
    "dark": ((0.56, 0.05, 0.07), (0.44, 0.03, 0.06), (0.62, 0.40, 0.18), 0.20, True),
}

# Skins (``synth-berries --skin``): "v2", the stage colours above; "field", the ripe stage's
# shoulder, tip and seed colours measured on a real ripe berry (the YCB 012 scan's texture,
# straw3d.berries.skin_stats; docs/berry_asset.md "Field-like berries"), every other stage as in v2.
SKINS = ("v2", "field")
FIELD_STAGES = {
    # CIELAB of the scan's skin background (seeds and pits filtered out) at s 0.15-0.35 and
    # 0.75-1: (35.1, 53.5, 34.2) and (36.5, 55.6, 35.0); its seeds: the background + (8.3, -4.8, -10.4).
    "ripe": ((0.637, 0.100, 0.122), (0.663, 0.099, 0.129), (0.722, 0.240, 0.264), 0.25, True),
}


def stage_colours(stage: str, rng: np.random.Generator, skin: str | None = None) -> dict:
    """One berry's colours for ``stage`` (``skin``: one of SKINS; None is "v2"), each channel
    jittered by a few percent."""
    table = FIELD_STAGES if skin == "field" and stage in FIELD_STAGES else STAGES
    shoulder, tip, achene, s0, _ = table[stage]
    j = lambda c, a: tuple(float(np.clip(x + rng.uniform(-a, a), 0, 1)) for x in c)  # noqa: E731
    return {"top_rgb": j(shoulder, 0.04), "body_rgb": j(tip, 0.04), "achene_rgb": j(achene, 0.05),
            "transition_s": float(np.clip(s0 + rng.uniform(-0.1, 0.1), 0.05, 0.95)),
            "transition_w": float(rng.uniform(0.04, 0.1))}


def body_colour(shape, s: np.ndarray) -> np.ndarray:
    """(..., 3) colour along the fruit: shoulders -> tip through a logistic step at transition_s."""
    t = 1.0 / (1.0 + np.exp(-(s - shape.transition_s) / shape.transition_w))
    return np.array(shape.top_rgb) * (1 - t[..., None]) + np.array(shape.body_rgb) * t[..., None]


def pit_height(h: np.ndarray, ys, xw, dy, dx, depth: float) -> None:
    """Add one achene to the height field ``h`` (metres): a bowl of ``depth`` with the seed's bump
    in its middle, on the pixels ``ys`` x ``xw`` at normalised offsets ``dy``, ``dx``."""
    d2 = dy**2 + dx**2
    bowl = -depth * np.clip(1.0 - d2, 0.0, None) ** 2
    seed = 0.45 * depth * np.clip(1.0 - d2 / 0.3, 0.0, None) ** 2
    h[np.ix_(ys, xw)] += bowl + seed


def normal_map(height: np.ndarray, texel_u_m: np.ndarray, texel_v_m: float, full_rows: int) -> np.ndarray:
    """Tangent-space normal map (full_rows, W, 3) uint8 of a body height field (rows, W).

    ``texel_u_m`` (rows,): metres per texel along u on each row (2 pi r / W), ``texel_v_m``: along
    the meridian. Tangent = +u (texture x), bitangent = +v (texture up = towards the top row), so
    n = normalise(-dh/du, -dh/dv, 1); rows below the body (the sepal strip) are flat.
    """
    dh_du = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) / (2.0 * texel_u_m[:, None])
    dh_drow = np.gradient(height, axis=0) / texel_v_m
    n = np.stack([-dh_du, dh_drow, np.ones_like(height)], axis=-1)  # dh/dv = -dh/drow
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    out = np.zeros((full_rows, height.shape[1], 3))
    out[..., 2] = 1.0
    out[:height.shape[0]] = n
    return np.clip(np.round((out + 1.0) * 127.5), 0, 255).astype(np.uint8)
