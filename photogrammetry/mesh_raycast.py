"""Ray casting against a triangle mesh: renders from a camera, depth maps and visibility tests.

One home for "what does camera c see of this mesh", used by the photo-consistency refinement
(which views see a vertex), the texture baker (which photos see a texel) and the QA sheet
(renders of the reconstruction from the photos' cameras). Open3D's CPU ray caster (Embree) does
the intersections; no OpenGL context and no bpy are needed.

Cameras are anything with ``K``, ``R``, ``t`` (world -> camera, OpenCV), ``width`` and
``height`` (``photogrammetry.cameras.Camera``); see docs/conventions.md.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import trimesh

from straw3d.geometry.image_sampling import sample_texture


def camera_centre(cam) -> np.ndarray:
    return -np.asarray(cam.R, float).T @ np.asarray(cam.t, float)


def pixel_rays(cam, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """World-frame ray origins and directions through the pixel centres (every ``step``-th pixel).

    Directions are K^-1 [u, v, 1] rotated to the world, so a ray's hit distance is the depth z.
    """
    u, v = np.meshgrid(np.arange(0, cam.width, step, dtype=float), np.arange(0, cam.height, step, dtype=float))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3)
    d_cam = pix @ np.linalg.inv(np.asarray(cam.K, float)).T
    d_world = d_cam @ np.asarray(cam.R, float)  # R^T applied to row vectors
    o = np.broadcast_to(camera_centre(cam), d_world.shape)
    return o, d_world


class Raycaster:
    """A mesh prepared for repeated ray queries (build once, query from many cameras)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.mesh = mesh
        self._texture = None  # the texture as an RGB array, converted once for all renders
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, dtype=np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(mesh.faces, dtype=np.uint32)),
        )

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t_hit (inf where missed), face index (-1 where missed), barycentrics (N, 3))."""
        rays = np.concatenate([origins, directions], axis=1).astype(np.float32)
        r = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = r["t_hit"].numpy().astype(float)
        face = r["primitive_ids"].numpy().astype(np.int64)
        uv = r["primitive_uvs"].numpy().astype(float)
        hit = np.isfinite(t)
        face[~hit] = -1
        # Open3D's primitive_uvs weight vertices 1 and 2; vertex 0 takes the rest.
        bary = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
        return t, face, bary

    def depth_map(self, cam, step: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth (z, inf where empty), face index and barycentrics per pixel, shaped (H, W[, 3])."""
        o, d = pixel_rays(cam, step)
        t, face, bary = self.cast(o, d)
        h = len(range(0, cam.height, step))
        w = len(range(0, cam.width, step))
        return t.reshape(h, w), face.reshape(h, w), bary.reshape(h, w, 3)

    def visible(self, points: np.ndarray, cam, tol: float) -> np.ndarray:
        """Whether each point (on or near the surface) is unoccluded from ``cam``.

        A ray from the camera centre towards the point must not hit the mesh more than ``tol``
        (metres) before reaching it, and the point must project inside the image.
        """
        points = np.asarray(points, float)
        c = camera_centre(cam)
        d = points - c
        dist = np.linalg.norm(d, axis=1)
        t, _, _ = self.cast(np.broadcast_to(c, d.shape), d / np.maximum(dist, 1e-12)[:, None])
        in_image = _in_image(points, cam)
        return in_image & (t >= dist - tol)

    def render(self, cam, background=(0, 0, 0)) -> tuple[np.ndarray, np.ndarray]:
        """RGB uint8 (H, W, 3) and coverage mask of the mesh's colours (texture, vertex colours
        or grey Lambert shading when it has neither), seen from ``cam``."""
        depth, face, bary = self.depth_map(cam)
        hit = face >= 0
        rgb = np.empty((cam.height, cam.width, 3), np.uint8)
        rgb[:] = np.asarray(background, np.uint8)
        if hit.any():
            if self._texture is None:
                self._texture = texture_array(self.mesh)
            rgb[hit] = surface_colour(self.mesh, face[hit], bary[hit], cam, texture=self._texture)
        return rgb, hit


def _in_image(points: np.ndarray, cam) -> np.ndarray:
    Xc = points @ np.asarray(cam.R, float).T + np.asarray(cam.t, float)
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (Xc @ np.asarray(cam.K, float).T)[:, :2] / z[:, None]
    return (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] < cam.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < cam.height - 0.5)


def texture_array(mesh: trimesh.Trimesh) -> np.ndarray | bool:
    """The mesh's texture as an RGB uint8 array, or False when it has none."""
    vis = mesh.visual
    if isinstance(vis, trimesh.visual.TextureVisuals) and vis.uv is not None and _texture_image(vis) is not None:
        return np.asarray(_texture_image(vis).convert("RGB"))
    return False


def surface_colour(mesh: trimesh.Trimesh, face: np.ndarray, bary: np.ndarray, cam=None, texture=None) -> np.ndarray:
    """uint8 RGB of surface points given as (face index, barycentrics)."""
    tri = mesh.faces[face]
    vis = mesh.visual
    img = texture_array(mesh) if texture is None else texture
    if img is not False:
        uv = np.einsum("nk,nkj->nj", bary, vis.uv[tri])
        return sample_texture(img, uv, border="clamp", dtype=np.float32).clip(0, 255).astype(np.uint8)
    if isinstance(vis, trimesh.visual.ColorVisuals) and vis.kind == "vertex":
        col = vis.vertex_colors[:, :3].astype(float)
        return np.einsum("nk,nkj->nj", bary, col[tri]).clip(0, 255).astype(np.uint8)
    n = mesh.face_normals[face]
    light = -np.asarray(cam.R, float)[2] if cam is not None else np.array([0.0, 0.0, 1.0])
    shade = 0.25 + 0.75 * np.abs(n @ light)
    return (shade[:, None] * np.array([200.0, 200.0, 200.0])).astype(np.uint8)


def _texture_image(vis):
    mat = vis.material
    img = getattr(mat, "image", None)
    if img is None:
        img = getattr(mat, "baseColorTexture", None)
    return img
