"""The render choices that matter for synthetic -> real transfer, as config switches (issue 13):
lighting randomisation, background, texture resolution, calyx masking. Defaults must plan exactly
the views they always did, so existing shards re-render byte-identically.

Mutants each check was seen to fail on: ``background_random`` ignored (one colour for every view);
``lighting.randomise`` ignored (the sun strength is not the middle of its range).
"""

import hashlib
import json

import numpy as np
import pytest
import trimesh

from straw3d.berries.asset import BerryAsset
from straw3d.errors import InputError
from straw3d.render.config import RenderConfig
from straw3d.render.plan import plan_views

# sha256 of the default plan of the ellipsoid below at seed 1234 (values rounded to 1e-6), computed
# with the code before the switches existed (commit 0f522ef's straw3d/render, run from a worktree).
DEFAULT_PLAN_SHA256 = "eebaa1046ff8b7053805999bdf6efa89d49aa153938fa401182c1af52ff4f998"


def _asset(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(m.vertices) * [0.014, 0.02, 0.014]
    asset = BerryAsset(root=tmp_path, id="ellipsoid_a", mesh="mesh.obj",
                       keypoints_3d={"top": np.array([0.0, 0.02, 0.0]), "tip": np.array([0.0, -0.02, 0.0])})
    return asset, v


def _rounded(x):
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in sorted(x.items())}
    if isinstance(x, (list, tuple)):
        return [_rounded(v) for v in x]
    if isinstance(x, float):
        return round(x, 6)
    return x


def _plan_hash(views) -> str:
    # The keys of the render job's views before PinholeCamera (the pinned hash predates it).
    doc = [_rounded({"view_index": v.view_index, "K": v.camera.K.tolist(), "R_obj2cam": v.camera.R.tolist(),
                     "t_obj2cam": v.camera.t.tolist(), "image_size": v.camera.width, "lighting": v.lighting,
                     "seed": v.seed, "crop": list(v.crop_full_px)}) for v in views]
    return hashlib.sha256(json.dumps(doc).encode()).hexdigest()


def test_defaults_plan_the_same_views_as_before(tmp_path):
    asset, v = _asset(tmp_path)
    views = plan_views(asset, RenderConfig(), 1234, vertices=v)
    assert _plan_hash(views) == DEFAULT_PLAN_SHA256
    explicit = RenderConfig.from_dict({"background_random": False, "lighting": {"randomise": True}})
    assert _plan_hash(plan_views(asset, explicit, 1234, vertices=v)) == DEFAULT_PLAN_SHA256
    assert all(x.background == [0, 0, 0] for x in views)
    # The views section (issue 22) at its default: the same grid, and no ``view`` record in a sample.
    grid = RenderConfig.from_dict({"views": {"mode": "grid"}, "theta": {"start": 0.0, "stop": 90.0}})
    assert grid.to_dict() == RenderConfig().to_dict()
    assert _plan_hash(plan_views(asset, grid, 1234, vertices=v)) == DEFAULT_PLAN_SHA256
    assert all(x.view is None for x in views)


def test_fixed_lighting_and_random_background_change_only_themselves(tmp_path):
    asset, v = _asset(tmp_path)
    base = plan_views(asset, RenderConfig(), 7, vertices=v)
    fixed = plan_views(asset, RenderConfig.from_dict({"lighting": {"randomise": False}}), 7, vertices=v)
    L = RenderConfig().lighting
    for b, f in zip(base, fixed):
        assert (b.yaw_deg, b.phi_deg, b.theta_deg) == (f.yaw_deg, f.phi_deg, f.theta_deg)
        assert f.lighting["sun_elevation_deg"] == pytest.approx(np.mean(L.sun_elevation_deg))
        assert f.lighting["sun_strength"] == pytest.approx(np.mean(L.sun_strength))
    assert len({b.lighting["sun_strength"] for b in base}) == len(base)  # randomised: all different
    rand = plan_views(asset, RenderConfig.from_dict({"background_random": True}), 7, vertices=v)
    assert [r.lighting for r in rand] == [b.lighting for b in base]
    assert [r.yaw_deg for r in rand] == [b.yaw_deg for b in base]
    colours = {tuple(r.background) for r in rand}
    assert len(colours) > len(rand) // 2 and all(0 <= c <= 255 for col in colours for c in col)
    again = plan_views(asset, RenderConfig.from_dict({"background_random": True}), 7, vertices=v)
    assert [r.background for r in again] == [r.background for r in rand]  # seeded


@pytest.mark.parametrize("section, field", [({"background_random": 1}, "render.background_random"),
                                            ({"lighting": {"randomise": "no"}}, "render.lighting.randomise")])
def test_switches_are_checked(section, field):
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        RenderConfig.from_dict(section)


@pytest.mark.blender
def test_rendered_random_background_is_recorded_and_verifies(sample_berry_dir):
    """Two real Cycles views with a random background and fixed light: every pixel outside the
    mask is the view's own recorded colour, and each sample passes the dataset checks."""
    from straw3d.berries.asset import load_berry
    from straw3d.dataset.verify import check_sample
    from straw3d.render.views import render_berry

    cfg = RenderConfig.from_dict({"samples": 2, "device": "cpu", "background_random": True, "texture_max_px": 256,
                                  "lighting": {"randomise": False}})
    samples = render_berry(sample_berry_dir, cfg, 3, view_indices=[0, 40])
    kp3d = load_berry(sample_berry_dir).keypoints_3d
    assert samples[0].meta["background"] != samples[1].meta["background"]
    assert samples[0].meta["lighting"]["sun_strength"] == samples[1].meta["lighting"]["sun_strength"]
    for s in samples:
        assert check_sample(s, kp3d) == []
        assert (s.rgb[s.mask == 0] == s.meta["background"]).all()
