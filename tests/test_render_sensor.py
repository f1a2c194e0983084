"""The camera after the render (``render.sensor``) and detector-like crops (``render.crop_jitter``),
issue 22: each effect in numpy, the seeded draws, the config, and one tiny real render.

Mutants each check was seen to fail on (named in each test's docstring): JPEG skipped; the window
grown back bicubic instead of the importer's bilinear; the window resampled with a corner (not
pixel-centre) mapping; defocus sigma ignored; the motion angle ignored; the shot noise ignored;
gamma applied as 1 / gamma; the noise drawn from NumPy's global random state; a degenerate range
not drawn (later draws shift); the crop jitter drawn from the view's main stream (the lighting
moves); the shift scaled by the jittered side; a sensor field declared without its check;
``to_dict`` keeping a default ``sensor``; ``annotate`` applying the sensor to the mask; verify's
background check skipped for every sample.
"""

import dataclasses

import cv2
import numpy as np
import pytest
from test_render_transfer_switches import DEFAULT_PLAN_SHA256, _asset, _plan_hash

from straw3d.config_file import apply_sets
from straw3d.dataset.importers.crop import CropWindow, cut_rgb, resize_square
from straw3d.errors import InputError
from straw3d.render.config import CropJitterConfig, RenderConfig, SensorConfig
from straw3d.render.plan import plan_views
from straw3d.render.sensor import apply_sensor, draw_sensor, jpeg, motion_kernel

SIZE = 256


def _neutral(**kw) -> dict:
    """Sensor parameters that change nothing (window = the crop, no blur, noise, JPEG or gain)."""
    p = {"window_px": SIZE, "defocus_sigma_px": 0.0, "motion_length_px": 0.0, "motion_angle_deg": 0.0,
         "noise_std": 0.0, "shot_noise": 0.0, "jpeg_quality": None, "white_balance": [1.0, 1.0, 1.0],
         "exposure_gain": 1.0, "gamma": 1.0, "noise_seed": 5}
    return p | kw


