"""The views of one berry: orientations, cameras, crops and lighting, as pure numpy (no Blender).

The paper does not give its orientation grid. Straw3D's default: theta in linspace(0, 90, 12)
(which contains the theta = 49 deg its results discuss) x 7 in-plane angles phi evenly spaced
over [-180, 180) with a seeded per-berry offset, and a seeded random yaw per view: 84 views.
View ``i`` has theta index ``i // n_phi`` and phi index ``i % n_phi``.

``render.views.mode: field`` plans instead the views a field camera has of a hanging berry
(issue 22): per view an elevation, azimuth and roll drawn from the view seed
(:func:`field_view`), converted to R_obj2cam by
:func:`straw3d.geometry.rotations.rotation_from_field_view`; theta is then negative whenever the
camera is above the berry (the calyx side).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from straw3d import seeds
from straw3d.berries.asset import BerryAsset
from straw3d.errors import BerryError
from straw3d.geometry import camera as cam
from straw3d.geometry.camera import PinholeCamera
from straw3d.geometry.rotations import (angles_from_rotation, direction_from_rotation, fold_theta_deg,
                                       rotation_from_angles, rotation_from_field_view, wrap_deg)
from straw3d.render.backdrop import draw_backdrop, photo_files
from straw3d.render.config import RenderConfig
from straw3d.render.lighting import draw_lighting
from straw3d.render.sensor import draw_sensor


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
    # The sample's ``view`` record (config.records_view): the theta sign and folded theta, and in
    # field mode the drawn elevation, azimuth and roll. None: the sample has no ``view`` field.
    view: dict | None = None
    # The sample's ``crop_jitter`` (render.crop_jitter: the drawn scale and shift of the crop box)
    # and ``sensor`` (render.sensor: the camera post-process :mod:`straw3d.render.sensor` applies to
    # the composited crop); None when off (the sample has no such field).
    crop_jitter: dict | None = None
    sensor: dict | None = None
    # The sample's ``backdrop`` (render.backdrop: the picture behind the berry,
    # :mod:`straw3d.render.backdrop`); None: the flat ``background`` colour.
    backdrop: dict | None = None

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


def field_view(config: RenderConfig, vseed: int) -> dict:
    """One field view's draws (``render.views``), uniform in each range, from the view seed's own
    stream ``derive_seed(vseed, "field")``: elevation, azimuth and roll in degrees."""
    V = config.views
    rng = seeds.rng(vseed, "field")
    out = {}
    for name, (lo, hi) in (("elevation_deg", V.elevation_deg), ("azimuth_deg", V.azimuth_deg),
                           ("roll_deg", V.roll_deg)):
        out[name] = float(rng.uniform(float(lo), float(hi))) if hi > lo else float(lo)
    return out


def jitter_crop(config: RenderConfig, vseed: int, left: float, top: float, size: float):
    """The crop box a detector might give instead of the true one (``render.crop_jitter``), from
    the view seed's own stream ``derive_seed(vseed, "crop_jitter")``: side times ``scale`` (uniform
    in its range), centre moved by ``(du, dv)`` times the true side (each uniform in +-``shift``).
    ((left, top, size) of the jittered box, the sample's ``crop_jitter`` record)."""
    J = config.crop_jitter
    rng = seeds.rng(vseed, "crop_jitter")
    scale = float(rng.uniform(float(J.scale[0]), float(J.scale[1])))
    du, dv = (float(x) for x in rng.uniform(-float(J.shift), float(J.shift), size=2))
    cu, cv = left + size / 2.0 + du * size, top + size / 2.0 + dv * size
    side = size * scale
    return (cu - side / 2.0, cv - side / 2.0, side), {"scale": scale, "shift": [du, dv]}


def view_record(theta_deg: float, field: dict | None = None) -> dict:
    """A sample's ``view`` (docs/dataset_format.md): how its orientation was chosen, the sign of
    theta (+1 tip side, -1 calyx side) and the paper's folded theta |theta|."""
    rec = {"mode": "grid" if field is None else "field", **(field or {})}
    rec["theta_sign"] = -1 if theta_deg < 0 else 1
    rec["theta_folded_deg"] = float(fold_theta_deg(theta_deg))
    return rec


def _orientations(asset: BerryAsset, config: RenderConfig, seed: int):
    """(view index, view seed, phi, theta, yaw, R, the view's rng for the rest of its draws, field
    draws or None) of every view, in view order."""
    if config.views.mode == "field":
        for index in range(config.n_views):
            vseed = view_seed(seed, asset.id, index)
            drawn = field_view(config, vseed)
            R = rotation_from_field_view(drawn["elevation_deg"], drawn["azimuth_deg"], drawn["roll_deg"])
            phi, theta, yaw = angles_from_rotation(R)
            yield index, vseed, phi, theta + 0.0, yaw, R, np.random.default_rng(vseed), drawn
        return
    offset = seeds.rng(seed, "render", asset.id, "phi_offset").uniform(0.0, 360.0 / config.n_phi)
    phis = phi_grid(config.n_phi, offset)
    for i_theta, theta in enumerate(theta_grid(config)):
        for i_phi, phi in enumerate(phis):
            index = i_theta * config.n_phi + i_phi
            vseed = view_seed(seed, asset.id, index)
            rng = np.random.default_rng(vseed)
            yaw = float(wrap_deg(rng.uniform(-180.0, 180.0)))
            R = rotation_from_angles(float(phi), float(theta), yaw)
            yield index, vseed, float(phi), float(theta), yaw, R, rng, None


def plan_views(asset: BerryAsset, config: RenderConfig, seed: int, vertices=None) -> list[ViewSpec]:
    """Every view of ``asset`` (``config.n_views`` of them), deterministic for ``seed``.

    The camera looks at the midpoint of the top-tip segment from ``camera.distance_m`` (so phi of
    the projected key points equals phi), and the crop is the square around the projected mesh
    (``crop_margin`` free on each side), taken from the rig's full image and rendered directly at
    ``image_size``: the rig's camera cropped (:meth:`PinholeCamera.crop`); with
    ``render.crop_jitter`` that box is scaled and moved first (:func:`jitter_crop`). With
    ``render.sensor`` each view carries its sensor draws (:func:`straw3d.render.sensor.draw_sensor`),
    with ``render.backdrop`` its backdrop draws (:func:`straw3d.render.backdrop.draw_backdrop`).
    ``vertices`` (berry frame) default to the asset's mesh.
    """
    if vertices is None:
        from straw3d.berries.render_mesh import load_render_mesh

        vertices = load_render_mesh(asset.mesh_path).vertices
    vertices = np.asarray(vertices, dtype=float)
    rig = config.camera
    K_full = rig.K()
    target = (np.asarray(asset.top, dtype=float) + np.asarray(asset.tip, dtype=float)) / 2.0
    photos = photo_files(config.backdrop.folder) if config.backdrop.mode == "photos" else None
    views = []
    for index, vseed, phi, theta, yaw, R, rng, drawn in _orientations(asset, config, seed):
        t = cam.look_at_translation(R, target, rig.distance_m)
        full = PinholeCamera(K_full, R, t, rig.width_px, rig.height_px)
        uv, z = full.project(vertices)
        if np.any(z <= 0):
            raise BerryError(asset.id, f"the mesh reaches behind the camera at {rig.distance_m} m: "
                                       "is it in metres? Otherwise increase render.camera.distance_m")
        left, top, size = cam.square_crop_box(uv, margin=config.crop_margin)
        jitter = None
        if config.crop_jitter.enabled:
            (left, top, size), jitter = jitter_crop(config, vseed, left, top, size)
        views.append(ViewSpec(
            view_index=index, seed=vseed, phi_deg=phi, theta_deg=theta, yaw_deg=yaw,
            camera=full.crop(left, top, size, int(config.image_size)),
            crop_full_px=(left, top, size), lighting=draw_lighting(config.lighting, rng, R),
            background=view_background(config, vseed),
            view=view_record(theta, drawn) if config.records_view else None,
            crop_jitter=jitter, sensor=draw_sensor(config.sensor, vseed) if config.sensor.enabled else None,
            backdrop=draw_backdrop(config.backdrop, vseed, photos),
        ))
    return views
