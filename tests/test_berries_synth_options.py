"""synth-berries --version 2 options (issue 22): the ripeness and shape mix, heart-shaped and wide
families, low-contrast achenes (dimples), the field skin and look, the skin's gloss.

Mutants each test was seen to fail on:
* parsing: an unknown name skipped instead of refused (``continue`` in ``parse_weights``);
* the mix: ``_pick`` drawing uniformly over the chosen names (ripe 100 of 200, bound 141..177), and
  the options not reaching ``sample_shape_v2`` (stages outside the mix drawn);
* default output: ``synth.options: null`` written for a berry without options, and the default
  family drawn with ``_pick`` over equal weights (other numbers from the generator): other vertex sums;
* dimples: ``achene_contrast`` recorded but not painted (seed contrast unchanged);
* heart and wide: either given the conic family's ranges (a blunter tip; longer than wide);
* rerun: ``_existing`` not comparing ``synth.options`` (a rerun with other options kept the berries);
* Blender: ``render_views.py`` not passing the material's ``specular`` (the two renders equal).
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import trimesh

from straw3d.berries.asset import load_berry
from straw3d.berries.skin_stats import synth_texture_stats
from straw3d.berries.synth import population_shapes, synth_berries
from straw3d.berries.synth_options import (FIELD_LOOK, RIPENESS_STAGES, SHAPE_FAMILIES, SynthOptions,
                                           synth_options)
from straw3d.cli import main
from straw3d.errors import InputError

# What berries written by the generator as it was before these options (commit b020abc) hold: a
# berry made without options must stay that berry, or existing datasets' berries would change.
# Compared as numbers, not as file hashes: the generator's sin/cos/exp go through numpy's SIMD
# kernels, whose last bit differs between CPUs (AVX-512 or not), and one flipped digit in the OBJ
# or one texel rounded the other way changes a hash. A changed draw moves these by far more than
# the bounds (an equal-weight family pick: vertex sums off by ~1e-2).
V1_SEED7 = {  # the synth_berries_dir fixture: synth_berries(2, seed=7, faces=2000, texture_px=256)
    "synth_s7_000": {"faces": 1920, "vertex_sum": [0.419211, 1.607575, -0.006291], "vertex_abs_sum": 31.392857,
                     "texture.png": [147.337, 189.71, 101.836]},
    "synth_s7_001": {"faces": 1832, "vertex_sum": [0.380318, -0.161316, 0.0004], "vertex_abs_sum": 27.076597,
                     "texture.png": [160.972, 48.808, 28.989]},
}
V2_SEED5 = {  # synth_berries(1, seed=5, faces=600, texture_px=64, version=2)
    "synth2_s5_000": {"faces": 606, "vertex_sum": [0.089108, 0.865348, -0.002503], "vertex_abs_sum": 6.513267,
                      "texture.png": [109.428, 163.203, 75.691], "normal.png": [127.927, 127.926, 254.792]},
}


def _stats(root) -> dict:
    """Face count, vertex sums (m) and mean texel of each image of a berry asset."""
    from PIL import Image

    m = trimesh.load(root / "mesh.obj", process=False, force="mesh")
    V = np.asarray(m.vertices)
    out = {"faces": len(m.faces), "vertex_sum": V.sum(0).tolist(), "vertex_abs_sum": float(np.abs(V).sum())}
    for name in ("texture.png", "normal.png"):
        if (root / name).exists():
            out[name] = np.asarray(Image.open(root / name).convert("RGB"), float).mean((0, 1)).tolist()
    return out


def _same_berry(root, ref) -> None:
    got = _stats(root)
    assert set(got) == set(ref) and got["faces"] == ref["faces"], (got, ref)
    # Vertices: written with 6 decimals, summed over <= 2000 vertices: 1e-5 m is ~10 last digits.
    np.testing.assert_allclose(got["vertex_sum"], ref["vertex_sum"], atol=1e-5)
    assert got["vertex_abs_sum"] == pytest.approx(ref["vertex_abs_sum"], abs=1e-5)
    for name in ("texture.png", "normal.png"):
        if name in ref:  # a texel may round the other way on another CPU: 0.02 of a level on the mean
            np.testing.assert_allclose(got[name], ref[name], atol=0.02)


def _files(asset) -> dict:
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(asset.root.iterdir())}


# ---- parsing -------------------------------------------------------------------------------------

@pytest.mark.parametrize("args, option, words", [
    (["--ripeness", "ripe=0.8,ripen=0.2"], "--ripeness", ["'ripen'", ", ".join(RIPENESS_STAGES)]),
    (["--shapes", "conic=1,hearts=1"], "--shapes", ["'hearts'", ", ".join(SHAPE_FAMILIES)]),
    (["--ripeness", "ripe=lots"], "--ripeness", ["not a number", "'lots'"]),
    (["--ripeness", "ripe=-1"], "--ripeness", [">= 0"]),
    (["--shapes", "heart=1,heart=2"], "--shapes", ["given twice"]),
    (["--ripeness", "ripe=0,dark=0"], "--ripeness", ["no ripeness stage has a positive weight"]),
    (["--achene-contrast", "1.5"], "--achene-contrast", ["[0, 1]"]),
    (["--roughness", "-0.1"], "--roughness", ["[0, 1]"]),
    # a choice is refused by the parser the declaration built (argparse's message, one line)
    (["--skin", "red"], "argument --skin", ["'red'", "'v2', 'field'"]),
    (["--look", "lab"], "argument --look", ["'lab'", "'field'"]),
])
def test_bad_options_are_refused_by_name(args, option, words, tmp_path, capsys):
    try:
        rc = main(["synth-berries", "1", "--out", str(tmp_path / "b"), "--version", "2", *args])
    except SystemExit as e:  # argparse's refusal
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err
    assert f"error: {option}: " in err and all(w in err for w in words), err
    assert not (tmp_path / "b").exists()  # refused before anything is written


def test_options_need_version_2_and_are_checked_in_python_and_in_the_config(tmp_path, capsys):
    assert main(["synth-berries", "1", "--out", str(tmp_path), "--ripeness", "ripe"]) == 2
    assert "--version: --ripeness need --version 2" in capsys.readouterr().err
    with pytest.raises(InputError, match="need version 2"):
        synth_berries(1, tmp_path, seed=0, options={"shapes": "wide"})
    with pytest.raises(InputError, match=r"field 'shapes': unknown shape family 'oval'; allowed: conic, "):
        synth_berries(1, tmp_path, seed=0, version=2, options={"shapes": {"oval": 1}})

    from straw3d.pipeline.config import BuildConfig

    doc = lambda syn: {"build": {"berries": "b", "out": "o", "synthetic": {"n": 2, "version": 2, **syn}}}  # noqa: E731
    cfg = BuildConfig.from_dict(doc({"ripeness": {"ripe": 4, "turning": 1}, "shapes": {"heart": 1}, "look": "field"}))
    assert cfg.synthetic.options() == synth_options("ripe=4,turning=1", "heart", look="field")
    assert cfg.synthetic.options().ripeness == {"turning": 0.2, "ripe": 0.8}
    with pytest.raises(InputError, match=r"cfg.yaml: field 'build.synthetic.ripeness.ripen': .*known: \['dark', "):
        BuildConfig.from_dict(doc({"ripeness": {"ripen": 1}}), source="cfg.yaml")
    with pytest.raises(InputError, match=r"field 'build.synthetic.achene_contrast': 2 is out of range"):
        BuildConfig.from_dict(doc({"achene_contrast": 2}), source="cfg.yaml")
    v1 = BuildConfig.from_dict({"build": {"berries": "b", "out": "o", "synthetic": {"ripeness": {"ripe": 1}}}})
    with pytest.raises(InputError, match=r"field 'build.synthetic.version'"):
        v1.synthetic.options()


# ---- the mix -------------------------------------------------------------------------------------

def _binomial_bounds(n: int, p: float, miss: float = 1e-4) -> tuple[int, int]:
    """Counts a Binomial(n, p) stays within with probability >= 1 - miss (two-sided)."""
    from scipy.stats import binom

    return int(binom.ppf(miss / 2, n, p)), int(binom.isf(miss / 2, n, p))


def test_the_mix_is_respected(tmp_path):
    n = 200
    ripeness, shapes = {"ripe": 0.8, "turning": 0.2}, {"conic": 1.0, "heart": 2.0, "wide": 1.0}
    drawn = population_shapes(n, 3, version=2, options={"ripeness": ripeness, "shapes": shapes})
    stages = [s.stage for s in drawn]
    families = [s.family for s in drawn]
    assert set(stages) <= set(ripeness) and set(families) <= set(shapes)  # zero weight: never drawn
    for counts, weights in ((stages, ripeness), (families, shapes)):
        total = sum(weights.values())
        for name, w in weights.items():
            lo, hi = _binomial_bounds(n, w / total)
            assert lo <= counts.count(name) <= hi, (name, counts.count(name), lo, hi)
    # What is drawn without meshing is what synth_berries makes.
    made = synth_berries(2, tmp_path, seed=3, faces=600, texture_px=64, version=2,
                         options={"ripeness": ripeness, "shapes": shapes})
    for a, s in zip(made, drawn):
        p = a.extra["synth"]["params"]
        assert (p["stage"], p["family"], p["length"]) == (s.stage, s.family, pytest.approx(s.length, rel=1e-5))
        assert a.ripeness == ("ripe" if s.stage == "ripe" else "unripe")
        assert a.extra["synth"]["options"]["ripeness"] == ripeness


# ---- default output unchanged --------------------------------------------------------------------

def test_default_output_is_unchanged(synth_berries_dir, tmp_path):
    for berry_id, ref in V1_SEED7.items():
        _same_berry(synth_berries_dir / berry_id, ref)
    written = []
    for options in (None, SynthOptions(), {}):
        (a,) = synth_berries(1, tmp_path / repr(options), seed=5, faces=600, texture_px=64, version=2,
                             options=options)
        assert a.id in V2_SEED5 and "options" not in a.extra["synth"], options
        _same_berry(a.root, V2_SEED5[a.id])
        written.append((_files(a), a.content_hash))
    assert written[0] == written[1] == written[2]  # no options, default options, {}: the same bytes


# ---- achenes as dimples, the field look ----------------------------------------------------------

def test_low_achene_contrast_makes_dimples_and_the_field_look_matches_the_scan(tmp_path):
    kw = dict(seed=2, faces=600, texture_px=256, version=2)
    dots = synth_berries(2, tmp_path / "dots", options={"ripeness": "ripe"}, **kw)
    dimples = synth_berries(2, tmp_path / "dimples", options={"ripeness": "ripe", "achene_contrast": 0.25}, **kw)
    for a, b in zip(dots, dimples):
        sa, sb = synth_texture_stats(a), synth_texture_stats(b)
        assert sa["seed_dE"] > 40 and sb["seed_dE"] < 0.35 * sa["seed_dE"], (sa, sb)  # seeds close to the skin
        assert abs(sb["pit_dL"]) < 0.35 * abs(sa["pit_dL"])
        # Only the achenes change: the skin's colour and the pits' relief (the normal map) stay.
        assert np.abs(np.subtract(sa["background_lab_mean"], sb["background_lab_mean"])).max() < 1.0
        assert _files(a)["normal.png"] == _files(b)["normal.png"]
        assert b.extra["synth"]["params"]["achene_contrast"] == 0.25
    # The field look: the YCB 012 scan's skin colour and seed contrast (docs/berry_asset.md, measured
    # at 0.136 mm texels: L*a*b* background 35.9, 54.6, 34.6, seeds dE 14.3, pits dL -3.2).
    field = synth_berries(2, tmp_path / "field", options={"look": "field"}, **kw)
    for a in field:
        s = synth_texture_stats(a)
        assert 7 < s["seed_dE"] < 21 and -5 < s["pit_dL"] < -1.5, s
        assert np.abs(np.subtract(s["background_lab_mean"], [35.9, 54.6, 34.6])).max() < 6, s
        assert a.material["roughness"] == FIELD_LOOK["roughness"] and a.material["specular"] == FIELD_LOOK["specular"]
        assert a.ripeness == "ripe" and a.extra["synth"]["options"]["look"] == "field"


def _body(asset) -> np.ndarray:
    m = trimesh.load(asset.mesh_path, process=False)
    return np.asarray(m.vertices)[np.unique(np.asarray(m.faces)[: asset.extra["stats"]["body_faces"]])]


def test_heart_and_wide_families(tmp_path):
    for fam in ("heart", "wide"):
        for a in synth_berries(4, tmp_path / fam, seed=1, faces=1200, texture_px=64, version=2,
                               options={"shapes": fam, "ripeness": "ripe"}):
            v = _body(a)
            length = float(np.linalg.norm(a.top - a.tip))
            width = float(np.ptp(v[:, [0, 2]], axis=0).max())
            s = (a.top[1] - v[:, 1]) / length  # 0 top .. 1 tip
            r = np.hypot(v[:, 0] - np.median(v[:, 0]), v[:, 2])
            bands = np.array([r[(s >= b) & (s < b + 0.1)].max() for b in np.arange(0.0, 1.0, 0.1)])
            bands /= bands.max()
            if fam == "wide":
                assert width > 1.02 * length, (a.id, width, length)  # wider than long, whatever the lobes
            else:  # broad shoulders high up (widest above 30 % of the length), straight sides to a
                # pointed tip (at 80-90 %: under a third of the widest; conic berries 0.35-0.52)
                assert np.argmax(bands) <= 2 and bands[8] < 0.33, (a.id, bands.round(2))


def test_rerun_keeps_the_same_berries_and_refuses_other_options(tmp_path):
    opts = {"ripeness": "ripe", "achene_contrast": 0.5}
    first = synth_berries(2, tmp_path, seed=4, faces=600, texture_px=64, version=2, options=opts)
    again = synth_berries(2, tmp_path, seed=4, faces=600, texture_px=64, version=2, options=dict(opts))
    assert [a.content_hash for a in again] == [a.content_hash for a in first]
    for other in (None, {"ripeness": "ripe", "achene_contrast": 0.6}):
        with pytest.raises(InputError, match="not this berry"):
            synth_berries(2, tmp_path, seed=4, faces=600, texture_px=64, version=2, options=other)


@pytest.mark.blender
def test_the_skin_specular_reaches_blender(tmp_path, monkeypatch):
    """The worker reads the material's ``specular`` (the material.specular of berry.yaml, once the
    render passes it): a render with specular 0 differs from one at the default 0.5."""
    import straw3d.render.views as views
    from straw3d.berries.render_mesh import load_render_mesh
    from straw3d.render.config import RenderConfig
    from straw3d.render.plan import plan_views

    (a,) = synth_berries(1, tmp_path, seed=6, faces=600, texture_px=64, version=2, options={"look": "field"})
    cfg = RenderConfig.from_dict({"samples": 2, "device": "cpu", "texture_max_px": 64, "image_size": 48,
                                  "denoise": False})
    mesh = load_render_mesh(a.mesh_path)
    view = plan_views(a, cfg, 1, vertices=mesh.vertices)[40]
    job_cls = views.RenderJob
    images = {}
    for spec in (None, 0.0):
        def job(*args, spec=spec, **kw):
            if spec is not None:
                kw["material"] = {**kw["material"], "specular": spec}
            return job_cls(*args, **kw)

        monkeypatch.setattr(views, "RenderJob", job)
        images[spec] = views.render_views(mesh, [view], cfg, device="cpu")[0][0]
    fruit = images[None][..., 3] > 0.5
    diff = np.abs(images[0.0][..., :3] - images[None][..., :3])[fruit].mean()
    assert fruit.sum() > 100 and diff > 0.002, diff
