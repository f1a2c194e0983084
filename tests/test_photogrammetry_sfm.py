"""Photogrammetry stage: virtual rig, capture ground truth, masks, SfM, scale, alignment.

Real bpy renders (the session fixture ``captured_photos``) and real pycolmap reconstructions,
on small inputs; accuracy is judged against the rig's ground truth, which the tests check
independently of the renderer (mesh silhouettes projected with the stored cameras).
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import trimesh
from fixtures.photogrammetry import CAPTURE_SIZE, CAPTURE_VIEWS, MIDDLEBURY

from photogrammetry import rig, scale
from photogrammetry.align import compare_cameras, rotation_angle_deg, umeyama
from photogrammetry.cameras import Camera, load_cameras_json, load_middlebury, save_cameras_json
from photogrammetry.masks import compute_masks, read_rgb, segment
from photogrammetry.photos import check_photos, exif_focal_px
from straw3d.errors import InputError


def silhouette(cam: Camera, mesh: trimesh.Trimesh) -> np.ndarray:
    """The mesh's silhouette rasterised with OpenCV: pixel centres at integer coordinates."""
    uv, _ = cam.project(mesh.vertices)
    out = np.zeros((cam.height, cam.width), np.uint8)
    for tri in np.round(uv[mesh.faces] * 16).astype(np.int32):
        cv2.fillConvexPoly(out, tri, 255, shift=4)
    return out


def iou(a, b) -> float:
    a, b = a > 0, b > 0
    return float((a & b).sum() / max(1, (a | b).sum()))


# ---- pure geometry ------------------------------------------------------------------------

def test_rig_plan_rings_distance_aim_and_seed():
    plan = rig.default_plan(views=30, width=640, height=480, elevations_deg=(10.0, 30.0, 50.0), seed=7)
    centre = np.array([0.01, -0.02, 0.03])
    cams, log = rig.plan_cameras(plan, centre)
    assert len(cams) == 30 and [e["ring"] for e in log].count(0) == 10
    d = np.array([np.linalg.norm(c.centre - centre) for c in cams])
    assert np.all(np.abs(d - 0.30) < 0.02)
    for c, e in zip(cams, log):
        assert abs(np.linalg.det(c.R) - 1) < 1e-9
        uv, z = c.project(centre[None])
        # The tripod aims at the turntable axis, a few mm from the berry: near the image centre.
        assert z[0] > 0 and np.linalg.norm(uv[0] - [319.5, 239.5]) < 0.02 * c.K[0, 0]
        elev = np.degrees(np.arcsin((c.centre - centre)[2] / np.linalg.norm(c.centre - centre)))
        assert abs(elev - e["elevation_deg"]) < 1.5
    assert cams[0].K[0, 0] == pytest.approx(45.0 / 17.3 * 640)
    again, _ = rig.plan_cameras(plan, centre)
    other, _ = rig.plan_cameras(rig.default_plan(views=30, width=640, height=480, seed=8), centre)
    assert all(np.allclose(a.R, b.R) for a, b in zip(cams, again))
    assert not np.allclose(cams[3].R, other[3].R)
    with pytest.raises(InputError, match="views"):
        rig.default_plan(views=2)


def test_umeyama_recovers_similarity_and_compare_cameras():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(20, 3))
    from straw3d.geometry.rotations import rotation_from_angles

    R = rotation_from_angles(30, 20, 50)
    Y = 2.5 * X @ R.T + [1, 2, 3]
    sim = umeyama(X, Y)
    assert sim.s == pytest.approx(2.5) and np.allclose(sim.R, R) and np.allclose(sim.apply(X), Y)
    cams, _ = rig.plan_cameras(rig.default_plan(views=12), np.zeros(3))
    inv = umeyama(Y, X)
    moved = [inv.apply_camera(c) for c in cams]  # same photos, in a frame scaled by 1/2.5
    rep = compare_cameras(moved, cams)
    # Exact data: both errors are float64 noise, measured 1e-14 (centres, relative) and 1.0e-13 to
    # 1.5e-13 deg (rotations) under the Nehalem, Sandybridge, Haswell and Zen OpenBLAS kernels; the
    # bounds sit four orders above. (arccos of the trace cannot resolve below ~1e-6 deg here.)
    assert rep["centre_error_rel_max"] < 1e-10 and rep["rotation_error_deg_max"] < 1e-9
    assert rotation_angle_deg(R, np.eye(3)) > 10


