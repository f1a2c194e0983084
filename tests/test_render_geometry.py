"""Render stage, the pure-numpy side: config checks, the view plan, lighting, ray casts, depth.

Field views and the calyx side (issue 22), mutants each test below was seen to fail on (tried
once, reverted): the elevation's sign flipped in ``rotation_from_field_view`` (the camera below the
berry for a positive elevation); the field draws from the dataset seed instead of the view seed;
``roll`` applied the other way (phi = 180 - roll); the sample's ``view`` record written for default
plans; verify without the field-camera check (a changed elevation passes) or without the
theta-sign check.
"""

import numpy as np
import pytest
import trimesh
import yaml

from straw3d.berries.asset import BerryAsset
from straw3d.errors import InputError
from straw3d.geometry.camera import project
from straw3d import seeds
from straw3d.geometry.rotations import (angles_from_rotation, phi_from_keypoints, rotation_from_angles,
                                       rotation_from_field_view, wrap_deg)
from straw3d.render.config import RenderConfig
from straw3d.render.lighting import blackbody_rgb, sun_direction_cam
from straw3d.render.plan import plan_views
from straw3d.render.raster import depth_map
from straw3d.render.visibility import first_hits, keypoint_visibility


def ellipsoid_asset(tmp_path, a=0.012, b=0.02):
    """An ellipsoid berry in the berry frame: axis along y, top at +b, tip at -b."""
    m = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(m.vertices) * [a, b, a]
    asset = BerryAsset(root=tmp_path, id="ell", mesh="mesh.obj",
                       keypoints_3d={"top": np.array([0.0, b, 0.0]), "tip": np.array([0.0, -b, 0.0])})
    return asset, v, np.asarray(m.faces)


# ---- config ---------------------------------------------------------------------------------

def test_config_defaults_match_the_paper_grid():
    c = RenderConfig()
    assert (c.image_size, c.theta.start, c.theta.stop, c.theta.num, c.n_phi) == (256, 0.0, 90.0, 12, 7)
    assert c.n_views == 84 and c.background == [0, 0, 0] and c.mask_calyx is True
    assert RenderConfig.from_dict(c.to_dict()) == c


@pytest.mark.parametrize("section, field", [
    ({"samples": 0}, "render.samples"),
    ({"image_size": 8}, "render.image_size"),
    ({"theta": {"stop": 120}}, "render.theta.stop"),
    ({"theta": {"start": 50, "stop": 40}}, "render.theta.stop"),
    ({"camera": {"distance_m": -1}}, "render.camera.distance_m"),
    ({"background": [0, 0, 300]}, "render.background"),
    ({"device": "tpu"}, "render.device"),
    ({"lighting": {"sun_strength": [5, 1]}}, "render.lighting.sun_strength"),
    ({"denoise": "yes"}, "render.denoise"),
    ({"sampels": 16}, "render.sampels"),
    ({"theta": {"start": -100}}, "render.theta.start"),
    ({"views": {"mode": "orbit"}}, "render.views.mode"),
    ({"views": {"elevation_deg": [10, -10]}}, "render.views.elevation_deg"),
    ({"views": {"elevation_deg": [-95, 0]}}, "render.views.elevation_deg"),
    ({"views": {"roll_deg": [-200, 0]}}, "render.views.roll_deg"),
    ({"views": {"count": 0}}, "render.views.count"),
    ({"views": {"tilt_deg": [0, 5]}}, "render.views.tilt_deg"),
])
def test_config_out_of_range_names_file_and_field(tmp_path, section, field):
    path = tmp_path / "straw3d.yaml"
    path.write_text(yaml.safe_dump({"seed": 1, "render": section}))
    with pytest.raises(InputError) as e:
        RenderConfig.from_yaml(path)
    assert e.value.field == field
    assert str(path) in str(e.value) and field in str(e.value)


def test_config_from_repo_yaml_reads_render_section():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "configs" / "straw3d.yaml"
    doc = yaml.safe_load(path.read_text())
    assert isinstance(doc["seed"], int)
    assert RenderConfig.from_yaml(path) == RenderConfig.from_dict(doc["render"])


# ---- the plan -------------------------------------------------------------------------------

