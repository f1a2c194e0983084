"""The virtual turntable rig: where the camera is for each photo of a capture session (pure numpy).

The paper's rig (Le Louedec & Cielniak): an Olympus E-50 (Four Thirds, 45 mm lens) on a tripod
about 30 cm from a berry held by two picks on a table that is turned by hand, photographed at a
few camera heights. Relative to the berry this is a set of rings of cameras around the vertical
turntable axis. What makes it a *manual* turntable, and what we therefore jitter (seeded):

* the turn between photos is uneven (``azimuth_jitter`` of the nominal step);
* the berry is not exactly on the turntable axis (``axis_offset_m``): it drifts in the frame;
* the tripod is set up again for each height: each ring has its own small elevation, distance
  and camera roll error.

A hand-held session (``CaptureOptions.trajectory == "handheld"``, :func:`_handheld_cameras`) is
the other kind: the fruit stays put and the photographer walks an arc round it, the height and
distance wandering and each photo aimed and rolled by hand.

The world frame is the mesh's own frame with +z up (the turntable axis); cameras aim at a point
on the turntable axis at the height of ``centre``. The sun is fixed in the room, so relative to the
berry it turns with the table: :func:`sun_direction` gives it per view.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from photogrammetry.cameras import Camera
from photogrammetry.options import CaptureOptions
from straw3d.errors import InputError
from straw3d.geometry.camera import intrinsics
from straw3d.geometry.rotations import rot_x, rot_y, rotation_angle_deg

UP = np.array([0.0, 0.0, 1.0])


# The camera keys a session is often given by (width=640, ...): the Rig's own fields.
_CAMERA_KEYS = {"width": "width_px", "height": "height_px", "distance_m": "distance_m", "focal_mm": "focal_mm",
                "sensor_width_mm": "sensor_width_mm"}


def default_plan(**overrides) -> CaptureOptions:
    """A session with CaptureOptions' defaults (the paper's rig, our session size) and
    ``overrides``, checked; the camera's numbers may be given flat (``width=640, focal_mm=100``)."""
    camera = {_CAMERA_KEYS[k]: overrides.pop(k) for k in list(overrides) if k in _CAMERA_KEYS}
    if "elevations_deg" in overrides:
        overrides["elevations_deg"] = tuple(overrides["elevations_deg"])
    plan = CaptureOptions(**overrides)
    return replace(plan, camera=replace(plan.camera, **camera)).check()