def test_cameras_json_roundtrip_and_bad_file(tmp_path):
    cams, _ = rig.plan_cameras(rig.default_plan(views=5), np.zeros(3))
    save_cameras_json(tmp_path / "c.json", cams)
    back = load_cameras_json(tmp_path / "c.json")
    assert [c.name for c in back] == [c.name for c in cams]
    assert all(np.allclose(a.P, b.P) for a, b in zip(back, cams))
    doc = json.loads((tmp_path / "c.json").read_text())
    doc["cameras"][2]["R"] = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"bad.json.*cameras\[2\]"):
        load_cameras_json(tmp_path / "bad.json")


def test_middlebury_calibration_projects_the_temple():
    cams = load_middlebury(MIDDLEBURY / "templeSR_par.txt")
    assert len(cams) == 16 and (cams[0].width, cams[0].height) == (640, 480)
    # The README's bounding box of the temple: its centre must be in front of every camera and
    # inside every image.
    centre = np.array([(-0.073568 + 0.028855) / 2, (0.021728 + 0.181892) / 2, (-0.012445 + 0.062736) / 2])
    for c in cams:
        uv, z = c.project(centre[None])
        assert z[0] > 0 and 0 < uv[0, 0] < 640 and 0 < uv[0, 1] < 480


def test_scale_parsing_and_camera_distance():
    assert scale.parse_scale(None) == scale.ScaleSpec("camera_distance", 0.30)
    assert scale.parse_scale("0.042") == scale.ScaleSpec("berry_length", 0.042)
    assert scale.parse_scale("factor=0.5").method == "factor"
    for bad in ("inches=3", "berry_length=-1", "camera_distance=300", "berry_length=abc"):
        with pytest.raises(InputError, match="scale"):
            scale.parse_scale(bad)
    cams, _ = rig.plan_cameras(rig.default_plan(views=12, distance_jitter_m=0.0, axis_offset_m=0.0), np.zeros(3))
    shrunk = scale.scale_cameras(cams, 0.1)
    f = scale.factor_from_camera_distance(shrunk, np.zeros(3), 0.30)
    assert f == pytest.approx(10.0, rel=1e-6)


# ---- capture with real bpy ----------------------------------------------------------------

@pytest.mark.blender
def test_capture_ground_truth_matches_photos_and_exif(captured_photos):
    cams = load_cameras_json(captured_photos / "ground_truth" / "cameras.json")
    photos = sorted(p.name for p in captured_photos.glob("*.jpg"))
    assert len(cams) == len(photos) == CAPTURE_VIEWS
    cap = json.loads((captured_photos / "ground_truth" / "capture.json").read_text())
    mesh = trimesh.load(captured_photos / "ground_truth" / cap["mesh"], force="mesh", process=False)
    ps = check_photos(captured_photos)
    assert (ps.width, ps.height) == CAPTURE_SIZE
    assert ps.focal_source.startswith("exif") and ps.focal_px == pytest.approx(cams[0].K[0, 0], rel=1e-3)
    assert exif_focal_px(captured_photos / photos[0], ps.width)[0] == pytest.approx(cams[0].K[0, 0], rel=1e-3)
    for c in cams[::7]:
        rgb = read_rgb(captured_photos / c.name)
        m = segment(rgb, "white")
        gt = silhouette(c, mesh)
        # Photo, mask and stored camera agree: the mask is the mesh seen through K, R, t.
        assert iou(m, gt) > 0.95, c.name
        # Picks run out of the bottom of the frame; the mask must not.
        assert not m[-3:].any(), f"{c.name}: a pick is still in the mask"
        wood = rgb[-3:, :, 2] < 200  # the backdrop's blue channel is ~240, the picks' far lower
        assert wood.any(), f"{c.name}: no pick visible at the bottom edge of the photo (scene changed?)"