def test_plan_grid_angles_and_cameras(tmp_path):
    asset, v, _ = ellipsoid_asset(tmp_path)
    cfg = RenderConfig()
    views = plan_views(asset, cfg, seed=3, vertices=v)
    assert len(views) == 84 and [x.view_index for x in views] == list(range(84))
    thetas = np.array([x.theta_deg for x in views]).reshape(12, 7)
    assert np.allclose(thetas, np.linspace(0, 90, 12)[:, None])
    assert np.any(np.isclose(np.linspace(0, 90, 12), 49.0909, atol=1e-3))
    phis = np.array([x.phi_deg for x in views]).reshape(12, 7)
    assert np.allclose(phis, phis[0])  # the same 7 in-plane angles at every theta
    gaps = np.diff(np.sort(phis[0]))
    assert np.allclose(gaps, 360 / 7) and np.all((phis >= -180) & (phis < 180))
    target = (asset.top + asset.tip) / 2
    for x in views:
        assert np.allclose(x.camera.R, rotation_from_angles(x.phi_deg, x.theta_deg, x.yaw_deg))
        assert np.allclose(x.camera.R @ target + x.camera.t, [0, 0, 0.30])
        assert np.allclose(x.direction_cam, x.camera.R @ [0, -1, 0])
        # The square crop holds the whole projected mesh, with the margin, at 256 px.
        uv, _ = project(x.camera.K, x.camera.R, x.camera.t, v)
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        assert lo.min() > -0.5 and hi.max() < 255.5
        assert max(hi - lo) == pytest.approx(256 / (1 + 2 * cfg.crop_margin), rel=1e-6)
        assert x.camera.K[0, 0] == x.camera.K[1, 1]


def test_phi_from_exact_keypoints_equals_planned_phi(tmp_path):
    asset, v, _ = ellipsoid_asset(tmp_path)
    for x in plan_views(asset, RenderConfig(), seed=11, vertices=v):
        if x.theta_deg > 89.9:  # tip at the camera: phi undefined
            continue
        uv, _ = project(x.camera.K, x.camera.R, x.camera.t, np.stack([asset.top, asset.tip]))
        assert abs(wrap_deg(phi_from_keypoints(uv[0], uv[1]) - x.phi_deg)) < 1e-6
        phi, theta, yaw = angles_from_rotation(x.camera.R)
        assert np.allclose([phi, theta, yaw], [x.phi_deg, x.theta_deg, x.yaw_deg], atol=1e-6)


def test_plan_is_deterministic_per_seed_and_differs_between_seeds(tmp_path):
    asset, v, _ = ellipsoid_asset(tmp_path)
    cfg = RenderConfig()
    a = plan_views(asset, cfg, seed=5, vertices=v)
    b = plan_views(asset, cfg, seed=5, vertices=v)
    c = plan_views(asset, cfg, seed=6, vertices=v)
    key = lambda vs: [(x.seed, x.phi_deg, x.yaw_deg, x.camera.K.tobytes(), x.lighting["sun_strength"])  # noqa: E731
                      for x in vs]
    assert key(a) == key(b)
    assert a[0].phi_deg != c[0].phi_deg and all(x.yaw_deg != y.yaw_deg for x, y in zip(a, c))
    assert len({x.seed for x in a}) == 84  # every view its own recorded seed


def test_lighting_in_configured_ranges_and_consistent_frames(tmp_path):
    asset, v, _ = ellipsoid_asset(tmp_path)
    cfg = RenderConfig()
    L = cfg.lighting
    for x in plan_views(asset, cfg, seed=9, vertices=v):
        li = x.lighting
        assert L.sun_elevation_deg[0] <= li["sun_elevation_deg"] <= L.sun_elevation_deg[1]
        assert L.sun_temperature_k[0] <= li["sun_temperature_k"] <= L.sun_temperature_k[1]
        assert L.sky_strength[0] <= li["sky_strength"] <= L.sky_strength[1]
        assert np.allclose(x.camera.R @ li["sun_direction_obj"], li["sun_direction_cam"])
        assert li["sun_direction_cam"][1] < 0  # from above (image-up is -y)


def test_sun_direction_and_blackbody_colour():
    assert np.allclose(sun_direction_cam(0, 0), [0, 0, -1])  # from behind the camera
    assert np.allclose(sun_direction_cam(90, 0), [0, -1, 0])  # from image-up
    assert np.allclose(sun_direction_cam(0, 90), [1, 0, 0])  # from the camera's right
    warm, white, cold = blackbody_rgb(3000), blackbody_rgb(6600), blackbody_rgb(12000)
    assert warm[0] == 1.0 and warm[2] < 0.3  # warm: red-dominated
    assert np.allclose(white, 1.0, atol=0.03)
    assert cold[2] == 1.0 and cold[0] < 0.8


# ---- visibility and depth -------------------------------------------------------------------

def test_ray_cast_hits_sphere_at_known_distance():
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.02)
    d = first_hits(np.array([0, 0, -0.3]), np.array([[0, 0, 1.0], [0, 1.0, 0]]), m.vertices, m.faces)
    assert d[0] == pytest.approx(0.28, abs=2e-4) and np.isinf(d[1])