def look_at(centre_cam: np.ndarray, target: np.ndarray, up=UP, roll_deg: float = 0.0) -> np.ndarray:
    """World->camera rotation (OpenCV: x right, y down, z forward) of a camera at ``centre_cam``
    looking at ``target`` with world ``up`` appearing up in the image, then rolled about z."""
    z = np.asarray(target, float) - np.asarray(centre_cam, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("camera looks along the up axis: look_at is undefined")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    a = np.deg2rad(roll_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return Rz @ R


def views_per_ring(views: int, rings: int) -> list[int]:
    """Split ``views`` over rings as evenly as possible, extra views to the lower rings."""
    base, extra = divmod(views, rings)
    return [base + (1 if i < extra else 0) for i in range(rings)]


def plan_cameras(plan: CaptureOptions, centre, name_format: str = "photo_{:03d}.jpg") -> tuple[list[Camera], list[dict]]:
    """Cameras (world = mesh frame, +z up) of one capture session around ``centre``.

    Returns the cameras and, per view, what a photographer's log would say (ring, nominal and
    actual turntable angle), which the capture records as ground truth.
    """
    plan.check()
    if plan.trajectory == "handheld":
        return _handheld_cameras(plan, np.asarray(centre, dtype=float), name_format)
    rng = np.random.default_rng(plan.seed)
    centre = np.asarray(centre, dtype=float)
    # Turntable axis: vertical, through a point a few mm from the berry's centre.
    off_dir = rng.uniform(0.0, 2.0 * np.pi)
    axis_xy = centre[:2] + plan.axis_offset_m * np.array([np.cos(off_dir), np.sin(off_dir)])
    aim = np.array([axis_xy[0], axis_xy[1], centre[2]])
    K = intrinsics(plan.focal_px, (plan.width - 1) / 2.0, (plan.height - 1) / 2.0)
    cams, log = [], []
    index = 0
    counts = views_per_ring(plan.views, len(plan.elevations_deg))
    for ring, (elev_nominal, n) in enumerate(zip(plan.elevations_deg, counts)):
        elev = np.deg2rad(elev_nominal + rng.normal(0.0, plan.elevation_jitter_deg))
        dist = plan.distance_m + rng.normal(0.0, plan.distance_jitter_m)
        roll = rng.normal(0.0, plan.roll_jitter_deg)
        step = 360.0 / n
        start = rng.uniform(0.0, step)  # rings start wherever the table happened to be
        for k in range(n):
            nominal = start + k * step
            turn = nominal + rng.normal(0.0, plan.azimuth_jitter * step)
            # The table turns by +turn; relative to the berry the camera turns by -turn.
            az = np.deg2rad(-turn)
            C = aim + dist * np.array([np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)])
            # The tripod aims at the turntable axis, which turns with the table only in our frame.
            R = look_at(C, aim, roll_deg=roll)
            cams.append(Camera(K=K, R=R, t=-R @ C, width=plan.width, height=plan.height,
                               name=name_format.format(index)))
            log.append({"name": cams[-1].name, "ring": ring, "elevation_deg": float(np.rad2deg(elev)),
                        "turntable_nominal_deg": float(nominal % 360.0), "turntable_deg": float(turn % 360.0),
                        "distance_m": float(dist)})
            index += 1
    return cams, log


def _wander(rng: np.random.Generator, s: np.ndarray) -> np.ndarray:
    """A smooth path in [-1, 1] over ``s`` in [0, 1]: two slow sines of random phase (how a hand's
    height and distance drift over a walk round the fruit, not a per-photo jump)."""
    p1, p2 = rng.uniform(0.0, 2.0 * np.pi, 2)
    return 0.6 * np.sin(2.0 * np.pi * 1.0 * s + p1) + 0.4 * np.sin(2.0 * np.pi * 2.5 * s + p2)


def _handheld_cameras(plan: CaptureOptions, centre: np.ndarray, name_format: str):
    """A photographer walking ``arc_deg`` round the fruit (which stays put): azimuth steps with the
    turntable's jitter, the height wandering between the lowest and highest elevation (one
    elevation: about it, by its jitter), the distance about ``distance_m`` by
    ``handheld_distance_jitter``, and each photo's aim and roll off by hand."""
    rng = np.random.default_rng(plan.seed)
    n = plan.views
    s = np.arange(n) / max(n - 1, 1)
    lo, hi = min(plan.elevations_deg), max(plan.elevations_deg)
    elev_deg = (lo + hi) / 2.0 + (hi - lo) / 2.0 * _wander(rng, s) + rng.normal(0.0, plan.elevation_jitter_deg, n)
    elev_deg = np.clip(elev_deg, -80.0, 80.0)  # the declared range: look_at has no "up" at the pole
    dist = plan.distance_m * (1.0 + plan.handheld_distance_jitter * _wander(rng, s))
    closed = plan.arc_deg >= 360.0
    step = plan.arc_deg / (n if closed else max(n - 1, 1))
    start = rng.uniform(0.0, 360.0)
    az_deg = start + step * np.arange(n) + rng.normal(0.0, plan.azimuth_jitter * step, n)
    roll = rng.normal(0.0, plan.roll_jitter_deg, n)
    tilt = np.deg2rad(rng.normal(0.0, plan.aim_jitter_deg, (n, 2)))  # aimed by hand: about image x and y
    K = intrinsics(plan.focal_px, (plan.width - 1) / 2.0, (plan.height - 1) / 2.0)
    cams, log = [], []
    for k in range(n):
        e, a = np.deg2rad(elev_deg[k]), np.deg2rad(az_deg[k])
        C = centre + dist[k] * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        off = rot_x(tilt[k, 0]) @ rot_y(tilt[k, 1])  # the optical axis this far off the fruit
        R = off @ look_at(C, centre, roll_deg=roll[k])
        cams.append(Camera(K=K, R=R, t=-R @ C, width=plan.width, height=plan.height, name=name_format.format(k)))
        log.append({"name": cams[-1].name, "ring": 0, "elevation_deg": float(elev_deg[k]),
                    "azimuth_deg": float(az_deg[k] % 360.0), "distance_m": float(dist[k]),
                    "aim_off_deg": float(rotation_angle_deg(off)), "roll_deg": float(roll[k])})
    return cams, log


def sun_direction(cam: Camera, elevation_deg: float = 40.0, azimuth_deg: float = -35.0) -> np.ndarray:
    """World direction *towards* the sun for one photo: fixed relative to the tripod (the room),
    ``azimuth_deg`` to the camera's left (negative) or right of its viewing direction."""
    fwd = cam.R[2].copy()
    fwd[2] = 0.0
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, UP)
    a, e = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    # Sun behind the camera (lighting the visible side), turned by azimuth, raised by elevation.
    horiz = -fwd * np.cos(a) + right * np.sin(a)
    d = horiz * np.cos(e) + UP * np.sin(e)
    return d / np.linalg.norm(d)


