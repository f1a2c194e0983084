"""Key point visibility by ray casting against the mesh, in pure numpy.

A key point is visible when the segment from the camera centre to it crosses no triangle before
it. The top key point is the centre of the calyx region and need not lie exactly on the surface
(it may sit in the stem cavity or a little above it), so hits within ``tolerance_m`` of the key
point along the ray do not count: they are the surface the key point is on.
"""

from __future__ import annotations

import numpy as np


def first_hits(origin, directions, vertices, faces, eps: float = 1e-12) -> np.ndarray:
    """Distance along each unit ray to its nearest triangle (inf where none): Moeller-Trumbore.

    Vectorised over all triangles per ray; fine for a few rays against ~10^5 faces.
    """
    o = np.asarray(origin, dtype=float)
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    s = o - v0
    q = np.cross(s, e1)
    out = np.full(len(directions), np.inf)
    for k, d in enumerate(np.atleast_2d(np.asarray(directions, dtype=float))):
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > eps
        inv = np.zeros_like(det)
        inv[ok] = 1.0 / det[ok]
        u = np.einsum("ij,ij->i", s, p) * inv
        v = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        if hit.any():
            out[k] = t[hit].min()
    return out


def keypoint_visibility(points_obj, R_obj2cam, t_obj2cam, vertices, faces, tolerance_m: float) -> np.ndarray:
    """Boolean visibility of berry-frame points seen by camera (R, t): no surface in front of them."""
    R = np.asarray(R_obj2cam, dtype=float)
    t = np.asarray(t_obj2cam, dtype=float)
    centre = -R.T @ t  # camera centre in the berry frame
    pts = np.atleast_2d(np.asarray(points_obj, dtype=float))
    rays = pts - centre
    dist = np.linalg.norm(rays, axis=1)
    hits = first_hits(centre, rays / dist[:, None], vertices, faces)
    return hits >= dist - tolerance_m
