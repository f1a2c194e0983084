"""The virtual rig's hand-held session and its photo effects (issue 23, item 1).

``straw3d capture --trajectory handheld``: a photographer walks an arc round the fruit, the height
wandering between the lowest and highest elevation, the distance about ``--distance``, each photo
aimed and rolled by hand; ``--motion-blur-px`` and ``--exposure-jitter`` blur and re-expose each
photo; ``--jpeg-quality`` sets the compression. Plans are pure numpy; one short real-bpy capture
checks that the effects reach the photos and the truth.
"""

from __future__ import annotations

import io
import json

import cv2
import numpy as np
import pytest
from fixtures.photogrammetry import YCB_MESH, sphere_observations

from photogrammetry import rig, turntable
from photogrammetry.options import CaptureOptions
from photogrammetry.rig_capture import composite_photo, motion_kernel, photo_effects
from straw3d.geometry.camera import project


def _handheld(**kw):
    base = dict(views=40, width=640, height=480, trajectory="handheld", elevations_deg=(10.0, 50.0), seed=3)
    return rig.default_plan(**{**base, **kw})


def test_a_handheld_walk_wanders_in_height_and_distance_and_keeps_the_fruit_in_view():
    """Heights spread over the elevation band (not rings), distances about --distance within the
    declared wander, azimuth steps covering the arc, the fruit's centre in every photo; the same
    seed gives the same walk. Mutant rejected: the hand-held branch ignored (plan_cameras then
    gives the turntable's rings: two elevations, one distance per ring)."""
    plan = _handheld()
    cams, log = rig.plan_cameras(plan, np.zeros(3))
    assert len(cams) == 40 and [entry["name"] for entry in log] == [c.name for c in cams]
    C = np.array([c.centre for c in cams])
    dist = np.linalg.norm(C, axis=1)
    elev = np.rad2deg(np.arcsin(C[:, 2] / dist))
    j = plan.handheld_distance_jitter
    assert dist.min() >= 0.30 * (1 - j) - 1e-9 and dist.max() <= 0.30 * (1 + j) + 1e-9
    assert dist.std() > 0.01  # the distance wanders, unlike a ring's
    assert elev.min() > 10.0 - 5 * plan.elevation_jitter_deg and elev.max() < 50.0 + 5 * plan.elevation_jitter_deg
    assert elev.max() - elev.min() > 20.0  # the height wanders over the band
    assert len(np.unique(np.round(elev))) > 10  # not two rings
    az = np.unwrap(np.arctan2(C[:, 1], C[:, 0]))
    assert np.rad2deg(az[-1] - az[0]) == pytest.approx(360.0 * 39 / 40, abs=25.0)
    uv = np.array([project(c.K, c.R, c.t, np.zeros((1, 3)))[0][0] for c in cams])
    assert (uv > 0).all() and (uv < [640, 480]).all()
    off = np.hypot(*(uv - [319.5, 239.5]).T)
    assert 0 < np.median(off) < plan.focal_px * np.tan(np.deg2rad(4 * plan.aim_jitter_deg))
    again, _ = rig.plan_cameras(_handheld(), np.zeros(3))
    assert all(np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t) for a, b in zip(cams, again))
    other, _ = rig.plan_cameras(_handheld(seed=4), np.zeros(3))
    assert not np.allclose(cams[5].centre, other[5].centre)
    half, _ = rig.plan_cameras(_handheld(arc_deg=180.0), np.zeros(3))
    C2 = np.array([c.centre for c in half])
    a2 = np.unwrap(np.arctan2(C2[:, 1], C2[:, 0]))
    assert np.rad2deg(a2[-1] - a2[0]) == pytest.approx(180.0, abs=20.0)


def test_the_turntable_prior_refuses_a_handheld_walk():
    """The rig's hand-held photos are what add-berry must not force onto a turntable: the prior
    refuses them (free cameras kept), while the same photos' turntable plan is accepted."""
    rng = np.random.default_rng(0)
    d = rng.normal(size=(400, 3))
    X = 0.02 * d / np.linalg.norm(d, axis=1, keepdims=True)

    def observe(cams):
        return sphere_observations(cams, X, noise_px=0.2, rng=rng)

    walk, _ = rig.plan_cameras(_handheld(views=24), np.zeros(3))
    out = turntable.refine_with_turntable(walk, X, *observe(walk))
    assert not out.accepted, out.summary()
    ring, _ = rig.plan_cameras(rig.default_plan(views=24, width=640, height=480, elevations_deg=(10.0, 50.0),
                                                seed=3), np.zeros(3))
    assert turntable.refine_with_turntable(ring, X, *observe(ring)).accepted


def test_settings_added_later_leave_an_earlier_captures_truth_as_it_was():
    """A turntable plan at the defaults records the same keys as before the hand-held settings
    existed (a stored capture still matches its plan); a hand-held one records what it changed."""
    before = {"views", "width", "height", "elevations_deg", "distance_m", "focal_mm", "sensor_width_mm",
              "azimuth_jitter", "axis_offset_m", "elevation_jitter_deg", "distance_jitter_m", "roll_jitter_deg",
              "seed"}
    assert set(rig.default_plan().to_dict()) == before
    from straw3d.config_file import set_fields

    assert set_fields(CaptureOptions()) == {}  # the camera section against its own default, not Rig()'s
    d = _handheld(motion_blur_px=4.0).to_dict()
    assert set(d) - before == {"trajectory", "motion_blur_px"} and d["trajectory"] == "handheld"


