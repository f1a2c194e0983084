"""The orientation convention of Straw3D, defined once (docs/conventions.md, "Angles").

A berry's orientation relative to the camera is R_obj2cam = Rz(phi) @ Rx(theta) @ Ry(yaw):

* yaw  (psi)   about the berry's own axis (the berry-frame y axis), applied first;
* theta        tilts the tip out of the image plane towards the camera (rotation about camera x);
* phi          turns the berry in the image plane (rotation about the camera's optical axis z).

With V_NEUTRAL = [0, -1, 0] (berry frame: the unit vector from the top key point to the tip),
the tip direction in the OpenCV camera frame is

    V = R @ V_NEUTRAL = [sin(phi) cos(theta), -cos(phi) cos(theta), -sin(theta)].

So phi = 0 puts the tip straight up in the image, phi = +90 deg to the right (clockwise on the
screen, since image y points down), |phi| = 180 deg straight down; theta = 0 is parallel to the
image plane and theta = 90 deg points the tip at the camera.

Naming: the paper (Le Louedec & Cielniak) calls the in-plane angle "pitch" in one place and
"roll" in another. Straw3D fixes: phi = roll (in-plane), theta = pitch (out of plane),
psi = yaw (about the fruit axis).
"""

from __future__ import annotations

import numpy as np

V_NEUTRAL = np.array([0.0, -1.0, 0.0])
"""Top -> tip unit vector in the berry frame (paper: V_neutral = [0, -1, 0])."""

THETA_RANGE_DEG = (0.0, 90.0)
PHI_RANGE_DEG = (-180.0, 180.0)

# Below this cos(theta) the in-plane angle is undefined (tip at the camera): we set phi = 0 and
# fold the in-plane turn into yaw, so R still round-trips exactly.
_GIMBAL_EPS = 1e-9


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_deg(angle_deg):
    """Wrap an angle (or array) to [-180, 180)."""
    return (np.asarray(angle_deg, dtype=float) + 180.0) % 360.0 - 180.0


def rotation_from_angles(phi_deg: float, theta_deg: float, yaw_deg: float = 0.0) -> np.ndarray:
    """R_obj2cam = Rz(phi) Rx(theta) Ry(yaw), angles in degrees."""
    phi, theta, yaw = np.deg2rad([phi_deg, theta_deg, yaw_deg])
    return rot_z(phi) @ rot_x(theta) @ rot_y(yaw)