@pytest.mark.blender
def test_manual_masks_take_precedence(captured_photos, tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    names = sorted(p.name for p in captured_photos.glob("*.jpg"))[:3]
    for n in names:
        (photos / n).write_bytes((captured_photos / n).read_bytes())
    (photos / "masks").mkdir()
    manual = np.zeros((CAPTURE_SIZE[1], CAPTURE_SIZE[0]), np.uint8)
    manual[100:200, 150:300] = 255
    cv2.imwrite(str(photos / "masks" / (names[1].rsplit(".", 1)[0] + ".png")), manual)
    stats = compute_masks([photos / n for n in names], tmp_path / "out", "auto")
    assert stats["photos"][names[1]]["source"] == "manual"
    assert stats["photos"][names[0]]["source"] == "auto:white"
    assert np.array_equal(cv2.imread(str(tmp_path / "out" / (names[1] + ".png")), 0), manual)


# ---- structure from motion ----------------------------------------------------------------

@pytest.mark.blender
def test_sfm_registers_every_rendered_photo_accurately(captured_photos, captured_sfm):
    """30 small views (640x480, 24 deg turns) of the rig: every camera within a fraction of a per
    cent of the ring radius, under the turntable prior.

    Free cameras were not: one photo's pose was barely determined (few matches where the berry
    shows its tip, a nearly affine 45 mm view), and moved between 3 % and 28 % of the ring radius
    with a 5 % change in the SIFT peak threshold or the thread count -- 14 % on another CPU
    (benchmarks/sfm_stability_bench.py). Mutant rejected: ``turntable="off"`` (7.6 % here)."""
    photos, _, res = captured_sfm
    assert res.registered == photos.names and not res.unregistered
    assert res.mean_reproj_error_px < 1.0
    assert res.turntable["accepted"], res.turntable
    assert [r["photos"] for r in res.turntable["rings"]] == [15, 15]
    truth = load_cameras_json(captured_photos / "ground_truth" / "cameras.json")
    rep = compare_cameras(res.cameras, truth)
    assert res.level_residual_deg < 5.0  # not a depth-reversed model
    # Bounds ~2.5x the worst of 60 perturbed runs (3 capture seeds x 5 SIFT thresholds x 1 and 2
    # threads: centre max 0.42 %, mean 0.31 %, rotation max 0.25 deg; free cameras up to 28 %).
    assert rep["centre_error_rel_mean"] < 0.006, rep
    assert rep["centre_error_rel_max"] < 0.010, rep
    assert rep["rotation_error_deg_mean"] < 0.4, rep
    assert rep["rotation_error_deg_max"] < 0.6, rep
    # The strawberry scan's skin is textured: every photo's features are above the weak-texture
    # line (measured median 16.8, min 15.0 per 1000 mask px; the orange, below, 10.4).
    from photogrammetry.sfm import FEW_FEATURES_PER_KPX

    per = res.features["per_photo"]
    assert sorted(per) == photos.names
    assert min(v[1] for v in per.values()) > FEW_FEATURES_PER_KPX, res.features
    # The masks are the berry (a few % of the frame) and no photo reached the features cap.
    assert max(v[2] for v in per.values()) < 0.2 and res.features["max_num_features"] == 2048
    assert max(v[0] for v in per.values()) < 0.95 * 2048, res.features


def test_a_low_density_blames_the_skin_only_where_the_mask_is_the_fruit():
    """The weak-texture cause is drawn from photos whose mask is the fruit and whose features did
    not stop at the cap: a scene capture's whole-frame mask, or a capped count, has a low density
    for reasons that are not the skin. Mutant rejected: no filter (both would blame the skin)."""
    from photogrammetry.sfm import FEW_FEATURES_PER_KPX, registration_failure_cause

    names = [f"p{i}" for i in range(5)]
    low = 0.5 * FEW_FEATURES_PER_KPX

    def cause(count, frac):
        feats = {"per_photo": {n: [count, low, frac] for n in names}, "max_num_features": 2048}
        return registration_failure_cause(1, names, feats)

    assert cause(300, 0.05).startswith("few features on the fruit")  # a smooth fruit in a tight mask
    assert cause(300, 0.9).startswith("too few matches")  # a scene capture: the mask is the room
    assert cause(2048, 0.3).startswith("too few matches")  # the extractor's cap, not the skin
    assert registration_failure_cause(2, names, {"per_photo": {n: [300, low, 0.9] for n in names}}).startswith(
        "the photos fell into several separate models")


@pytest.mark.blender
def test_sfm_with_two_threads_agrees_with_one(captured_photos, captured_sfm, tmp_path):
    """The thread count changes COLMAP's features and matches (free cameras moved 7.6 % -> 8.3 %
    of the ring radius from 1 to 2 threads); under the turntable prior the two agree within the
    stated tolerance: camera centres within 1.2 % of the ring radius, rotations 0.6 deg (each is
    within 0.42 % and 0.25 deg of the truth in the stability benchmark)."""
    from photogrammetry.sfm import SfmOptions, run_sfm

    photos, masks, one = captured_sfm
    two = run_sfm(photos, masks, tmp_path / "sfm2", "ycb", SfmOptions(seed=0, num_threads=2))
    assert two.registered == one.registered
    rep = compare_cameras(two.cameras, one.cameras)
    print(f"1 vs 2 threads: centres {100 * rep['centre_error_rel_max']:.3f} % max, rotations "
          f"{rep['rotation_error_deg_max']:.3f} deg max")
    assert rep["centre_error_rel_max"] < 0.012, rep
    assert rep["rotation_error_deg_max"] < 0.6, rep
    truth = load_cameras_json(captured_photos / "ground_truth" / "cameras.json")
    rep = compare_cameras(two.cameras, truth)
    assert rep["centre_error_rel_max"] < 0.010 and rep["rotation_error_deg_max"] < 0.6, rep


def test_middlebury_temple_registers_and_matches_calibration(tmp_path):
    """The real templeSparseRing photos (black background, 16 views): all register, the
    turntable prior finds the gantry's two rings (five photos were taken with the camera upside
    down), and the cameras agree with the published calibration after a similarity alignment.

    Measured: free cameras 0.81 deg mean / 1.26 deg max rotation error and 0.39 % / 1.19 % centre
    error; under the prior 0.91-0.93 deg max, 0.11-0.13 % / 0.34-0.43 % over the Nehalem,
    Sandybridge, Haswell and Zen OpenBLAS kernels (the kernel moves the result by that much).
    Mutant rejected: ``turntable="off"`` (its centre error max, 1.19 %, is over the bound below)."""
    from photogrammetry.sfm import SfmOptions, run_sfm

    calib = load_middlebury(MIDDLEBURY / "templeSR_par.txt")
    # PNGs carry no EXIF: give the focal length a user would know from the lens (mean fx, fy).
    photos = check_photos(MIDDLEBURY, focal_px=float(np.mean([calib[0].K[0, 0], calib[0].K[1, 1]])))
    stats = compute_masks(photos.paths, tmp_path / "masks", "auto", "temple")
    assert stats["background"] == "black"
    res = run_sfm(photos, tmp_path / "masks", tmp_path / "sfm", "temple", SfmOptions(seed=0))
    rep = compare_cameras(res.cameras, calib)
    print(f"middlebury templeSparseRing: {len(res.registered)}/16 registered, turntable {res.turntable['reason']}; "
          f"rotation error mean {rep['rotation_error_deg_mean']:.2f} max {rep['rotation_error_deg_max']:.2f} deg, "
          f"centre error mean {100 * rep['centre_error_rel_mean']:.2f} % max {100 * rep['centre_error_rel_max']:.2f} % "
          f"of the ring radius")
    assert len(res.registered) == 16
    assert res.turntable["accepted"] and sorted(r["photos"] for r in res.turntable["rings"]) == [5, 11]
    assert rep["rotation_error_deg_max"] < 1.5, rep
    assert rep["centre_error_rel_mean"] < 0.004, rep
    assert rep["centre_error_rel_max"] < 0.008, rep

    # The plain baseline (pycolmap's defaults, unmasked photos) beside it, on held-out points.
    # Measured (four runs, 1 and 2 threads): plain 13/16 registered, held-out median 0.154-0.162 px
    # against Straw3D's 0.146-0.160 px (p 0.72-0.996 for plain being better). With Straw3D's focal
    # length held 7 % low (0.169-0.184 px) the plain model wins (p 3e-8..5e-5) although it registers
    # fewer photos: the comparison can fail (mutant rejected: the test's sides swapped in
    # compare_with_plain).
    import pycolmap

    from photogrammetry.baseline import compare_with_plain, plain_reconstruction

    b = res.baseline
    print("plain baseline:", b)
    assert b["winner"] == "straw3d" and b["registered"] == 16 and b["held_out_points"] > 100, b
    assert b["plain_held_out_px"] > 0 and 0 <= b["p_value"] <= 1
    # The mutant is compared with the model it was made from (the one written, after the turntable
    # prior), against one plain model: only the focal length differs between the two comparisons.
    plain = plain_reconstruction(MIDDLEBURY, photos.names, tmp_path / "plain", 0, 1, 100, 2048)
    ref = compare_with_plain(pycolmap.Reconstruction(res.model_dir), plain, num_threads=1)
    assert ref["winner"] == "straw3d", ref
    wrong = pycolmap.Reconstruction(res.model_dir)
    cam = next(iter(wrong.cameras.values()))
    cam.params = np.r_[cam.params[0] * 0.93, cam.params[1:]]
    worse = compare_with_plain(wrong, plain, num_threads=1)
    print("as written:", ref, "with the focal length 7 % low:", worse)
    assert worse["held_out_px"] > ref["held_out_px"] and worse["p_value"] < 0.05
    assert worse["winner"] == "plain"
