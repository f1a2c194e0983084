"""A small z-buffer rasteriser in numpy: the depth member of a sample (camera-frame z, metres).

Depth is geometry, not shading, so it is computed here from the same K, R, t and mesh as the
annotation rather than read back from Blender. A pixel is covered when its centre lies inside a
projected triangle; 1/z is affine in screen space for a planar triangle, so interpolating it with
the screen-space barycentrics gives the exact depth of the surface through that pixel centre.
"""

from __future__ import annotations

import numpy as np

from straw3d.geometry.camera import project


def depth_map(K, R, t, vertices, faces, size: int, chunk: int = 200_000) -> np.ndarray:
    """float32 (size, size) z of the nearest surface at each pixel centre, 0 where none."""
    uv, z = project(K, R, t, vertices)
    faces = np.asarray(faces)
    tri_uv = uv[faces]  # (F, 3, 2)
    tri_iz = 1.0 / z[faces]  # (F, 3)
    lo = np.clip(np.ceil(tri_uv.min(axis=1)), 0, size - 1).astype(np.int64)
    hi = np.clip(np.floor(tri_uv.max(axis=1)), 0, size - 1).astype(np.int64)
    nx = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    ny = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    onscreen = (tri_uv.max(axis=1) >= 0).all(axis=1) & (tri_uv.min(axis=1) <= size - 1).all(axis=1)
    counts = np.where(onscreen, nx * ny, 0)
    zbuf = np.full(size * size, np.inf)
    face_ids = np.nonzero(counts)[0]
    # Process faces in groups whose candidate pixels fit in ``chunk`` entries.
    cum = np.cumsum(counts[face_ids])
    start = 0
    while start < len(face_ids):
        stop = int(np.searchsorted(cum, (cum[start - 1] if start else 0) + chunk, side="right"))
        stop = max(stop, start + 1)
        ids = face_ids[start:stop]
        c = counts[ids]
        f = np.repeat(ids, c)
        k = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        px = lo[f, 0] + k % nx[f]
        py = lo[f, 1] + k // nx[f]
        a, b, d = tri_uv[f, 0], tri_uv[f, 1], tri_uv[f, 2]
        den = (b[:, 1] - d[:, 1]) * (a[:, 0] - d[:, 0]) + (d[:, 0] - b[:, 0]) * (a[:, 1] - d[:, 1])
        ok = np.abs(den) > 1e-12
        den = np.where(ok, den, 1.0)
        w0 = ((b[:, 1] - d[:, 1]) * (px - d[:, 0]) + (d[:, 0] - b[:, 0]) * (py - d[:, 1])) / den
        w1 = ((d[:, 1] - a[:, 1]) * (px - d[:, 0]) + (a[:, 0] - d[:, 0]) * (py - d[:, 1])) / den
        w2 = 1.0 - w0 - w1
        inside = ok & (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
        iz = w0 * tri_iz[f, 0] + w1 * tri_iz[f, 1] + w2 * tri_iz[f, 2]
        sel = inside & (iz > 0)
        np.minimum.at(zbuf, (py * size + px)[sel], 1.0 / iz[sel])
        start = stop
    zbuf[~np.isfinite(zbuf)] = 0.0
    return zbuf.reshape(size, size).astype(np.float32)