def test_keypoint_visibility_near_side_visible_far_side_hidden(tmp_path):
    asset, v, f = ellipsoid_asset(tmp_path)
    R = rotation_from_angles(0.0, 60.0, 0.0)  # tip tilted towards the camera, top away
    t = np.array([0, 0, 0.3])
    vis = keypoint_visibility(np.stack([asset.top, asset.tip]), R, t, v, f, tolerance_m=0.001)
    assert vis.tolist() == [False, True]
    vis0 = keypoint_visibility(np.stack([asset.top, asset.tip]), rotation_from_angles(0, 0, 0), t, v, f, 0.001)
    assert vis0.tolist() == [True, True]  # side view: both ends on the silhouette


def test_depth_map_matches_ray_cast(tmp_path):
    asset, v, f = ellipsoid_asset(tmp_path)
    x = plan_views(asset, RenderConfig(), seed=1, vertices=v)[30]
    depth = depth_map(x.camera.K, x.camera.R, x.camera.t, v, f, 256)
    assert (depth > 0).mean() > 0.2
    centre = -x.camera.R.T @ x.camera.t
    Kinv = np.linalg.inv(x.camera.K)
    rng = np.random.default_rng(0)
    ys, xs = np.nonzero(depth > 0)
    for i in rng.choice(len(xs), 20, replace=False):
        ray_cam = Kinv @ [xs[i], ys[i], 1.0]
        ray = x.camera.R.T @ (ray_cam / np.linalg.norm(ray_cam))
        dist = first_hits(centre, ray[None], v, f)[0]
        assert depth[ys[i], xs[i]] == pytest.approx(dist * (ray_cam / np.linalg.norm(ray_cam))[2], abs=1e-6)


# ---- field views and the calyx side (issue 22) ------------------------------------------------

FIELD = {"mode": "field", "count": 40, "elevation_deg": [-30.0, 30.0], "roll_deg": [-10.0, 10.0]}


def test_views_section_is_grid_by_default_and_leaves_the_config_dict_as_before():
    default = RenderConfig().to_dict()
    assert "views" not in default and RenderConfig().views.mode == "grid" and RenderConfig().n_views == 84
    assert RenderConfig.from_dict({"views": {"mode": "grid"}}).to_dict() == default
    field = RenderConfig.from_dict({"views": FIELD})
    assert field.n_views == 40 and field.to_dict()["views"]["mode"] == "field"
    assert RenderConfig.from_dict(field.to_dict()) == field  # round trip
    assert RenderConfig.from_dict({"theta": {"start": -90.0}}).theta.start == -90.0


def test_field_views_are_a_level_camera_around_a_hanging_berry(tmp_path):
    """Each view's drawn elevation, azimuth and roll (from the view seed's own stream) make a
    camera that is above the berry by sin(elevation) of its distance, sees it hang tip down in the
    image turned by the roll (phi = 180 + roll), and tilted away (theta = -elevation) when above."""
    asset, v, _ = ellipsoid_asset(tmp_path)
    cfg = RenderConfig.from_dict({"views": FIELD})
    views = plan_views(asset, cfg, seed=3, vertices=v)
    assert len(views) == 40 and [x.view_index for x in views] == list(range(40))
    target = (asset.top + asset.tip) / 2
    drawn = np.array([[x.view[k] for k in ("elevation_deg", "azimuth_deg", "roll_deg")] for x in views])
    assert drawn[:, 0].min() >= -30 and drawn[:, 0].max() <= 30 and np.ptp(drawn[:, 0]) > 40
    assert np.abs(drawn[:, 2]).max() <= 10 and np.ptp(drawn[:, 1]) > 180
    for x, (el, az, roll) in zip(views, drawn):
        g = seeds.rng(x.seed, "field")  # the view seed's own stream, in this order
        assert [g.uniform(-30, 30), g.uniform(-180, 180), g.uniform(-10, 10)] == [el, az, roll]
        assert x.view["mode"] == "field" and x.seed == seeds.derive_seed(3, "render", asset.id, x.view_index)
        c = x.camera.centre - target  # independent of the angles: where the camera is
        assert c[1] / np.linalg.norm(c) == pytest.approx(np.sin(np.radians(el)), abs=1e-9)
        assert np.degrees(np.arctan2(c[0], c[2])) == pytest.approx(az, abs=1e-6)
        assert np.allclose(x.camera.R @ target + x.camera.t, [0, 0, 0.30])
        np.testing.assert_allclose(x.camera.R, rotation_from_field_view(el, az, roll), atol=1e-12)
        np.testing.assert_allclose(x.camera.R, rotation_from_angles(x.phi_deg, x.theta_deg, x.yaw_deg), atol=1e-12)
        assert x.theta_deg == pytest.approx(-el, abs=1e-9)
        assert x.view["theta_sign"] == (-1 if el > 0 else 1) and x.view["theta_folded_deg"] == abs(x.theta_deg)
        uv, z = x.camera.project(np.stack([asset.top, asset.tip]))
        assert abs(wrap_deg(phi_from_keypoints(uv[0], uv[1]) - (180.0 + roll))) < 1e-6  # tip down, rolled
        assert abs(wrap_deg(x.phi_deg - (180.0 + roll))) < 1e-9
        assert (z[0] < z[1]) == (el > 0)  # from above the top is nearer than the tip
    again = plan_views(asset, cfg, seed=3, vertices=v)
    assert [(x.seed, x.view, x.lighting) for x in again] == [(x.seed, x.view, x.lighting) for x in views]
    other = plan_views(asset, cfg, seed=4, vertices=v)
    assert all(a.view["elevation_deg"] != b.view["elevation_deg"] for a, b in zip(views, other))


