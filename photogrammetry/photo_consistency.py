"""Photo-consistency refinement of a visual hull: recover what silhouettes cannot see.

A visual hull is exact only on its rims; a concavity such as the stem cavity is bridged over.
The true surface lies inside the hull, where the photos agree. Each vertex searches along its
inward normal for the depth at which a small patch on its tangent plane looks the same in the
views that see it: mean normalised cross-correlation (NCC) between the most frontal view and the
next few (the classic window-based multi-view score, Seitz et al., CVPR 2006, sec. 3.2). The
per-vertex depths are fused by a confidence-weighted Laplacian smoothing (hull depth where the
photos are uninformative), and the search is repeated finer around the moved surface.
"""

from __future__ import annotations

import cv2
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import trimesh

from photogrammetry.mesh_raycast import Raycaster, camera_centre
from straw3d.errors import InputError

# A vertex seen more obliquely than this from a view does not use that view: its patch would be
# foreshortened to a line.
MAX_VIEW_ANGLE_DEG = 70.0


def _gray(images) -> list[np.ndarray]:
    out = []
    for im in images:
        im = np.asarray(im)
        g = cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) if im.ndim == 3 else im
        g = g.astype(np.float32) / (255.0 if g.dtype == np.uint8 else 1.0)
        # A light blur keeps the bilinear samples of a sub-pixel patch from aliasing sensor noise.
        out.append(cv2.GaussianBlur(g, (0, 0), 0.7))
    return out


def _tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(n, t1)


