"""Pins docs/conventions.md with worked examples: angles, directions, cameras, Blender's camera."""

import itertools

import numpy as np
import pytest

from straw3d.geometry import camera, rotations as rot


@pytest.mark.parametrize(
    "phi, theta, v",
    [
        (0, 0, [0, -1, 0]),
        (90, 0, [1, 0, 0]),
        (180, 0, [0, 1, 0]),
        (-90, 0, [-1, 0, 0]),
        (0, 90, [0, 0, -1]),
        (30, 49, [0.328, -0.568, -0.755]),
    ],
)
def test_worked_examples_direction(phi, theta, v):
    R = rot.rotation_from_angles(phi, theta, 37.0)  # yaw never moves the axis
    np.testing.assert_allclose(rot.direction_from_rotation(R), v, atol=1e-3)
    np.testing.assert_allclose(rot.direction_from_angles(phi, theta), v, atol=1e-3)


def test_identity_is_zero_angles_and_tip_up():
    np.testing.assert_allclose(rot.rotation_from_angles(0, 0, 0), np.eye(3), atol=1e-15)
    assert rot.angles_from_rotation(np.eye(3)) == pytest.approx((0.0, 0.0, 0.0))


def test_axis_order_is_z_x_y():
    phi, theta, yaw = 25.0, 40.0, -70.0
    expected = rot.rot_z(np.deg2rad(phi)) @ rot.rot_x(np.deg2rad(theta)) @ rot.rot_y(np.deg2rad(yaw))
    np.testing.assert_allclose(rot.rotation_from_angles(phi, theta, yaw), expected)
    # yaw is about the berry's own axis: it leaves the berry-frame axis (and so V) alone
    R = rot.rotation_from_angles(phi, theta, yaw)
    np.testing.assert_allclose(R @ rot.V_NEUTRAL, rot.rotation_from_angles(phi, theta, 0) @ rot.V_NEUTRAL)


def test_round_trip_over_grid():
    """Exact up to float64 noise, which measures 3e-14 deg (phi, yaw), 7e-15 deg (theta) and 5e-16
    (matrix entries) over this grid, under the Nehalem and Haswell OpenBLAS kernels; the bounds sit
    three to four orders above. theta by asin(-Vz) instead of atan2 is off by 9e-10 deg at 89.9999."""
    for phi, theta, yaw in itertools.product(
        np.linspace(-180, 179, 19), [*np.linspace(0, 89.5, 10), 89.9999, -45.0, -89.9999], np.linspace(-180, 170, 8)
    ):
        R = rot.rotation_from_angles(phi, theta, yaw)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        p2, t2, y2 = rot.angles_from_rotation(R)
        assert rot.phi_error_deg(p2, phi) < 1e-10
        assert t2 == pytest.approx(theta, abs=1e-10)
        assert rot.phi_error_deg(y2, yaw) < 1e-10
        np.testing.assert_allclose(rot.rotation_from_angles(p2, t2, y2), R, atol=1e-12)


@pytest.mark.parametrize("phi", [-180.0, 180.0, 179.999])
def test_phi_edge_wraps_to_minus_180(phi):
    p2, _, _ = rot.angles_from_rotation(rot.rotation_from_angles(phi, 20, 0))
    assert -180.0 <= p2 < 180.0
    assert rot.phi_error_deg(p2, phi) < 1e-7


def test_theta_90_is_gimbal_lock_folded_into_yaw():
    R = rot.rotation_from_angles(60.0, 90.0, 10.0)
    p2, t2, y2 = rot.angles_from_rotation(R)
    assert (p2, t2) == pytest.approx((0.0, 90.0))
    np.testing.assert_allclose(rot.rotation_from_angles(p2, t2, y2), R, atol=1e-10)


def test_theta_0_parallel_to_image_plane():
    v = rot.direction_from_angles(123.0, 0.0)
    assert v[2] == pytest.approx(0.0)


