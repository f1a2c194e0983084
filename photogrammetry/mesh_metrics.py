"""Accuracy of a reconstruction against a reference mesh: Chamfer distance, volume, alignment.

Issue 4's targets: symmetric mean Chamfer distance after a similarity alignment within 1 % of
the berry's length, volume within 3 %.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import trimesh
from scipy.spatial import cKDTree

from straw3d.errors import InputError


def _as_mesh(m, what: str) -> trimesh.Trimesh:
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise InputError(None, f"{what} must be a non-empty trimesh.Trimesh, got {type(m).__name__}")
    return m


def point_to_surface(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Unsigned distance (metres) from each point to the nearest point of ``mesh``'s surface."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(mesh.faces, np.uint32)))
    d = scene.compute_distance(o3d.core.Tensor(np.ascontiguousarray(points, np.float32)))
    return d.numpy().astype(float)


def chamfer_distance(a: trimesh.Trimesh, b: trimesh.Trimesh, n: int = 20000, seed: int = 0) -> float:
    """Symmetric mean Chamfer distance (metres) between two surfaces.

    ``n`` points are sampled uniformly by area on each surface; each point's distance is to the
    other *surface* (not to its samples, which would add the sampling spacing to the error):
    ``0.5 * (mean d(a -> B) + mean d(b -> A))``.
    """
    a = _as_mesh(a, "a")
    b = _as_mesh(b, "b")
    pa, _ = trimesh.sample.sample_surface(a, n, seed=seed)
    pb, _ = trimesh.sample.sample_surface(b, n, seed=seed + 1)
    return float(0.5 * (point_to_surface(pa, b).mean() + point_to_surface(pb, a).mean()))


def closed_volume(mesh: trimesh.Trimesh, what: str = "mesh") -> float:
    """Enclosed volume (m^3) of a watertight mesh; merges split texture-seam vertices first."""
    m = _as_mesh(mesh, what)
    if not m.is_watertight:
        m = m.copy()
        m.merge_vertices(merge_tex=True, merge_norm=True)
    if not m.is_watertight:
        raise InputError(None, f"{what} is not watertight: its volume is undefined (close it with clean_mesh)")
    return float(abs(m.volume))


def volume_ratio(reconstructed: trimesh.Trimesh, reference: trimesh.Trimesh) -> float:
    """Volume of ``reconstructed`` / volume of ``reference`` (1.0 is perfect)."""
    return closed_volume(reconstructed, "reconstructed mesh") / closed_volume(reference, "reference mesh")


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``dst ~ s R src + t`` between corresponding points (N, 3).

    Umeyama, "Least-squares estimation of transformation parameters between two point patterns",
    IEEE TPAMI 13(4), 1991, eqs. 40-42 (the reflection case handled by the sign matrix S).
    """
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise InputError(None, f"umeyama needs two (N>=3, 3) arrays of corresponding points, got {src.shape}, {dst.shape}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = (xs ** 2).sum() / len(src)
    if var_s < 1e-300:
        raise InputError(None, "umeyama: the source points all coincide")
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / var_s) if with_scale else 1.0
    t = mu_d - s * R @ mu_s
    return s, R, t


def apply_similarity(mesh: trimesh.Trimesh, s: float, R: np.ndarray, t: np.ndarray) -> trimesh.Trimesh:
    """A copy of ``mesh`` with vertices ``s R v + t``."""
    out = mesh.copy()
    out.vertices = s * np.asarray(mesh.vertices) @ np.asarray(R).T + np.asarray(t)
    return out


def align_icp(source: trimesh.Trimesh, target: trimesh.Trimesh, with_scale: bool = True,
              iterations: int = 40, n: int = 5000, seed: int = 0,
              init: tuple[float, np.ndarray, np.ndarray] | None = None) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (s, R, t) taking ``source`` onto ``target`` by ICP with Umeyama steps.

    Starts from ``init`` (default: identity, i.e. the meshes are roughly aligned already, as
    after a camera alignment) and matches each source sample to the nearest target sample.
    """
    rng = np.random.default_rng(seed)
    ps, _ = trimesh.sample.sample_surface(_as_mesh(source, "source"), n, seed=int(rng.integers(1 << 30)))
    pt, _ = trimesh.sample.sample_surface(_as_mesh(target, "target"), 4 * n, seed=int(rng.integers(1 << 30)))
    tree = cKDTree(pt)
    s, R, t = init if init is not None else (1.0, np.eye(3), np.zeros(3))
    prev = np.inf
    for _ in range(iterations):
        moved = s * ps @ R.T + t
        d, j = tree.query(moved)
        # Trim the worst matches: a remnant the reference lacks should not drag the alignment.
        keep = d <= np.quantile(d, 0.9)
        s, R, t = umeyama(ps[keep], pt[j[keep]], with_scale=with_scale)
        err = float(d[keep].mean())
        if abs(prev - err) < 1e-9:
            break
        prev = err
    return s, R, t


def berry_length(mesh: trimesh.Trimesh) -> float:
    """The longest extent (metres) of the mesh along its principal axes: the 'berry's length'
    that issue 4's 1 % Chamfer target is relative to."""
    v = np.asarray(mesh.vertices, float)
    v = v - v.mean(0)
    _, _, Vt = np.linalg.svd(v, full_matrices=False)
    proj = v @ Vt.T
    return float((proj.max(0) - proj.min(0)).max())
