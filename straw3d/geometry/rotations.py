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

    theta is asin(-Vz) and lies in [-90, 90]; a berry whose tip points away from the camera gets a
    negative theta (Straw3D renders only theta in [0, 90]). At theta = +-90 phi is undefined:
    phi = 0 is returned and the in-plane turn goes into yaw.
    """
    R = np.asarray(R, dtype=float)
    v = R @ V_NEUTRAL
    theta = np.arcsin(np.clip(-v[2], -1.0, 1.0))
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


def angles_from_direction(v) -> tuple[np.ndarray, np.ndarray]:
    """(phi, theta) in degrees of tip direction(s) v (need not be unit); phi = 0 where undefined."""
    v = np.asarray(v, dtype=float)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    theta = np.rad2deg(np.arcsin(np.clip(-v[..., 2], -1.0, 1.0)))
    planar = np.hypot(v[..., 0], v[..., 1])
    phi = np.where(planar > _GIMBAL_EPS, np.rad2deg(np.arctan2(v[..., 0], -v[..., 1])), 0.0)
    return wrap_deg(phi), theta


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


def angular_error_deg(v_pred, v_gt) -> np.ndarray:
    """epsilon = acos(V_pred . V_gt) in degrees (paper, orientation error); inputs normalised."""
    a = np.asarray(v_pred, dtype=float)
    b = np.asarray(v_gt, dtype=float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.rad2deg(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def phi_error_deg(phi_pred, phi_gt) -> np.ndarray:
    """Absolute in-plane error with wrap-around, in [0, 180]."""
    return np.abs(wrap_deg(np.asarray(phi_pred) - np.asarray(phi_gt)))