def test_angular_error_and_phi_error():
    assert rot.angular_error_deg([0, -1, 0], [1, 0, 0]) == pytest.approx(90.0)
    assert rot.angular_error_deg([0, 0, -2], [0, 0, -1]) == pytest.approx(0.0, abs=1e-6)
    a = rot.direction_from_angles(10, 30)
    b = rot.direction_from_angles(10, 45)
    assert rot.angular_error_deg(a, b) == pytest.approx(15.0)
    assert rot.phi_error_deg(179.0, -179.0) == pytest.approx(2.0)
    assert np.isnan(rot.angular_error_deg([0, 0, 0], [0, 0, 1]))  # no direction, no angle


@pytest.mark.parametrize("angle_deg", [1e-9, 1e-6, 1e-3, 1.0, 90.0, 179.0, 179.999999])
def test_small_and_large_angles_keep_their_precision(angle_deg):
    """Rotation and vector angles by atan2 (axis-angle), not arccos: arccos(1 - x^2/2) reads a
    1e-9 deg angle as 0 or ~1.2e-6 deg depending on rounding. Relative error 1e-6 at every angle."""
    a = np.deg2rad(angle_deg)
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K  # Rodrigues
    base = rot.rotation_from_angles(30.0, 20.0, 50.0)
    assert rot.rotation_angle_deg(R) == pytest.approx(angle_deg, rel=1e-6)
    assert rot.relative_rotation_angle_deg(R @ base, base) == pytest.approx(angle_deg, rel=1e-6)
    v = np.array([1.0, 0.0, 0.0])
    w = np.array([np.cos(a), np.sin(a), 0.0]) * 3.0
    assert rot.vector_angle_deg(v, w) == pytest.approx(angle_deg, rel=1e-6)
    assert rot.angular_error_deg(v, w) == pytest.approx(angle_deg, rel=1e-6)


def test_phi_from_exact_projected_keypoints_equals_ground_truth():
    """The projected top->tip vector gives the true phi, under perspective, for any crop."""
    rig = camera.Rig()
    # the berry axis is parallel to -y but need not pass through the centre of mass
    top, tip = np.array([0.001, 0.018, -0.002]), np.array([0.001, -0.024, -0.002])
    mid = (top + tip) / 2
    rng = np.random.default_rng(0)
    for _ in range(200):
        phi, theta, yaw = rng.uniform(-180, 180), rng.uniform(0, 89), rng.uniform(-180, 180)
        R = rot.rotation_from_angles(phi, theta, yaw)
        t = camera.look_at_translation(R, mid, rig.distance_m)
        K = camera.crop_intrinsics(rig.K(), *rng.uniform([1000, 800, 900], [1400, 1200, 1500]), out_px=256)
        uv, z = camera.project(K, R, t, np.stack([top, tip]))
        assert np.all(z > 0)
        assert rot.phi_error_deg(rot.phi_from_keypoints(uv[0], uv[1]), phi) < 1e-6


def test_phi_from_keypoints_worked_example():
    # tip straight right of the top in the image: +90 deg; straight below: 180 (= -180)
    assert rot.phi_from_keypoints([100, 100], [150, 100]) == pytest.approx(90.0)
    assert rot.phi_from_keypoints([100, 100], [100, 50]) == pytest.approx(0.0)
    assert rot.phi_error_deg(rot.phi_from_keypoints([100, 100], [100, 150]), 180.0) < 1e-9


def test_pixel_centre_convention_and_crop():
    K = camera.intrinsics(1000.0, 319.5, 239.5)  # 640x480 with the principal point mid-image
    uv, _ = camera.project(K, np.eye(3), np.zeros(3), [[0, 0, 1.0]])
    np.testing.assert_allclose(uv[0], [319.5, 239.5])
    # a crop of the full image's own outer edges (-0.5) at the same size is the identity
    np.testing.assert_allclose(camera.crop_intrinsics(K, -0.5, -0.5, 640, 640), K)
    # a 2x down-sampled crop: full pixel centres 0 and 1 land on output coordinate -0.25 and 0.25
    Kc = camera.crop_intrinsics(K, -0.5, -0.5, 640, 320)
    X = np.array([[(0 - 319.5) / 1000.0, 0, 1.0], [(1 - 319.5) / 1000.0, 0, 1.0]])
    uvc, _ = camera.project(Kc, np.eye(3), np.zeros(3), X)
    np.testing.assert_allclose(uvc[:, 0], [-0.25, 0.25])


