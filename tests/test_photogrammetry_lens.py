"""The virtual rig's lens (issue 21): OpenCV distortion on the rendered photos, exactly.

``photogrammetry.rig`` holds the model (OpenCV's k1, k2, p1, p2) and ``photogrammetry.rig_capture``
renders each view as a slightly larger pinhole image and resamples it so that photo pixel (u, v)
shows the point whose distorted projection is (u, v). Checked here without Blender: the model
against OpenCV's and COLMAP's own projections, the inverse against the model, and a synthetic
render of dots put through the capture's resampling against ``cv2.projectPoints`` of the dots' 3-D
points (sub-pixel). The SfM side (k recovered from rig photos, k rejected on a pinhole's) is in
``test_photogrammetry_real_captures.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from fixtures.photogrammetry import (CAPTURE_ELEVATIONS, CLOSEUP_DISTANCE_M, CLOSEUP_FOCAL_MM, YCB_MESH,
                                    assert_hints_exist)

from photogrammetry import rig
from photogrammetry.cameras import Camera
from photogrammetry.rig_capture import distort_render, true_silhouette
from straw3d.errors import InputError

# The close-up rig's camera (20 mm on Four Thirds at 640x480: f = 740 px), where a berry fills the
# frame and k1 = -0.1 moves the image corner by ~12 px.
F_CLOSEUP = CLOSEUP_FOCAL_MM / 17.3 * 640
LENSES = {"k1": (-0.1, 0.0, 0.0, 0.0), "k1 k2 p1 p2": (-0.1, 0.02, 0.001, -0.0015), "pincushion": (0.08, 0.0, 0.0, 0.0)}


def _cam(f=F_CLOSEUP, w=640, h=480, R=np.eye(3), t=np.zeros(3)) -> Camera:
    return Camera(K=[[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]], R=R, t=t, width=w, height=h, name="p.jpg")


def _frame_points(cam: Camera, n: int = 400, seed: int = 0, depth: float = 0.11) -> np.ndarray:
    """World points seen anywhere in ``cam``'s frame (corners included), at ``depth``."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform([-0.5, -0.5], [cam.width - 0.5, cam.height - 0.5], (n, 2))
    uv = np.vstack([uv, [[-0.5, -0.5], [cam.width - 0.5, cam.height - 0.5]]])
    xy = (uv - cam.K[:2, 2]) / cam.K[0, 0]
    Xc = np.c_[xy, np.ones(len(xy))] * depth
    return (Xc - cam.t) @ cam.R  # world = R^T (X_cam - t)


@pytest.mark.parametrize("lens", LENSES.values(), ids=LENSES.keys())
def test_the_lens_model_is_opencvs_and_colmaps(lens):
    """``project_distorted`` is ``cv2.projectPoints`` with distCoeffs (k1, k2, p1, p2), and COLMAP's
    OPENCV camera (and for k1 alone SIMPLE_RADIAL: its ``k`` is OpenCV's ``k1`` with fx = fy = f) once
    COLMAP's +0.5 pixel centres are taken off. Mutants seen to fail: p1 and p2 swapped, k2 on r^2."""
    import pycolmap

    R = cv2.Rodrigues(np.array([0.3, -0.2, 0.1]))[0]
    cam = _cam(R=R, t=np.array([0.01, -0.02, 0.0]))
    X = _frame_points(cam)
    uv, z = rig.project_distorted(cam, X, lens)
    assert (z > 0).all()
    ref = cv2.projectPoints(X, cv2.Rodrigues(cam.R)[0], cam.t, cam.K, np.array(lens))[0].reshape(-1, 2)
    np.testing.assert_allclose(uv, ref, atol=1e-9)
    f, cx, cy = cam.K[0, 0], cam.K[0, 2] + 0.5, cam.K[1, 2] + 0.5
    Xc = X @ cam.R.T + cam.t
    opencv = pycolmap.Camera(model="OPENCV", width=640, height=480, params=[f, f, cx, cy, *lens])
    np.testing.assert_allclose(np.asarray(opencv.img_from_cam(Xc)) - 0.5, uv, atol=1e-9)
    if lens[1:] == (0.0, 0.0, 0.0):
        radial = pycolmap.Camera(model="SIMPLE_RADIAL", width=640, height=480, params=[f, cx, cy, lens[0]])
        np.testing.assert_allclose(np.asarray(radial.img_from_cam(Xc)) - 0.5, uv, atol=1e-9)
    # the lens does move the points: by ~8-12 px at the corners of this frame
    assert np.abs(uv - cam.project(X)[0]).max() > 5.0


