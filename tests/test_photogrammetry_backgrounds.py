"""Backgrounds that are not a clean sheet (issue 12, item 3): masks seeded by the SfM sparse points.

Real bpy captures of the bundled YCB strawberry by the virtual rig over a wooden table (with the
turntable disc and picks in view) and over a cluttered room (``capture(background="table" |
"clutter")``, which also writes the true berry silhouettes), real pycolmap on the unmasked
photos, then ``photogrammetry.scene_masks``; and the real Middlebury temple photos, whose
sheet masks the new path must agree with.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from fixtures.photogrammetry import MIDDLEBURY, YCB_MESH, assert_hints_exist

from photogrammetry import scene_masks
from photogrammetry.rig_capture import composite_photo, load_true_silhouettes
from photogrammetry.masks import classify_background, compute_masks, read_rgb
from photogrammetry.photos import check_photos
from photogrammetry.sfm import SfmOptions, run_sfm
from straw3d.errors import InputError

pytestmark = [pytest.mark.blender, pytest.mark.slow]

# As the sheet fixture (fixtures/photogrammetry.py), with 24 views: two rings of 12 (30 deg turns).
SCENE_VIEWS = 24
SCENE_SIZE = (640, 480)
SCENE_ELEVATIONS = (15.0, 40.0)


SCENE_SAMPLES = 10


# The two scene captures, as the rig renders them with the plan below (`benchmarks/backgrounds_bench.py
# --captures DIR` writes them; its run files quote what they give), bundled without their copy of the
# mesh: rendering a scene capture took 25 min on a loaded 2-core machine, far over a test's budget.
# test_bundled_capture_is_what_the_rig_renders re-renders one photo of each to keep them honest.
BUNDLED = Path(__file__).parent / "fixtures" / "data" / "scene_captures"


def _plan(seed: int):
    from photogrammetry.rig import default_plan

    return default_plan(views=SCENE_VIEWS, width=SCENE_SIZE[0], height=SCENE_SIZE[1],
                        elevations_deg=SCENE_ELEVATIONS, seed=seed)


def _capture(tmp_path_factory, kind: str, seed: int):
    """The rig capture: copied from the bundled one (or ``STRAW3D_SCENE_CAPTURES=DIR/<kind>/``) when
    that was made with exactly this plan, background and sample count, else rendered here."""
    from photogrammetry.rig_capture import copy_mesh, capture

    out = tmp_path_factory.mktemp(kind) / "photos"
    plan = _plan(seed)
    for root in (Path(os.environ.get("STRAW3D_SCENE_CAPTURES", "/nonexistent")), BUNDLED):
        cached = root / kind
        if (cached / "ground_truth" / "capture.json").is_file():
            rec = json.loads((cached / "ground_truth" / "capture.json").read_text())
            if (rec["plan"], rec["background"], rec["samples"]) == (plan.to_dict(), kind, SCENE_SAMPLES):
                shutil.copytree(cached, out)
                if not (out / "ground_truth" / "mesh").is_dir():
                    copy_mesh(YCB_MESH, out / "ground_truth" / "mesh")
                return out
    capture(YCB_MESH, out, plan, background=kind, samples=SCENE_SAMPLES)
    return out


@pytest.mark.parametrize("kind", ["table", "clutter"])
def test_bundled_capture_is_what_the_rig_renders(tmp_path, kind):
    """One photo of each bundled capture rendered again by the rig: the same picture (its sensor noise
    is drawn afresh, hence PSNR, not bytes) and the same true silhouette."""
    from photogrammetry.rig_capture import capture

    name = "photo_000.jpg" if kind == "table" else "photo_010.jpg"
    out = tmp_path / "one"
    capture(YCB_MESH, out, _plan(3), background=kind, samples=SCENE_SAMPLES, photos=[name])
    a = read_rgb(out / name).astype(float)
    b = read_rgb(BUNDLED / kind / name).astype(float)
    psnr = 10 * np.log10(255.0 ** 2 / np.mean((a - b) ** 2))
    print(f"{kind} {name}: PSNR {psnr:.2f} dB against the bundled photo")
    assert psnr > 30.0, f"{kind}: the rig's {name} differs from the bundled capture (PSNR {psnr:.1f} dB)"
    sil = lambda d: cv2.imread(str(d / "ground_truth" / "silhouettes" / (name + ".png")), cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(sil(out), sil(BUNDLED / kind))


def _segment(photos_dir, work, refine: bool = True):
    """What add-berry's --background scene does: SfM on whole frames, then the seeded masks."""
    photos = check_photos(photos_dir)
    scene_masks.whole_frame_masks(photos.paths, work / "full")
    sfm = run_sfm(photos, work / "full", work / "sfm", "scene", SfmOptions(seed=0, num_threads=1))
    stats = scene_masks.compute_scene_masks(photos.paths, sfm.cameras, sfm.model_dir, work / "masks", "scene",
                                            refine=refine)
    return photos, sfm, stats


