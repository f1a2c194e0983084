"""Render stage with real bpy: a few Cycles views of the sample berry, checked independently of
the renderer's own annotation (mask vs. a numpy/OpenCV silhouette, key points vs. projection,
the camera conversion vs. Blender's own projection).

Mutants rejected (tried once each, reverted): the stored key points 0.5 px, or 0.01 px, off on u
(``views.annotate``): test_keypoints_equal_projected_3d_keypoints; ``verify.KEYPOINT_TOL_PX`` back at
0.5 px: test_verify_flags_a_keypoint_a_hundredth_of_a_pixel_off; the principal point 0.01 px off in
``opencv_to_blender``'s shift_x: test_opencv_to_blender_round_trip_against_bpy_projection."""

import copy

import cv2
import numpy as np
import pytest

from fixtures.render import RENDER_TEST_SEED
from straw3d.dataset.verify import check_sample
from straw3d.errors import BerryError
from straw3d.geometry.camera import project
from straw3d.geometry.rotations import phi_from_keypoints, wrap_deg
from straw3d.render.config import RenderConfig
from straw3d.render.views import composite, render_berry
from straw3d.processes import run_blender_script

pytestmark = pytest.mark.blender

# Stored key point vs. the 3D key point projected with the stored K, R, t: the same float64
# computation (measured 0 px on these views; verify's single-point projection <= 1e-12 px over every
# planned view up to 4096 px), so 1e-3 px, which also holds for float32 storage (half an ulp: 7.6e-6 px
# at 256 px, 1.2e-4 px at 4096 px) and fails a 0.01 px shift (straw3d.dataset.verify.KEYPOINT_TOL_PX).
KEYPOINT_TOL_PX = 1e-3
# Blender's own projection of the probe points (float32 inside bpy) vs ours: measured <= 3.3e-4 px on
# these 4 views x 42 points; 15x that still fails a 0.01 px error in the camera conversion.
PROBE_TOL_PX = 5e-3
META_FIELDS = {"format_version", "berry_id", "view_index", "image_size", "K", "R_obj2cam", "t_obj2cam",
               "keypoints", "angles_deg", "direction_cam", "seed", "lighting", "calyx_masked", "background"}


def silhouette(meta, vertices, faces) -> np.ndarray:
    """The mesh's silhouette under the stored K, R, t, filled with OpenCV (pixel centres on the grid)."""
    uv, _ = project(np.array(meta["K"]), np.array(meta["R_obj2cam"]), np.array(meta["t_obj2cam"]), vertices)
    w, h = meta["image_size"]
    out = np.zeros((h, w), np.uint8)
    shift = 8  # sub-pixel vertex positions
    pts = np.round(uv[faces] * (1 << shift)).astype(np.int32)
    for tri in pts:  # one call per triangle: a single fillPoly of all of them fills even-odd
        cv2.fillConvexPoly(out, tri, 255, lineType=cv2.LINE_8, shift=shift)
    return out


def iou(a, b):
    a, b = a > 0, b > 0
    return (a & b).sum() / (a | b).sum()


def test_samples_carry_every_json_field(rendered_plain):
    r = rendered_plain
    assert [s.meta["view_index"] for s in r.samples] == [v.view_index for v in r.views]
    for s, v in zip(r.samples, r.views):
        assert set(s.meta) >= META_FIELDS
        assert s.key == f"ycb_012__{v.view_index:03d}"
        assert s.rgb.shape == (256, 256, 3) and s.rgb.dtype == np.uint8
        assert s.mask.shape == (256, 256) and set(np.unique(s.mask)) <= {0, 255}
        assert s.meta["image_size"] == [256, 256] and s.meta["seed"] == v.seed
        assert np.allclose(s.meta["direction_cam"], np.array(s.meta["R_obj2cam"]) @ [0, -1, 0])
        assert s.meta["calyx_masked"] is False and s.meta["background"] == [0, 0, 0]
        # Background pixels (away from the anti-aliased edge) are exactly the background colour.
        far = cv2.dilate(s.mask, np.ones((5, 5), np.uint8)) == 0
        assert far.any() and np.all(s.rgb[far] == 0)
    assert r.info["device"]["device"] == "CPU"
    assert r.info["progress_calls"][-1] == (len(r.views), len(r.views))


