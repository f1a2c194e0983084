"""The turntable prior (photogrammetry/turntable.py): pure numpy, no renders.

Worked example on real calibration: the Middlebury templeSparseRing gantry is a turntable with two
rings (the camera is upside down for five photos). Synthetic sessions check that refinement pins a
badly posed photo, and that photos which are not a turntable session are refused.
"""

from __future__ import annotations

import numpy as np
import pytest
from fixtures.photogrammetry import MIDDLEBURY, sphere_observations

from photogrammetry import rig, turntable
from photogrammetry.align import compare_cameras
from photogrammetry.cameras import Camera, load_middlebury
from photogrammetry.rig import look_at


def test_middlebury_calibration_is_a_two_ring_turntable():
    """The published cameras fit the model exactly: 11 photos upright, 5 with the camera rolled
    180 deg (the gantry arm past the pole) -- the same height, another set-up.

    Mutant rejected: clustering rings by view angle alone (no roll) puts all 16 in one ring,
    whose single pose is 180 deg off for five photos."""
    cams = load_middlebury(MIDDLEBURY / "templeSR_par.txt")
    m = turntable.fit_turntable(cams)
    # Rings are numbered from the lowest camera up; the five rolled photos look 0.8 deg less steeply.
    assert m.rings.tolist() == [1] * 11 + [0] * 5
    assert m.axis_spread_deg < 1e-3
    Rv, tv = m.poses()
    for i, c in enumerate(cams):
        assert turntable.rotation_angle_about(Rv[i].T @ c.R, m.axis) == pytest.approx(0.0, abs=1e-6)
        assert np.allclose(Rv[i], c.R, atol=1e-6), c.name
        assert np.allclose(-Rv[i].T @ tv[i], c.centre, atol=1e-6), c.name
    s = m.summary()
    assert [r["photos"] for r in s["rings"]] == [5, 11]


def _session(seed: int, rings=(15.0, 40.0), views=24, points=600, noise_px=0.3):
    """A rig session (two rings) of points on a 4 cm blob, with noisy observations."""
    plan = rig.default_plan(views=views, width=640, height=480, elevations_deg=rings, seed=seed)
    cams, _ = rig.plan_cameras(plan, np.zeros(3))
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(points, 3))
    X = 0.02 * d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.8, 1.0, (points, 1))
    oc, op, uv = [], [], []
    for i, c in enumerate(cams):
        px, z = c.project(X)
        facing = (X @ (c.centre / np.linalg.norm(c.centre))) > 0.005  # the near side of the blob only
        for j in np.flatnonzero(facing & (z > 0)):
            oc.append(i)
            op.append(j)
            uv.append(px[j] + rng.normal(0, noise_px, 2))
    return cams, X, np.array(oc), np.array(op), np.array(uv)


def _moved(c: Camera, angle_deg: float, shift: np.ndarray) -> Camera:
    """The camera turned about its own y axis and shifted: a weakly determined photo's error."""
    a = np.deg2rad(angle_deg)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    R = Ry @ c.R
    C = c.centre + shift
    return Camera(K=c.K, R=R, t=-R @ C, width=c.width, height=c.height, name=c.name)


def test_refinement_pins_a_badly_posed_photo_to_its_ring():
    """One photo 6 deg and 1.5 cm off (as free SfM left photo_006 of the 30-view rig capture), the
    points perturbed: refined under the prior every camera is back within 0.2 % of the ring
    radius and 0.1 deg.

    Mutant rejected: the sign of d(residual)/d(theta) flipped in ``_jacobians`` (the step then
    walks the turns the wrong way and the solve stalls with the photo still off)."""
    truth, X, oc, op, uv = _session(seed=1)
    start = list(truth)
    start[5] = _moved(truth[5], 6.0, np.array([0.015, -0.004, 0.006]))
    rng = np.random.default_rng(2)
    Xs = X + rng.normal(0, 0.0005, X.shape)
    assert compare_cameras(start, truth)["centre_error_rel_max"] > 0.03
    out = turntable.refine_with_turntable(start, Xs, oc, op, uv)
    assert out.accepted, out.reason
    rep = compare_cameras(out.result.cameras, truth)
    # Measured 0.078 % and 0.074 deg, alike to 1e-12 under the four OpenBLAS kernels; over _session seeds
    # 1-20 (the same 6 deg / 1.5 cm error on photo 5) up to 0.13 % and 0.080 deg.
    assert rep["centre_error_rel_max"] < 0.002, rep
    assert rep["rotation_error_deg_max"] < 0.1, rep
    assert out.result.reprojection_error_px < 0.5  # the noise is 0.3 px per axis
    assert [r["photos"] for r in out.summary()["rings"]] == [12, 12]


