"""straw3d.dataset.realism: the crop statistics synthetic_to_real.py puts beside the errors.

Pure numpy on hand-made crops whose answers are known. Mutants each check was seen to fail on
(applied one at a time, then reverted):
* the Lab conversion without the sRGB curve (the 0..1 values taken as linear): mid grey is no
  longer L* 53.59;
* ``box_width`` as ``sqrt(w * h)`` (the box's mean side) instead of ``sqrt(w^2 + h^2 - L^2)``:
  the aspect of a 2:1 ellipse at 30 degrees is no longer 2;
* ``emd_1d`` without the bin width: a histogram moved by one bin is 1 apart, not 5 a* units;
* ``summarise`` counting an absent top (not labelled) as not visible: the rate drops to 1/3;
* ``regions`` taking the mask's complement as the background of an unmasked photo crop's box
  (the whole crop then): the background statistics include the berry's red.
"""

from __future__ import annotations

import numpy as np
import pytest

from straw3d.dataset import realism as R


def _ellipse(size, centre, length, width, angle_deg):
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    a = np.deg2rad(angle_deg)
    u = np.array([np.cos(a), np.sin(a)])
    dx, dy = xx - centre[0], yy - centre[1]
    along, across = dx * u[0] + dy * u[1], -dx * u[1] + dy * u[0]
    inside = (along / (length / 2)) ** 2 + (across / (width / 2)) ** 2 <= 1
    top = np.asarray(centre) - u * length / 2
    tip = np.asarray(centre) + u * length / 2
    return inside, top, tip


def _meta(top, tip, box=None, visible=(1, 1), keypoints_only=False):
    m = {"keypoints": {"top": None if top is None else [float(top[0]), float(top[1]), visible[0]],
                       "tip": [float(tip[0]), float(tip[1]), visible[1]]}}
    if top is None:
        m["keypoints"]["top"] = [None, None, 0]
    if box is not None:
        m["box"] = list(box)
    if keypoints_only:
        m["ground_truth"] = "keypoints_only"
    return m


def test_lab_of_known_colours():
    lab = R.srgb_to_lab(np.array([[255, 255, 255], [0, 0, 0], [255, 0, 0], [0, 255, 0], [128, 128, 128]], np.uint8))
    np.testing.assert_allclose(lab[4], [53.59, 0, 0], atol=0.01)  # mid grey: through the sRGB curve
    np.testing.assert_allclose(lab[0], [100, 0, 0], atol=0.01)
    np.testing.assert_allclose(lab[1], [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(lab[2], [53.24, 80.09, 67.20], atol=0.02)  # the usual sRGB red (D65)
    np.testing.assert_allclose(lab[3], [87.73, -86.18, 83.18], atol=0.02)


def test_sharpness_is_the_laplacian_variance():
    flat = np.full((32, 32, 3), 120, np.uint8)
    assert R.laplacian(R.grey(flat)).var() == 0
    board = ((np.indices((32, 32)).sum(axis=0) % 2) * 255).astype(np.uint8)
    lap = R.laplacian(board.astype(float))
    assert np.allclose(np.abs(lap), 4 * 255) and lap.var() == pytest.approx((4 * 255) ** 2)
    sharp = np.repeat(board[..., None], 3, axis=2)
    blurred = (sharp.astype(float) + np.roll(sharp, 1, axis=0) + np.roll(sharp, 1, axis=1)) / 3
    meta = _meta([4, 4], [20, 20])
    assert R.crop_stats(blurred, None, meta)["sharpness"] < R.crop_stats(sharp, None, meta)["sharpness"]


@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0, 135.0])
def test_aspect_of_an_ellipse_at_any_angle(angle):
    """Length 120 px, width 60 px: the aspect is 2 however the berry lies (the box changes). The
    exact bounding box gives exactly the width; a rasterised mask's box is up to a pixel wider."""
    a = np.deg2rad(angle)
    w, h = np.hypot(120 * np.cos(a), 60 * np.sin(a)), np.hypot(120 * np.sin(a), 60 * np.cos(a))
    assert R.box_width([10, 20, 10 + w, 20 + h], 120) == pytest.approx(60)
    mask, top, tip = _ellipse(256, (128, 128), 120, 60, angle)
    s = R.crop_stats(np.zeros((256, 256, 3), np.uint8), mask.astype(np.uint8) * 255, _meta(top, tip))
    assert s["length_px"] == pytest.approx(120)
    assert s["aspect"] == pytest.approx(2.0, rel=0.06)
    assert s["aspect_moments"] == pytest.approx(2.0, rel=0.04)


