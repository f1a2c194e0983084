"""Similarity alignment of two camera sets, and the errors reported against a calibration.

SfM recovers cameras up to a similarity (rotation, translation, scale). To compare them with a
calibration (the virtual rig's ground truth, Middlebury's ``*_par.txt``) we fit the similarity
that maps the SfM camera centres onto the true ones (Umeyama 1991, least squares, with
reflection guard), then report centre errors and camera rotation errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from photogrammetry import mesh_metrics
from photogrammetry.cameras import Camera
from straw3d.geometry.rotations import relative_rotation_angle_deg


@dataclass
class Similarity:
    """``x_dst = s * R @ x_src + t``."""

    s: float
    R: np.ndarray
    t: np.ndarray

    def apply(self, X) -> np.ndarray:
        return self.s * np.asarray(X, float) @ self.R.T + self.t

    def apply_camera(self, cam: Camera) -> Camera:
        """The same photo's camera in the destination frame (pixels unchanged)."""
        R_new = cam.R @ self.R.T
        C_new = self.apply(cam.centre[None])[0]
        return Camera(K=cam.K, R=R_new, t=-R_new @ C_new, width=cam.width, height=cam.height, name=cam.name)

    def to_dict(self) -> dict:
        return {"scale": float(self.s), "R": self.R.tolist(), "t": self.t.tolist()}


def umeyama(src, dst, with_scale: bool = True) -> Similarity:
    """Least-squares similarity mapping points ``src`` (N, 3) onto ``dst`` (N, 3), N >= 3.

    A :class:`Similarity` around :func:`photogrammetry.mesh_metrics.umeyama` (the one
    implementation of Umeyama 1991).
    """
    s, R, t = mesh_metrics.umeyama(src, dst, with_scale=with_scale)
    return Similarity(s=s, R=R, t=t)


def rotation_angle_deg(Ra, Rb) -> float:
    """Angle of the rotation Ra Rb^T, degrees (axis-angle via atan2:
    :func:`straw3d.geometry.rotations.relative_rotation_angle_deg`)."""
    return float(relative_rotation_angle_deg(Ra, Rb))


def compare_cameras(estimated: list[Camera], truth: list[Camera]) -> dict:
    """Align ``estimated`` onto ``truth`` (matched by name) and report the errors.

    ``centre_error_rel``: camera centre errors divided by the true ring radius (mean distance of
    the true centres from their centroid); ``rotation_error_deg``: angle between each aligned
    camera's orientation and the true one.
    """
    by_name = {c.name: c for c in truth}
    pairs = [(e, by_name[e.name]) for e in estimated if e.name in by_name]
    if len(pairs) < 3:
        raise ValueError(f"need at least 3 cameras in common to align, got {len(pairs)}")
    src = np.array([e.centre for e, _ in pairs])
    dst = np.array([g.centre for _, g in pairs])
    sim = umeyama(src, dst)
    aligned = [sim.apply_camera(e) for e, _ in pairs]
    radius = float(np.linalg.norm(dst - dst.mean(0), axis=1).mean())
    cerr = np.array([np.linalg.norm(a.centre - g.centre) for a, (_, g) in zip(aligned, pairs)])
    rerr = np.array([rotation_angle_deg(a.R, g.R) for a, (_, g) in zip(aligned, pairs)])
    return {
        "cameras": len(pairs), "similarity": sim.to_dict(), "ring_radius": radius,
        "centre_error_mean": float(cerr.mean()), "centre_error_max": float(cerr.max()),
        "centre_error_rel_mean": float(cerr.mean() / radius), "centre_error_rel_max": float(cerr.max() / radius),
        "rotation_error_deg_mean": float(rerr.mean()), "rotation_error_deg_max": float(rerr.max()),
        "per_camera": {a.name: {"centre_error": float(c), "rotation_error_deg": float(r)}
                       for a, c, r in zip(aligned, cerr, rerr)},
        "_similarity": sim,
    }
