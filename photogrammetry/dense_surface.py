"""Step 3 of add-berry: a dense surface from the photos, their masks and their cameras.

Two paths, chosen by ``method``:

* ``"hull"`` (CPU, the default on this machine): the visual hull of the masks
  (:mod:`photogrammetry.visual_hull`), made manifold and decimated (:mod:`photogrammetry.clean_mesh`),
  then refined by photo-consistency (:mod:`photogrammetry.photo_consistency`) so that what the
  silhouettes cannot see (the stem cavity) is recovered where the photos are textured.
* ``"colmap"``: pycolmap's patch-match stereo and stereo fusion, then the fused points moved
  from the SfM model's frame into the cameras' (scaled, re-centred) frame
  (:func:`model_points_to_world`), cut to the silhouettes (:func:`points_in_silhouettes`: the
  photos' backdrops and the picks are not the berry), and Poisson meshing. pycolmap's patch-match
  refuses to run without CUDA (``pycolmap.has_cuda`` is False for the PyPI wheel this project
  installs), so this path needs a CUDA build of pycolmap and the SfM model on disk. Its frame
  handling and silhouette cut are unit-tested; the CUDA steps themselves have never run in this
  project's tests, so it is used only when asked for.

``"auto"`` takes ``"hull"``: it picks only paths the test suite runs.
"""

from __future__ import annotations

import logging
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from photogrammetry.clean_mesh import clean_mesh, largest_component
from photogrammetry.options import DENSE_METHODS as METHODS
from photogrammetry.options import RESOLUTION_RANGE
from photogrammetry.photo_consistency import refine_surface
from photogrammetry.visual_hull import visual_hull
from straw3d.errors import InputError

log = logging.getLogger(__name__)

# One view in this many may have a wrong mask without carving the hull (k-of-n carving): measured on
# 30 rig photos, two masks each missing a 25 % wedge gave Chamfer 5.0 % of the length with k = 0
# and 0.63 % with k = 1, while clean masks cost 0.41 -> 0.58 % (hull alone, 96^3; with the
# photo-consistency refinement at 128^3: 0.33 -> 0.35 % clean, 5.2 -> 0.57 % damaged).
OUTLIER_VIEWS_PER = 40


def auto_outlier_views(n_views: int) -> int:
    """How many silhouettes a voxel may lie outside and still survive: 1 for up to 40 photos, 2
    for 41-80, ...; 0 below 8 photos, where every view is needed to carve anything."""
    return 0 if n_views < 8 else int(np.ceil(n_views / OUTLIER_VIEWS_PER))


def colmap_available() -> bool:
    try:
        import pycolmap
    except ImportError:
        return False
    return bool(getattr(pycolmap, "has_cuda", False))


def pick_method(method: str, colmap_sparse=None) -> str:
    """The dense path to run: ``auto`` is the hull, the path the tests cover on any machine."""
    if method not in METHODS:
        raise InputError(None, f"unknown dense method {method!r}: use one of {', '.join(METHODS)}", field="method")
    return "hull" if method == "auto" else method


def model_points_to_world(points: np.ndarray, factor: float, centre) -> np.ndarray:
    """SfM-model coordinates -> the frame of the scaled cameras add-berry works in.

    ``photogrammetry.scale.scale_cameras(cams, factor, centre)`` moves the world so that
    ``centre`` goes to the origin and lengths are multiplied by ``factor``; a point must move
    the same way for its pixels to stay where they were.
    """
    return (np.asarray(points, float) - np.asarray(centre, float)) * float(factor)


def points_in_silhouettes(points: np.ndarray, masks, cameras, min_fraction: float = 0.9) -> np.ndarray:
    """Boolean (N,): points inside the mask of at least ``min_fraction`` of the photos that see
    them (project inside the image, in front of the camera). Points no photo sees are dropped."""
    P = np.asarray(points, float)
    inside = np.zeros(len(P), int)
    seen = np.zeros(len(P), int)
    for m, cam in zip(masks, cameras):
        uv, z = cam.project(P)
        u, v = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
        ok = (z > 0) & (u >= 0) & (v >= 0) & (u < cam.width) & (v < cam.height)
        seen += ok
        hit = np.zeros(len(P), bool)
        hit[ok] = np.asarray(m, bool)[v[ok], u[ok]]
        inside += hit
    return (seen > 0) & (inside >= min_fraction * np.maximum(seen, 1))