def test_keypoints_equal_projected_3d_keypoints(rendered_plain):
    r = rendered_plain
    for s in r.samples:
        m = s.meta
        uv, _ = project(np.array(m["K"]), np.array(m["R_obj2cam"]), np.array(m["t_obj2cam"]),
                        np.stack([r.asset.top, r.asset.tip]))
        stored = np.array([m["keypoints"]["top"][:2], m["keypoints"]["tip"][:2]])
        assert np.abs(stored - uv).max() <= KEYPOINT_TOL_PX, s.key


def test_verify_flags_a_keypoint_a_hundredth_of_a_pixel_off(rendered_plain):
    """verify's projection check on real renders: clean as stored, a problem for 0.5 or 0.01 px on u."""
    s = rendered_plain.samples[1]
    kp3d = rendered_plain.asset.keypoints_3d
    assert check_sample(s, kp3d) == []
    for shift in (0.5, 0.01):
        moved = copy.deepcopy(s)
        moved.meta["keypoints"]["tip"][0] += shift
        flagged = [p for p in check_sample(moved, kp3d) if p.startswith("keypoints.tip is") and "with K, R, t" in p]
        assert flagged, shift


def test_mask_equals_mesh_silhouette(rendered_plain):
    r = rendered_plain
    for s in r.samples:
        sil = silhouette(s.meta, r.mesh.vertices, r.mesh.faces)
        assert iou(s.mask, sil) >= 0.95, s.key
        assert (s.mask > 0).sum() > 0.2 * s.mask.size  # the berry fills the crop


def test_calyx_mask_is_inside_silhouette_and_smaller(rendered_plain, rendered_calyx):
    smaller = 0
    for plain, masked in zip(rendered_plain.samples, rendered_calyx.samples):
        assert masked.meta["calyx_masked"] is True
        sil = silhouette(masked.meta, rendered_calyx.mesh.vertices, rendered_calyx.mesh.faces)
        grown = cv2.dilate(sil, np.ones((3, 3), np.uint8))
        assert ((masked.mask > 0) & (grown == 0)).sum() <= 0.002 * (masked.mask > 0).sum()
        assert (masked.mask > 0).sum() <= (plain.mask > 0).sum() * 1.002
        smaller += (masked.mask > 0).sum() < 0.97 * (plain.mask > 0).sum()
        # Masked calyx pixels are background colour in the image.
        hole = (plain.mask > 0) & (cv2.dilate(masked.mask, np.ones((5, 5), np.uint8)) == 0)
        assert np.all(masked.rgb[hole] == 0)
    assert smaller >= 1  # the calyx is in view at least in the side views


def test_visible_keypoints_lie_on_fruit_pixels(rendered_plain):
    n_visible = 0
    for s in rendered_plain.samples:
        near_fruit = cv2.dilate(s.mask, np.ones((5, 5), np.uint8))  # within 2 px
        for name in ("top", "tip"):
            u, v, vis = s.meta["keypoints"][name]
            if vis:
                n_visible += 1
                assert near_fruit[int(round(v)), int(round(u))] == 255, (s.key, name)
    assert n_visible >= 4


def test_phi_from_stored_keypoints_equals_stored_phi(rendered_plain):
    checked = 0
    for s in rendered_plain.samples:
        if s.meta["angles_deg"]["theta"] > 89.9:  # tip at the camera: phi undefined
            continue
        kp = s.meta["keypoints"]
        assert abs(wrap_deg(phi_from_keypoints(kp["top"], kp["tip"]) - s.meta["angles_deg"]["phi"])) < 1e-6
        checked += 1
    assert checked >= 3


