"""The scene around the berry and its occlusion labels (issue 16): config, geometry, ray-cast
statuses, the independent per-pixel check against real Blender renders with and without the
occluders, and `verify` flagging each kind of corrupted label.

Mutants each check was seen to fail on (tried once each, reverted):
- key point statuses ignoring the occluders (``annotate_scene`` ray-casting against no scene):
  the per-pixel test (the tip behind a leaf changes pixel but is called visible);
- the worker's visible-mask pass without holdouts (occluders add alpha): the per-pixel test;
- verify without the amodal-contains-visible check; with 1 - |amodal| / |visible| as the fraction;
  without the flag/status consistency check; without the key-point-on-mask check; without the
  occluded_by check: each fails the corruption test;
- leaves placed without sliding in front of the berry: the draws test (a blade inside the fruit);
- ``occluded_by`` naming the last occluder hit (or the first listed) instead of the nearest:
  test_occluded_by_names_the_nearest_of_two_occluders_on_the_ray.
Default shards stay byte-identical: tests/test_render_transfer_switches.py pins the default plan.
"""

import copy
import json

import cv2
import numpy as np
import pytest
import trimesh

from fixtures.render import RENDER_TEST_SEED
from straw3d.berries.asset import BerryAsset
from straw3d.dataset.verify import check_sample
from straw3d.errors import InputError
from straw3d.geometry.rotations import rotation_from_angles
from straw3d.render import scene as sc
from straw3d.render.config import RenderConfig
from straw3d.render.plan import plan_views