@pytest.mark.parametrize("lens", LENSES.values(), ids=LENSES.keys())
def test_undistort_is_the_exact_inverse(lens):
    cam = _cam()
    uv = np.random.default_rng(1).uniform(-0.5, [639.5, 479.5], (2000, 2))
    back = rig.distort_pixels(rig.undistort_pixels(uv, cam.K, lens), cam.K, lens)
    np.testing.assert_allclose(back, uv, atol=1e-8)
    np.testing.assert_allclose(rig.undistort_pixels(rig.distort_pixels(uv, cam.K, lens), cam.K, lens), uv, atol=1e-8)


def test_a_lens_that_folds_over_the_frame_is_refused():
    """k1 = -1 at f = 740 px: r_d stops growing with r inside the frame; no camera can be inverted."""
    with pytest.raises(ValueError, match="cannot be inverted"):
        rig.render_camera(_cam(), (-1.5, 0.0, 0.0, 0.0))
    with pytest.raises(InputError, match="k1, k1,k2 or k1,k2,p1,p2"):
        rig.check_distortion((0.1, 0.2, 0.3))
    assert rig.check_distortion(None) == rig.check_distortion([0.0]) == (0.0, 0.0, 0.0, 0.0)
    assert rig.check_distortion(-0.1) == (-0.1, 0.0, 0.0, 0.0)


# Measured (spline order 3 at the maps' exact positions): at most 0.0018 px off over 35 dots, on every
# lens here; the exact resampling of the same dots (each Gaussian evaluated at its source position)
# is off by 0.0019 px (a dot's centroid is not exactly its distorted centre). cv2.remap, which
# rounds positions to 1/32 px, gave 0.064 px (INTER_CUBIC) and 0.014 px (LANCZOS4).
DOT_TOL_PX = 0.025


