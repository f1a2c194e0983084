"""Visual hull: the largest shape consistent with every silhouette (Laurentini 1994).

Each voxel centre gets, per view, the signed distance of its projection to the silhouette's
contour (pixels, positive inside, from OpenCV's distance transform) scaled to metres by depth / f;
the field is the minimum over views. Marching cubes at level 0 of that continuous field places the
surface between voxels, so a 128^3 grid gives sub-voxel silhouettes rather than voxel steps.
"""

from __future__ import annotations

import cv2
import numpy as np
import trimesh
from scipy import ndimage
from skimage import measure

from straw3d.errors import InputError

# Voxels further outside than this many voxel sizes can never bring the surface back: stop
# projecting them into the remaining views (most of the box is carved after a few views).
_ACTIVE_BAND_VOXELS = 3.0


def silhouette_distance(mask: np.ndarray) -> np.ndarray:
    """Signed distance (pixels, float32) to the mask's contour: positive inside, negative outside.

    The contour lies half a pixel from the centres of the pixels on either side of it.
    """
    m = np.asarray(mask).astype(bool)
    if not m.any():
        return np.full(m.shape, -1e6, np.float32)
    inside = cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, 5)
    outside = cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, 5)
    return np.where(m, inside - 0.5, 0.5 - outside).astype(np.float32)


def _check_inputs(masks, cameras):
    if len(masks) != len(cameras):
        raise InputError(None, f"{len(masks)} masks for {len(cameras)} cameras: need one mask per camera")
    if len(cameras) < 2:
        raise InputError(None, f"a visual hull needs at least 2 views, got {len(cameras)}")
    for i, (m, c) in enumerate(zip(masks, cameras)):
        if np.asarray(m).shape[:2] != (c.height, c.width):
            raise InputError(getattr(c, "name", f"view {i}"),
                             f"mask is {np.asarray(m).shape[:2]} but the camera is {c.height}x{c.width}")
        if not np.asarray(m).any():
            raise InputError(getattr(c, "name", f"view {i}"), "the mask is empty: no object in this photo")


def bbox_from_masks(masks, cameras) -> np.ndarray:
    """A box (2, 3) that contains the object, from the silhouettes alone.

    The object's centre is the point nearest (least squares) to the rays through the silhouettes'
    centroids; its radius is bounded by the widest silhouette's radius at that depth. The box is
    deliberately loose: :func:`visual_hull` tightens it with a coarse pass.
    """
    _check_inputs(masks, cameras)
    A = np.zeros((3, 3))
    b = np.zeros(3)
    rays = []
    for m, cam in zip(masks, cameras):
        v, u = np.nonzero(np.asarray(m))
        c = -cam.R.T @ cam.t
        d = cam.R.T @ np.linalg.solve(cam.K, [u.mean(), v.mean(), 1.0])
        d /= np.linalg.norm(d)
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
        rays.append((u, v, c))
    centre = np.linalg.solve(A, b)
    radius = 0.0
    for (u, v, c), cam in zip(rays, cameras):
        depth = (cam.R @ centre + cam.t)[2]
        if depth <= 0:
            raise InputError(getattr(cam, "name", None), "the object's centre is behind this camera")
        uc, vc = cam.K[:2, :2] @ ((cam.R @ centre + cam.t)[:2] / depth) + cam.K[:2, 2]
        r_px = np.sqrt((u - uc) ** 2 + (v - vc) ** 2).max() + 1.0
        radius = max(radius, r_px * depth / min(cam.K[0, 0], cam.K[1, 1]))
    return np.stack([centre - 1.2 * radius, centre + 1.2 * radius])