def angles_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rotation_from_angles`: (phi, theta, yaw) in degrees.

    theta is asin(-Vz) (computed as atan2(-Vz, |Vxy|), exact near +-90 where asin is not) and lies
    in [-90, 90]; a berry whose tip points away from the camera gets a
    negative theta (the calyx side: the default grid renders only theta in [0, 90], a grid with
    ``render.theta.start`` below 0 and ``render.views`` field mode render negative theta too; the
    paper's methods and metrics see :func:`fold_theta_deg`). At theta = +-90 phi is undefined:
    phi = 0 is returned and the in-plane turn goes into yaw.
    """
    R = np.asarray(R, dtype=float)
    v = R @ V_NEUTRAL
    theta = np.arctan2(-v[2], np.hypot(v[0], v[1]))
    if np.hypot(v[0], v[1]) > _GIMBAL_EPS:
        phi = np.arctan2(v[0], -v[1])
    else:
        phi = 0.0
    m = rot_x(theta).T @ rot_z(phi).T @ R  # = Ry(yaw)
    yaw = np.arctan2(m[0, 2], m[0, 0])
    phi_d, theta_d, yaw_d = np.rad2deg([phi, theta, yaw])
    return float(wrap_deg(phi_d)), float(theta_d), float(wrap_deg(yaw_d))


def direction_from_angles(phi_deg, theta_deg) -> np.ndarray:
    """Unit tip direction V in the camera frame; broadcasts over arrays (last axis = xyz)."""
    phi, theta = np.deg2rad(phi_deg), np.deg2rad(theta_deg)
    return np.stack(
        [np.sin(phi) * np.cos(theta), -np.cos(phi) * np.cos(theta), -np.sin(theta)], axis=-1
    )


def direction_from_rotation(R: np.ndarray) -> np.ndarray:
    """V = R @ V_NEUTRAL."""
    return np.asarray(R, dtype=float) @ V_NEUTRAL


def phi_from_keypoints(top_uv, tip_uv) -> np.ndarray:
    """In-plane angle phi (degrees) of the image vector top -> tip.

    The paper writes phi = arctan(y / x) of the key-point vector; we use atan2 with the zero and
    sense of :mod:`straw3d.geometry.rotations`: phi = atan2(du, -dv) with du, dv in pixels
    (u right, v down). For a pinhole camera with square pixels whose optical axis passes through
    the berry axis (how Straw3D places its cameras), this equals the ground-truth phi exactly.
    Broadcasts over leading axes.
    """
    d = np.asarray(tip_uv, dtype=float)[..., :2] - np.asarray(top_uv, dtype=float)[..., :2]
    return wrap_deg(np.rad2deg(np.arctan2(d[..., 0], -d[..., 1])))


def vector_angle_deg(a, b) -> np.ndarray:
    """Angle between vectors ``a`` and ``b`` (any length; NaN for a zero vector), degrees, over the last axis.

    Computed as atan2(|a x b|, a . b): arccos of a dot product near +-1 loses half the digits
    (an angle of 1e-8 rad reads as 0 or as 1.5e-8 depending on the last bit, which the BLAS kernel
    decides), atan2 keeps full float64 precision at every angle. Broadcasts.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a, b = np.broadcast_arrays(a, b)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    zero = (np.linalg.norm(a, axis=-1) == 0) | (np.linalg.norm(b, axis=-1) == 0)
    return np.where(zero, np.nan, np.rad2deg(np.arctan2(cross, dot)))  # no direction: no angle


def rotation_angle_deg(R) -> np.ndarray:
    """Angle of the rotation ``R`` (..., 3, 3), degrees in [0, 180].

    From the axis-angle form: the skew part of R is sin(angle) times the unit axis (|w| / 2), the
    trace is 1 + 2 cos(angle); atan2 of the two is exact to float64 noise at small angles, where
    arccos((trace - 1) / 2) cannot resolve below ~1e-6 deg.
    """
    R = np.asarray(R, dtype=float)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    c = np.trace(R, axis1=-2, axis2=-1) - 1.0
    return np.rad2deg(np.arctan2(np.linalg.norm(w, axis=-1), c))


def relative_rotation_angle_deg(Ra, Rb) -> np.ndarray:
    """Angle of the rotation ``Ra Rb^T`` between two orientations, degrees (broadcasts)."""
    return rotation_angle_deg(np.asarray(Ra, float) @ np.swapaxes(np.asarray(Rb, float), -1, -2))


def angular_error_deg(v_pred, v_gt) -> np.ndarray:
    """epsilon = acos(V_pred . V_gt) in degrees (paper, orientation error), for any vector lengths.

    The same angle as the paper's formula, computed as :func:`vector_angle_deg` (atan2) so that it
    keeps its precision near 0 and 180 deg.
    """
    return vector_angle_deg(v_pred, v_gt)


def phi_error_deg(phi_pred, phi_gt) -> np.ndarray:
    """Absolute in-plane error with wrap-around, in [0, 180]."""
    return np.abs(wrap_deg(np.asarray(phi_pred) - np.asarray(phi_gt)))


# ---- the calyx side (negative theta) and the field camera (issue 22) -------------------------

def fold_theta_deg(theta_deg):
    """The paper's theta of a view: |theta| in [0, 90] (docs/conventions.md, "Folded theta").

    The paper's numerical formula and its theta regressor estimate theta from key point and
    contour distances, which are the same for a berry tilted by theta towards the camera and by
    theta away from it: they predict the folded value, and their metrics compare it."""
    return np.abs(np.asarray(theta_deg, dtype=float))


def fold_direction(v) -> np.ndarray:
    """V mirrored through the image plane onto the tip-side hemisphere: (Vx, Vy, -|Vz|), i.e.
    direction_from_angles(phi, |theta|). The identity on every view with theta >= 0. Broadcasts."""
    v = np.array(v, dtype=float)
    v[..., 2] = -np.abs(v[..., 2])
    return v


def rotation_from_field_view(elevation_deg: float, azimuth_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """R_obj2cam of a field camera looking at a hanging berry (docs/render.md, "Field views").

    The berry hangs from its peduncle: its axis vertical, tip down, so the berry frame's +y is up.
    The camera sits at ``elevation_deg`` above the horizontal plane through the point it aims at
    (+ = above the berry, looking down at the calyx) and ``azimuth_deg`` around the vertical axis
    (its position seen from the berry: 0 = the berry frame's +z side, 90 = +x), held level (image
    x horizontal, image up = up), then turned by ``roll_deg`` about its optical axis: the image
    content turns clockwise on screen by ``roll_deg`` (the sense of phi).

    Built from the viewing direction, not from the angles: camera x = (cos a, 0, -sin a),
    z (forward) = -(cos e sin a, sin e, cos e cos a), y = z x x, then Rz(roll). In the angles of
    :func:`rotation_from_angles` it is phi = 180 + roll, theta = -elevation, yaw = 180 - azimuth
    (tests/test_conventions.py): a berry seen level from the side hangs tip down in the image
    (phi = 180, theta = 0), one seen from above points its tip away (theta < 0).
    """
    e, a = np.deg2rad(elevation_deg), np.deg2rad(azimuth_deg)
    x = np.array([np.cos(a), 0.0, -np.sin(a)])
    z = -np.array([np.cos(e) * np.sin(a), np.sin(e), np.cos(e) * np.cos(a)])
    y = np.cross(z, x)
    return rot_z(np.deg2rad(roll_deg)) @ np.stack([x, y, z])