@pytest.mark.parametrize("lens", LENSES.values(), ids=LENSES.keys())
def test_the_distorted_photo_shows_each_point_where_the_lens_projects_it(lens):
    """A synthetic pinhole render (no Blender): Gaussian dots at the projections of 3-D points through
    the render camera the capture would use (:func:`photogrammetry.rig.render_camera`, larger than the
    photo), put through the capture's resampling (:func:`photogrammetry.rig_capture.distort_render`). Each
    dot's centroid in the photo lies within ``DOT_TOL_PX`` of ``cv2.projectPoints`` of its point with
    the lens, and ~2-12 px from its pinhole projection. Mutants seen to fail: the maps built the
    wrong way round (initUndistortRectifyMap's direction: the photo undistorted instead of
    distorted), the render's principal-point offset left out, k1's sign flipped, straight (not
    premultiplied) alpha resampled."""
    cam = _cam(R=cv2.Rodrigues(np.array([0.05, 0.4, -0.02]))[0], t=np.array([0.0, 0.0, 0.02]))
    render, (mx, my) = rig.render_camera(cam, lens)
    assert (render.K[0, 0], render.K[1, 1]) == (cam.K[0, 0], cam.K[1, 1]) and render.width >= render.height
    maps = rig.distortion_maps(cam, render, lens)
    # every photo pixel reads inside the render, with room for the cubic spline's support
    assert maps[0].min() > 1 and maps[0].max() < render.width - 2
    assert maps[1].min() > 1 and maps[1].max() < render.height - 2
    # dots on a 7 x 5 grid over the photo, the outer ones 8 px from its edge
    grid = np.stack(np.meshgrid(np.linspace(8, cam.width - 9, 7), np.linspace(8, cam.height - 9, 5)), -1)
    target = grid.reshape(-1, 2)
    X = (np.c_[(rig.undistort_pixels(target, cam.K, lens) - cam.K[:2, 2]) / cam.K[0, 0], np.ones(len(target))]
         * 0.11 - cam.t) @ cam.R
    uv_render, _ = render.project(X)
    yy, xx = np.mgrid[0:render.height, 0:render.width]
    alpha = np.zeros((render.height, render.width))
    for u, v in uv_render:
        alpha += np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 1.5 ** 2))
    rgba = np.zeros((render.height, render.width, 4), np.uint8)
    rgba[..., :3] = (200, 30, 40)
    rgba[..., 3] = np.clip(np.rint(255 * alpha), 0, 255)
    photo = distort_render(rgba, cam, render, lens)
    assert photo.shape == (cam.height, cam.width, 4)

    want = cv2.projectPoints(X, cv2.Rodrigues(cam.R)[0], cam.t, cam.K, np.array(lens))[0].reshape(-1, 2)
    a = photo[..., 3].astype(float)
    got = []
    for u, v in want:
        u0, v0 = int(round(u)), int(round(v))
        w = a[v0 - 6:v0 + 7, u0 - 6:u0 + 7]
        wy, wx = np.mgrid[v0 - 6:v0 + 7, u0 - 6:u0 + 7]
        got.append([(w * wx).sum() / w.sum(), (w * wy).sum() / w.sum()])
    err = np.linalg.norm(np.array(got) - want, axis=1)
    moved = np.linalg.norm(cam.project(X)[0] - want, axis=1)
    print(f"lens {lens}: render {render.width}x{render.height} (+{mx}, +{my} px a side); dot centroids "
          f"{err.max():.4f} px (max) from the lens's projection, {moved.min():.2f}-{moved.max():.2f} px from the "
          f"pinhole's")
    assert err.max() < DOT_TOL_PX
    assert moved.max() > 2.0
    # and the colour is the dots' own where they are opaque (premultiplied resampling: no dark fringe)
    opaque = photo[..., 3] > 128
    assert np.abs(photo[opaque][:, :3].astype(int) - [200, 30, 40]).max() <= 2


def test_true_silhouette_through_the_lens_is_the_resampled_pinhole_silhouette():
    """The capture's true silhouettes (the mesh's vertices distorted, then rasterised) agree with the
    pinhole silhouette of the render camera put through the photo's resampling: the masks and the
    photos see one lens. The berry is turned into the photo's lower right (0.2 m away), where
    k1 = -0.1 moves its outline by ~3-9 px. Measured 1 - IoU: 0.0058 (both silhouettes are aliased
    rasterisations: ~0.25 px along the outline); the pinhole silhouette of the photo's camera 0.049.
    Mutant seen to fail: silhouettes left pinhole."""
    from straw3d.berries.render_mesh import load_render_mesh

    mesh = load_render_mesh(YCB_MESH)
    centre = (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0)) / 2
    plan = rig.default_plan(views=4, width=640, height=480, elevations_deg=CAPTURE_ELEVATIONS, seed=5,
                            distance_m=0.2, focal_mm=CLOSEUP_FOCAL_MM)
    aimed = rig.plan_cameras(plan, centre)[0][1]
    turn = cv2.Rodrigues(np.array([-0.16, 0.26, 0.0]))[0]  # about the camera centre
    cam = Camera(K=aimed.K, R=turn @ aimed.R, t=turn @ aimed.t, width=640, height=480, name="p.jpg")
    lens = LENSES["k1"]
    render, _ = rig.render_camera(cam, lens)
    pin = true_silhouette(render, mesh.vertices, mesh.faces)
    rgba = np.dstack([np.repeat(pin[..., None], 3, axis=2), pin])
    resampled = distort_render(rgba, cam, render, lens)[..., 3] > 127
    through = true_silhouette(cam, mesh.vertices, mesh.faces, lens) > 127
    plain = true_silhouette(cam, mesh.vertices, mesh.faces) > 127

    def miss(a, b):
        return 1.0 - (a & b).sum() / (a | b).sum()

    ys, xs = np.nonzero(through)
    print(f"1 - IoU vs the resampled render: through the lens {miss(through, resampled):.4f}, pinhole "
          f"{miss(plain, resampled):.4f} (berry centred at {xs.mean():.0f}, {ys.mean():.0f} px)")
    assert xs.mean() > 450 and ys.mean() > 320 and not through[:, -1].any() and not through[-1].any()
    assert miss(through, resampled) < 0.012
    assert miss(plain, resampled) > 4 * miss(through, resampled)