def _ellipsoid(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(m.vertices) * [0.014, 0.02, 0.014]
    asset = BerryAsset(root=tmp_path / "ellipsoid_a", id="ellipsoid_a", mesh="mesh.obj",
                       keypoints_3d={"top": np.array([0.0, 0.02, 0.0]), "tip": np.array([0.0, -0.02, 0.0])})
    return asset, v, np.asarray(m.faces)


SCENE = {"enabled": True, "peduncle": {"enabled": True}, "leaves": {"count": [1, 2]}, "neighbours": {"count": [0, 0]},
         "occluded_fraction": [0.15, 0.5]}


# ---- config -----------------------------------------------------------------------------------

def test_scene_is_off_by_default_and_leaves_the_config_dict_as_before():
    default = RenderConfig().to_dict()
    assert "scene" not in default and RenderConfig().scene.enabled is False
    assert RenderConfig.from_dict({"scene": {"enabled": False}}).to_dict() == default
    on = RenderConfig.from_dict({"scene": SCENE}).to_dict()
    assert on["scene"]["enabled"] is True and RenderConfig.from_dict(on).to_dict() == on  # round trip


@pytest.mark.parametrize("section, field", [
    ({"leaves": {"count": [2, 1]}}, "render.scene.leaves.count"),
    ({"leaves": {"count": [0.5, 1]}}, "render.scene.leaves.count"),
    ({"occluded_fraction": [0.2, 1.5]}, "render.scene.occluded_fraction"),
    ({"peduncle": {"enabled": "yes"}}, "render.scene.peduncle.enabled"),
    ({"neighbours": {"colour": 1}}, "render.scene.neighbours.colour"),
    ({"max_tries": 0}, "render.scene.max_tries"),
])
def test_scene_config_errors_name_the_field(section, field):
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        RenderConfig.from_dict({"scene": section})


# ---- geometry and draws (numpy) ----------------------------------------------------------------

def test_peduncle_leaves_the_top_along_the_axis_with_its_seeded_bend():
    cfg = RenderConfig.from_dict({"scene": SCENE})
    top = np.array([0.001, 0.02, -0.002])
    p = sc.peduncle(5, "b", top, cfg)
    rings = p.mesh.vertices[:-1].reshape(sc.TUBE_SEGMENTS + 1, sc.TUBE_SIDES, 3).mean(axis=1)  # centre line
    np.testing.assert_allclose(rings[0], top, atol=1e-12)
    t0 = rings[1] - rings[0]
    assert np.degrees(np.arccos(t0[1] / np.linalg.norm(t0))) < p.params["bend_deg"] / sc.TUBE_SEGMENTS + 1e-6
    t1 = rings[-1] - rings[-2]
    turn = np.degrees(np.arccos(np.dot(t0, t1) / np.linalg.norm(t0) / np.linalg.norm(t1)))
    # chords of an arc: first to last chord turn by (n - 1) / n of the total bend
    assert turn == pytest.approx(p.params["bend_deg"] * (sc.TUBE_SEGMENTS - 1) / sc.TUBE_SEGMENTS, rel=1e-6)
    arc = np.linalg.norm(np.diff(rings, axis=0), axis=1).sum()
    assert arc == pytest.approx(p.params["length_m"], rel=1e-3)  # chords of a <= 50 deg arc in 24 pieces
    lo, hi = cfg.scene.peduncle.bend_deg
    assert lo <= p.params["bend_deg"] <= hi and rings[-1][1] > top[1]
    assert np.min(np.linalg.norm(rings - p.picking_point, axis=1)) < arc / sc.TUBE_SEGMENTS
    again = sc.peduncle(5, "b", top, cfg)
    assert np.array_equal(again.mesh.vertices, p.mesh.vertices)
    assert not np.array_equal(sc.peduncle(6, "b", top, cfg).mesh.vertices, p.mesh.vertices)


def test_leaf_is_serrated_with_its_drawn_number_of_teeth():
    cfg = RenderConfig.from_dict({"scene": SCENE})
    v, f, uv, params = sc.leaf_mesh(np.random.default_rng(3), cfg)
    n = len(v) // 3
    half = v[n:2 * n, 1]  # one edge's half-widths along the midrib
    # A smooth blade has one widest point; each tooth adds one (those near the narrow ends are
    # swallowed by the outline's slope: measured teeth - 4 to teeth - 5 over seeds 0-5).
    peaks = int(((half[1:-1] > half[:-2]) & (half[1:-1] >= half[2:])).sum())
    assert params["teeth"] // 2 <= peaks <= params["teeth"]
    assert params["length_m"] == pytest.approx(np.ptp(v[:, 0]))
    assert f.max() < len(v) and uv.min() >= 0 and uv.max() <= 1
    assert np.array_equal(sc.leaf_mesh(np.random.default_rng(3), cfg)[0], v)


def test_scene_draws_are_seeded_and_reach_the_target_without_moving_the_crop(tmp_path):
    asset, v, f = _ellipsoid(tmp_path)
    cfg = RenderConfig.from_dict({"scene": SCENE, "theta": {"num": 3}, "n_phi": 3})
    views = plan_views(asset, cfg, 11, vertices=v)
    plain = plan_views(asset, RenderConfig.from_dict({"theta": {"num": 3}, "n_phi": 3}), 11, vertices=v)
    for a, b in zip(views, plain):  # the crop and camera come from the berry alone
        assert a.camera.to_dict() == b.camera.to_dict() and a.lighting == b.lighting
    mesh = type("M", (), {"vertices": v, "faces": f})
    p1, p2 = sc.plan_scene(asset, mesh, views, cfg, 11), sc.plan_scene(asset, mesh, views, cfg, 11)
    for a, b in zip(p1.views, p2.views):
        assert json.dumps(a.draws, default=str) == json.dumps(b.draws, default=str)
        assert [o.matrix.tolist() for o in a.occluders] == [o.matrix.tolist() for o in b.occluders]
    lo, hi = cfg.scene.occluded_fraction
    assert all(lo <= s.planned_fraction <= hi and s.within_target for s in p1.views)
    for view, s in zip(views, p1.views):  # every leaf wholly in front of the berry, never inside it
        z_near = (v @ view.camera.R.T + view.camera.t)[:, 2].min()
        for occ, draw in zip(s.occluders[1:], s.draws[1:]):
            leaf_v, _ = sc.placed(p1.meshes[occ.mesh], occ)
            z = (leaf_v @ view.camera.R.T + view.camera.t)[:, 2]
            assert z.max() <= z_near - draw["gap_m"] + 1e-9
    assert {o.kind for s in p1.views for o in s.occluders} == {"leaf", "peduncle"}
    # A target no draw can reach: the closest draw is kept and the sample says so.
    hard = RenderConfig.from_dict({"scene": {**SCENE, "occluded_fraction": [0.99, 1.0], "max_tries": 3},
                                   "theta": {"num": 1}, "n_phi": 1})
    s = sc.plan_scene(asset, mesh, plan_views(asset, hard, 11, vertices=v), hard, 11).views[0]
    assert s.tries == 3 and not s.within_target and s.planned_fraction < 0.99


def test_keypoint_status_from_ray_casts_names_the_occluder():
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    R, t = np.eye(3), np.array([0.0, 0.0, 0.3])  # camera on -z of the berry, looking at +z
    front, back, side = [0, 0, -0.02], [0, 0, 0.02], [0.02, 0, 0]
    leaf_v = np.array([[-0.01, -0.01, -0.05], [0.01, -0.01, -0.05], [0.01, 0.01, -0.05], [-0.01, 0.01, -0.05]])
    leaf_f = np.array([[0, 1, 2], [0, 2, 3]])
    pts = np.array([front, back, side])
    st = sc.keypoint_status(pts, R, t, m.vertices, m.faces, 1e-3, [])
    assert st == [("visible", None), ("self_occluded", None), ("visible", None)]
    st = sc.keypoint_status(pts, R, t, m.vertices, m.faces, 1e-3, [("peduncle", m.vertices * 0, m.faces),
                                                                       ("leaf", leaf_v, leaf_f)])
    assert st == [("occluded", "leaf"), ("self_occluded", None), ("visible", None)]
    # Faces a point lies inside (the picking point in its stem) are left out for that point only.
    st = sc.keypoint_status(pts, R, t, m.vertices, m.faces, 1e-3, [("leaf", leaf_v, leaf_f)], {0: {0: [0, 1]}})
    assert st[0] == ("visible", None)


def test_occluded_by_names_the_nearest_of_two_occluders_on_the_ray():
    """A leaf in front of a neighbouring berry in front of the key point (and the other way round):
    the label is the nearer one's kind, whichever comes first or last in the scene's list."""
    berry = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    R, t = np.eye(3), np.array([0.0, 0.0, 0.3])  # camera at z = -0.3 of the berry frame, looking at +z
    front = np.array([[0.0, 0.0, -0.02]])  # on the berry, facing the camera

    def leaf(z):  # a 2 cm square across the ray, at depth z
        return ("leaf", np.array([[-0.01, -0.01, z], [0.01, -0.01, z], [0.01, 0.01, z], [-0.01, 0.01, z]]),
                np.array([[0, 1, 2], [0, 2, 3]]))

    def neighbour(z):  # a 1 cm berry centred on the ray at depth z
        nb = trimesh.creation.icosphere(subdivisions=2, radius=0.01)
        return ("berry", np.asarray(nb.vertices) + [0.0, 0.0, z], np.asarray(nb.faces))

    for near, far, want in ((leaf(-0.15), neighbour(-0.07), "leaf"), (neighbour(-0.15), leaf(-0.07), "berry")):
        for geo in ([near, far], [far, near]):
            st = sc.keypoint_status(front, R, t, berry.vertices, berry.faces, 1e-3, geo)
            assert st == [("occluded", want)], ([g[0] for g in geo], st)


def test_on_the_theta_grid_no_camera_sees_the_top_through_its_stem(tmp_path):
    """Why ``occluded_by.top`` is never ``peduncle`` (docs/render.md, "Scene"): every planned camera
    (theta in [0, 90], aimed at the top-tip midpoint) is on the tip's side of the top's plane and
    the stem on the other, so no ray to the top crosses the stem. (Mutant seen failing: the stem
    grown along -y, into the fruit.)"""
    from straw3d.render.visibility import first_hits

    asset, v, f = _ellipsoid(tmp_path)
    cfg = RenderConfig.from_dict({"scene": {**SCENE, "peduncle": {"enabled": True, "bend_deg": [50.0, 50.0]}},
                                  "theta": {"start": 0.0, "stop": 90.0, "num": 12}, "n_phi": 7})
    axis = (asset.top - asset.tip) / np.linalg.norm(asset.top - asset.tip)
    stem = sc.peduncle(RENDER_TEST_SEED, asset.id, asset.top, cfg).mesh
    assert ((stem.vertices - asset.top) @ axis).min() > -1e-12  # the stem is above the top's plane
    for view in plan_views(asset, cfg, RENDER_TEST_SEED, vertices=v):
        c = view.camera.centre
        assert (c - asset.top) @ axis < 0, view.view_index  # the camera below it
        d = asset.top - c
        dist = np.linalg.norm(d)  # the ray goes on past the top, into the stem's far wall: hits beyond
        assert first_hits(c, d / dist, stem.vertices, stem.faces)[0] > dist, view.view_index


def test_from_the_calyx_side_the_stem_hides_the_top_even_within_the_tolerance(tmp_path):
    """Field cameras above a hanging berry (render.views, issue 22) look down at the calyx: the
    stem's wall crosses the ray to the top 0.9-1.1 mm before it, inside the 1.2 mm visibility
    tolerance of this 40 mm berry, while the fruit leaves the top in view. The label is
    ``occluded`` by ``peduncle`` (the tolerance is for the fruit surface the top sits in, not for
    occluders). Cameras below the berry never have the stem in front of the top. (Mutant seen
    failing: the tolerance applied to occluders too, ``hit < dist - tolerance``: ``visible``.)"""
    from straw3d.render.visibility import first_hits, keypoint_visibility

    asset, v, f = _ellipsoid(tmp_path)
    scene = {"enabled": True, "peduncle": {"enabled": True, "radius_m": [0.0009, 0.0009]}}
    tol = RenderConfig().visibility_tolerance * np.linalg.norm(asset.top - asset.tip)
    for elevation, above in (([10.0, 40.0], True), ([-40.0, -15.0], False)):
        cfg = RenderConfig.from_dict({"scene": scene, "views": {"mode": "field", "count": 6,
                                                                "elevation_deg": elevation}})
        stem = sc.peduncle(RENDER_TEST_SEED, asset.id, asset.top, cfg)
        geo = [("peduncle", stem.mesh.vertices, stem.mesh.faces)]
        for view in plan_views(asset, cfg, RENDER_TEST_SEED, vertices=v):
            R, t, c = view.camera.R, view.camera.t, view.camera.centre
            assert (view.theta_deg < 0) == above
            d = asset.top - c
            dist = np.linalg.norm(d)
            hit = first_hits(c, d / dist, stem.mesh.vertices, stem.mesh.faces)[0]
            status = sc.keypoint_status(asset.top[None], R, t, v, f, tol, geo)[0]
            if above:
                assert keypoint_visibility(asset.top[None], R, t, v, f, tol)[0], view.view_index  # fruit: in view
                assert dist - tol < hit < dist, (view.view_index, dist - hit)  # the stem just in front
                assert status == ("occluded", "peduncle"), view.view_index
            else:
                assert hit > dist and status[1] is None, view.view_index


# ---- real Blender: the independent per-pixel check ---------------------------------------------

def _band(mask):
    """Pixels within 1 px (8-neighbourhood) of the mask's edge."""
    k = np.ones((3, 3), np.uint8)
    m = mask.astype(np.uint8)
    return cv2.dilate(m, k).astype(bool) & ~cv2.erode(m, k).astype(bool)


@pytest.mark.blender
def test_occlusion_labels_match_the_pixels_the_occluders_change(rendered_scene):
    """Render the same views with and without the occluders: the pixels that differ inside the
    amodal mask are the occluded ones. Compared with the labelled visible mask, the occluded
    fraction and each top/tip status. (The picking point lies on the stem, itself an occluder, so
    its pixel always changes: its status is checked by the ray-cast test above only.)"""
    checked = {"visible": 0, "occluded": 0}
    for a, b in zip(rendered_scene.with_scene, rendered_scene.without):
        assert a.key == b.key and a.meta["seed"] == b.meta["seed"]
        amodal, visible = a.amodal > 0, a.mask > 0
        n = int(amodal.sum())
        # The amodal mask is the berry's own silhouette: the clean render's mask (the mask pass draws
        # the picture's 4 samples from the same seed: measured 0 px apart; 16 mask samples gave
        # <= 62 px = 0.22 %), bound 0.2 %.
        assert (amodal ^ (b.mask > 0)).sum() <= 0.002 * n, a.key
        changed = (np.abs(a.rgb.astype(int) - b.rgb.astype(int)).max(axis=2) > 0) & amodal
        occluded = amodal & ~visible
        assert occluded.sum() > 0.05 * n, a.key  # the scene does hide part of the berry
        # Away from the occluders' edges (the 1 px the pixel filter blurs) the two agree; measured
        # <= 2 disagreeing px per view outside that band (<= 5 with 16 mask samples), bound 30 px.
        assert ((changed ^ occluded) & ~_band(occluded)).sum() <= 30, a.key
        # measured |fraction from changed pixels - label| <= 0.0063 (the blurred edge band), bound 0.01
        assert abs(changed.sum() / n - a.meta["occluded_fraction"]) <= 0.01, a.key
        assert a.meta["occluded_fraction"] == pytest.approx(1 - visible.sum() / n)
        # Berry pixels within 1 px of both a changed and an unchanged berry pixel: an occluder's edge.
        k = np.ones((3, 3), np.uint8)
        near_edge = cv2.dilate(changed.astype(np.uint8), k).astype(bool) \
            & cv2.dilate((amodal & ~changed).astype(np.uint8), k).astype(bool)
        for name in ("top", "tip"):
            u, v, flag = a.meta["keypoints"][name]
            status = a.meta["keypoint_status"][name]
            px = int(round(v)), int(round(u))
            # Only key points on the labelled berry region and off the occluders' edges: the top in a
            # masked calyx sits under the stem's base, which is where it is (not what hides it).
            if not amodal[px] or near_edge[px] or status == "self_occluded":
                continue
            assert changed[px] == (status == "occluded"), (a.key, name, status)
            assert flag == (status == "visible")
            checked[status] += 1
    assert checked["visible"] >= 2 and checked["occluded"] >= 1, checked


@pytest.mark.blender
def test_rendered_calyx_side_views_show_the_stem_where_the_top_is_labelled_hidden(sample_berry_dir):
    """Two field views from above the YCB berry (render.views, issue 22), rendered with its stem
    and without (same seeds, occluders seen by camera rays only, calyx not masked): the samples
    verify, record their drawn elevation, azimuth and roll, have theta < 0, and the top -- which
    the fruit leaves in view -- is labelled ``occluded`` by ``peduncle`` exactly where its pixel
    shows the stem (it changes between the two renders). (Mutant seen failing: the tolerance
    applied to occluders: the top labelled ``visible``, which verify flags as off the visible mask.)"""
    from fixtures.render import SCENE_TEST_RENDER
    from straw3d.berries.asset import load_berry
    from straw3d.render.views import render_berry

    base = {**SCENE_TEST_RENDER, "mask_calyx": False,
            "views": {"mode": "field", "count": 2, "elevation_deg": [20.0, 35.0]}}
    scene = {"enabled": True, "peduncle": {"enabled": True}, "leaves": {"count": [0, 0]},
             "neighbours": {"count": [0, 0]}, "occluded_fraction": [0.0, 1.0], "occluder_lighting": False}
    with_stem = render_berry(sample_berry_dir, RenderConfig.from_dict({**base, "scene": scene}), RENDER_TEST_SEED)
    without = render_berry(sample_berry_dir, RenderConfig.from_dict(base), RENDER_TEST_SEED)
    kp3d = load_berry(sample_berry_dir).keypoints_3d
    for a, b in zip(with_stem, without):
        assert check_sample(a, kp3d) == [] and check_sample(b, kp3d) == [], a.key
        assert a.meta["view"] == b.meta["view"] and 20.0 <= a.meta["view"]["elevation_deg"] <= 35.0
        assert a.meta["angles_deg"]["theta"] < 0 and a.meta["view"]["theta_sign"] == -1
        assert b.meta["keypoints"]["top"][2] == 1  # the fruit leaves the top in view
        u, v, flag = a.meta["keypoints"]["top"]
        px = int(round(v)), int(round(u))
        assert np.abs(a.rgb[px].astype(int) - b.rgb[px].astype(int)).max() > 0, a.key  # the stem is there
        assert (a.meta["keypoint_status"]["top"], a.meta["occluded_by"]["top"], flag) == ("occluded", "peduncle", 0)


# ---- verify flags corrupted labels ------------------------------------------------------------

def _corrupt(sample, change):
    s = copy.deepcopy(sample)
    change(s)
    return s


@pytest.mark.blender
def test_verify_accepts_scene_samples_and_flags_each_corrupted_label(rendered_scene):
    kp3d = rendered_scene.asset.keypoints_3d
    for s in rendered_scene.with_scene:
        assert check_sample(s, kp3d) == [], s.key
    s = next(x for x in rendered_scene.with_scene if x.meta["keypoint_status"]["tip"] == "visible")
    o = next(x for x in rendered_scene.with_scene if x.meta["keypoint_status"]["tip"] == "occluded")

    def grow_visible(x):  # a visible pixel where the amodal mask has none
        ys, xs = np.nonzero(x.amodal == 0)
        x.mask[ys[0], xs[0]] = 255
        x.meta["occluded_fraction"] -= 1 / (x.amodal > 0).sum()

    def fraction(x):
        x.meta["occluded_fraction"] = x.meta["occluded_fraction"] + 0.05

    def flag(x):  # flagged visible while the status says a leaf hides it
        x.meta["keypoints"]["tip"][2] = 1

    def status(x):
        x.meta["keypoint_status"]["tip"] = "self_occluded"

    def by(x):
        x.meta["occluded_by"]["tip"] = "cloud"

    def off_mask(x):  # cut the visible mask away around a visible tip
        u, v, _ = x.meta["keypoints"]["tip"]
        cv2.circle(x.mask, (int(round(u)), int(round(v))), 4, 0, -1)
        x.meta["occluded_fraction"] = 1 - (x.mask > 0).sum() / (x.amodal > 0).sum()

    def no_amodal(x):
        x.amodal = None

    cases = [(s, grow_visible, "outside the amodal mask"), (s, fraction, "occluded_fraction"),
             (o, flag, "flagged visible but its status is occluded"), (s, status, "flagged visible but its status"),
             (o, by, "occluded_by.tip 'cloud'"), (s, off_mask, "px from the visible mask"),
             (s, no_amodal, "lacks its amodal mask")]
    for base, change, expect in cases:
        problems = check_sample(_corrupt(base, change), kp3d)
        assert any(expect in p for p in problems), (change.__name__, problems)


# ---- the shipped config, through the CLI ------------------------------------------------------

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_shipped_occluded_config_is_the_default_one_plus_its_scene():
    from straw3d.pipeline.config import BuildConfig

    default = BuildConfig.from_yaml(REPO / "configs" / "straw3d.yaml")
    occluded = BuildConfig.from_yaml(REPO / "configs" / "straw3d-occluded.yaml")
    d = occluded.render.to_dict()
    scene = d.pop("scene")
    assert d == default.render.to_dict() and occluded.seed == default.seed  # same berries, views, light
    assert scene["enabled"] and scene["peduncle"]["enabled"] and scene["leaves"]["count"][1] > 0
    assert scene["neighbours"]["count"][1] > 0 and occluded.out != default.out


@pytest.mark.blender
def test_occluded_config_builds_and_renders_a_verified_dataset(tmp_path, tiny_berries_src):
    """`straw3d build` and `straw3d render` with configs/straw3d-occluded.yaml (its render settings
    shrunk to the pipeline tests' tiny 2 x 2 views at 64 px) on two tiny berries: verified clean,
    with amodal masks, occlusion labels and the picking point."""
    import yaml
    from fixtures.pipeline import TINY_RENDER, copy_berries

    from straw3d.cli import main
    from straw3d.dataset.codec import AMODAL
    from straw3d.dataset.shards import iter_records, iter_shard
    from straw3d.dataset.verify import verify_dataset

    berries = copy_berries(tiny_berries_src, tmp_path / "berries", ids={"b0", "b1"})
    doc = yaml.safe_load((REPO / "configs" / "straw3d-occluded.yaml").read_text())
    doc["render"].update(TINY_RENDER)
    doc["render"]["scene"]["mask_samples"] = 4
    doc["build"].update(berries=str(berries), out=str(tmp_path / "built"), workers=1)
    config = tmp_path / "occluded.yaml"
    config.write_text(yaml.safe_dump(doc))
    assert main(["build", "--config", str(config)]) == 0
    assert main(["render", str(berries / "b0"), "--out", str(tmp_path / "rendered"), "--config", str(config),
                 "--views", "1,3"]) == 0
    for out, n in ((tmp_path / "built", 8), (tmp_path / "rendered", 2)):
        assert verify_dataset(out) == []
        shards = sorted((out / "shards").glob("*.tar"))
        records = [m for p in shards for _, m in iter_records(p)]
        assert len(records) == n and all(AMODAL in m for m in records)
        samples = [s for p in shards for s in iter_shard(p)]
        assert all(set(s.meta["keypoints"]) == {"top", "tip", "picking_point"} for s in samples)
        assert all(s.meta["keypoints"][k][2] == (s.meta["keypoint_status"][k] == "visible")
                   or s.meta["keypoint_status"][k] == "visible" for s in samples for k in s.meta["keypoints"])
        assert any(s.meta["occluded_fraction"] > 0.05 for s in samples)
        assert (out / "contact_sheets").is_dir()


def test_codec_stores_the_amodal_mask_only_when_there_is_one():
    from straw3d.dataset.codec import AMODAL, MEMBERS, decode_members, encode_sample
    from straw3d.dataset.sample import Sample, keypoint_status

    rgb = np.zeros((8, 8, 3), np.uint8)
    mask = np.zeros((8, 8), np.uint8)
    mask[2:5, 2:5] = 255
    amodal = mask.copy()
    amodal[2:7, 2:7] = 255
    meta = {"keypoints": {"top": [1.0, 1.0, 1], "tip": [3.0, 3.0, 0]}}
    plain = encode_sample(Sample("b__000", rgb, mask, meta))
    assert list(plain) == [m for m in MEMBERS if m in plain] and AMODAL not in plain  # as before issue 16
    members = encode_sample(Sample("b__000", rgb, mask, meta, amodal=amodal))
    assert list(members) == [m for m in MEMBERS if m in members] and AMODAL in members
    back = decode_members("b__000", members)
    assert np.array_equal(back.amodal, amodal) and np.array_equal(back.mask, mask)
    assert decode_members("b__000", plain).amodal is None
    assert keypoint_status(meta) == {"top": "visible", "tip": "self_occluded"}  # derived without a scene
    assert keypoint_status({**meta, "ground_truth": "keypoints_only"})["tip"] is None  # a photo: hidden by what?
    stored = {**meta, "keypoint_status": {"top": "visible", "tip": "occluded"}}
    assert keypoint_status(stored)["tip"] == "occluded"


def test_build_keys_scene_shards_on_the_neighbour_berries(tmp_path, tiny_berries_src):
    """A neighbour that changes changes every scene berry's render key; without a scene the key is
    what it always was (no new field)."""
    from fixtures.pipeline import TINY_RENDER, copy_berries

    from straw3d.berries.asset import load_berry, write_berry_yaml
    from straw3d.pipeline.build import _with_neighbours
    from straw3d.pipeline.config import BuildConfig

    berries = copy_berries(tiny_berries_src, tmp_path / "berries", ids={"b0", "b1"})
    build = {"berries": str(berries), "out": str(tmp_path / "o")}
    plain = BuildConfig.from_dict({"render": TINY_RENDER, "build": build})
    assert _with_neighbours(plain, plain.render.to_dict()) == plain.render.to_dict()
    cfg = BuildConfig.from_dict({"render": {**TINY_RENDER, "scene": {"enabled": True}}, "build": build})
    before = _with_neighbours(cfg, cfg.render.to_dict())
    assert before["scene"]["neighbours"]["folder"] == str(berries.resolve())
    changed = load_berry(berries / "b1")
    changed.cultivar = "Malling Centenary"
    write_berry_yaml(changed)
    after = _with_neighbours(cfg, cfg.render.to_dict())
    assert after["scene_neighbour_hashes"]["b1"] != before["scene_neighbour_hashes"]["b1"]
    assert after["scene_neighbour_hashes"]["b0"] == before["scene_neighbour_hashes"]["b0"]


# ---- COCO export and import of the occlusion labels ---------------------------------------------

@pytest.mark.blender
def test_coco_export_carries_the_occlusion_labels_and_imports_back(rendered_scene, tmp_path):
    """Scene samples -> export-coco -> import-annotations: the statuses become v flags (2 visible,
    1 hidden) and come back as the crops' visible flags; the picking point is the third key point
    and comes back in ``source.picking_point_px``; visible and amodal masks are ``segmentation`` and
    ``a_segm``; ``occlusion`` is the sample's labels. Without the extra fields the file imports as a
    plain COCO file. (Mutant seen failing: the export without the picking point.)"""
    from straw3d.cli import main
    from straw3d.dataset.coco import export_coco
    from straw3d.dataset.torch_data import iter_samples
    from straw3d.dataset.verify import verify_dataset
    from straw3d.dataset.writer import finalize_dataset, write_berry_shards

    samples = rendered_scene.with_scene
    asset = rendered_scene.asset
    root = tmp_path / "scene"
    infos = write_berry_shards(samples, root / "shards", asset.id)
    finalize_dataset(root, infos, [asset], {"render": rendered_scene.config.to_dict()}, {"dataset_seed": RENDER_TEST_SEED})
    ann_path = export_coco(root, tmp_path / "coco" / "annotations.json", progress=False)
    doc = json.loads(ann_path.read_text())
    (cat,) = doc["categories"]
    assert cat["keypoints"] == ["top", "tip", "picking_point"] and cat["skeleton"] == [[1, 2], [1, 3]]
    by_key = {s.key: s for s in samples}
    images = {im["id"]: im["file_name"].removesuffix(".png") for im in doc["images"]}
    flag = {"visible": 2, "self_occluded": 1, "occluded": 1}
    hidden = 0
    for ann in doc["annotations"]:
        s = by_key[images[ann["image_id"]]]
        for i, name in enumerate(cat["keypoints"]):
            u, v, _ = s.meta["keypoints"][name]
            inside = -0.5 <= u <= 255.5 and -0.5 <= v <= 255.5
            want = flag[s.meta["keypoint_status"][name]] if inside else 0
            assert ann["keypoints"][3 * i + 2] == want, (s.key, name)
            hidden += want == 1
        assert ann["area"] == (s.mask > 0).sum() and ann["a_area"] == (s.amodal > 0).sum() > ann["area"]
        assert ann["occlusion"] == {k: s.meta[k] for k in ("occluded_fraction", "keypoint_status", "occluded_by")}
    assert hidden >= 1  # the fixture has hidden key points (the tip behind a leaf in view 12)

    out = tmp_path / "imported"
    assert main(["import-annotations", str(ann_path), "--format", "coco", "--top", "top", "--tip", "tip",
                 "--out", str(out)]) == 0
    assert verify_dataset(out) == []
    back = list(iter_samples(out))
    assert len(back) == len(samples)
    n_pick = 0
    for b in back:
        s = by_key[b.meta["source"]["photo"].removesuffix(".png")]
        for name in ("top", "tip"):  # status -> v flag -> the crop's visible flag
            assert b.meta["keypoints"][name][2] == int(s.meta["keypoint_status"][name] == "visible"), (s.key, name)
        assert b.meta["source"]["occlusion"]["keypoint_status"] == s.meta["keypoint_status"]
        u, v, _ = s.meta["keypoints"]["picking_point"]
        if -0.5 <= u <= 255.5 and -0.5 <= v <= 255.5:
            assert b.meta["source"]["picking_point_px"] == pytest.approx(
                [u, v, int(s.meta["keypoint_status"]["picking_point"] == "visible")])
            n_pick += 1
        else:
            assert "picking_point_px" not in b.meta["source"]
    assert n_pick >= 1

    # The same file without the occlusion fields and the third key point: a plain COCO import.
    for ann in doc["annotations"]:
        for k in ("occlusion", "a_segm", "a_bbox", "a_area"):
            ann.pop(k)
        ann["keypoints"] = ann["keypoints"][:6]
    cat["keypoints"], cat["skeleton"] = cat["keypoints"][:2], [[1, 2]]
    ann_path.write_text(json.dumps(doc))
    plain = tmp_path / "plain"
    assert main(["import-annotations", str(ann_path), "--format", "coco", "--top", "top", "--tip", "tip",
                 "--out", str(plain)]) == 0
    again = list(iter_samples(plain))
    assert [a.meta["keypoints"] for a in again] == [b.meta["keypoints"] for b in back]
    assert not any({"occlusion", "picking_point_px"} & set(a.meta["source"]) for a in again)