def ring_radius(cams: list[Camera]) -> float:
    """Mean distance of the camera centres from their centroid: the scale accuracy is judged by."""
    C = np.array([c.centre for c in cams])
    return float(np.linalg.norm(C - C.mean(axis=0), axis=1).mean())


# ---- lens distortion ---------------------------------------------------------------------------------
# A real lens is not a pinhole. The rig's photos can carry OpenCV's radial/tangential distortion
# (distCoeffs k1, k2, p1, p2) about the principal point: a camera point X_cam = (x z, y z, z) is seen at
#   r2 = x^2 + y^2, radial = 1 + k1 r2 + k2 r2^2,
#   x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2),  y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y,
#   pixel = (fx x_d + cx, fy y_d + cy).
# COLMAP's SIMPLE_RADIAL k is k1 (k2 = p1 = p2 = 0, fx = fy = f) and its OPENCV model these four.

DISTORTION_KEYS = ("k1", "k2", "p1", "p2")
NO_DISTORTION = (0.0, 0.0, 0.0, 0.0)


def check_distortion(coeffs) -> tuple[float, float, float, float]:
    """``coeffs`` as OpenCV's (k1, k2, p1, p2): fewer values are padded with zeros (``(k1,)``,
    ``(k1, k2)``), None is no distortion."""
    if coeffs is None:
        return NO_DISTORTION
    c = [float(x) for x in np.atleast_1d(np.asarray(coeffs, dtype=float))]
    if len(c) not in (1, 2, 4) or not all(np.isfinite(c)):
        raise InputError(None, f"distortion: expected k1, k1,k2 or k1,k2,p1,p2 (OpenCV), got {coeffs!r}",
                         field="distortion")
    return tuple(c + [0.0] * (4 - len(c)))


def distort_normalised(xy, coeffs) -> np.ndarray:
    """OpenCV's distortion of normalised image points (N, 2): ``x / z`` -> ``x_d`` (above)."""
    k1, k2, p1, p2 = check_distortion(coeffs)
    xy = np.asarray(xy, dtype=float)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + k2 * r2)
    return np.stack([x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                     y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y], axis=-1)


def undistort_normalised(xy_d, coeffs, tol: float = 1e-13, max_iter: int = 50) -> np.ndarray:
    """The exact inverse of :func:`distort_normalised` (Newton's method on the 2x2 Jacobian, started
    at ``x_d``): the normalised pinhole points whose distortion is ``xy_d``. Raises ValueError where
    it does not converge (the lens folds over: a distortion that strong is outside its range)."""
    k1, k2, p1, p2 = check_distortion(coeffs)
    xd = np.asarray(xy_d, dtype=float)
    xy = xd.copy()
    for _ in range(max_iter):
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + k2 * r2)
        g = 2.0 * (k1 + 2.0 * k2 * r2)  # d radial / d(x, y) = g * (x, y)
        a = radial + g * x * x + 2.0 * p1 * y + 6.0 * p2 * x
        b = g * x * y + 2.0 * p1 * x + 2.0 * p2 * y
        d = radial + g * y * y + 6.0 * p1 * y + 2.0 * p2 * x
        res = distort_normalised(xy, (k1, k2, p1, p2)) - xd
        det = a * d - b * b
        step = np.stack([d * res[..., 0] - b * res[..., 1], a * res[..., 1] - b * res[..., 0]], axis=-1)
        step /= det[..., None]
        xy = xy - step
        if np.all(np.isfinite(step)) and np.abs(step).max(initial=0.0) < tol:
            break
    res = np.abs(distort_normalised(xy, (k1, k2, p1, p2)) - xd).max(initial=0.0)
    if not res < 1e-10 or not (det > 0).all():
        raise ValueError(f"distortion {coeffs} cannot be inverted over these points (residual {res:.3g}, the "
                         f"lens folds over where the Jacobian's determinant is <= 0)")
    return xy


def distort_pixels(uv, K, coeffs) -> np.ndarray:
    """Pinhole pixels (N, 2) of camera matrix ``K`` -> where the distorted lens puts them."""
    K = np.asarray(K, dtype=float)
    f, c = np.array([K[0, 0], K[1, 1]]), K[:2, 2]
    return distort_normalised((np.asarray(uv, float) - c) / f, coeffs) * f + c