def select_views(mesh: trimesh.Trimesh, cameras, k: int, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex, the ``k`` unoccluded views that see it most frontally (N, k) (-1: none) and
    the cosine of each view's angle to the normal (N, k)."""
    V = np.asarray(mesh.vertices)
    Nrm = np.asarray(mesh.vertex_normals)
    rc = Raycaster(mesh)
    cos_min = np.cos(np.deg2rad(MAX_VIEW_ANGLE_DEG))
    score = np.full((len(V), len(cameras)), -1.0)
    for ci, cam in enumerate(cameras):
        d = camera_centre(cam) - V
        cos = np.einsum("ij,ij->i", d, Nrm) / np.linalg.norm(d, axis=1)
        cand = np.nonzero(cos > cos_min)[0]
        if len(cand):
            vis = rc.visible(V[cand], cam, tol)
            score[cand[vis], ci] = cos[cand[vis]]
    k = min(k, len(cameras))
    order = np.argsort(-score, axis=1)[:, :k]
    best = np.take_along_axis(score, order, axis=1)
    order[best <= 0] = -1
    return order, best


def _project(cam, P: np.ndarray) -> np.ndarray:
    Xc = P @ np.asarray(cam.R, float).T + np.asarray(cam.t, float)
    uv = Xc @ np.asarray(cam.K, float).T
    return (uv[..., :2] / np.maximum(uv[..., 2:3], 1e-12)).astype(np.float32)


def _sample(gray: np.ndarray, uv: np.ndarray) -> np.ndarray:
    flat = uv.reshape(-1, 2)
    out = np.empty(len(flat), np.float32)
    step = 30000  # cv2.remap's maps are limited to SHRT_MAX per dimension
    for s in range(0, len(flat), step):
        m = flat[s:s + step]
        out[s:s + step] = cv2.remap(gray, m[:, :1].copy(), m[:, 1:].copy(), cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)[:, 0]
    return out.reshape(uv.shape[:-1])


def _standardise(x: np.ndarray, min_std: float) -> np.ndarray:
    x = x - x.mean(axis=-1, keepdims=True)
    sd = np.sqrt((x ** 2).mean(axis=-1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(sd > min_std, x / sd, np.nan)


def ncc_scores(mesh: trimesh.Trimesh, gray, cameras, views: np.ndarray, offsets: np.ndarray,
               patch: int = 5, spacing_px: float = 1.5, min_std: float = 0.01, chunk: int = 800) -> np.ndarray:
    """Mean NCC (N, len(offsets)) between the reference view (``views[:, 0]``) and the others of a
    tangent-plane patch moved ``offsets`` metres along each vertex's normal; NaN where untextured
    or seen by fewer than two views."""
    V = np.asarray(mesh.vertices)
    Nrm = np.asarray(mesh.vertex_normals)
    t1, t2 = _tangent_basis(Nrm)
    g = (np.arange(patch) - (patch - 1) / 2.0) * spacing_px
    ga, gb = [x.ravel() for x in np.meshgrid(g, g)]
    centres = np.array([camera_centre(c) for c in cameras])
    focal = np.array([0.5 * (c.K[0, 0] + c.K[1, 1]) for c in cameras])
    out = np.full((len(V), len(offsets)), np.nan, np.float32)
    for s in range(0, len(V), chunk):
        idx = np.arange(s, min(s + chunk, len(V)))
        vw = views[idx]
        ok = (vw[:, 0] >= 0) & (vw[:, 1] >= 0)
        idx, vw = idx[ok], vw[ok]
        if len(idx) == 0:
            continue
        # One reference-view pixel on the surface, so the patch covers patch x patch pixels there.
        h = np.linalg.norm(V[idx] - centres[vw[:, 0]], axis=1) / focal[vw[:, 0]]
        base = V[idx][:, None, :] + offsets[None, :, None] * Nrm[idx][:, None, :]          # (n, K, 3)
        disp = h[:, None, None] * (ga[None, :, None] * t1[idx][:, None, :] + gb[None, :, None] * t2[idx][:, None, :])
        P = base[:, :, None, :] + disp[:, None, :, :]                                       # (n, K, p2, 3)
        samples = np.full((len(idx), vw.shape[1], len(offsets), len(ga)), np.nan, np.float32)
        for j in range(vw.shape[1]):
            for ci in np.unique(vw[:, j]):
                if ci < 0:
                    continue
                rows = np.nonzero(vw[:, j] == ci)[0]
                samples[rows, j] = _sample(gray[ci], _project(cameras[ci], P[rows]))
        z = _standardise(samples, min_std)
        ncc = np.einsum("nkp,njkp->njk", np.nan_to_num(z[:, 0]), np.nan_to_num(z[:, 1:])) / len(ga)
        valid = np.isfinite(z[:, 0, :, :1]).all(-1)[:, None, :] & np.isfinite(z[:, 1:, :, :1]).all(-1)
        ncc[~valid] = np.nan
        with np.errstate(invalid="ignore"):
            with_any = valid.any(axis=1)
            mean = np.where(with_any, np.nansum(ncc, axis=1) / np.maximum(valid.sum(axis=1), 1), np.nan)
        out[idx] = mean
    return out


def _laplacian(mesh: trimesh.Trimesh) -> sp.csr_matrix:
    e = mesh.edges_unique
    n = len(mesh.vertices)
    A = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    return sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A


def fuse_offsets(mesh: trimesh.Trimesh, target: np.ndarray, weight: np.ndarray, smoothness: float) -> np.ndarray:
    """Offsets minimising sum w_i (o_i - target_i)^2 + smoothness * sum_edges (o_i - o_j)^2."""
    L = _laplacian(mesh)
    A = sp.diags(np.maximum(weight, 1e-6)) + smoothness * L
    return spla.spsolve(A.tocsc(), np.maximum(weight, 1e-6) * target)


def refine_surface(mesh: trimesh.Trimesh, images, cameras, *, search_depth: float | None = None,
                   step: float | None = None, views_per_vertex: int = 5, iterations: int = 2,
                   min_ncc: float = 0.85, smoothness: float = 0.3, patch: int = 5) -> trimesh.Trimesh:
    """Move the hull's vertices along their normals to where the photos agree.

    ``search_depth`` (metres, default 10 % of the hull's smallest extent) is how deep a
    concavity may be; ``step`` the depth sampling (default 1/60 of the search depth). A vertex's
    own estimate counts only where its best NCC exceeds ``min_ncc`` (then with that NCC as its
    weight); elsewhere it follows its neighbours, or stays on the hull. Later iterations search
    +-4 steps around the moved surface at half the step. Measured on rendered YCB views
    (benchmarks/results/photogrammetry_dense.md): per-vertex estimates above NCC 0.85 have a
    median error of 0.04 mm where the hull's is 0.11 mm; larger patches and lower thresholds
    were worse.
    """
    if len(images) != len(cameras):
        raise InputError(None, f"{len(images)} images for {len(cameras)} cameras: need one image per camera")
    for i, (im, c) in enumerate(zip(images, cameras)):
        if np.asarray(im).shape[:2] != (c.height, c.width):
            raise InputError(getattr(c, "name", f"view {i}"), f"image is {np.asarray(im).shape[:2]}, camera {c.height}x{c.width}")
    gray = _gray(images)
    mesh = mesh.copy()
    depth = search_depth if search_depth is not None else 0.10 * float(np.min(mesh.extents))
    step = step if step is not None else depth / 60.0
    offsets = np.arange(-depth, 2.0 * step + 1e-12, step)
    stats = {"confident_fraction": [], "mean_abs_offset_m": []}
    for _ in range(iterations):
        views, _ = select_views(mesh, cameras, views_per_vertex, tol=2.0 * step)
        scores = ncc_scores(mesh, gray, cameras, views, offsets, patch=patch)
        filled = np.where(np.isfinite(scores), scores, -1.0)
        k_best = filled.argmax(axis=1)
        best = filled[np.arange(len(filled)), k_best]
        confident = best > min_ncc
        o = fuse_offsets(mesh, np.where(confident, offsets[k_best], 0.0), np.where(confident, best, 1e-3), smoothness)
        mesh.vertices = np.asarray(mesh.vertices) + o[:, None] * np.asarray(mesh.vertex_normals)
        stats["confident_fraction"].append(float(confident.mean()))
        stats["mean_abs_offset_m"].append(float(np.abs(o).mean()))
        step = step / 2.0
        offsets = np.arange(-4.0 * step, 4.0 * step + 1e-12, step)
    mesh.metadata["refine"] = stats
    return mesh