def dense_surface(images: list[np.ndarray], masks: list[np.ndarray], cameras, bbox=None, resolution: int = 128,
                  refine: bool = True, method: str = "auto", *, refine_faces: int = 20000,
                  outlier_views: int | str = "auto", colmap_sparse=None, colmap_images=None,
                  colmap_workspace=None, colmap_to_world: tuple[float, np.ndarray] | None = None) -> trimesh.Trimesh:
    """A closed surface (metres, the cameras' world frame) of the masked object.

    ``images``: RGB uint8 (H, W, 3) per camera; ``masks``: bool (H, W), True on the fruit;
    ``cameras``: :class:`photogrammetry.cameras.Camera` (world -> camera, OpenCV). ``bbox``
    ([[x0, y0, z0], [x1, y1, z1]]) bounds the object; without it the silhouettes give one.
    ``resolution`` voxels span the box's longest side. ``outlier_views`` k > 0 tolerates masks
    with holes: a voxel is carved only when more than k views agree it is outside (``"auto"``:
    :func:`auto_outlier_views`), so one photo's wrong mask cannot bite a hole in the berry. ``colmap_sparse`` /
    ``colmap_images`` (an SfM model folder and its photos) and ``colmap_to_world`` (the
    ``(factor, centre)`` that scaled the model's cameras into ``cameras``) are what the
    ``"colmap"`` path needs.

    ``mesh.metadata["dense"]`` records the method, the voxel size and the time of each step.
    """
    if not (len(images) == len(masks) == len(cameras)):
        raise InputError(None, f"{len(images)} images, {len(masks)} masks, {len(cameras)} cameras: need one of each per photo")
    lo, hi = RESOLUTION_RANGE  # declared once (photogrammetry/options.py); add-berry checks it up front
    if not lo <= resolution <= hi:
        raise InputError(None, f"resolution {resolution} must be in [{lo}, {hi}]", field="resolution")
    chosen = pick_method(method, colmap_sparse)
    timings = {}
    if chosen == "colmap":
        t0 = time.perf_counter()
        mesh = colmap_dense_surface(colmap_sparse, colmap_images, colmap_workspace, masks=masks, cameras=cameras,
                                    to_world=colmap_to_world)
        timings["colmap_s"] = time.perf_counter() - t0
        mesh.metadata["dense"] = {"method": "colmap", "timings_s": timings}
        return mesh

    if outlier_views == "auto":
        outlier_views = auto_outlier_views(len(cameras))
    t0 = time.perf_counter()
    hull = visual_hull(masks, cameras, bbox=bbox, resolution=resolution, outlier_views=int(outlier_views))
    voxel = hull.metadata["voxel_size"]
    timings["visual_hull_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # Refinement moves vertices along normals: it needs one closed, consistently oriented
    # component at a vertex density the NCC search can afford.
    mesh = clean_mesh(largest_component(hull), target_faces=refine_faces, smooth_iters=3, thin_fraction=0.0,
                      name="visual hull")
    timings["hull_cleanup_s"] = time.perf_counter() - t0
    if refine:
        t0 = time.perf_counter()
        mesh = refine_surface(mesh, images, cameras, step=voxel / 3.0)
        timings["refine_s"] = time.perf_counter() - t0
    mesh.metadata["dense"] = {"method": "hull", "voxel_size_m": float(voxel), "resolution": int(resolution),
                              "outlier_views": int(outlier_views),
                              "bbox": hull.metadata["bbox"], "refined": bool(refine),
                              "refine": mesh.metadata.get("refine"), "timings_s": timings}
    log.info("dense surface (hull%s): %d faces, %s", "+refine" if refine else "", len(mesh.faces), timings)
    return mesh


def colmap_dense_surface(sparse_dir, image_dir, workspace=None, *, masks=None, cameras=None,
                         to_world: tuple[float, np.ndarray] | None = None) -> trimesh.Trimesh:
    """pycolmap patch-match stereo + fusion of an SfM model (needs CUDA), the fused points moved
    into the cameras' frame and cut to the silhouettes, then Poisson meshing (open3d)."""
    import pycolmap

    if not colmap_available():
        raise InputError(None, "method 'colmap' needs pycolmap built with CUDA (pycolmap.has_cuda is False "
                               "here): use method 'hull' or install a CUDA build of pycolmap", field="method")
    if sparse_dir is None or image_dir is None:
        raise InputError(None, "method 'colmap' needs the SfM model folder and the photo folder", field="colmap_sparse")
    if to_world is None or masks is None or cameras is None:
        raise InputError(None, "method 'colmap' needs colmap_to_world=(factor, centre) -- the scale that took the SfM "
                               "model's cameras to these cameras -- and the masks and cameras", field="colmap_to_world")
    sparse_dir, image_dir = Path(sparse_dir), Path(image_dir)
    if not sparse_dir.is_dir():
        raise InputError(sparse_dir, "SfM model folder not found")
    with tempfile.TemporaryDirectory(prefix="straw3d-mvs-") as tmp:
        ws = Path(workspace) if workspace is not None else Path(tmp)
        ws.mkdir(parents=True, exist_ok=True)
        pycolmap.undistort_images(ws, sparse_dir, image_dir)
        pycolmap.patch_match_stereo(ws)
        fused = ws / "fused.ply"
        pycolmap.stereo_fusion(fused, ws)
        import open3d as o3d

        cloud = o3d.io.read_point_cloud(str(fused))
        pts = model_points_to_world(np.asarray(cloud.points), *to_world)
        keep = points_in_silhouettes(pts, masks, cameras)
        if keep.sum() < 100:
            raise InputError(fused, f"only {int(keep.sum())} of {len(pts)} fused points fall inside the masks: the "
                                    f"model and the cameras disagree, or the masks miss the berry")
        cloud.points = o3d.utility.Vector3dVector(pts[keep])
        if cloud.has_normals():
            cloud.normals = o3d.utility.Vector3dVector(np.asarray(cloud.normals)[keep])  # rotation-free similarity
        if cloud.has_colors():
            cloud.colors = o3d.utility.Vector3dVector(np.asarray(cloud.colors)[keep])
        surf, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(cloud, depth=8)
        mesh = trimesh.Trimesh(np.asarray(surf.vertices), np.asarray(surf.triangles), process=True)
    if len(mesh.faces) == 0:
        raise InputError(fused, "Poisson meshing produced no faces")
    return largest_component(mesh)