def undistort_pixels(uv, K, coeffs) -> np.ndarray:
    """Inverse of :func:`distort_pixels`: distorted pixels -> the pinhole pixels they show."""
    K = np.asarray(K, dtype=float)
    f, c = np.array([K[0, 0], K[1, 1]]), K[:2, 2]
    return undistort_normalised((np.asarray(uv, float) - c) / f, coeffs) * f + c


def project_distorted(cam: Camera, X, coeffs) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) and depths (N,) of world points X in the photo of ``cam`` taken through the lens
    ``coeffs``: the pinhole projection, distorted (without distortion: ``cam.project``, bit for bit)."""
    coeffs = check_distortion(coeffs)
    if not any(coeffs):
        return cam.project(X)
    Xc = np.atleast_2d(np.asarray(X, float)) @ cam.R.T + cam.t
    z = Xc[:, 2]
    xy = Xc[:, :2] / z[:, None]
    return distort_normalised(xy, coeffs) * np.array([cam.K[0, 0], cam.K[1, 1]]) + cam.K[:2, 2], z


def _border_pixels(width: int, height: int, step: float = 4.0) -> np.ndarray:
    """Points along the image's outer edge (-0.5 .. W - 0.5), every ``step`` px."""
    xs = np.append(np.arange(-0.5, width - 0.5, step), width - 0.5)
    ys = np.append(np.arange(-0.5, height - 0.5, step), height - 0.5)
    return np.concatenate([np.stack([xs, np.full_like(xs, -0.5)], 1), np.stack([xs, np.full_like(xs, height - 0.5)], 1),
                           np.stack([np.full_like(ys, -0.5), ys], 1), np.stack([np.full_like(ys, width - 0.5), ys], 1)])


def render_camera(cam: Camera, coeffs, pad_px: int = 3) -> tuple[Camera, tuple[int, int]]:
    """The pinhole camera to render so that ``cam``'s photo through the lens ``coeffs`` can be
    resampled from it: the same pose and focal length, the image grown by ``(mx, my)`` pixels on
    each side (the principal point moved with it) so that every output pixel's undistorted position
    -- and ``pad_px`` of interpolation support around it -- lies inside. Returns ``(camera, (mx, my))``;
    no distortion returns ``cam`` and ``(0, 0)``."""
    coeffs = check_distortion(coeffs)
    if not any(coeffs):
        return cam, (0, 0)
    W, H = cam.width, cam.height
    b = _border_pixels(W, H)
    inner = np.stack(np.meshgrid(np.linspace(-0.5, W - 0.5, 33), np.linspace(-0.5, H - 0.5, 25)), -1).reshape(-1, 2)
    src = undistort_pixels(np.concatenate([b, inner]), cam.K, coeffs)
    mx = int(np.ceil(max(0.0, -0.5 - src[:, 0].min(), src[:, 0].max() - (W - 0.5)))) + pad_px
    my = int(np.ceil(max(0.0, -0.5 - src[:, 1].min(), src[:, 1].max() - (H - 0.5)))) + pad_px
    if W + 2 * mx < H + 2 * my:  # Blender's horizontal sensor fit needs a landscape render
        mx = (H + 2 * my - W + 1) // 2
    K = cam.K.copy()
    K[0, 2] += mx
    K[1, 2] += my
    return Camera(K=K, R=cam.R, t=cam.t, width=W + 2 * mx, height=H + 2 * my, name=cam.name), (mx, my)


def distortion_maps(cam: Camera, render_cam: Camera, coeffs) -> tuple[np.ndarray, np.ndarray]:
    """Where each pixel of the distorted photo reads the pinhole render (float64 x and y maps, ``cam``'s
    H x W): output pixel (u, v) reads the position in the render of ``render_cam``
    (:func:`render_camera`) that shows the point whose distorted projection is (u, v)."""
    if not np.allclose([render_cam.K[0, 0], render_cam.K[1, 1]], [cam.K[0, 0], cam.K[1, 1]], rtol=1e-12):
        raise ValueError("the render and the photo must share the focal length (photogrammetry.rig.render_camera)")
    uu, vv = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    src = undistort_pixels(np.stack([uu, vv], -1).reshape(-1, 2), cam.K, coeffs)
    src += render_cam.K[:2, 2] - cam.K[:2, 2]
    src = src.reshape(cam.height, cam.width, 2)
    return src[..., 0].copy(), src[..., 1].copy()