def test_refinement_is_deterministic():
    truth, X, oc, op, uv = _session(seed=4)
    start = list(truth)
    start[3] = _moved(truth[3], 3.0, np.array([0.005, 0.0, 0.002]))
    a = turntable.refine_with_turntable(start, X, oc, op, uv).result
    b = turntable.refine_with_turntable(start, X, oc, op, uv).result
    assert all(np.array_equal(p.R, q.R) and np.array_equal(p.t, q.t) for p, q in zip(a.cameras, b.cameras))
    assert np.array_equal(a.points, b.points)


def test_hand_held_photos_are_not_forced_onto_a_turntable():
    """Cameras around the berry at random heights and headings (hand-held): refused, free
    cameras kept, with the reason.

    Either guard alone refuses it (the axis-spread check, and the reprojection-error check);
    mutant rejected: both guards removed (the model is then accepted)."""
    rng = np.random.default_rng(5)
    cams = []
    for i in range(20):
        az, el = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(-10, 70))
        C = 0.3 * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        R = look_at(C, rng.normal(0, 0.01, 3), roll_deg=rng.normal(0, 15))
        K = np.array([[1600.0, 0, 319.5], [0, 1600.0, 239.5], [0, 0, 1]])
        cams.append(Camera(K=K, R=R, t=-R @ C, width=640, height=480, name=f"h{i:02d}.jpg"))
    d = rng.normal(size=(400, 3))
    X = 0.02 * d / np.linalg.norm(d, axis=1, keepdims=True)
    out = turntable.refine_with_turntable(cams, X, *sphere_observations(cams, X))
    assert not out.accepted
    assert "not a turntable session" in out.reason or "worse than free cameras" in out.reason
    assert out.summary()["accepted"] is False


def test_a_berry_that_moved_on_the_table_is_refused():
    """Half way round the lower ring the berry slipped 3 mm on its picks: no single axis explains
    both halves, the model fits pixels worse than free cameras, and it is refused.

    Mutant rejected: the reprojection-error check removed (the relative rotations still share
    the axis, so only that check can see the slip)."""
    truth, X, oc, op, uv = _session(seed=6, noise_px=0.2)
    slipped = [c if not (6 <= i < 12) else Camera(K=c.K, R=c.R, t=c.t + c.R @ np.array([0.003, 0.0, 0.0]),
                                                   width=c.width, height=c.height, name=c.name)
               for i, c in enumerate(truth)]
    # Observations as the slipped cameras saw them (the berry moved = the camera moved relative to it).
    uv2 = uv.copy()
    for n, (i, j) in enumerate(zip(oc, op)):
        if 6 <= i < 12:
            uv2[n] = slipped[i].project(X[j][None])[0][0]
    out = turntable.refine_with_turntable(slipped, X, oc, op, uv2)
    assert not out.accepted and "worse than free cameras" in out.reason, out.reason


def test_ring_clustering_folds_a_stray_photo_into_its_ring():
    view = np.array([100.0] * 10 + [93.0] + [130.0] * 10)  # one photo's free pose 7 deg off
    roll = np.zeros(21)
    labels = turntable._cluster_rings(view, roll, 4.0)
    assert labels.tolist() == [0] * 11 + [1] * 10  # the lower ring (smaller view angle) first
    roll2 = roll.copy()
    roll2[15:] = 180.0  # same height, camera upside down: another ring
    assert turntable._cluster_rings(view, roll2, 4.0).tolist() == [0] * 11 + [1] * 4 + [2] * 6