def test_histogram_distances():
    h = np.zeros(10)
    h[3] = 1
    g = np.roll(h, 1)
    assert R.histogram_intersection(h, h) == 1 and R.emd_1d(h, h, 5.0) == 0
    assert R.histogram_intersection(h, g) == 0 and R.emd_1d(h, g, 5.0) == pytest.approx(5.0)
    a = {"lab_hist": {c: h.tolist() for c in "Lab"}}
    b = {"lab_hist": {c: g.tolist() for c in "Lab"}}
    d = R.compare(a, b)
    assert d["a"]["emd"] == pytest.approx(220 / 10) and d["L"]["emd"] == pytest.approx(100 / 10)


def _red_berry_crop():
    """A red ellipse (the berry) on green leaves (the background), 128 px."""
    mask, top, tip = _ellipse(128, (64, 64), 80, 50, 90)
    rgb = np.zeros((128, 128, 3), np.uint8)
    rgb[:] = (40, 120, 40)
    rgb[mask] = (200, 20, 30)
    return rgb, mask, top, tip


def test_masked_and_proxy_regions_measure_the_berry_and_its_background():
    rgb, mask, top, tip = _red_berry_crop()
    berry_lab = R.srgb_to_lab(np.array([200, 20, 30], np.uint8))
    leaf_lab = R.srgb_to_lab(np.array([40, 120, 40], np.uint8))
    masked = R.crop_stats(rgb, mask.astype(np.uint8) * 255, _meta(top, tip))
    assert masked["region"] == "mask"
    assert masked["berry_a"] == pytest.approx(berry_lab[1]) and masked["background_a"] == pytest.approx(leaf_lab[1])
    assert masked["background_L_std"] == pytest.approx(0, abs=1e-9)
    assert masked["berry_saturation"] == pytest.approx(0.9) and masked["background_saturation"] == pytest.approx(80 / 120)
    # A photo crop from a box alone: the berry is the ellipse inside the box, the background outside it.
    box = R.mask_box(mask)
    photo = R.crop_stats(rgb, None, _meta(top, tip, box=box, keypoints_only=True))
    assert photo["region"] == "proxy" and not photo["masked"]
    assert photo["berry_a"] == pytest.approx(berry_lab[1]) and photo["background_a"] == pytest.approx(leaf_lab[1])
    assert photo["aspect"] == pytest.approx(masked["aspect"])
    # Asked to, a masked crop is measured as a photo crop is (both sets alike).
    as_photo = R.crop_stats(rgb, mask.astype(np.uint8) * 255, _meta(top, tip), region="proxy")
    assert as_photo["region"] == "proxy" and as_photo["berry_a"] == pytest.approx(berry_lab[1])
    hist = masked["hist"]
    assert all(h.sum() == pytest.approx(1) for h in hist.values())


def test_summary_rates_and_quartiles():
    rgb, mask, top, tip = _red_berry_crop()
    m = mask.astype(np.uint8) * 255
    stats = [R.crop_stats(rgb, m, _meta(top, tip, visible=(1, 1))),
             R.crop_stats(rgb, m, _meta(top, tip, visible=(0, 1))),
             R.crop_stats(rgb, m, _meta(None, tip))]  # top not labelled: not counted either way
    s = R.summarise(stats)
    assert s["n_top_present"] == 2 and s["top_visible_rate"] == pytest.approx(0.5)
    assert s["n_crops"] == 3 and s["n_masked"] == 3 and s["regions"] == ["mask"]
    assert s["berry_a"]["median"] == pytest.approx(stats[0]["berry_a"]) and s["lab_hist_n"] == 3
    assert s["aspect"]["n"] == 2  # no length without the top
    assert R.compare(s, s)["b"]["intersection"] == pytest.approx(1)


def test_evenly_keeps_ends_and_count():
    assert R.evenly(list(range(10)), 3) == [0, 4, 9] or R.evenly(list(range(10)), 3) == [0, 5, 9]
    assert R.evenly([1, 2], 5) == [1, 2] and R.evenly([1, 2, 3], None) == [1, 2, 3]
