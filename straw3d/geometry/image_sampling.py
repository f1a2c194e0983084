"""Bilinear samples of images (photos, masks) and of textures (by texture coordinates).

Pixel centres at integer coordinates, (0, 0) the centre of the top-left pixel (docs/conventions.md);
texture coordinates as in OBJ/glTF: v = 0 at the bottom row, [0, 1] spanning the image's outer edges.
"""

from __future__ import annotations

import numpy as np

BORDERS = ("clamp", "wrap")


def uv_to_pixels(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """Texture coordinates to pixel coordinates of a ``width`` x ``height`` image."""
    return np.stack([uv[:, 0] * width - 0.5, (1.0 - uv[:, 1]) * height - 0.5], axis=1)


def pixels_to_uv(px: np.ndarray, width: int, height: int) -> np.ndarray:
    return np.stack([(px[:, 0] + 0.5) / width, 1.0 - (px[:, 1] + 0.5) / height], axis=1)


def sample_bilinear(img: np.ndarray, px: np.ndarray, dtype=np.float32) -> np.ndarray:
    """Bilinear samples of ``img`` (H, W[, C]) at float pixel coordinates ``px`` (N, 2), clamped at
    the border; texels are converted to ``dtype`` first. Returns float (N[, C])."""
    img = np.asarray(img)
    h, w = img.shape[:2]
    x = np.clip(px[:, 0], 0, w - 1)
    y = np.clip(px[:, 1], 0, h - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), w - 2 if w > 1 else 0)
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2 if h > 1 else 0)
    fx = x - x0
    fy = y - y0
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    if img.ndim == 3:
        fx = fx[:, None]
        fy = fy[:, None]
    im = img.astype(dtype, copy=False)
    top = im[y0, x0] * (1 - fx) + im[y0, x1] * fx
    bot = im[y1, x0] * (1 - fx) + im[y1, x1] * fx
    return top * (1 - fy) + bot * fy


def sample_texture(img: np.ndarray, uv: np.ndarray, *, border: str, dtype=np.float32) -> np.ndarray:
    """Bilinear samples of the texture ``img`` at texture coordinates ``uv`` (N, 2).

    ``border="wrap"``: coordinates outside [0, 1) repeat the texture, as renderers repeat it;
    ``border="clamp"``: they take the edge texel. Either way a sample within half a texel of the
    image's edge takes the edge texel, not a blend with the opposite edge. ``dtype`` as for
    :func:`sample_bilinear`.
    """
    if border not in BORDERS:
        raise ValueError(f"border must be one of {BORDERS}, got {border!r}")
    uv = np.asarray(uv, dtype=np.float64)
    if border == "wrap":
        # Wrapped here, in texture coordinates, not in pixels: with v flipped, u = 1 and v = 1
        # must land where u = 0 and v = 0 do.
        uv = uv % 1.0
    h, w = np.shape(img)[:2]
    return sample_bilinear(img, uv_to_pixels(uv, w, h), dtype=dtype)
