"""Pinhole cameras in the OpenCV convention, crops, and the one conversion to Blender's camera.

Conventions (docs/conventions.md, "Camera"): camera frame x right, y down, z forward; pixel
centres at integer coordinates, (0, 0) is the centre of the top-left pixel, so the image spans
[-0.5, W - 0.5] x [-0.5, H - 0.5]. A point X in the berry frame maps to the camera frame as
X_cam = R_obj2cam @ X + t_obj2cam (metres) and to pixels as K @ X_cam / z.

:class:`PinholeCamera` is the one camera type: the photogrammetry cameras, a render view's camera,
the camera a sample is verified with and the one a Blender worker is given are all this class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Blender's camera looks down its local -Z with +Y up (OpenGL-style); OpenCV's looks down +Z
# with +Y down. The two differ by a half-turn about x.
_CV_TO_BLENDER_CAM = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Rig:
    """A physical camera: lens, sensor and image size (defaults: the paper's Olympus E-50 rig)."""

    focal_mm: float = 45.0
    sensor_width_mm: float = 17.3  # Four Thirds: 17.3 x 13.0 mm
    width_px: int = 3264
    height_px: int = 2448
    distance_m: float = 0.30

    def K(self) -> np.ndarray:
        f = self.focal_mm / self.sensor_width_mm * self.width_px
        return intrinsics(f, (self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0)


def intrinsics(f: float, cx: float, cy: float) -> np.ndarray:
    """3x3 K with square pixels and no skew."""
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def look_at_translation(R_obj2cam: np.ndarray, target_obj, distance_m: float) -> np.ndarray:
    """t_obj2cam that puts the berry-frame point ``target_obj`` on the optical axis at ``distance_m``.

    Straw3D aims at a point of the top-tip axis, which makes phi from the projected key points
    equal the ground-truth phi (see rotations.phi_from_keypoints).
    """
    return np.array([0.0, 0.0, float(distance_m)]) - np.asarray(R_obj2cam) @ np.asarray(target_obj)


def to_camera(R: np.ndarray, t: np.ndarray, X) -> np.ndarray:
    return np.asarray(X, dtype=float) @ np.asarray(R, dtype=float).T + np.asarray(t, dtype=float)


def project(K: np.ndarray, R: np.ndarray, t: np.ndarray, X) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) and depths z (N,) of berry-frame points X (N, 3)."""
    Xc = to_camera(R, t, np.atleast_2d(X))
    z = Xc[:, 2]
    uvw = Xc @ np.asarray(K, dtype=float).T
    return uvw[:, :2] / uvw[:, 2:3], z


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """A pinhole camera (OpenCV): world -> camera ``X_cam = R @ X + t``, pixels ``K @ X_cam / z``,
    a ``width`` x ``height`` image. "World" is the berry frame for renders and ground truth, an
    SfM frame before photogrammetry scales and aligns it. ``name``: the photo's file name, if any.

    Frozen (no field is reassigned; a moved camera is a new one). Equality is identity: compare
    ``to_dict()`` for values.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    name: str | None = None

    def __post_init__(self):
        set_ = object.__setattr__  # frozen: normalise once, here
        # Own read-only copies: a camera that moves is a new camera, never an edited array shared
        # with whoever built this one (or with a crop of it).
        for name, shape in (("K", (3, 3)), ("R", (3, 3)), ("t", (3,))):
            a = np.array(getattr(self, name), dtype=float).reshape(shape)
            a.setflags(write=False)
            set_(self, name, a)
        set_(self, "width", int(self.width))
        set_(self, "height", int(self.height))
        if self.name is not None:
            set_(self, "name", str(self.name))

    @property
    def centre(self) -> np.ndarray:
        """The camera centre in world coordinates, ``-R^T t``."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """3x4 projection matrix ``K [R | t]``."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def project(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) and depths (N,) of world points X (N, 3): :func:`project`."""
        return project(self.K, self.R, self.t, X)

    def crop(self, left: float, top: float, size: float, out_px: int) -> PinholeCamera:
        """The same pose seeing a square crop re-sampled to ``out_px`` pixels (:func:`crop_intrinsics`)."""
        return PinholeCamera(crop_intrinsics(self.K, left, top, size, out_px), self.R, self.t, out_px, out_px,
                             self.name)

    def to_dict(self) -> dict:
        """JSON-ready: ``name, width, height, K, R, t`` (the cameras.json entry of photogrammetry.cameras)."""
        return {"name": self.name, "width": self.width, "height": self.height,
                "K": self.K.tolist(), "R": self.R.tolist(), "t": self.t.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> PinholeCamera:
        """Inverse of :meth:`to_dict`; ``name`` may be absent. Raises ValueError naming a missing or
        unknown key (a misspelt key is an error, not a default)."""
        if not isinstance(d, dict):
            raise ValueError(f"a camera is an object with K, R, t, width, height, got {type(d).__name__}")
        missing = [k for k in ("K", "R", "t", "width", "height") if k not in d]
        unknown = sorted(set(d) - {"K", "R", "t", "width", "height", "name"})
        if missing or unknown:
            raise ValueError(f"camera: missing keys {missing}, unknown keys {unknown}")
        return cls(K=d["K"], R=d["R"], t=d["t"], width=d["width"], height=d["height"], name=d.get("name"))

    def to_blender(self, sensor_width_mm: float = 36.0) -> BlenderCamera:
        """Blender's camera of this one: :func:`opencv_to_blender`, the one conversion."""
        return opencv_to_blender(self.K, self.R, self.t, self.width, self.height, sensor_width_mm=sensor_width_mm)

    @classmethod
    def from_blender(cls, bc: BlenderCamera, name: str | None = None) -> PinholeCamera:
        """Inverse of :meth:`to_blender` (:func:`blender_to_opencv`)."""
        K, R, t = blender_to_opencv(bc)
        return cls(K, R, t, bc.width, bc.height, name)


def crop_intrinsics(K_full: np.ndarray, left: float, top: float, size: float, out_px: int) -> np.ndarray:
    """K of a square crop re-sampled to ``out_px`` pixels.

    ``left``/``top`` are the crop's outer edges in the full image's continuous coordinates (the
    full image's own outer edge is -0.5) and ``size`` its side in full-image pixels. Output pixel
    i has its centre at full coordinate left + (i + 0.5) * size / out_px.
    """
    a = out_px / float(size)
    K = np.asarray(K_full, dtype=float)
    return np.array(
        [
            [K[0, 0] * a, 0.0, (K[0, 2] - left) * a - 0.5],
            [0.0, K[1, 1] * a, (K[1, 2] - top) * a - 0.5],
            [0.0, 0.0, 1.0],
        ]
    )


def square_crop_box(uv: np.ndarray, margin: float = 0.1) -> tuple[float, float, float]:
    """(left, top, size) of a square around projected points uv, ``margin`` of the side each way."""
    uv = np.asarray(uv, dtype=float)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    centre = (lo + hi) / 2.0
    size = float((hi - lo).max()) * (1.0 + 2.0 * margin)
    return float(centre[0] - size / 2.0), float(centre[1] - size / 2.0), size


@dataclass(frozen=True)
class BlenderCamera:
    """What a Blender camera needs: world matrix (4x4, the berry frame is Blender's world) and
    lens/sensor/shift for a ``width`` x ``height`` render with sensor_fit = 'HORIZONTAL'."""

    matrix_world: np.ndarray
    lens_mm: float
    sensor_width_mm: float
    shift_x: float
    shift_y: float
    width: int
    height: int


def opencv_to_blender(
    K: np.ndarray, R_obj2cam: np.ndarray, t_obj2cam: np.ndarray, width: int, height: int,
    sensor_width_mm: float = 36.0,
) -> BlenderCamera:
    """The only place the OpenCV camera becomes Blender's (inverse: :func:`blender_to_opencv`).

    Blender's shift is in units of the larger image side: a positive shift_x moves the frame
    right, so the principal point sits at (W-1)/2 - shift_x * max(W, H) in OpenCV pixels;
    shift_y moves it up, so cy = (H-1)/2 + shift_y * max(W, H).
    """
    K = np.asarray(K, dtype=float)
    if abs(K[0, 0] - K[1, 1]) > 1e-9 * K[0, 0] or abs(K[0, 1]) > 1e-12:
        raise ValueError(f"Blender cameras need square pixels and no skew, got K={K.tolist()}")
    if width < height:
        raise ValueError("sensor_fit HORIZONTAL needs width >= height")
    R = np.asarray(R_obj2cam, dtype=float)
    t = np.asarray(t_obj2cam, dtype=float)
    M = np.eye(4)
    M[:3, :3] = R.T @ _CV_TO_BLENDER_CAM
    M[:3, 3] = -R.T @ t
    side = float(max(width, height))
    return BlenderCamera(
        matrix_world=M,
        lens_mm=float(K[0, 0] * sensor_width_mm / width),
        sensor_width_mm=float(sensor_width_mm),
        shift_x=float(((width - 1) / 2.0 - K[0, 2]) / side),
        shift_y=float((K[1, 2] - (height - 1) / 2.0) / side),
        width=int(width),
        height=int(height),
    )


def blender_to_opencv(cam: BlenderCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, R_obj2cam, t_obj2cam) of a :class:`BlenderCamera`."""
    side = float(max(cam.width, cam.height))
    f = cam.lens_mm / cam.sensor_width_mm * cam.width
    K = intrinsics(f, (cam.width - 1) / 2.0 - cam.shift_x * side, (cam.height - 1) / 2.0 + cam.shift_y * side)
    M = np.asarray(cam.matrix_world, dtype=float)
    R = (M[:3, :3] @ _CV_TO_BLENDER_CAM).T
    t = -R @ M[:3, 3]
    return K, R, t