def test_capture_cli_takes_the_distortion_flag():
    from straw3d.cli import build_parser

    p = build_parser()
    args = p.parse_args(["capture", "m.obj", "--out", "o", "--distortion=-0.1,0.01"])
    assert args.distortion == (-0.1, 0.01)
    assert p.parse_args(["capture", "m.obj", "--out", "o", "--distortion", "-0.1"]).distortion == (-0.1,)
    assert p.parse_args(["capture", "m.obj", "--out", "o"]).distortion is None
    with pytest.raises(SystemExit):
        p.parse_args(["capture", "m.obj", "--out", "o", "--distortion=-0.1,0,0"])


@pytest.mark.blender
def test_capture_records_the_lens_and_photographs_through_it(tmp_path):
    """One photo of the close-up rig through k1 = -0.1 with real bpy: ``cameras.json`` and
    ``capture.json`` record the lens (``load_true_distortion`` reads it back; a capture without one
    reads zeros), and the berry's outline in the photo is the true silhouette through the lens, not
    the pinhole one (measured 1 - IoU against the photo's mask: 0.0039 vs 0.0113). Mutants seen to
    fail: the capture not resampling the renders, silhouettes left pinhole."""
    from photogrammetry.rig_capture import capture, load_true_distortion, load_true_silhouettes
    from photogrammetry.masks import segment

    plan = rig.default_plan(views=30, width=640, height=480, elevations_deg=CAPTURE_ELEVATIONS, seed=5,
                            distance_m=CLOSEUP_DISTANCE_M, focal_mm=CLOSEUP_FOCAL_MM)
    lens = (-0.1, 0.0, 0.0, 0.0)
    out = tmp_path / "photos"
    capture(YCB_MESH, out, plan, background="white", samples=4, photos=["photo_004.jpg"], distortion=lens[:1])
    gt = out / "ground_truth"
    doc = json.loads((gt / "cameras.json").read_text())
    assert doc["distortion"] == {"model": "OPENCV", "k1": -0.1, "k2": 0.0, "p1": 0.0, "p2": 0.0}
    assert json.loads((gt / "capture.json").read_text())["distortion"] == doc["distortion"]
    assert load_true_distortion(out) == lens
    del doc["distortion"]
    (tmp_path / "old" / "ground_truth").mkdir(parents=True)
    (tmp_path / "old" / "ground_truth" / "cameras.json").write_text(json.dumps(doc))
    assert load_true_distortion(tmp_path / "old") == (0.0, 0.0, 0.0, 0.0)

    from photogrammetry.cameras import load_cameras_json
    from straw3d.berries.render_mesh import load_render_mesh

    cam = load_cameras_json(gt / "cameras.json")[0]
    rgb = cv2.cvtColor(cv2.imread(str(out / "photo_004.jpg")), cv2.COLOR_BGR2RGB)
    mask = segment(rgb, "white") > 127
    mesh = load_render_mesh(YCB_MESH)
    through = load_true_silhouettes(out)["photo_004.jpg"]
    plain = true_silhouette(cam, mesh.vertices, mesh.faces) > 127

    def miss(a, b):
        return 1.0 - (a & b).sum() / (a | b).sum()

    print(f"photo's mask, 1 - IoU: vs the silhouette through the lens {miss(mask, through):.4f}, vs the pinhole "
          f"one {miss(mask, plain):.4f}")
    assert miss(mask, through) < 0.6 * miss(mask, plain)


