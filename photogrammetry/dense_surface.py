"""Step 3 of add-berry: a dense surface from the photos, their masks and their cameras.

Two paths, chosen by ``method``:

* ``"hull"`` (CPU, the default on this machine): the visual hull of the masks
  (:mod:`photogrammetry.visual_hull`), made manifold and decimated (:mod:`photogrammetry.clean_mesh`),
  then refined by photo-consistency (:mod:`photogrammetry.photo_consistency`) so that what the
  silhouettes cannot see (the stem cavity) is recovered where the photos are textured.
* ``"colmap"``: pycolmap's patch-match stereo, stereo fusion and Poisson meshing. pycolmap's
  patch-match refuses to run without CUDA (``pycolmap.has_cuda`` is False for the PyPI wheel this
  project installs), so this path needs a CUDA build of pycolmap and the SfM model on disk; it is
  written and guarded but was not run here.

``"auto"`` takes ``"colmap"`` when pycolmap has CUDA and an SfM model is given, else ``"hull"``.
"""

from __future__ import annotations

import logging
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from photogrammetry.clean_mesh import clean_mesh, largest_component
from photogrammetry.photo_consistency import refine_surface
from photogrammetry.visual_hull import visual_hull
from straw3d.errors import InputError

log = logging.getLogger(__name__)

METHODS = ("auto", "hull", "colmap")


def colmap_available() -> bool:
    try:
        import pycolmap
    except ImportError:
        return False
    return bool(getattr(pycolmap, "has_cuda", False))


def pick_method(method: str, colmap_sparse=None) -> str:
    if method not in METHODS:
        raise InputError(None, f"unknown dense method {method!r}: use one of {', '.join(METHODS)}", field="method")
    if method == "auto":
        return "colmap" if (colmap_available() and colmap_sparse is not None) else "hull"
    return method


def dense_surface(images: list[np.ndarray], masks: list[np.ndarray], cameras, bbox=None, resolution: int = 128,
                  refine: bool = True, method: str = "auto", *, refine_faces: int = 20000,
                  outlier_views: int = 0, colmap_sparse=None, colmap_images=None,
                  colmap_workspace=None) -> trimesh.Trimesh:
    """A closed surface (metres, the cameras' world frame) of the masked object.

    ``images``: RGB uint8 (H, W, 3) per camera; ``masks``: bool (H, W), True on the fruit;
    ``cameras``: :class:`photogrammetry.cameras.Camera` (world -> camera, OpenCV). ``bbox``
    ([[x0, y0, z0], [x1, y1, z1]]) bounds the object; without it the silhouettes give one.
    ``resolution`` voxels span the box's longest side. ``outlier_views`` > 0 tolerates masks
    with holes (a voxel survives outside that many silhouettes). ``colmap_sparse`` /
    ``colmap_images`` (an SfM model folder and its photos) are what the ``"colmap"`` path needs.

    ``mesh.metadata["dense"]`` records the method, the voxel size and the time of each step.
    """
    if not (len(images) == len(masks) == len(cameras)):
        raise InputError(None, f"{len(images)} images, {len(masks)} masks, {len(cameras)} cameras: need one of each per photo")
    if not 16 <= resolution <= 512:
        raise InputError(None, f"resolution {resolution} must be in [16, 512]", field="resolution")
    chosen = pick_method(method, colmap_sparse)
    timings = {}
    if chosen == "colmap":
        t0 = time.perf_counter()
        mesh = colmap_dense_surface(colmap_sparse, colmap_images, colmap_workspace)
        timings["colmap_s"] = time.perf_counter() - t0
        mesh.metadata["dense"] = {"method": "colmap", "timings_s": timings}
        return mesh

    t0 = time.perf_counter()
    hull = visual_hull(masks, cameras, bbox=bbox, resolution=resolution, outlier_views=outlier_views)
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
                              "bbox": hull.metadata["bbox"], "refined": bool(refine),
                              "refine": mesh.metadata.get("refine"), "timings_s": timings}
    log.info("dense surface (hull%s): %d faces, %s", "+refine" if refine else "", len(mesh.faces), timings)
    return mesh


def colmap_dense_surface(sparse_dir, image_dir, workspace=None) -> trimesh.Trimesh:
    """pycolmap patch-match stereo + fusion + Poisson meshing of an SfM model (needs CUDA)."""
    import pycolmap

    if not colmap_available():
        raise InputError(None, "method 'colmap' needs pycolmap built with CUDA (pycolmap.has_cuda is False "
                               "here): use method 'hull' or install a CUDA build of pycolmap", field="method")
    if sparse_dir is None or image_dir is None:
        raise InputError(None, "method 'colmap' needs the SfM model folder and the photo folder", field="colmap_sparse")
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
        meshed = ws / "meshed-poisson.ply"
        pycolmap.poisson_meshing(fused, meshed)
        mesh = trimesh.load(meshed, force="mesh", process=True)
    if len(mesh.faces) == 0:
        raise InputError(meshed, "Poisson meshing produced no faces")
    return largest_component(mesh)
