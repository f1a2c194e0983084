"""Procedural berries, version 2: shape families, ripeness stages, achene pits, subsurface scattering
(issue 13), and the dataset card's procedural-vs-scanned sheet.

Version 1 stays the default and writes the same files for the same seed (checked by hand against
the files of commit 0f522ef: same content hashes for ``synth_berries(3, seed=7, faces=2000,
texture_px=256)``; here: its berry.yaml carries no version-2 field and no material).

Mutants each check was seen to fail on: the normal map not passed to the worker, or the subsurface
settings not (that render's pixels equal the plain render's); ``flatten`` ignored (wedge cross-sections round); the stage's
gradient replaced by v1's (turning shoulders as red as the tip).
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from straw3d.berries.asset import load_berry
from straw3d.berries.synth import FAMILIES, synth_berries
from straw3d.berries.synth_skin import STAGES

V2_SEED = 11


@pytest.fixture(scope="module")
def v2(tmp_path_factory):
    return synth_berries(12, tmp_path_factory.mktemp("v2"), seed=V2_SEED, faces=1500, texture_px=256, version=2)


def test_version_1_files_carry_nothing_new(synth_berries_dir):
    for d in sorted(p for p in synth_berries_dir.iterdir() if p.is_dir()):
        a = load_berry(d)
        assert a.material is None and "material" not in a.to_yaml_dict()
        params = a.extra["synth"]["params"]
        assert a.extra["synth"]["version"] == 1 and not {"family", "stage", "flatten", "pit_depth_m"} & set(params)


def test_families_stages_and_everything_recorded(v2, tmp_path):
    params = [a.extra["synth"]["params"] for a in v2]
    assert {p["family"] for p in params} == set(FAMILIES)
    assert len({p["stage"] for p in params}) >= 4 and {p["stage"] for p in params} <= set(STAGES)
    for a, p in zip(v2, params):
        assert a.id.startswith(f"synth2_s{V2_SEED}_") and a.extra["synth"]["version"] == 2
        assert a.ripeness == ("ripe" if STAGES[p["stage"]][4] else "unripe")
        assert a.material["normal_map"] == "normal.png" and 0 < a.material["subsurface_weight"] <= 0.3
        assert (a.root / "normal.png") in a.files()
    again = synth_berries(3, tmp_path, seed=V2_SEED, faces=1500, texture_px=256, version=2)
    assert [a.content_hash for a in again] == [a.content_hash for a in v2[:3]]  # seeded


def test_wedge_berries_are_flattened(v2):
    for a in v2:
        p = a.extra["synth"]["params"]
        v = np.asarray([[float(t) for t in ln.split()[1:4]] for ln in (a.root / "mesh.obj").read_text().splitlines()
                        if ln.startswith("v ")])
        body = v[: a.extra["stats"]["body_faces"]]
        mid = body[np.abs(body[:, 1] - np.median(body[:, 1])) < 0.1 * a.extra["stats"]["length_m"]]
        ratio = np.ptp(mid[:, 2]) / np.ptp(mid[:, 0])
        # Measured: at most 7.8 % off on these 12 berries, the same under every OpenBLAS kernel; over
        # seeds 1-13 up to 13 % (elongated and conic shapes: seeds 2 and 3 would not pass this bound).
        assert ratio == pytest.approx(p["flatten"], rel=0.12), (p["family"], ratio, p["flatten"])
        if p["family"] == "wedge":
            assert ratio < 0.9


def test_stage_gradient_and_pit_normal_map(v2):
    turning = [a for a in v2 if a.extra["synth"]["params"]["stage"] in ("turning", "white", "pink")]
    assert turning
    for a in v2:
        tex = np.asarray(Image.open(a.root / "texture.png").convert("RGB"), float)
        body = tex[: int(0.875 * tex.shape[0])]
        rows = body.shape[0]
        shoulder, tip = body[int(0.15 * rows):int(0.3 * rows)].mean((0, 1)), body[int(0.85 * rows):].mean((0, 1))
        p = a.extra["synth"]["params"]
        if p["stage"] == "turning":
            assert shoulder[1] > tip[1] + 60, (shoulder, tip)  # white/green shoulders, red tip
        nm = np.asarray(Image.open(a.root / "normal.png").convert("RGB"), float) / 127.5 - 1
        assert np.allclose(np.linalg.norm(nm, axis=-1), 1, atol=0.03)
        tilted = nm[..., 2] < 0.97
        assert 0.01 < tilted[: rows].mean() < 0.6 and not tilted[rows + 2:].any()  # pits on the body only


@pytest.mark.blender
def test_normal_map_and_subsurface_reach_the_renderer(v2, tmp_path, rendered_calyx):
    from straw3d.dataset.verify import check_sample
    from straw3d.dataset.writer import finalize_dataset, write_berry_shards
    from straw3d.pipeline.card import write_dataset_card
    from straw3d.berries.render_mesh import load_render_mesh
    from straw3d.render.config import RenderConfig
    from straw3d.render.plan import plan_views
    from straw3d.render.views import annotate, render_berry, render_views, surface_hints

    a = v2[0]
    cfg = RenderConfig.from_dict({"samples": 2, "device": "cpu", "texture_max_px": 256})
    mesh = load_render_mesh(a.mesh_path)
    view = plan_views(a, cfg, 1, vertices=mesh.vertices)[40]
    hints = surface_hints(a)
    images = {}
    for name, surface in (("plain", None), ("normal map", {k: hints[k] for k in ("normal_map", "normal_strength")}),
                          ("subsurface", {"subsurface": hints["subsurface"]}), ("both", hints)):
        images[name] = render_views(mesh, [view], cfg, device="cpu", holdout_faces=a.calyx_face_indices(),
                                    surface=surface)[0][0]
    fruit = images["plain"][..., 3] > 0.5
    for name in ("normal map", "subsurface", "both"):  # each hint changes the fruit's pixels
        diff = np.abs(images[name][..., :3] - images["plain"][..., :3])[fruit].mean()
        assert diff > 0.002, (name, diff)
    s = annotate(a, mesh, view, images["both"], cfg)
    assert check_sample(s, a.keypoints_3d) == []
    # The dataset card shows procedural berries above scanned ones.
    samples = render_berry(a.root, cfg, 1, view_indices=[40, 41])
    root = tmp_path / "ds"
    infos = write_berry_shards(samples, root / "shards", a.id)
    infos += write_berry_shards(rendered_calyx.samples, root / "shards", rendered_calyx.asset.id)
    finalize_dataset(root, infos, [a, rendered_calyx.asset], cfg.to_dict(), {"dataset_seed": 1})
    md = write_dataset_card(root).read_text()
    assert "## Procedural and scanned berries" in md and "1 of 1 procedural berries above 1 of 1 scanned" in md
    sheet = np.asarray(Image.open(root / "card" / "procedural_vs_scanned.png").convert("RGB"))
    half = sheet.shape[0] // 2
    assert sheet[:half].std() > 10 and sheet[half:].std() > 10