def test_opencv_to_blender_round_trip_against_bpy_projection(rendered_plain):
    r = rendered_plain
    pts = r.info["probe_points"]
    for rec, v in zip(r.info["views"], r.views):
        ours, _ = project(v.camera.K, v.camera.R, v.camera.t, pts)
        assert np.abs(np.array(rec["probe_uv"]) - ours).max() <= PROBE_TOL_PX


def test_composite_uses_configured_background():
    rgba = np.zeros((4, 4, 4), np.float32)
    rgba[1:3, 1:3] = [1.0, 0.0, 0.0, 1.0]
    rgba[0, 0] = [1.0, 1.0, 1.0, 0.5]
    rgb, mask = composite(rgba, [0, 0, 255])
    assert rgb[1, 1].tolist() == [255, 0, 0] and rgb[3, 3].tolist() == [0, 0, 255]
    assert rgb[0, 0].tolist() == [128, 128, 255] and mask[0, 0] == 255 and mask[3, 3] == 0


def test_bad_calyx_labels_and_view_indices_fail_before_blender(sample_berry_dir, tmp_path):
    import shutil

    from straw3d.berries.asset import load_berry

    copy = tmp_path / "ycb_012"
    shutil.copytree(sample_berry_dir, copy)
    np.save(copy / "calyx_faces.npy", np.array([0, 10**7]))
    with pytest.raises(BerryError, match="ycb_012.*calyx face indices"):
        render_berry(load_berry(copy, verify_hash=False), RenderConfig(), seed=1)
    with pytest.raises(ValueError, match="view indices"):
        render_berry(sample_berry_dir, RenderConfig(), seed=1, view_indices=[84])


def test_depth_member_matches_mask_and_keypoint_depth(rendered_calyx, rendered_plain):
    r = rendered_calyx
    for s, v in zip(r.samples, r.views):
        assert s.depth is not None and s.depth.dtype == np.float32 and s.depth.shape == (256, 256)
        assert np.all(s.depth[s.mask == 0] == 0)
        inner = cv2.erode(s.mask, np.ones((3, 3), np.uint8)) > 0
        assert np.all(s.depth[inner] > 0)
        u, vv, vis = s.meta["keypoints"]["tip"]
        if vis:  # the visible tip's pixel shows the surface at (about) the tip's depth
            z_tip = (v.camera.R @ r.asset.tip + v.camera.t)[2]
            assert s.depth[int(round(vv)), int(round(u))] == pytest.approx(z_tip, abs=0.003)
    assert all(s.depth is None for s in rendered_plain.samples)  # write_depth off: no member


def test_device_gpu_without_a_gpu_fails_naming_the_berry(sample_berry_dir):
    # Skipped only where Cycles itself finds a GPU device (the probe asks it, backend by backend,
    # as select_device does): a render node such as /dev/dri/renderD128 alone is no Cycles GPU.
    found = run_blender_script("blender_scripts.probe", {}, timeout_s=120)["gpu_devices"]
    if found:
        pytest.skip(f"Cycles found a GPU ({found}): 'gpu' would succeed")
    with pytest.raises(BerryError, match="ycb_012.*no GPU"):
        render_berry(sample_berry_dir, RenderConfig.from_dict({"samples": 1}), seed=1, device="gpu",
                     view_indices=[0])


def test_same_seed_renders_identical_pixels_whatever_the_subset_or_order(rendered_plain, sample_berry_dir):
    """Cycles' seed comes from each view's seed: a view renders the same wherever it falls in a job
    (resumed runs and parallel executors render arbitrary subsets)."""
    r = rendered_plain
    again = render_berry(sample_berry_dir, r.config, RENDER_TEST_SEED, view_indices=[83, 12])
    by_index = {s.meta["view_index"]: s for s in r.samples}
    for s in again:
        first = by_index[s.meta["view_index"]]
        assert np.array_equal(s.rgb, first.rgb) and np.array_equal(s.mask, first.mask)
        assert s.meta == first.meta