def test_a_theta_grid_reaching_the_calyx_side_records_the_sign_and_the_folded_theta(tmp_path):
    asset, v, _ = ellipsoid_asset(tmp_path)
    cfg = RenderConfig.from_dict({"theta": {"start": -90.0, "stop": 90.0, "num": 5}, "n_phi": 3})
    views = plan_views(asset, cfg, seed=5, vertices=v)
    axis = (asset.top - asset.tip) / np.linalg.norm(asset.top - asset.tip)
    assert [x.theta_deg for x in views[::3]] == [-90.0, -45.0, 0.0, 45.0, 90.0]
    assert [x.view for x in views[::3]] == [{"mode": "grid", "theta_sign": s, "theta_folded_deg": f}
                                            for s, f in ((-1, 90.0), (-1, 45.0), (1, 0.0), (1, 45.0), (1, 90.0))]
    for x in views:
        assert np.allclose(angles_from_rotation(x.camera.R)[1], x.theta_deg)
        # theta < 0: the camera is on the calyx side of the top's plane (it sees the top end on).
        assert (((x.camera.centre - asset.top) @ axis) > 0) == (x.theta_deg < -10)
    # The default grid records nothing: its samples keep their bytes.
    assert all(x.view is None for x in plan_views(asset, RenderConfig(), seed=5, vertices=v))


def _silhouette_samples(asset, v, f, cfg, seed):
    """Samples made by the render stage's own annotation from a z-buffer silhouette (no Blender)."""
    from straw3d.render.views import annotate

    mesh = type("M", (), {"vertices": v, "faces": f})
    out = []
    for x in plan_views(asset, cfg, seed, vertices=v):
        rgba = np.zeros((x.camera.width, x.camera.width, 4), np.float32)
        rgba[depth_map(x.camera.K, x.camera.R, x.camera.t, v, f, x.camera.width) > 0] = [0.8, 0.1, 0.1, 1.0]
        out.append(annotate(asset, mesh, x, rgba, cfg))
    return out


def test_verify_accepts_calyx_side_samples_and_flags_a_wrong_view_record(tmp_path):
    import copy

    from straw3d.dataset.verify import check_sample

    asset, v, f = ellipsoid_asset(tmp_path)
    cfg = RenderConfig.from_dict({"views": {**FIELD, "count": 6}, "image_size": 64})
    samples = _silhouette_samples(asset, v, f, cfg, seed=8)
    kp3d = asset.keypoints_3d
    assert any(s.meta["angles_deg"]["theta"] < 0 for s in samples)
    for s in samples:
        assert check_sample(s, kp3d) == [], s.key
        assert s.meta["view"]["mode"] == "field"
    calyx = next(s for s in samples if s.meta["angles_deg"]["theta"] < 0)
    grid = _silhouette_samples(asset, v, f, RenderConfig.from_dict({"image_size": 64, "theta": {"num": 2},
                                                                      "n_phi": 1}), seed=8)
    assert all("view" not in s.meta and check_sample(s, kp3d) == [] for s in grid)

    def changed(edit):
        s = copy.deepcopy(calyx)
        edit(s.meta)
        return check_sample(s, kp3d)

    assert any("not the field camera" in p for p in changed(lambda m: m["view"].update(elevation_deg=-m["view"][
        "elevation_deg"])))
    assert any("theta_sign" in p for p in changed(lambda m: m["view"].update(theta_sign=1)))
    assert any("theta_folded_deg" in p for p in changed(lambda m: m["view"].update(theta_folded_deg=0.0)))
    assert any("outside [0, 90]" in p for p in changed(lambda m: m.pop("view")))  # no record: tip side only
