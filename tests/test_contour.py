"""Contour distances on analytic shapes whose answers are known (docs/conventions.md)."""

import numpy as np
import pytest

from straw3d.geometry.contour import contour_distances, distance_to_contour, mask_centre


def ellipse_mask(h, w, cu, cv, a, b, angle_deg=0.0):
    """Pixel centres inside the ellipse with semi-axes a (along angle) and b."""
    v, u = np.mgrid[0:h, 0:w].astype(float)
    c, s = np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg))
    x, y = (u - cu) * c + (v - cv) * s, -(u - cu) * s + (v - cv) * c
    return ((x / a) ** 2 + (y / b) ** 2 <= 1.0).astype(np.uint8) * 255


def test_disc_centre_and_side_distance():
    m = ellipse_mask(256, 256, 120.3, 131.7, 60, 60)
    np.testing.assert_allclose(mask_centre(m), [120.3, 131.7], atol=0.05)
    for ang in np.linspace(0, 2 * np.pi, 13):
        d = distance_to_contour(m, mask_centre(m), [np.cos(ang), np.sin(ang)])
        assert d == pytest.approx(60.0, abs=0.6)


def test_disc_keypoints_dhat():
    m = ellipse_mask(256, 256, 128, 128, 80, 80)
    top, tip = [128, 128 - 40], [128, 128 + 80]  # half-way to the contour; on it
    d = contour_distances(m, top, tip)
    assert d.d_top == pytest.approx(40.0, abs=0.1)
    assert d.d_topside == pytest.approx(80.0, abs=0.6)
    assert d.dhat_top == pytest.approx(0.5, abs=0.01)
    assert d.dhat_tip == pytest.approx(1.0, abs=0.01)
    assert d.d_tt == pytest.approx(120.0)


@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0, 135.0])
def test_rotated_ellipse_side_distance_along_major_and_minor_axes(angle):
    m = ellipse_mask(256, 256, 128, 128, 100, 45, angle)
    c = np.deg2rad(angle)
    major, minor = np.array([np.cos(c), np.sin(c)]), np.array([-np.sin(c), np.cos(c)])
    top = np.array([128, 128]) - 50 * major
    tip = np.array([128, 128]) + 30 * minor
    d = contour_distances(m, top, tip)
    assert d.d_topside == pytest.approx(100.0, abs=1.0)
    assert d.d_tipside == pytest.approx(45.0, abs=1.0)
    assert d.dhat_top == pytest.approx(0.5, abs=0.01)
    assert d.dhat_tip == pytest.approx(30 / 45, abs=0.02)


def test_keypoint_at_centre_gives_zero_ratio():
    m = ellipse_mask(128, 128, 64, 64, 40, 30)
    d = contour_distances(m, [64, 24], [64, 64])
    assert d.dhat_tip == 0.0
    assert d.d_tipside == pytest.approx(30.0, abs=0.6)  # along the top's (vertical) line, reversed: semi-axis b


def test_empty_mask_is_an_error():
    with pytest.raises(ValueError, match="no fruit"):
        contour_distances(np.zeros((8, 8), np.uint8), [1, 1], [2, 2])