# ---- the focal/k rule (photogrammetry.intrinsics.refine_focal) on a lens that distorts -------------

def rig_in_a_room(seed: int, k1: float, start: float = 0.9, sigma_px: float = 0.3, n_berry: int = 600,
                  n_wall: int = 900, elevations_deg=CAPTURE_ELEVATIONS, zoom: float = 1.0):
    """A mapped SfM model (pycolmap) of the close-up rig's 30 views in a room, built from the truth
    instead of from photos: feature points on a berry-sized ellipsoid and on a wall 0.6 m round the
    turntable (so that, unlike on a sheet, features fill the frame out to its corners), observed
    through SIMPLE_RADIAL ``k1`` (OpenCV's k1) with ``sigma_px`` of noise; then "mapped" as
    ``photogrammetry.sfm`` maps: one camera, focal length held at ``start`` x the truth and k at 0,
    a bundle adjustment, observations over 4 px dropped (COLMAP's filter), adjusted again. ``zoom``
    multiplies the lens's focal length and the camera distance alike (the berry keeps its size).
    Returns ``(reconstruction, true focal px)``."""
    import pycolmap

    from photogrammetry.intrinsics import bundle_adjust

    rng = np.random.default_rng([seed, 21])
    plan = rig.default_plan(views=30, width=640, height=480, elevations_deg=tuple(elevations_deg), seed=seed,
                            distance_m=CLOSEUP_DISTANCE_M * zoom, focal_mm=CLOSEUP_FOCAL_MM * zoom)
    cams, _ = rig.plan_cameras(plan, np.zeros(3))
    d = rng.normal(size=(n_berry, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    radii = np.array([0.025, 0.025, 0.0275])
    a, z = rng.uniform(0, 2 * np.pi, n_wall), rng.uniform(-0.15, 0.45, n_wall)
    X = np.vstack([d * radii, np.c_[0.6 * np.cos(a), 0.6 * np.sin(a), z]])
    normals = np.vstack([d / radii, -np.c_[np.cos(a), np.sin(a), np.zeros(n_wall)]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    lens = pycolmap.Camera(model="SIMPLE_RADIAL", width=640, height=480, camera_id=1,
                           params=[plan.focal_px, 320.0, 240.0, k1])  # COLMAP's centre: Straw3D's + 0.5
    seen = []
    for c in cams:
        Xc = X @ c.R.T + c.t
        facing = ((normals @ c.R.T) * -Xc).sum(axis=1) > 0.15 * np.linalg.norm(Xc, axis=1)
        C, ray = c.centre, X - c.centre
        s = np.clip(-(ray @ C) / (ray ** 2).sum(axis=1), 0.0, 1.0)
        behind_berry = (np.linalg.norm(C + ray * s[:, None], axis=1) < 0.027) & (np.linalg.norm(X, axis=1) > 0.1)
        idx = np.nonzero(facing & ~behind_berry & (Xc[:, 2] > 0.01))[0]
        uv = np.asarray(lens.img_from_cam(Xc[idx])) + rng.normal(0.0, sigma_px, (len(idx), 2))
        inside = (uv > 0).all(axis=1) & (uv[:, 0] < 640) & (uv[:, 1] < 480)
        seen.append((idx[inside], uv[inside]))
    count = np.bincount(np.concatenate([i for i, _ in seen]), minlength=len(X))
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(lens)
    tracks = {}
    for n, (c, (idx, uv)) in enumerate(zip(cams, seen)):
        keep = count[idx] >= 2
        rec.add_image_with_trivial_frame(pycolmap.Image(name=c.name, keypoints=uv[keep], camera_id=1, image_id=n + 1),
                                         pycolmap.Rigid3d(pycolmap.Rotation3d(c.R), c.t))
        for j, q in enumerate(idx[keep]):
            tracks.setdefault(int(q), []).append((n + 1, j))
    for q, track in tracks.items():
        pid = rec.add_point3D(X[q], pycolmap.Track())
        for image_id, j in track:
            rec.add_observation(pid, pycolmap.TrackElement(image_id, j))
    cam = rec.camera(1)
    p = np.array(cam.params)
    p[0], p[3] = start * plan.focal_px, 0.0
    cam.params = p
    bundle_adjust(rec, focal=False, extra=False, num_threads=1)
    for q in [q for q, pt in rec.points3D.items() if not pt.error < 4.0]:
        rec.delete_point3D(q)
    bundle_adjust(rec, focal=False, extra=False, num_threads=1)
    return rec, plan.focal_px


# Recorded over seeds 0-4 of rig_in_a_room (photogrammetry.intrinsics as of issue 23: the parameters
# chosen on held-out points): with k1 = -0.1 the joint focal + k candidate won every time (Wilcoxon
# p 4e-8..0.016), k = -0.0998..-0.1046, focal length -0.05..+0.28 %; the rule before it (focal length
# first with k = 0, then k alone if that lowered the mean error by 5 %) kept k = -0.034..-0.052 with
# the focal length -2.9..-3.1 %. With k1 = 0 the focal length alone won 5 of 5, focal length
# -0.08..+0.14 % (on the Wilcoxon test alone, without MIN_HELD_OUT_GAIN, seed 3 kept k alone at
# p 0.023 with k = +0.0019 for a 0.1 % gain).
ROOM_SEED = 0


@pytest.mark.parametrize("k1", [-0.1, 0.0], ids=["lens k1=-0.1", "pinhole"])
def test_intrinsics_chosen_on_held_out_points_find_the_lens(k1):
    """``refine_focal`` chooses focal length alone, then k alone, or both jointly by the held-out
    points' reprojection errors (a paired test), on the close-up rig's views in a room (features out
    to the frame's corners, :func:`rig_in_a_room`, no rendering): through k1 = -0.1 the joint
    candidate wins, k within 0.01 of the truth and the focal length within 1 % (issue 23's bounds);
    through a pinhole the focal length alone wins, within 0.5 %, k = 0. Mutants seen to fail: no
    joint candidate (lens: the focal length alone is kept, -2.9 %), ``TEST_ALPHA = 1`` (pinhole: the
    joint candidate is kept, k -0.0029)."""
    from photogrammetry.intrinsics import refine_focal

    rec, f_true = rig_in_a_room(ROOM_SEED, k1)
    _, r = refine_focal(rec, num_threads=1)
    print(f"k1 {k1}: chosen {r['chosen']}, focal {100 * (r['focal_px'] / f_true - 1):+.2f} % from "
          f"{100 * (r['start_focal_px'] / f_true - 1):+.0f} %, k {r['distortion_k']:+.4f}; candidates "
          + ", ".join(f"{n}: held-out {c['held_out_px']:.3f} px, p {c.get('p_value')}" for n, c in r["candidates"].items())
          + f"; {r['held_out_points']} held-out points of {rec.num_points3D()}")
    assert set(r["candidates"]) == {"focal", "focal_then_k", "focal_k"} and r["held_out_points"] > 100
    assert abs(r["focal_px"] / f_true - 1) < (0.01 if k1 else 0.005)
    if k1:
        assert r["chosen"] == "focal_k" and r["k_kept"] and r["error_k_px"] is not None
        assert abs(r["distortion_k"] - k1) < 0.01
    else:
        assert r["chosen"] == "focal" and not r["k_kept"] and r["distortion_k"] == 0.0


@pytest.mark.parametrize("k1", [-0.1, 0.0], ids=["lens k1=-0.1", "pinhole"])
def test_an_exif_focal_length_is_held_and_k_kept_only_where_the_photos_support_it(k1):
    """With the focal length known (EXIF, ``refine_k``: a phone's EXIF says nothing of its lens),
    the same held-out choice between no intrinsic and k alone: through k1 = -0.1 k is kept within
    0.01 of the truth, the focal length untouched; through a pinhole the model comes back as
    mapped (the same object), k = 0. Mutant seen to fail: refine_k keeping the first candidate
    always (the lens then keeps k = 0)."""
    from photogrammetry.intrinsics import refine_k

    rec, f_true = rig_in_a_room(ROOM_SEED, k1, start=1.0)
    out, r = refine_k(rec, num_threads=1)
    assert set(r["candidates"]) == {"fixed", "k"} and r["held_out_points"] > 100 and r["focal_held"]
    assert r["focal_px"] == pytest.approx(f_true, rel=1e-12)
    assert next(iter(out.cameras.values())).params[0] == pytest.approx(f_true, rel=1e-12)
    if k1:
        assert r["chosen"] == "k" and r["k_kept"] and abs(r["distortion_k"] - k1) < 0.01, r["candidates"]
    else:
        assert r["chosen"] == "fixed" and out is rec and r["distortion_k"] == 0.0, r["candidates"]


def test_a_focal_length_the_photos_barely_fix_is_reported_and_warned_about():
    """``focal_determination`` profiles the cost along the focal length with the cameras and points
    free to compensate: on the close-up rig's two rings (no distortion) a 2 % focal change costs
    6-7 % of mean squared error, through one ring with a 3x longer lens from 3x as far (the
    focal-distance trade-off of a narrow field of view) under 1 %; add-berry's report then warns with
    the remedies, naming options that exist."""
    from types import SimpleNamespace

    from photogrammetry.intrinsics import PROFILE_STEP, WEAK_FOCAL_RISE_PCT, refine_focal
    from photogrammetry.photos_to_berry import _intrinsics_report
    from photogrammetry.sfm import cameras_from_reconstruction

    dets, reports = {}, {}
    for name, kw in {"two rings": {}, "one ring, long lens": dict(elevations_deg=(30.0,), zoom=3.0)}.items():
        rec, f_true = rig_in_a_room(ROOM_SEED, 0.0, n_wall=0, **kw)
        out, rep = refine_focal(rec, num_threads=1, refine_k=False)
        det = rep["determination"]  # refine_focal's report carries the profile of the model it returns
        assert set(det) == {"observations", "step_pct", "rise_pct", "sigma_pct"} and det["observations"] > 100, det
        assert det["step_pct"] == pytest.approx(100 * PROFILE_STEP)
        dets[name] = det
        photos = SimpleNamespace(root=Path("photos"), focal_px=rep["start_focal_px"], focal_source="fallback")
        sfm = SimpleNamespace(cameras=cameras_from_reconstruction(out)[0], intrinsics=rep, distortion_k=0.0)
        reports[name] = _intrinsics_report(photos, sfm, True)
        print(f"{name}: focal {100 * (rep['focal_px'] / f_true - 1):+.2f} % off, {det}")
    assert dets["two rings"]["rise_pct"] > 2 * WEAK_FOCAL_RISE_PCT and "warning" not in reports["two rings"]
    assert dets["one ring, long lens"]["rise_pct"] < WEAK_FOCAL_RISE_PCT / 2
    assert dets["one ring, long lens"]["sigma_pct"] > 2 * dets["two rings"]["sigma_pct"]
    msg = reports["one ring, long lens"]["warning"]
    assert "weakly" in msg and {"--board", "--focal-px", "--intrinsics"} <= set(assert_hints_exist(msg))