def _picture(seed=0) -> np.ndarray:
    """A sharp 256 px test picture: a textured red disc with specks on black (a rendered berry's kind)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    disc = (xx - 128.0) ** 2 / 90 ** 2 + (yy - 120.0) ** 2 / 110 ** 2 <= 1
    img = np.zeros((SIZE, SIZE, 3), np.uint8)
    tex = np.clip(150 + 60 * rng.standard_normal((SIZE, SIZE)), 0, 255)
    img[..., 0] = np.where(disc, tex, 0)
    img[..., 1] = np.where(disc, tex * 0.25, 0)
    img[..., 2] = np.where(disc & (rng.random((SIZE, SIZE)) < 0.03), 230, np.where(disc, 30, 0))
    return img


def _lap_var(rgb) -> float:
    return float(cv2.Laplacian(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var())


# ---- each effect ---------------------------------------------------------------------------------
def test_neutral_parameters_change_nothing():
    img = _picture()
    assert np.array_equal(apply_sensor(img, _neutral()), img)
    assert np.array_equal(apply_sensor(img, _neutral(window_px=4 * SIZE)), img)  # a window above the crop


def test_jpeg_changes_pixels_and_quality_matters():
    """Mutant: ``jpeg_quality`` skipped (the picture comes back unchanged)."""
    img = _picture()
    low, high = apply_sensor(img, _neutral(jpeg_quality=20)), apply_sensor(img, _neutral(jpeg_quality=95))
    assert not np.array_equal(low, img) and not np.array_equal(high, img)
    err = lambda x: float(np.abs(x.astype(int) - img).mean())  # noqa: E731
    assert err(low) > err(high) > 0
    assert np.array_equal(jpeg(img, 20), low)


def test_the_window_is_resampled_exactly_as_the_importer_resamples_a_photo_window():
    """A crop with only the window drawn is the render shrunk to the window and grown back by the
    importer's own crop code (``cut_rgb`` of that window), byte for byte; it is much softer.
    Mutant: the window grown back bicubic (``INTER_CUBIC``), not bilinear like the importer."""
    img = _picture()
    for n in (58, 89, 115):
        out = apply_sensor(img, _neutral(window_px=n))
        photo = resize_square(img, n)  # the photo's coarser pixels
        assert np.array_equal(out, cut_rgb(photo, CropWindow(0, 0, n, SIZE), (0, 0, 0)))
        assert _lap_var(out) < 0.25 * _lap_var(img)
    assert _lap_var(apply_sensor(img, _neutral(window_px=58))) < _lap_var(apply_sensor(img, _neutral(window_px=115)))


def test_the_window_keeps_the_crop_frame():
    """A blob's centroid stays where it was (< 0.05 px): the key points need no change.
    Mutant: the window resampled with a corner mapping (``warpAffine`` by n / 256 without the
    half-pixel shift), which moves it by about (256 / n - 1) / 2 px."""
    yy, xx = np.mgrid[0:SIZE, 0:SIZE].astype(float)
    u0, v0 = 100.3, 150.7
    spot = 255 * np.exp(-((xx - u0) ** 2 + (yy - v0) ** 2) / (2 * 7.0 ** 2))
    img = np.repeat(np.round(spot)[..., None], 3, axis=2).astype(np.uint8)
    for n in (58, 89, 115):
        g = apply_sensor(img, _neutral(window_px=n))[..., 0].astype(float)
        assert abs((g * xx).sum() / g.sum() - u0) < 0.05 and abs((g * yy).sum() / g.sum() - v0) < 0.05


def test_defocus_lowers_the_laplacian_variance_with_sigma():
    """Mutant: ``defocus_sigma_px`` ignored."""
    img = _picture()
    v = [_lap_var(apply_sensor(img, _neutral(defocus_sigma_px=s))) for s in (0.0, 0.5, 1.0, 2.0)]
    assert v[0] > v[1] > v[2] > v[3] and v[3] < 0.2 * v[0]


def test_motion_blur_spreads_along_its_angle():
    """An impulse becomes a line of the drawn length along the drawn angle.
    Mutant: the angle ignored (every line along +u)."""
    k = motion_kernel(6.0, 0.0)
    assert k.dtype == np.float32 and abs(float(k.sum()) - 1) < 1e-6 and k.shape == (7, 7)
    img = np.zeros((SIZE, SIZE, 3), np.uint8)
    img[128, 128] = 255
    for angle, axis in ((0.0, 1), (90.0, 0)):
        out = apply_sensor(img, _neutral(motion_length_px=6.0, motion_angle_deg=angle))[..., 0].astype(float)
        along = out.sum(axis=1 - axis)  # profile along the expected axis
        across = out.sum(axis=axis)
        spread = lambda p: np.sqrt((p * (np.arange(SIZE) - 128) ** 2).sum() / p.sum())  # noqa: E731
        assert spread(along) > 1.4 and spread(across) < 0.3  # a 6 px box has sd 6 / sqrt(12) = 1.73
    diag = apply_sensor(img, _neutral(motion_length_px=6.0, motion_angle_deg=45.0))[..., 0]
    assert diag[130, 130] > 0 and diag[128, 131] == 0


def test_noise_is_read_plus_shot_noise():
    """On a flat grey the noise's standard deviation is sqrt(read^2 + shot^2 x) (8-bit levels).
    Mutant: the shot noise ignored."""
    flat = np.full((SIZE, SIZE, 3), 128, np.uint8)
    x = 128 / 255
    for read, shot in ((3.0, 0.0), (0.0, 8.0), (2.0, 6.0)):
        out = apply_sensor(flat, _neutral(noise_std=read, shot_noise=shot)).astype(float)
        assert out.std() == pytest.approx(np.sqrt(read ** 2 + shot ** 2 * x), rel=0.05)
        assert abs(out.mean() - 128) < 0.1


def test_exposure_white_balance_and_gamma():
    """out = (x * exposure * wb_c) ** gamma on 0..1 values. Mutant: gamma applied as 1 / gamma."""
    flat = np.full((SIZE, SIZE, 3), 128, np.uint8)
    p = _neutral(exposure_gain=1.2, white_balance=[1.1, 1.0, 0.8], gamma=1.4)
    out = apply_sensor(flat, p)[0, 0].astype(float)
    want = [255 * (128 / 255 * 1.2 * w) ** 1.4 for w in (1.1, 1.0, 0.8)]
    assert np.abs(out - want).max() <= 0.5


# ---- the draws ----------------------------------------------------------------------------------
def test_draws_are_seeded_ranged_and_recorded_in_full():
    """Same seed: the same draws and the same bytes, whatever NumPy's global random state and
    OpenCV's thread count; other view seeds: other draws.
    Mutant: the noise drawn from ``np.random`` (the global state)."""
    cfg = SensorConfig(enabled=True)
    p = draw_sensor(cfg, 1234)
    assert p == draw_sensor(cfg, 1234)
    assert cfg.window_px[0] <= p["window_px"] <= cfg.window_px[1] and isinstance(p["window_px"], int)
    assert cfg.jpeg_quality[0] <= p["jpeg_quality"] <= cfg.jpeg_quality[1]
    assert all(cfg.white_balance[0] <= w <= cfg.white_balance[1] for w in p["white_balance"])
    img = _picture()
    np.random.seed(0)
    a = apply_sensor(img, p)
    np.random.seed(1)
    threads = cv2.getNumThreads()
    try:
        cv2.setNumThreads(1)
        b = apply_sensor(img, p)
    finally:
        cv2.setNumThreads(threads)
    assert a.tobytes() == b.tobytes() and not np.array_equal(a, img)
    others = [draw_sensor(cfg, s) for s in range(20)]
    assert len({(d["window_px"], d["defocus_sigma_px"], d["noise_seed"]) for d in others}) == 20
    assert len({d["noise_seed"] for d in others}) == 20


def test_a_range_changed_leaves_the_other_draws_alone():
    """Every range is drawn in a fixed order, degenerate or not. Mutant: a range with lo == hi not
    drawn (the later draws shift)."""
    base = draw_sensor(SensorConfig(enabled=True), 99)
    fixed = draw_sensor(SensorConfig(enabled=True, defocus_sigma_px=[0.0, 0.0], jpeg_quality=[90, 90]), 99)
    assert fixed["defocus_sigma_px"] == 0.0 and fixed["jpeg_quality"] == 90
    for k in base:
        if k not in ("defocus_sigma_px", "jpeg_quality"):
            assert fixed[k] == base[k], k
    assert draw_sensor(SensorConfig(enabled=True, jpeg=False), 99)["jpeg_quality"] is None


# ---- the config ---------------------------------------------------------------------------------
def test_defaults_leave_the_config_dict_and_the_plan_as_they_were(tmp_path):
    """Mutant: ``to_dict`` keeping a default ``sensor`` (every existing build key would change)."""
    d = RenderConfig().to_dict()
    assert "sensor" not in d and "crop_jitter" not in d
    off = RenderConfig.from_dict({"sensor": {"enabled": False}, "crop_jitter": {"enabled": False}})
    assert off.to_dict() == d
    on = RenderConfig.from_dict({"sensor": {"enabled": True}, "crop_jitter": {"enabled": True, "shift": 0.1}})
    assert on.to_dict()["sensor"] == dataclasses.asdict(SensorConfig(enabled=True))
    assert RenderConfig.from_dict(on.to_dict()) == on
    asset, v = _asset(tmp_path)
    views = plan_views(asset, off, 1234, vertices=v)
    assert _plan_hash(views) == DEFAULT_PLAN_SHA256
    assert all(x.sensor is None and x.crop_jitter is None for x in views)


def test_set_turns_the_sensor_on():
    doc = apply_sets({"render": {"samples": 2}}, ["render.sensor.enabled=true", "render.sensor.window_px=[70, 90]"])
    cfg = RenderConfig.from_dict(doc["render"])
    assert cfg.sensor.enabled and cfg.sensor.window_px == [70, 90] and cfg.sensor.jpeg


@pytest.mark.parametrize("section, field", [
    ({"sensor": {"window_px": [120, 60]}}, "render.sensor.window_px"),
    ({"sensor": {"window_px": [1, 60]}}, "render.sensor.window_px"),
    ({"sensor": {"jpeg_quality": [0, 90]}}, "render.sensor.jpeg_quality"),
    ({"sensor": {"defocus_sigma_px": [-1, 1]}}, "render.sensor.defocus_sigma_px"),
    ({"sensor": {"noise_std": 3}}, "render.sensor.noise_std"),
    ({"sensor": {"enabled": "yes"}}, "render.sensor.enabled"),
    ({"sensor": {"gamma": [0.0, 1.0]}}, "render.sensor.gamma"),
    ({"sensor": {"blur": 1}}, "render.sensor.blur"),
    ({"crop_jitter": {"scale": [0.0, 1.0]}}, "render.crop_jitter.scale"),
    ({"crop_jitter": {"shift": 2.0}}, "render.crop_jitter.shift"),
])
def test_config_errors_name_the_field(section, field):
    """Mutant: a sensor field declared as a plain default (no range): its bad value is accepted."""
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        RenderConfig.from_dict(section)


# ---- crop jitter in the plan ----------------------------------------------------------------------
def test_crop_jitter_moves_only_the_crop(tmp_path):
    """The jittered box is the true one scaled by ``scale`` about its centre moved by ``shift`` x the
    true side; pose, lighting and seeds are untouched and K is the crop of the jittered box.
    Mutants: the jitter drawn from the view's main stream (the lighting changes); the shift scaled
    by the jittered side."""
    asset, v = _asset(tmp_path)
    base = plan_views(asset, RenderConfig(), 7, vertices=v)
    cfg = RenderConfig.from_dict({"crop_jitter": {"enabled": True, "scale": [0.8, 1.2], "shift": 0.1}})
    jit = plan_views(asset, cfg, 7, vertices=v)
    scales = []
    for b, j in zip(base, jit):
        assert (b.seed, b.lighting, b.angles_deg) == (j.seed, j.lighting, j.angles_deg)
        assert np.array_equal(b.camera.R, j.camera.R) and np.array_equal(b.camera.t, j.camera.t)
        s, (du, dv) = j.crop_jitter["scale"], j.crop_jitter["shift"]
        assert 0.8 <= s <= 1.2 and abs(du) <= 0.1 and abs(dv) <= 0.1
        bl, bt, bs = b.crop_full_px
        jl, jt, js = j.crop_full_px
        assert js == pytest.approx(bs * s)
        assert jl + js / 2 == pytest.approx(bl + bs / 2 + du * bs)
        assert jt + js / 2 == pytest.approx(bt + bs / 2 + dv * bs)
        full = b.camera.K  # K of the true box; the jittered box's K follows from it
        a = bs / js
        assert j.camera.K[0, 0] == pytest.approx(full[0, 0] * a)
        assert j.camera.K[0, 2] == pytest.approx((full[0, 2] + 0.5 - (jl - bl) * SIZE / bs) * a - 0.5)
        scales.append(s)
    assert len(set(scales)) == len(scales)
    assert [x.crop_jitter for x in plan_views(asset, cfg, 7, vertices=v)] == [x.crop_jitter for x in jit]


# ---- annotate -------------------------------------------------------------------------------------
def _mesh(v):
    import trimesh

    from straw3d.berries.render_mesh import RenderMesh

    m = trimesh.creation.icosphere(subdivisions=3)
    return RenderMesh(vertices=v, faces=np.asarray(m.faces, np.int64), uv=np.zeros((len(v), 2)),
                      texture=np.zeros((4, 4, 3), np.uint8), path=None)


def test_annotate_applies_the_sensor_to_the_picture_only(tmp_path):
    """Default config: no ``sensor`` in the json and the composited bytes; with the sensor the
    picture changes, the mask and key points do not, and the json records the draws.
    Mutant: the sensor applied to the mask too."""
    from straw3d.render.views import annotate, composite

    asset, v = _asset(tmp_path)
    rmesh = _mesh(v)
    rgba = np.zeros((SIZE, SIZE, 4), np.float32)
    rgba[..., :3] = _picture()[..., :3] / 255.0
    rgba[..., 3] = (_picture()[..., 0] > 0).astype(np.float32)
    plain_cfg, sensor_cfg = RenderConfig(), RenderConfig.from_dict({"sensor": {"enabled": True}})
    plain_view = plan_views(asset, plain_cfg, 3, vertices=v)[5]
    sensor_view = plan_views(asset, sensor_cfg, 3, vertices=v)[5]
    plain = annotate(asset, rmesh, plain_view, rgba, plain_cfg)
    rgb, mask = composite(rgba, plain_cfg.background)
    assert "sensor" not in plain.meta and "crop_jitter" not in plain.meta
    assert plain.rgb.tobytes() == rgb.tobytes() and plain.mask.tobytes() == mask.tobytes()
    seen = annotate(asset, rmesh, sensor_view, rgba, sensor_cfg)
    assert seen.meta["sensor"] == sensor_view.sensor == draw_sensor(sensor_cfg.sensor, sensor_view.seed)
    assert np.array_equal(seen.rgb, apply_sensor(rgb, sensor_view.sensor)) and not np.array_equal(seen.rgb, rgb)
    assert np.array_equal(seen.mask, mask)
    assert seen.meta["keypoints"] == plain.meta["keypoints"] and seen.meta["K"] == plain.meta["K"]


# ---- one tiny real render ---------------------------------------------------------------------------
@pytest.mark.blender
def test_rendered_views_with_sensor_and_crop_jitter_verify(sample_berry_dir):
    """Two real Cycles views with crop jitter and the sensor: each passes the dataset checks (key
    points projected from the 3D key points with the stored, jittered camera), the json records both,
    the picture is softer and differs from the sensor-less annotation of the same render while the
    mask is the same. Mutant: verify's background check skipped for every sample (the sensor-less
    sample with a background pixel changed is not flagged)."""
    from straw3d.berries.asset import load_berry
    from straw3d.berries.render_mesh import load_render_mesh
    from straw3d.dataset.verify import check_sample
    from straw3d.render.views import annotate, render_views

    cfg = RenderConfig.from_dict({"samples": 2, "device": "cpu", "texture_max_px": 256, "threads": 2,
                                  "crop_jitter": {"enabled": True, "scale": [0.85, 1.2], "shift": 0.08},
                                  "sensor": {"enabled": True}})
    asset = load_berry(sample_berry_dir)
    rmesh = load_render_mesh(asset.mesh_path)
    views = [plan_views(asset, cfg, 11, vertices=rmesh.vertices)[i] for i in (0, 40)]
    rgba, _ = render_views(rmesh, views, cfg, device="cpu", holdout_faces=asset.calyx_face_indices())
    for view, img in zip(views, rgba):
        s = annotate(asset, rmesh, view, img, cfg)
        assert check_sample(s, asset.keypoints_3d) == []
        assert s.meta["crop_jitter"] == view.crop_jitter and s.meta["sensor"] == view.sensor
        clean = annotate(asset, rmesh, dataclasses.replace(view, sensor=None), img, cfg)
        assert "sensor" not in clean.meta and check_sample(clean, asset.keypoints_3d) == []
        assert np.array_equal(s.mask, clean.mask) and s.meta["keypoints"] == clean.meta["keypoints"]
        assert _lap_var(s.rgb) < 0.25 * _lap_var(clean.rgb)
        r, c = np.argwhere(clean.mask == 0)[0]
        clean.rgb[r, c] = 7  # without ``sensor`` the background check still applies
        assert any("outside the mask are not the background" in p for p in check_sample(clean, asset.keypoints_3d))
        bad = dict(s.meta, sensor={"window_px": 1})
        assert any(p.startswith("sensor ") for p in check_sample(dataclasses.replace(s, meta=bad), asset.keypoints_3d))


def test_sharpen_is_an_unsharp_mask_drawn_last():
    """``sharpen`` 0 (or absent, as in records written before it) changes nothing; above 0 the
    picture gets sharper with the amount; its draw comes after every other, so turning it on moves
    none of them. Mutant: sharpening applied after the JPEG (the bytes differ from the mask-then-JPEG
    order), or drawn first (the window changes)."""
    img = _picture()
    base = _neutral()
    assert np.array_equal(apply_sensor(img, base | {"sharpen": 0.0}), apply_sensor(img, base))
    soft = _neutral(window_px=89)
    v = [_lap_var(apply_sensor(img, soft | {"sharpen": a})) for a in (0.0, 1.0, 2.0)]
    assert v[0] < v[1] < v[2] and v[2] > 2 * v[0]
    # What it does at the photo window: x + a (x - G1(x)), before the JPEG.
    n = min(int(soft["window_px"]), SIZE)
    x = resize_square(img, n).astype(np.float32) / 255.0
    x = x + np.float32(1.5) * (x - cv2.GaussianBlur(x, (0, 0), 1.0, sigmaY=1.0, borderType=cv2.BORDER_REFLECT_101))
    want = resize_square(jpeg(np.clip(np.round(x * 255.0), 0, 255).astype(np.uint8), 90), SIZE)
    assert np.array_equal(apply_sensor(img, soft | {"sharpen": 1.5, "jpeg_quality": 90}), want)
    off, on = draw_sensor(SensorConfig(enabled=True), 7), draw_sensor(SensorConfig(enabled=True, sharpen=[1.0, 3.0]), 7)
    assert off["sharpen"] == 0.0 and 1.0 <= on["sharpen"] <= 3.0
    assert {k: x for k, x in on.items() if k != "sharpen"} == {k: x for k, x in off.items() if k != "sharpen"}
