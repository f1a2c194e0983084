"""The views of one berry: orientations, cameras, crops and lighting, as pure numpy (no Blender).

The paper does not give its orientation grid. Straw3D's default: theta in linspace(0, 90, 12)
(which contains the theta = 49 deg its results discuss) x 7 in-plane angles phi evenly spaced
over [-180, 180) with a seeded per-berry offset, and a seeded random yaw per view: 84 views.
View ``i`` has theta index ``i // n_phi`` and phi index ``i % n_phi``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from straw3d import seeds
from straw3d.berries.asset import BerryAsset
from straw3d.errors import BerryError
from straw3d.geometry import camera as cam
from straw3d.geometry.camera import PinholeCamera
from straw3d.geometry.rotations import direction_from_rotation, rotation_from_angles, wrap_deg
from straw3d.render.config import RenderConfig
from straw3d.render.lighting import draw_lighting


@dataclass
class ViewSpec:
    """One view to render. ``camera``: berry frame -> camera, its K the exact intrinsics of the
    square ``image_size`` crop (OpenCV, docs/conventions.md)."""

    view_index: int
    seed: int
    phi_deg: float
    theta_deg: float
    yaw_deg: float
    camera: PinholeCamera
    crop_full_px: tuple[float, float, float]  # (left, top, size) of the crop in the rig's full image
    lighting: dict
    background: list[int] | None = None  # the view's background colour (None: config.background)

    @property
    def angles_deg(self) -> dict:
        return {"phi": self.phi_deg, "theta": self.theta_deg, "yaw": self.yaw_deg}

    @property
    def direction_cam(self) -> np.ndarray:
        return direction_from_rotation(self.camera.R)


def phi_grid(n_phi: int, offset_deg: float) -> np.ndarray:
    """n_phi angles evenly spaced over [-180, 180), shifted by offset_deg, wrapped."""
    return wrap_deg(-180.0 + offset_deg + np.arange(n_phi) * (360.0 / n_phi))


def theta_grid(config: RenderConfig) -> np.ndarray:
    return np.linspace(config.theta.start, config.theta.stop, int(config.theta.num))


def view_seed(seed: int, berry_id: str, view_index: int) -> int:
    return seeds.derive_seed(seed, "render", berry_id, int(view_index))


def view_background(config: RenderConfig, vseed: int) -> list[int]:
    """The view's background colour: ``config.background``, or with ``background_random`` a uniform
    random colour from its own stream of the view seed (so no other draw of the view changes)."""
    if not config.background_random:
        return [int(c) for c in config.background]
    rng = seeds.rng(vseed, "background")
    return [int(c) for c in rng.integers(0, 256, size=3)]


def plan_views(asset: BerryAsset, config: RenderConfig, seed: int, vertices=None) -> list[ViewSpec]:
    """Every view of ``asset`` (``config.n_views`` of them), deterministic for ``seed``.

    The camera looks at the midpoint of the top-tip segment from ``camera.distance_m`` (so phi of
    the projected key points equals phi), and the crop is the square around the projected mesh
    (``crop_margin`` free on each side), taken from the rig's full image and rendered directly at
    ``image_size``: the rig's camera cropped (:meth:`PinholeCamera.crop`). ``vertices`` (berry
    frame) default to the asset's mesh.
    """
    if vertices is None:
        from straw3d.berries.render_mesh import load_render_mesh

        vertices = load_render_mesh(asset.mesh_path).vertices
    vertices = np.asarray(vertices, dtype=float)
    rig = config.camera
    K_full = rig.K()
    target = (np.asarray(asset.top, dtype=float) + np.asarray(asset.tip, dtype=float)) / 2.0
    offset = seeds.rng(seed, "render", asset.id, "phi_offset").uniform(0.0, 360.0 / config.n_phi)
    phis = phi_grid(config.n_phi, offset)
    views = []
    for i_theta, theta in enumerate(theta_grid(config)):
        for i_phi, phi in enumerate(phis):
            index = i_theta * config.n_phi + i_phi
            vseed = view_seed(seed, asset.id, index)
            rng = np.random.default_rng(vseed)
            yaw = float(wrap_deg(rng.uniform(-180.0, 180.0)))
            R = rotation_from_angles(float(phi), float(theta), yaw)
            t = cam.look_at_translation(R, target, rig.distance_m)
            full = PinholeCamera(K_full, R, t, rig.width_px, rig.height_px)
            uv, z = full.project(vertices)
            if np.any(z <= 0):
                raise BerryError(asset.id, f"the mesh reaches behind the camera at {rig.distance_m} m: "
                                           "is it in metres? Otherwise increase render.camera.distance_m")
            left, top, size = cam.square_crop_box(uv, margin=config.crop_margin)
            views.append(ViewSpec(
                view_index=index, seed=vseed, phi_deg=float(phi), theta_deg=float(theta), yaw_deg=yaw,
                camera=full.crop(left, top, size, int(config.image_size)),
                crop_full_px=(left, top, size), lighting=draw_lighting(config.lighting, rng, R),
                background=view_background(config, vseed),
            ))
    return views