def test_motion_blur_is_a_line_of_the_drawn_length_and_direction():
    """The kernel sums to one, spreads an impulse along its angle by its length (the variance of a
    uniform segment of length L is L^2 / 12), and is none under a pixel."""
    assert motion_kernel(0.5, 30.0) is None
    for length, angle in ((6.0, 0.0), (9.0, 90.0), (8.0, 45.0)):
        k = motion_kernel(length, angle)
        assert k.sum() == pytest.approx(1.0, abs=1e-6)
        ys, xs = np.mgrid[: k.shape[0], : k.shape[1]]
        c = (k.shape[0] - 1) / 2.0
        a = np.deg2rad(angle)
        along = (xs - c) * np.cos(a) + (ys - c) * np.sin(a)
        across = -(xs - c) * np.sin(a) + (ys - c) * np.cos(a)
        assert np.sqrt((k * along**2).sum() * 12.0) == pytest.approx(length, rel=0.2), (length, angle)
        assert np.sqrt((k * across**2).sum()) < 0.6


def test_photo_effects_are_seeded_per_photo_and_change_the_photo():
    """Per-photo blur and gain come from the plan's seed (the capture test checks a subset of
    photos gets the whole plan's draws); a photo
    with a gain of 2 is twice as bright, a blurred one less sharp; without effects the photo is
    the plain composite, noise for noise (what every earlier capture drew)."""
    plan = _handheld(motion_blur_px=8.0, exposure_jitter=0.3)
    names = [f"photo_{i:03d}.jpg" for i in range(10)]
    fx = photo_effects(plan, names)
    assert fx == photo_effects(plan, names) and fx != photo_effects(_handheld(motion_blur_px=8.0,
                                                                              exposure_jitter=0.3, seed=9), names)
    assert all(0.0 <= e["motion_blur_px"] <= 8.0 for e in fx)
    assert len({round(e["exposure_gain"], 6) for e in fx}) == 10
    rgba = np.zeros((64, 64, 4), np.uint8)
    rgba[16:48, 16:48] = (100, 60, 40, 255)
    rgba[30:34, :, :3] = 200
    plain = composite_photo(rgba, "black", np.random.default_rng(1))
    assert np.array_equal(plain, composite_photo(rgba, "black", np.random.default_rng(1), effects=None))
    bright = composite_photo(rgba, "black", np.random.default_rng(1),
                             effects={"motion_blur_px": 0.0, "motion_angle_deg": 0.0, "exposure_gain": 2.0})
    inner = (slice(20, 28), slice(20, 28))
    assert bright[inner].mean() == pytest.approx(2 * plain[inner].mean(), rel=0.05)
    blurred = composite_photo(rgba, "black", np.random.default_rng(1),
                              effects={"motion_blur_px": 9.0, "motion_angle_deg": 90.0, "exposure_gain": 1.0})

    def sharpness(img):
        return cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var()

    assert sharpness(blurred) < 0.5 * sharpness(plain)


def test_a_handheld_capture_records_its_walk_and_effects(tmp_path):
    """Two photos of a hand-held walk with real bpy: the plan, the per-photo walk and effects are in
    capture.json; the photos were written at the asked JPEG quality (smaller files than at 95)."""
    from photogrammetry.rig_capture import capture

    plan = rig.default_plan(views=12, width=320, height=240, trajectory="handheld", elevations_deg=(15.0, 40.0),
                            seed=2, motion_blur_px=3.0, exposure_jitter=0.2, jpeg_quality=60)
    out = tmp_path / "photos"
    capture(YCB_MESH, out, plan, background="white", samples=2, photos=["photo_003.jpg", "photo_007.jpg"])
    doc = json.loads((out / "ground_truth" / "capture.json").read_text())
    assert doc["plan"]["trajectory"] == "handheld" and doc["plan"]["jpeg_quality"] == 60
    assert [e["name"] for e in doc["photo_effects"]] == ["photo_003.jpg", "photo_007.jpg"]
    assert doc["photo_effects"][0] == photo_effects(plan, [f"photo_{i:03d}.jpg" for i in range(12)])[3]
    assert doc["sun_fixed_in_scene"] is True
    walk = {e["name"]: e for e in doc["turntable"]}
    assert set(walk) >= {"photo_003.jpg", "photo_007.jpg"} and "azimuth_deg" in walk["photo_003.jpg"]
    from PIL import Image

    def tables(quality):  # libjpeg's quantisation tables at a quality
        buf = io.BytesIO()
        Image.new("RGB", (16, 16)).save(buf, format="JPEG", quality=quality)
        return Image.open(buf).quantization

    written = Image.open(out / "photo_003.jpg").quantization
    assert written == tables(60) and written != tables(92)
