"""The one camera type, ``straw3d.geometry.camera.PinholeCamera``, on a worked example by hand.

K = [[100, 0, 32], [0, 100, 24], [0, 0, 1]] (a 64 x 48 image), R = Rz(90 deg) (x_cam = -y,
y_cam = x), t = [0.1, 0, 2]. The point X = [0.2, 0.1, 0.5]: R X = [-0.1, 0.2, 0.5], + t =
[0, 0.2, 2.5], so u = 100 * 0 / 2.5 + 32 = 32, v = 100 * 0.2 / 2.5 + 24 = 32, depth 2.5. The
centre -R^T t = -[0, -0.1, 2] = [0, 0.1, -2] (R centre + t = 0). Blender: lens = fx * 36 / W =
56.25 mm, shift_x = ((W-1)/2 - cx) / max(W, H) = -0.5 / 64, shift_y = (cy - (H-1)/2) / 64 = 0.5 / 64,
location = the centre.

Mutants rejected (tried once each, reverted): ``centre`` as ``-R @ t`` (the transpose dropped:
[0, -0.1, -2]); ``from_dict`` ignoring unknown keys; ``crop`` keeping the full image's size.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from photogrammetry.cameras import Camera
from straw3d.geometry.camera import PinholeCamera

K = [[100.0, 0.0, 32.0], [0.0, 100.0, 24.0], [0.0, 0.0, 1.0]]
R = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
T = [0.1, 0.0, 2.0]


def _cam(name="photo_000.jpg") -> PinholeCamera:
    return PinholeCamera(K, R, T, 64, 48, name)


def test_projection_and_centre_by_hand():
    c = _cam()
    uv, z = c.project([0.2, 0.1, 0.5])
    np.testing.assert_allclose(uv, [[32.0, 32.0]], atol=1e-12)
    np.testing.assert_allclose(z, [2.5], atol=1e-12)
    np.testing.assert_allclose(c.centre, [0.0, 0.1, -2.0], atol=1e-12)
    np.testing.assert_allclose(c.P @ [0.2, 0.1, 0.5, 1.0], [80.0, 80.0, 2.5], atol=1e-12)  # 2.5 * (u, v, 1)


def test_crop_by_hand():
    # The full width resampled to 32 px: a = 32 / 64, cx' = (32 + 0.5) * a - 0.5.
    c = _cam().crop(-0.5, -0.5, 64.0, 32)
    np.testing.assert_allclose(c.K, [[50.0, 0.0, 15.75], [0.0, 50.0, 11.75], [0.0, 0.0, 1.0]])
    assert (c.width, c.height, c.name) == (32, 32, "photo_000.jpg")
    np.testing.assert_array_equal(c.R, _cam().R)


def test_dict_round_trip_and_strict_keys():
    c = _cam()
    d = json.loads(json.dumps(c.to_dict()))
    assert d == {"name": "photo_000.jpg", "width": 64, "height": 48, "K": K, "R": R, "t": T}
    back = PinholeCamera.from_dict(d)
    assert back.to_dict() == c.to_dict()
    assert PinholeCamera.from_dict({k: v for k, v in d.items() if k != "name"}).name is None
    with pytest.raises(ValueError, match=r"unknown keys \['k'\]"):
        PinholeCamera.from_dict({**d, "k": 0.0})
    with pytest.raises(ValueError, match=r"missing keys \['t'\]"):
        PinholeCamera.from_dict({k: v for k, v in d.items() if k != "t"})
    assert Camera is PinholeCamera  # photogrammetry's cameras are this type


def test_blender_by_hand_and_back():
    c = _cam()
    bc = c.to_blender()
    assert bc.lens_mm == pytest.approx(56.25)
    assert (bc.shift_x, bc.shift_y) == (pytest.approx(-0.5 / 64), pytest.approx(0.5 / 64))
    np.testing.assert_allclose(bc.matrix_world[:3, 3], [0.0, 0.1, -2.0], atol=1e-12)
    back = PinholeCamera.from_blender(bc, name=c.name)
    for a, b in zip((back.K, back.R, back.t), (c.K, c.R, c.t)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert (back.width, back.height, back.name) == (64, 48, "photo_000.jpg")


def test_pinhole_camera_owns_read_only_arrays():
    """Frozen means frozen: the camera copies K, R, t (editing the caller's array later does not move
    it) and refuses in-place edits (a moved camera is a new one)."""
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    cam = PinholeCamera(K=K, R=np.eye(3), t=np.zeros(3), width=100, height=80)
    K[0, 0] = 5.0
    assert cam.K[0, 0] == 100.0
    with pytest.raises(ValueError):
        cam.K[0, 0] = 7.0
    assert cam.crop(0.0, 0.0, 50.0, 25).K[0, 0] == pytest.approx(50.0)