def test_square_crop_contains_points():
    uv = np.array([[10.0, 20.0], [50.0, 30.0], [20.0, 90.0]])
    left, top, size = camera.square_crop_box(uv, margin=0.1)
    assert size == pytest.approx(70 * 1.2)
    assert left < 10 and left + size > 50 and top < 20 and top + size > 90


def test_blender_camera_round_trip():
    R = rot.rotation_from_angles(33, 21, -80)
    t = np.array([0.003, -0.002, 0.3])
    K = camera.intrinsics(1500.0, 140.2, 110.7)
    cam = camera.opencv_to_blender(K, R, t, 256, 256)
    K2, R2, t2 = camera.blender_to_opencv(cam)
    np.testing.assert_allclose(K2, K, atol=1e-9)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)
    # Blender cameras look down their local -Z: the world viewing direction is R^T @ [0, 0, 1]
    np.testing.assert_allclose(-cam.matrix_world[:3, 2], R.T @ [0, 0, 1], atol=1e-12)
    # the camera sits where the berry-frame origin is t in front of it
    np.testing.assert_allclose(R @ cam.matrix_world[:3, 3] + t, 0, atol=1e-12)


def test_blender_camera_refuses_non_square_pixels():
    K = np.array([[1000.0, 0, 128], [0, 900.0, 128], [0, 0, 1]])
    with pytest.raises(ValueError, match="square pixels"):
        camera.opencv_to_blender(K, np.eye(3), [0, 0, 1], 256, 256)


# ---- the calyx side and the field camera (issue 22; docs/conventions.md, "Folded theta") -----

@pytest.mark.parametrize("elevation, azimuth, roll, phi, theta, yaw, v", [
    (0, 180, 0, -180, 0, 0, [0, 1, 0]),  # level, from the berry's -z side: tip straight down, R = Rz(180)
    (0, 90, 0, -180, 0, 90, [0, 1, 0]),  # from +x: the same picture, the berry turned about its axis
    (0, 180, 10, -170, 0, 0, [-0.174, 0.985, 0]),  # rolled 10 deg: the tip swings clockwise on screen
    (30, 180, 0, -180, -30, 0, [0, 0.866, 0.5]),  # from 30 deg above: the tip points away (theta < 0)
    (-30, 180, 0, -180, 30, 0, [0, 0.866, -0.5]),  # from below: towards the camera (the paper's side)
])
def test_field_camera_worked_examples(elevation, azimuth, roll, phi, theta, yaw, v):
    """A hanging berry (tip down, berry +y up) seen by a level camera: phi = 180 + roll,
    theta = -elevation, yaw = 180 - azimuth. Mutants rejected: the elevation's sign flipped
    (theta +30 from above), roll the other way (phi 170 instead of -170)."""
    R = rot.rotation_from_field_view(elevation, azimuth, roll)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    p, t, y = rot.angles_from_rotation(R)
    assert rot.phi_error_deg(p, phi) < 1e-9 and t == pytest.approx(theta, abs=1e-9)
    assert rot.phi_error_deg(y, yaw) < 1e-9
    np.testing.assert_allclose(rot.direction_from_rotation(R), v, atol=1e-3)
    # Independently of the angles: the camera looks down (forward has a -y part) when above, and
    # its image x stays horizontal before the roll.
    forward = R.T @ [0, 0, 1]
    assert forward[1] == pytest.approx(-np.sin(np.radians(elevation)), abs=1e-12)
    assert (rot.rot_z(np.radians(roll)).T @ R)[0, 1] == pytest.approx(0.0, abs=1e-12)


def test_folding_theta_and_direction_mirror_the_calyx_side_onto_the_tip_side():
    assert rot.fold_theta_deg([-30.0, 0.0, 49.0, -90.0]).tolist() == [30.0, 0.0, 49.0, 90.0]
    v = rot.direction_from_angles(20.0, -30.0)
    np.testing.assert_allclose(rot.fold_direction(v), rot.direction_from_angles(20.0, 30.0), atol=1e-12)
    tip_side = rot.direction_from_angles(np.array([0.0, 20.0, 33.0]), np.array([0.0, 49.0, 90.0]))
    assert np.array_equal(rot.fold_direction(tip_side), tip_side)  # the identity for theta >= 0