def _ious(photos_dir, mask_dir, names) -> np.ndarray:
    truth = load_true_silhouettes(photos_dir)
    out = []
    for n in names:
        m = cv2.imread(str(mask_dir / (n + ".png")), cv2.IMREAD_GRAYSCALE) > 127
        out.append((m & truth[n]).sum() / max(1, (m | truth[n]).sum()))
    return np.array(out)


@pytest.fixture(scope="module")
def table_run(tmp_path_factory):
    photos_dir = _capture(tmp_path_factory, "table", seed=3)
    work = tmp_path_factory.mktemp("table_work")
    return photos_dir, work, *_segment(photos_dir, work)


@pytest.fixture(scope="module")
def clutter_run(tmp_path_factory):
    photos_dir = _capture(tmp_path_factory, "clutter", seed=3)
    work = tmp_path_factory.mktemp("clutter_work")
    return photos_dir, work, *_segment(photos_dir, work)


def _on_berry(photos_dir, sfm, points) -> np.ndarray:
    """Per photo: the fraction of ``points`` (SfM frame) that project inside its true silhouette
    (grown by 2 px): whether the cluster the seeds come from is the berry."""
    truth = load_true_silhouettes(photos_dir)
    out = []
    for c in sfm.cameras:
        sil = cv2.dilate(truth[c.name].astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        uv, _ = c.project(points)
        q = np.round(uv).astype(int)
        ok = (q[:, 0] >= 0) & (q[:, 0] < c.width) & (q[:, 1] >= 0) & (q[:, 1] < c.height)
        inside = np.zeros(len(q), bool)
        inside[ok] = sil[q[ok, 1], q[ok, 0]]
        out.append(inside.mean())
    return np.array(out)


def _report(tag, photos, sfm, ious):
    print(f"{tag}: {len(sfm.registered)}/{len(photos.names)} registered on whole photos; mask IoU vs the true "
          f"silhouettes mean {ious.mean():.4f} min {ious.min():.4f}")


def _check_scene_masks(tag, run, iou_mean: float, iou_min: float) -> None:
    """All but one photo registered on the whole frames; the masks' IoU against the true silhouettes
    at least ``iou_mean`` / ``iou_min``; the seeds' cluster on the berry in every photo (>= 0.98)."""
    photos_dir, work, photos, sfm, stats = run
    ious = _ious(photos_dir, work / "masks", sfm.registered)
    _report(tag, photos, sfm, ious)
    assert len(sfm.registered) >= SCENE_VIEWS - 1
    assert ious.mean() >= iou_mean and ious.min() >= iou_min
    on = _on_berry(photos_dir, sfm, stats["object_points"])
    print(f"{tag}: object points on the berry, per photo: min {on.min():.4f}")
    assert on.min() >= 0.98


def test_table_masks_match_the_true_silhouettes(table_run):
    photos_dir, *_, stats = table_run
    # The rig wrote the true silhouettes (picks excluded) beside its cameras.
    assert len(list((photos_dir / "ground_truth" / "silhouettes").glob("*.png"))) == SCENE_VIEWS
    # Measured (benchmarks/backgrounds_bench.py on the same capture, and this test): 24/24 registered;
    # IoU mean 0.9904, min 0.9878. Margins: one photo, 0.01, 0.018. Without the check across views
    # 0.9898 / 0.9863; the seeds' hull alone (no GrabCut) 0.897 / 0.848.
    # The seeds' cluster is the berry: measured, its 1290 of 1608 points project inside every
    # photo's true silhouette (+2 px) at 0.9969 at least (all 1608 points: 0.80). It is also what
    # the scale step centres on.
    _check_scene_masks("table", table_run, iou_mean=0.98, iou_min=0.97)
    assert stats["cluster"]["object_points"] >= 500
    assert len(stats["object_points"]) == stats["cluster"]["object_points"]


def test_clutter_masks_match_the_true_silhouettes(clutter_run):
    # Measured (the benchmark on the same capture, and this test): 24/24 registered; IoU mean 0.9860,
    # min 0.9604. Margins: one photo, 0.011, 0.02. Without the check across views 0.9627 / 0.6770:
    # in photo_010 (and photo_004) GrabCut takes in a box behind the berry whose flat salmon and tan
    # squares touch its outline and carry no keypoint; the hull of all masks cuts 30 % off that mask.
    # The seeds' hull alone gives 0.813 / 0.673.
    # Measured: the cluster's 1104 of 1441 points on the berry at 0.9973 at least (all points: 0.77).
    _check_scene_masks("clutter", clutter_run, iou_mean=0.975, iou_min=0.94)


def test_auto_tells_a_scene_from_a_sheet(table_run, tmp_path):
    """``--background auto``: the rig's table photos are a scene; the same berry pasted on the rig's
    white sheet, and the real temple on its black cloth, are sheets."""
    photos_dir, *_ = table_run
    assert classify_background(sorted(photos_dir.glob("*.jpg")))[0] == "scene"
    truth = load_true_silhouettes(photos_dir)
    rng = np.random.default_rng(0)
    sheet = []
    for n in sorted(truth)[:5]:
        rgba = np.dstack([read_rgb(photos_dir / n), np.where(truth[n], 255, 0).astype(np.uint8)])
        sheet.append(tmp_path / n)
        cv2.imwrite(str(sheet[-1]), cv2.cvtColor(composite_photo(rgba, "white", rng), cv2.COLOR_RGB2BGR))
    kind, spreads = classify_background(sheet)
    temple, t_spreads = classify_background(sorted(MIDDLEBURY.glob("*.png")))
    _, s_spreads = classify_background(sorted(photos_dir.glob("*.jpg")))
    print(f"border spread: sheet {np.round(spreads, 2)}, temple {np.round(t_spreads, 2)}, table {np.round(s_spreads, 2)}")
    assert (kind, temple) == ("white", "black")


def test_temple_scene_masks_agree_with_its_sheet_masks(tmp_path):
    """The real Middlebury temple (black cloth): the scene path's masks against the sheet masks,
    which are right but for a fold of the cloth that one of them takes in."""
    photos = check_photos(MIDDLEBURY)
    compute_masks(photos.paths, tmp_path / "sheet", "black", "temple")
    scene_masks.whole_frame_masks(photos.paths, tmp_path / "full")
    # As add-berry maps photos without EXIF: the focal length refined from its 768 px start. Held at
    # the start (calibrated: 1523 px) the masks' hull cut a median 5.2 % off each mask and
    # compute_scene_masks stops (test_cameras_that_contradict_the_masks_stop_before_the_surface).
    sfm = run_sfm(photos, tmp_path / "full", tmp_path / "sfm", "temple",
                  SfmOptions(seed=0, num_threads=1, refine_focal=True))
    stats = scene_masks.compute_scene_masks(photos.paths, sfm.cameras, sfm.model_dir, tmp_path / "masks", "temple")
    print("temple: consensus", {k: v for k, v in stats["consensus"].items() if k != "per_photo_cut"})
    assert stats["consensus"]["applied"] and sorted(stats["consensus"]["per_photo_cut"]) == sorted(sfm.registered)
    ious = []
    for n in sfm.registered:
        a = cv2.imread(str(tmp_path / "masks" / (n + ".png")), cv2.IMREAD_GRAYSCALE) > 127
        b = cv2.imread(str(tmp_path / "sheet" / (n + ".png")), cv2.IMREAD_GRAYSCALE) > 127
        ious.append((a & b).sum() / max(1, (a | b).sum()))
    ious = np.array(ious)
    print(f"temple: {len(sfm.registered)}/16 registered on whole photos; scene vs sheet mask IoU mean "
          f"{ious.mean():.4f} min {ious.min():.4f}")
    # Measured: 16/16; mean 0.9629, min 0.9239 with the focal length refined (0.9679 / 0.9293 when
    # it was held at 768 px and the masks were not checked against each other; templeSR0004: the
    # sheet mask takes in a fold of the cloth). Margins 0.01 and 0.024.
    assert len(sfm.registered) == 16
    assert ious.mean() >= 0.953 and ious.min() >= 0.90


def test_too_few_object_points_names_the_berry_photos_and_options(table_run, tmp_path):
    photos_dir, work, photos, sfm, stats = table_run
    few = stats["cluster"]["object_points"]
    with pytest.raises(InputError) as e:
        scene_masks.compute_scene_masks(photos.paths, sfm.cameras, sfm.model_dir, tmp_path / "m", "ycb_table",
                                        min_object_points=few + 1)
    msg = str(e.value)
    print(msg)
    assert "ycb_table" in msg and f"only {few} of" in msg and "masks/" in msg and "--background white|black" in msg
    # Too few points seen in the photos: the photos are named.
    with pytest.raises(InputError, match=r"24 of 24 registered photos see fewer than 10000 .*photo_000\.jpg"):
        scene_masks.compute_scene_masks(photos.paths, sfm.cameras, sfm.model_dir, tmp_path / "m", "ycb_table",
                                        min_seeds_per_photo=10_000)


TURN_DEG = 3.0


def test_cameras_that_contradict_the_masks_stop_before_the_surface(table_run, tmp_path):
    """The masks checked against each other (``agree_across_views``): with the table capture's own
    cameras a median cut near 0 and the cut of every photo in the report; with every camera turned
    by TURN_DEG about a random axis (cameras that no longer agree with each other) the hull cuts
    most masks and the masks step stops, naming the berry, what was measured and options that
    exist."""
    import dataclasses

    photos_dir, work, photos, sfm, stats = table_run
    cons = stats["consensus"]
    assert cons["applied"] and cons["median_cut"] < 0.01 and sorted(cons["per_photo_cut"]) == sorted(sfm.registered)
    rng = np.random.default_rng(0)
    wrong = []
    for c in sfm.cameras:  # each camera turned by TURN_DEG about a random axis through its centre
        axis = rng.normal(size=3)
        R = cv2.Rodrigues(np.deg2rad(TURN_DEG) * axis / np.linalg.norm(axis))[0] @ c.R
        wrong.append(dataclasses.replace(c, R=R, t=-R @ c.centre))
    with pytest.raises(InputError) as e:
        scene_masks.compute_scene_masks(photos.paths, wrong, sfm.model_dir, tmp_path / "m", "ycb_table")
    msg = str(e.value)
    print(msg)
    assert "ycb_table" in msg and re.search(r"cuts a median \d+\.\d % off each mask", msg)
    assert {"--focal-px", "--intrinsics", "--board", "--background"} <= set(assert_hints_exist(msg))
    assert len(list((tmp_path / "m").glob("*.png"))) == len(photos.names)  # the masks are kept


def test_manual_masks_override_scene_masks(table_run, tmp_path):
    photos_dir, work, photos, sfm, stats = table_run
    folder = tmp_path / "photos"
    shutil.copytree(photos_dir, folder)
    (folder / "masks").mkdir()
    mine = np.zeros((SCENE_SIZE[1], SCENE_SIZE[0]), np.uint8)
    mine[100:200, 100:200] = 255
    cv2.imwrite(str(folder / "masks" / "photo_003.png"), mine)
    paths = [folder / p.name for p in photos.paths]
    out = scene_masks.compute_scene_masks(paths, sfm.cameras, sfm.model_dir, tmp_path / "m", "ycb")
    assert out["photos"]["photo_003.jpg"]["source"] == "manual"
    assert np.array_equal(cv2.imread(str(tmp_path / "m" / "photo_003.jpg.png"), cv2.IMREAD_GRAYSCALE), mine)


def test_add_berry_on_the_table_finishes_within_the_chamfer_target(table_run, tmp_path):
    """The whole of add-berry on the table photos, --background auto: SfM on the whole photos, the
    scene masks, the surface. Measured (benchmarks/results/runs/backgrounds-20261215T131702Z.json,
    the same capture and options): 24/24 registered, Chamfer 0.345 % of the length. Bound 0.6 %
    (the issue's target is 1 %)."""
    from photogrammetry.photos_to_berry import AddBerryOptions, add_berry

    photos_dir, *_ = table_run
    qa = add_berry(photos_dir, "ycb_table", tmp_path / "berries",
                   AddBerryOptions(num_threads=1, keep_work=str(tmp_path / "keep"), resolution=96,
                                   target_faces=5000, texture_size=512))
    chamfer = qa["ground_truth"]["surface"]["chamfer_rel_length"]
    print(f"add-berry on the table: {qa['registered']}/{qa['photos']} registered, masks "
          f"{qa['masks']['background']}, Chamfer {100 * chamfer:.3f} % of the length")
    assert qa["masks"]["background"] == "scene" and qa["registered"] >= SCENE_VIEWS - 1
    assert chamfer <= 0.006
