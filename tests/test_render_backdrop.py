"""render.backdrop (issue 22): the picture behind the berry, drawn per view from the view seed, and
the berry's own gloss reaching the worker. No Blender: the composited picture is checked on a
synthetic RGBA render, the worker's material on its settings."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from test_render_sensor import _mesh, _picture
from test_render_transfer_switches import DEFAULT_PLAN_SHA256, _asset, _plan_hash

from straw3d.config_file import apply_sets
from straw3d.dataset.verify import check_backdrop, check_sample
from straw3d.errors import InputError
from straw3d.render.backdrop import backdrop_image, draw_backdrop, photo_files
from straw3d.render.config import BackdropConfig, RenderConfig
from straw3d.render.plan import plan_views

SIZE = 256


def _rgba():
    pic = _picture()
    rgba = np.zeros((SIZE, SIZE, 4), np.float32)
    rgba[..., :3] = pic / 255.0
    rgba[..., 3] = (pic[..., 0] > 0).astype(np.float32)
    return rgba


def test_default_is_the_flat_colour_and_leaves_config_and_plan_alone(tmp_path):
    """Mutant: ``to_dict`` keeping the default backdrop (every existing build key would change)."""
    assert "backdrop" not in RenderConfig().to_dict()
    assert RenderConfig.from_dict({"backdrop": {"mode": "none"}}).to_dict() == RenderConfig().to_dict()
    asset, v = _asset(tmp_path)
    views = plan_views(asset, RenderConfig(), 1234, vertices=v)
    assert _plan_hash(views) == DEFAULT_PLAN_SHA256 and all(x.backdrop is None for x in views)
    on = RenderConfig.from_dict(apply_sets({}, ["render.backdrop.mode=procedural"])["render"])
    assert on.to_dict()["backdrop"]["mode"] == "procedural"
    # Turning the backdrop on moves no other draw of the views (its own seed stream).
    views_on = plan_views(asset, on, 1234, vertices=v)
    assert _plan_hash(views_on) == DEFAULT_PLAN_SHA256


def test_procedural_draws_are_seeded_recorded_and_rebuilt_from_the_record():
    cfg = BackdropConfig(mode="procedural", leaves=[2, 6], stems=[0, 2], berries=[1, 2], blur_px=[2.0, 3.0])
    recs = [draw_backdrop(cfg, s) for s in range(40)]
    assert recs[3] == draw_backdrop(cfg, 3)  # seeded
    assert len({r["seed"] for r in recs}) == 40
    assert all(2 <= r["leaves"] <= 6 and 0 <= r["stems"] <= 2 and 1 <= r["berries"] <= 2 and 2 <= r["blur_px"] <= 3
               for r in recs)
    assert all(check_backdrop(r) == [] for r in recs)
    a, b = backdrop_image(recs[0], SIZE), backdrop_image(dict(recs[0]), SIZE)
    assert a.shape == (SIZE, SIZE, 3) and a.dtype == np.uint8 and np.array_equal(a, b)
    assert not np.array_equal(a, backdrop_image(recs[1], SIZE))
    # Not flat: a greenhouse's texture (the flat colour has none), and softer with more blur.
    grey = lambda im: cv2.cvtColor(im, cv2.COLOR_RGB2GRAY).astype(np.float64)  # noqa: E731
    assert grey(a).std() > 5.0
    sharp, soft = dict(recs[0], blur_px=0.5), dict(recs[0], blur_px=8.0)
    lap = lambda im: float(cv2.Laplacian(grey(im), cv2.CV_64F).var())  # noqa: E731
    assert lap(backdrop_image(soft, SIZE)) < 0.2 * lap(backdrop_image(sharp, SIZE))
    # A neighbour berry is red and lies at the crop's edge, not over the middle.
    one = dict(recs[0], leaves=0, stems=0, berries=1, blur_px=0.0)
    none = dict(one, berries=0)
    diff = np.any(backdrop_image(one, SIZE) != backdrop_image(none, SIZE), axis=-1)
    assert diff.mean() > 0.02 and not diff[SIZE // 2 - 8:SIZE // 2 + 8, SIZE // 2 - 8:SIZE // 2 + 8].all()
    red = backdrop_image(one, SIZE)[diff].astype(int)
    assert np.median(red[:, 0] - red[:, 1]) > 40


def test_annotate_composites_the_backdrop_behind_the_berry_only(tmp_path):
    """Outside the mask the sample's picture is exactly the view's backdrop, inside it is the render;
    the mask and key points are the flat-colour sample's. Mutant: composite over the flat colour
    (the backdrop recorded but not drawn)."""
    from straw3d.render.views import annotate, composite

    asset, v = _asset(tmp_path)
    rmesh, rgba = _mesh(v), _rgba()
    plain_cfg = RenderConfig()
    cfg = RenderConfig.from_dict({"backdrop": {"mode": "procedural"}})
    plain = annotate(asset, rmesh, plan_views(asset, plain_cfg, 3, vertices=v)[5], rgba, plain_cfg)
    view = plan_views(asset, cfg, 3, vertices=v)[5]
    s = annotate(asset, rmesh, view, rgba, cfg)
    assert s.meta["backdrop"] == view.backdrop == draw_backdrop(cfg.backdrop, view.seed)
    behind = backdrop_image(view.backdrop, SIZE)
    out = s.mask == 0
    assert out.any() and np.array_equal(s.rgb[out], behind[out])
    full = rgba[..., 3] == 1.0
    assert np.array_equal(s.rgb[full], plain.rgb[full])
    assert np.array_equal(s.mask, plain.mask) and s.meta["keypoints"] == plain.meta["keypoints"]
    assert "backdrop" not in plain.meta
    assert np.array_equal(composite(rgba, behind)[0], s.rgb)
    assert check_sample(s) == []  # a backdrop sample passes the dataset checks
    bad = dict(s.meta, backdrop=dict(s.meta["backdrop"], leaves=-1))
    assert any(p.startswith("backdrop ") for p in check_sample(dataclasses.replace(s, meta=bad)))


def test_photos_come_from_the_users_folder(tmp_path):
    folder = tmp_path / "backgrounds"
    cfg = RenderConfig.from_dict({"backdrop": {"mode": "photos", "folder": str(folder), "photo_scale": [0.5, 0.5]}})
    with pytest.raises(InputError, match="render.backdrop.folder"):
        photo_files(folder)
    folder.mkdir()
    with pytest.raises(InputError, match="no .*photo"):
        photo_files(folder)
    rng = np.random.default_rng(0)
    for name in ("b.png", "a.jpg"):
        cv2.imwrite(str(folder / name), rng.integers(0, 256, (300, 400, 3), dtype=np.uint8))
    (folder / "notes.txt").write_text("not a photo")
    assert [p.name for p in photo_files(folder)] == ["a.jpg", "b.png"]
    recs = [draw_backdrop(cfg.backdrop, s, photo_files(folder)) for s in range(30)]
    assert {r["file"] for r in recs} == {"a.jpg", "b.png"} and all(check_backdrop(r) == [] for r in recs)
    r = dict(recs[0], position=[0.0, 0.0], mirror=False, blur_px=0.0)
    img = backdrop_image(r, 150, folder)
    src = cv2.cvtColor(cv2.imread(str(folder / r["file"])), cv2.COLOR_BGR2RGB)
    assert np.array_equal(img, src[:150, :150])  # the window 0.5 x 300 px at (0, 0), no resampling
    mirrored = backdrop_image(dict(r, mirror=True), 150, folder)
    assert np.array_equal(mirrored, img[:, ::-1])
    asset, v = _asset(tmp_path)
    assert all(x.backdrop["kind"] == "photo" for x in plan_views(asset, cfg, 3, vertices=v))


def test_the_berrys_own_gloss_reaches_the_worker(tmp_path):
    """berry.yaml material.roughness/specular (synth-berries --roughness/--specular) override
    render.roughness for a principled skin. Mutant: render_views ignoring them (issue 22's gap)."""
    from straw3d.berries.asset import BerryAsset
    from straw3d.render.views import skin_material, surface_hints

    cfg = RenderConfig()
    glossy = BerryAsset(root=tmp_path, id="b", mesh="mesh.obj", keypoints_3d={}, material={"roughness": 0.6,
                                                                                            "specular": 0.3})
    plain = BerryAsset(root=tmp_path, id="c", mesh="mesh.obj", keypoints_3d={})
    assert skin_material(cfg, surface_hints(glossy)) == {"kind": "principled", "roughness": 0.6, "specular": 0.3}
    assert skin_material(cfg, surface_hints(plain)) == {"kind": "principled", "roughness": cfg.roughness}
    diffuse = RenderConfig.from_dict({"material": "diffuse"})
    assert skin_material(diffuse, surface_hints(glossy)) == {"kind": "diffuse", "roughness": cfg.roughness}