def hull_field(masks, cameras, bbox, resolution: int, outlier_views: int = 0,
               guide: tuple[np.ndarray, np.ndarray, float] | None = None,
               distances: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """(field (nx, ny, nz) float32 metres, positive inside; grid origin (3,); voxel size) over ``bbox``.

    The grid is cubic (the voxel size is the box's longest side / ``resolution``). With
    ``outlier_views`` = k a voxel survives when it is inside all but k silhouettes (the field is
    the (k+1)-th smallest distance): a robust hull for masks with occasional holes, as thresholded
    photos of dark, shadowed parts have.

    ``guide`` is a coarser field (field, origin, voxel) of the same masks and cameras: only the
    voxels within two coarse voxels of its surface are projected; the others take its
    (interpolated) value, whose sign cannot be wrong that far from the surface. ``distances``
    are the masks' :func:`silhouette_distance` maps, when already computed.
    """
    if not 0 <= outlier_views < len(cameras) - 1:
        raise InputError(None, f"outlier_views must be in [0, {len(cameras) - 2}], got {outlier_views}")
    _check_inputs(masks, cameras)
    bbox = np.asarray(bbox, float)
    if bbox.shape != (2, 3) or np.any(bbox[1] <= bbox[0]):
        raise InputError(None, f"bbox must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {bbox.tolist()}")
    voxel = float((bbox[1] - bbox[0]).max()) / resolution
    dims = np.maximum(np.ceil((bbox[1] - bbox[0]) / voxel).astype(int), 2)
    origin = bbox[0] + 0.5 * voxel
    axes = [origin[i] + voxel * np.arange(dims[i]) for i in range(3)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)
    # The k+1 smallest distances so far, sorted along axis 1.
    smallest = np.full((len(X), outlier_views + 1), np.inf, np.float32)
    active = np.arange(len(X))
    if guide is not None:
        g_field, g_origin, g_voxel = guide
        coords = ((X - np.asarray(g_origin, np.float32)) / np.float32(g_voxel)).T
        g = ndimage.map_coordinates(g_field, coords, order=1, mode="nearest").astype(np.float32)
        near = np.abs(g) < 2.0 * g_voxel
        smallest[~near] = g[~near, None]
        active = active[near]
    band = _ACTIVE_BAND_VOXELS * voxel
    for vi, (m, cam) in enumerate(zip(masks, cameras)):
        sd = distances[vi] if distances is not None else silhouette_distance(m)
        Xa = X[active]
        Xc = Xa @ cam.R.T.astype(np.float32) + cam.t.astype(np.float32)
        z = Xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (Xc @ cam.K.T.astype(np.float32))[:, :2] / z[:, None]
        inside_img = (z > 0) & (uv[:, 0] > -0.5) & (uv[:, 0] < cam.width - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < cam.height - 0.5)
        d_px = np.full(len(Xa), -1e6, np.float32)
        if inside_img.any():
            mx = uv[inside_img, 0].astype(np.float32).reshape(-1, 1)
            my = uv[inside_img, 1].astype(np.float32).reshape(-1, 1)
            # cv2.remap's maps are limited to SHRT_MAX in each dimension: sample in slices.
            vals = np.empty(len(mx), np.float32)
            step = 30000
            for s in range(0, len(mx), step):
                vals[s:s + step] = cv2.remap(sd, mx[s:s + step], my[s:s + step], cv2.INTER_LINEAR,
                                             borderMode=cv2.BORDER_REPLICATE)[:, 0]
            d_px[inside_img] = vals
        f = 0.5 * (cam.K[0, 0] + cam.K[1, 1])
        d_m = d_px * np.maximum(z, 1e-9) / f
        cur = smallest[active]
        if outlier_views == 0:
            cur = np.minimum(cur, d_m[:, None])
        else:
            cur = np.sort(np.concatenate([cur, d_m[:, None]], axis=1), axis=1)[:, :-1]
        smallest[active] = cur
        active = active[cur[:, -1] > -band]
    field = smallest[:, -1].reshape(tuple(dims))
    field[~np.isfinite(field)] = -1e3
    return field, origin, voxel


def field_to_mesh(field: np.ndarray, origin: np.ndarray, voxel: float) -> trimesh.Trimesh:
    """The level-0 surface of ``field`` (positive inside), outward normals, in world metres."""
    if not (field > 0).any():
        raise InputError(None, "the visual hull is empty: the silhouettes do not intersect (wrong cameras or masks?)")
    # Pad so that a hull touching the box still closes.
    padded = np.pad(field, 1, constant_values=-voxel * 10)
    verts, faces, _, _ = measure.marching_cubes(padded, level=0.0, spacing=(voxel, voxel, voxel))
    verts = verts + np.asarray(origin) - voxel
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def occupied_bbox(field: np.ndarray, origin: np.ndarray, voxel: float, pad_voxels: float = 2.0) -> np.ndarray:
    idx = np.argwhere(field > 0)
    lo = origin + (idx.min(axis=0) - pad_voxels) * voxel
    hi = origin + (idx.max(axis=0) + pad_voxels) * voxel
    return np.stack([lo, hi])


def visual_hull(masks, cameras, bbox=None, resolution: int = 128, coarse_resolution: int = 40,
                outlier_views: int = 0) -> trimesh.Trimesh:
    """The visual hull of the silhouettes as a closed mesh (metres, outward normals).

    Without ``bbox`` the box comes from :func:`bbox_from_masks`, tightened by a coarse carving at
    ``coarse_resolution`` so that the full ``resolution`` is spent on the object.
    """
    loose = bbox_from_masks(masks, cameras) if bbox is None else np.asarray(bbox, float)
    sds = [silhouette_distance(m) for m in masks]
    coarse = hull_field(masks, cameras, loose, coarse_resolution, outlier_views, distances=sds)
    if not (coarse[0] > 0).any():
        raise InputError(None, "the visual hull is empty: the silhouettes do not intersect (wrong cameras or masks?)")
    if bbox is None:
        bbox = occupied_bbox(*coarse, pad_voxels=2.0)
    field, origin, voxel = hull_field(masks, cameras, bbox, resolution, outlier_views, guide=coarse, distances=sds)
    mesh = field_to_mesh(field, origin, voxel)
    mesh.metadata["voxel_size"] = voxel
    mesh.metadata["bbox"] = np.asarray(bbox).tolist()
    return mesh
