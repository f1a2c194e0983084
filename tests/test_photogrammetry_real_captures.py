"""``add-berry`` as a new user meets it (issue 10): real photos finish, failures come early, keep
the work, and every hint names an option the command has.

* ``closeup_photos``: the YCB berry from 11 cm through a 20 mm lens, no EXIF -- under the default
  scale it measures ~14.6 cm, like the issue's real capture (13.1 cm). The first run
  (``closeup_first_run``) must fail at the size check seconds after SfM, keep the work folder,
  and have refined a focal length given 10 % low; a rerun with ``--scale berry_length`` and the
  same ``--keep-work`` reuses masks and SfM and gives the asset at the given length.
* the Middlebury temple (real photos, black background, published calibration) through the whole
  of add-berry: size check relaxed, top given as a pixel, ``--calyx none``.
* an unripe synthetic berry photographed by the virtual rig: the calyx found on green flesh.
"""

from __future__ import annotations

import io
import json
import re
import shutil
from contextlib import redirect_stdout

import cv2
import numpy as np
import pytest
import trimesh
import yaml
from fixtures.photogrammetry import MIDDLEBURY, assert_hints_exist
from PIL import Image

from photogrammetry.photos_to_berry import AddBerryOptions, add_berry
from photogrammetry.align import compare_cameras
from photogrammetry.cameras import load_cameras_json, load_middlebury
from photogrammetry.keypoint_hints import parse_hint
from straw3d.berries.asset import load_berry
from straw3d.cli import main as cli_main
from straw3d.errors import BerryError, InputError

def _copy_work(src, dst):
    shutil.copytree(src, dst)
    return dst


# ---- the close-up capture: fail early, keep the work, refine the focal length ---------------------

def test_size_is_checked_right_after_sfm_and_the_work_is_kept(closeup_first_run):
    """The issue's first failure (13.1 cm under the default scale, found after texturing, nothing
    kept). Mutants seen to fail this: the size check moved after the texture (``recon/`` exists),
    the work folder copied only on success (no ``sfm/model``)."""
    work, error, _, berries = closeup_first_run
    assert isinstance(error, BerryError), error
    msg = str(error)
    print("first run:", msg)
    assert msg.startswith("berry 'closeup', size_check: the object measures ")
    size_cm = float(re.search(r"measures ([\d.]+) cm", msg).group(1))
    assert 12.5 < size_cm < 17.0  # true 5.5 cm x 0.30 / 0.11 = 15 cm; measured 14.6 cm
    assert {"--scale", "--max-size-cm"} <= set(assert_hints_exist(msg))
    assert f"work folder kept in {work}" in msg
    assert (work / "masks").is_dir() and (work / "sfm" / "model").is_dir() and (work / "sfm" / "result.json").is_file()
    assert not (work / "recon").exists(), "the size failed only after the dense surface"
    assert not berries.exists() or not any(berries.iterdir())


def test_focal_length_without_exif_is_refined_to_within_2_percent(closeup_first_run):
    """Started 10 % low on photos without EXIF, the focal length ends within 2 % of the truth
    (measured +0.4 %), and the rig's pinhole gives k nothing to find: tried on the held-out points,
    it is left at 0 (``photogrammetry.intrinsics``: the focal length alone is kept). Mutants seen to
    fail: ``--intrinsics fixed`` behaviour for no-EXIF photos (focal stays at -10 %). A lens that
    does distort: ``test_photogrammetry_lens.py``."""
    work, _, f_true, _ = closeup_first_run
    intr = json.loads((work / "sfm" / "result.json").read_text())["intrinsics"]
    print(f"focal: start {intr['start_focal_px']:.1f}, refined {intr['focal_px']:.1f}, truth {f_true:.1f} px; "
          f"k candidate {intr['k_candidate']}, kept {intr['k_kept']}; candidates {intr['candidates']}")
    assert intr["start_focal_px"] == pytest.approx(0.9 * f_true)
    assert abs(intr["focal_px"] / f_true - 1) < 0.02
    assert intr["k_candidate"] is not None, "k was not tried"
    assert not intr["k_kept"] and intr["distortion_k"] == 0.0 and intr["chosen"] == "focal"


@pytest.mark.slow
def test_berry_length_scale_reuses_the_kept_work_and_gives_that_length(closeup_photos, closeup_first_run,
                                                                       sample_berry_dir, tmp_path, capsys):
    """The issue's second failure: ``--scale berry_length`` died on the size check made before
    the rescale. With it applied first the asset's top-tip is the given length (within 1 %) and
    its scale matches the rig's truth. Mutant seen to fail: the old order (size checked before
    the berry-length rescale) raises the size error here."""
    work, _, f_true, _ = closeup_first_run
    scan = load_berry(sample_berry_dir)  # the same berry's scan: its top-tip is the "callipers" length
    length = float(np.linalg.norm(scan.top - scan.tip))
    kept = _copy_work(work, tmp_path / "work")
    berries = tmp_path / "berries"
    rc = cli_main(["add-berry", str(closeup_photos), "--id", "closeup", "--out", str(berries),
                   "--scale", f"berry_length={length:.5f}", "--focal-px", str(0.9 * f_true), "--threads", "1",
                   "--keep-work", str(kept), "--resolution", "80", "--faces", "5000", "--texture-size", "512"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    asset = load_berry(berries / "closeup")
    qa = json.loads((berries / "closeup" / "qa" / "qa.json").read_text())
    got = float(np.linalg.norm(asset.top - asset.tip))
    gt = qa["ground_truth"]
    print(f"berry_length={length:.4f}: asset top-tip {got:.4f} m; scale error vs truth "
          f"{100 * gt['surface']['scale_error_rel']:.2f} %, Chamfer {100 * gt['surface']['chamfer_rel_length']:.2f} % "
          f"of the length; focal {qa['focal_px']:.1f} px ({qa['focal_source']})")
    assert abs(got / length - 1) < 0.01
    assert abs(gt["surface"]["scale_error_rel"]) < 0.05  # top/tip found on the scan vs on the reconstruction
    assert {"masks", "sfm"} <= set(qa["reused_from_work_folder"])
    assert qa["intrinsics"]["refined"] and "refined by bundle adjustment" in qa["focal_source"]
    assert abs(qa["focal_px"] / f_true - 1) < 0.02
    meta = yaml.safe_load((berries / "closeup" / "berry.yaml").read_text())["photogrammetry"]
    assert meta["scale"]["method"] == "berry_length" and "refined" in meta["focal_source"]
    assert "focal length" in out.out and f"work folder kept in {kept}" in out.out
    assert (kept / "recon" / "recon.obj").is_file()


# ---- every error path: berry, step, what was measured, an option that exists ----------------------

def _cli_error(args, capsys) -> str:
    rc = cli_main(["add-berry", *map(str, args)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    return err


def test_errors_before_sfm_name_berry_step_and_existing_options(tmp_path, closeup_photos, capsys):
    """Each cheap failure, through the command line: exit 2, no traceback, the berry and the step
    named, and every option the message names exists (mutant seen to fail: the old calyx hint
    "--top x,y,z" with no --top on add-berry; a message naming --units)."""
    photos = sorted(closeup_photos.glob("*.jpg"))
    out = tmp_path / "berries"

    def folder(name, files):
        d = tmp_path / name
        d.mkdir()
        for f in files:
            shutil.copy2(f, d / f.name)
        return d

    few = folder("few", photos[:5])
    cases = {
        "too few photos": ([few], r"berry 'b', check_photos: .*found 5 photos.*at least 8"),
        "calyx none without top": ([few, "--calyx", "none"], r"berry 'b', options: .*--calyx none.*--top PHOTO:U,V"),
        "malformed top": ([few, "--top", "left,up"], r"berry 'b', options: --top: expected X,Y,Z .* or PHOTO:U,V"),
        "berry length out of range": ([few, "--scale", "berry_length=0.3"],
                                      r"options: .*30 cm, outside a berry's 0.5-12 cm.*--max-size-cm"),
        "bad max size": ([few, "--max-size-cm", "0.1"], r"options: --max-size-cm: 0.1 is out of range \(0.5, 500\]"),
        "texture too small": ([few, "--texture-size", "256", "--faces", "4000"],
                              r"options: --texture-size 256 is too small for --faces 4000.*--texture-size 512"),
        "not a work folder": ([few, "--keep-work", few], r"--keep-work: this folder exists and is not"),
    }
    mixed = folder("mixed", photos[:9])
    with Image.open(mixed / photos[3].name) as im:
        im.resize((320, 240)).save(mixed / photos[3].name, quality=90)
    cases["mixed sizes"] = ([mixed], rf"check_photos: .*{photos[3].name}.*different sizes")
    blank = tmp_path / "blank"
    blank.mkdir()
    for i in range(9):
        Image.fromarray(np.full((240, 320, 3), 240, np.uint8)).save(blank / f"p{i}.jpg")
    cases["no berry in the photos"] = ([blank], r"masks: no berry found in 9 of 9 photos.*--background")
    (out / "b").mkdir(parents=True)
    cases["asset exists"] = ([few], r"options: .*exists: pass --overwrite")
    for name, (args, pattern) in cases.items():
        argv = [args[0], "--id", "b", "--out", out if name == "asset exists" else tmp_path / "nothing", *args[1:]]
        err = _cli_error(argv, capsys)
        assert re.search(pattern, err), f"{name}: {err}"
        assert_hints_exist(err)
    assert not (tmp_path / "nothing").exists()


def test_keypoint_pixel_errors_come_right_after_sfm(tmp_path, closeup_photos, closeup_first_run, capsys):
    """``--top PHOTO:U,V`` is checked against the registered cameras and masks right after SfM
    (reused here from the kept work): an unknown photo, a pixel off the image, a pixel off the
    berry. Mutant seen to fail: checking the pixel only when the mesh exists (no error before
    the surface step; ``recon/`` appears)."""
    work, _, f_true, _ = closeup_first_run
    base = ["--id", "b", "--out", tmp_path / "berries", "--scale", "berry_length=0.055", "--threads", "1",
            "--focal-px", 0.9 * f_true]
    cases = {"nosuch.jpg:10,10": r"--top nosuch.jpg:10,10: no photo named 'nosuch.jpg'",
             "photo_003.jpg:900,10": r"--top photo_003.jpg:900,10: pixel outside the 640x480 photo",
             "photo_003.jpg:5,5": r"--top photo_003.jpg:5,5: the pixel is \d+ px off the fruit's mask"}
    for i, (top, pattern) in enumerate(cases.items()):
        kept = _copy_work(work, tmp_path / f"work{i}")
        err = _cli_error([closeup_photos, *base, "--top", top, "--keep-work", kept], capsys)
        assert re.search(r"berry 'b', check_keypoint_pixels: " + pattern, err), err
        assert_hints_exist(err)
        assert not (kept / "recon").exists()


def test_parse_hint_forms():
    h = parse_hint("photo_012.jpg:812,455", "top")
    assert (h.photo, h.pixel, h.point) == ("photo_012.jpg", (812.0, 455.0), None)
    assert parse_hint(" 0.01, -0.02,0.003", "tip").point == (0.01, -0.02, 0.003)
    assert parse_hint(None, "top") is None
    for bad in ("1,2", "photo.jpg:1", "photo.jpg:a,b", "x,y,z"):
        with pytest.raises(InputError, match="field 'top': --top: expected"):
            parse_hint(bad, "top")


# ---- real photos end to end: the Middlebury temple --------------------------------------------------

# A pixel on the temple's stepped end in the first photo: the "top" (the temple has no calyx).
TEMPLE_TOP = "templeSR0001.png:180,270"
# Measured: mean 0.896, min 0.827 with --threads 1 (the test; identical run to run); with
# --threads 2, three runs: mean 0.897-0.906, min 0.829-0.843 (rotation max 1.215-1.231 deg, focal
# 1513.6-1517.4 px). The masks fill the gaps between the columns that the hull cannot carve.
TEMPLE_IOU_MEAN, TEMPLE_IOU_MIN = 0.85, 0.75


def _temple_camera_distance(calib) -> float:
    """What a user would measure with a tape: camera to object centre (README's bounding box)."""
    centre = np.array([(-0.073568 + 0.028855) / 2, (0.021728 + 0.181892) / 2, (-0.012445 + 0.062736) / 2])
    return float(np.median([np.linalg.norm(c.centre - centre) for c in calib]))


@pytest.mark.slow
def test_middlebury_temple_goes_through_add_berry(tmp_path):
    """Real photos (16 PNGs, no EXIF, black background) through the whole of add-berry as a user
    would meet it: the size check (a 16 cm temple) names --max-size-cm; relaxed, the missing calyx
    names --top and --calyx none, with the mesh kept; a 3-D top off the mesh is refused; given as
    a pixel, the asset is watertight and textured, the cameras agree with the published
    calibration, and the mesh seen through the *calibration's* cameras covers the photos' masks;
    given as the point that pixel found, in the kept mesh's coordinates, the same asset results.
    The first run's masks and SfM, and the second's surface, are reused (one SfM in all)."""
    calib = load_middlebury(MIDDLEBURY / "templeSR_par.txt")
    work, berries = tmp_path / "work", tmp_path / "berries"
    base = dict(scale=f"camera_distance={_temple_camera_distance(calib):.4f}", num_threads=1, keep_work=str(work),
                resolution=96, target_faces=6000, texture_size=512)

    with pytest.raises(BerryError) as first:
        add_berry(MIDDLEBURY, "temple", berries, AddBerryOptions(**base))
    msg = str(first.value)
    print("temple, first run:", msg)
    assert "size_check: the object measures" in msg and "--max-size-cm" in assert_hints_exist(msg)
    assert 14.0 < float(re.search(r"measures ([\d.]+) cm", msg).group(1)) < 18.0  # bounding box: 16.0 cm

    with pytest.raises(BerryError) as second:
        add_berry(MIDDLEBURY, "temple", berries, AddBerryOptions(**base, max_size_cm=20))
    msg = str(second.value)
    print("temple, second run:", msg)
    assert "berry_frame: cannot find the top" in msg
    assert {"--top", "--calyx"} <= set(assert_hints_exist(msg))
    assert f"mesh: {work / 'recon' / 'recon.obj'}" in msg and (work / "recon" / "recon.obj").is_file()

    with pytest.raises(BerryError) as third:
        add_berry(MIDDLEBURY, "temple", berries, AddBerryOptions(**base, max_size_cm=20, top="0,0,1", calyx="none"))
    assert re.search(r"berry_frame: key point .* is \d+\.\d mm from the mesh surface", str(third.value))
    assert_hints_exist(str(third.value))
    assert not berries.exists() or not any(berries.iterdir())

    qa = add_berry(MIDDLEBURY, "temple", berries, AddBerryOptions(**base, max_size_cm=20, top=TEMPLE_TOP, calyx="none"))
    assert {"masks", "sfm", "surface"} <= set(qa["reused_from_work_folder"])
    asset = load_berry(berries / "temple")
    mesh = trimesh.load(asset.mesh_path, process=False)
    assert isinstance(mesh.visual, trimesh.visual.TextureVisuals) and mesh.visual.material.image is not None
    closed = mesh.copy()
    closed.merge_vertices(merge_tex=True, merge_norm=True)
    assert closed.is_watertight and qa["mesh"]["watertight"]

    berry_cams = load_cameras_json(berries / "temple" / "qa" / "cameras.json")
    rep = compare_cameras(berry_cams, calib)
    f_calib = float(np.mean([calib[0].K[0, 0], calib[0].K[1, 1]]))
    # The temple's pixel top: the asset's top projects back onto it.
    cam0 = next(c for c in berry_cams if c.name == "templeSR0001.png")
    uv, _ = cam0.project(asset.top[None])
    # Silhouettes of the asset through the calibration's cameras vs the masks add-berry made.
    sim = rep["_similarity"]
    in_calib = trimesh.Trimesh(sim.apply(mesh.vertices), mesh.faces, process=False)
    from photogrammetry.mesh_raycast import Raycaster

    rc = Raycaster(in_calib)
    ious = []
    for c in calib:
        hit = rc.depth_map(c)[1] >= 0
        mask = cv2.imread(str(work / "masks" / (c.name + ".png")), cv2.IMREAD_GRAYSCALE) > 127
        ious.append(float((hit & mask).sum() / (hit | mask).sum()))
    print(f"temple end to end: {qa['registered']}/16 registered, rotation error vs calibration "
          f"{rep['rotation_error_deg_mean']:.2f} mean / {rep['rotation_error_deg_max']:.2f} max deg, centres "
          f"{100 * rep['centre_error_rel_mean']:.2f} %; focal {qa['focal_px']:.1f} px vs calibration {f_calib:.1f} "
          f"({qa['focal_source']}); silhouette IoU through the calibration cameras mean {np.mean(ious):.3f} "
          f"min {np.min(ious):.3f}; top pixel reprojects {np.linalg.norm(uv[0] - [180, 270]):.2f} px away")
    assert qa["registered"] == 16
    assert rep["rotation_error_deg_max"] < 1.5, rep
    assert abs(qa["focal_px"] / f_calib - 1) < 0.02  # no EXIF: started at 768 px, refined
    assert np.linalg.norm(uv[0] - [180, 270]) < 1.0
    assert np.mean(ious) > TEMPLE_IOU_MEAN and np.min(ious) > TEMPLE_IOU_MIN

    # The same top as X,Y,Z in the kept mesh's coordinates (recon/recon.obj): the same asset.
    to_kept = np.linalg.inv(np.array(asset.extra["import"]["source_to_berry"]))
    top_kept = ",".join(f"{x:.6f}" for x in (to_kept @ np.r_[asset.top, 1.0])[:3])
    add_berry(MIDDLEBURY, "temple", berries, AddBerryOptions(**base, max_size_cm=20, top=top_kept, calyx="none",
                                                             overwrite=True))
    again = load_berry(berries / "temple")
    assert again.extra["import"]["keypoints"]["top"] == "given"
    np.testing.assert_allclose(again.top, asset.top, atol=1e-5)



# ---- unripe berries: green flesh beside a green calyx -----------------------------------------------

@pytest.mark.slow
@pytest.mark.blender
def test_unripe_berry_top_found_from_rig_photos(unripe_capture, tmp_path):
    """The calyx finder on an unripe berry (green flesh, green calyx) photographed by the virtual
    rig: the surface and texture are built from the photos, the top must land within 2 mm of the
    synthetic berry's exact top. The rig's true cameras stand in for SfM here: the procedural
    texture gives SIFT ~400 features per photo and 2-7 of 30 photos registered at 640x480
    (measured; 48 views at 800x600 did register but cost 190 s of rendering and 107 s of SfM);
    SfM itself is tested on the YCB captures and the real temple. Mutant seen to fail: the old
    rule (the largest green patch) takes in the flesh: "calyx not found (green area 100.0 %)"."""
    from photogrammetry.clean_mesh import clean_mesh
    from photogrammetry.dense_surface import dense_surface
    from photogrammetry.masks import compute_masks, read_rgb
    from photogrammetry.texture_bake import bake_texture
    from straw3d.berries.import_mesh import import_mesh

    truth, photos = unripe_capture
    cams = load_cameras_json(photos / "ground_truth" / "cameras.json")
    compute_masks([photos / c.name for c in cams], tmp_path / "masks", "auto", truth.id)
    images = [read_rgb(photos / c.name) for c in cams]
    masks = [cv2.imread(str(tmp_path / "masks" / (c.name + ".png")), cv2.IMREAD_GRAYSCALE) > 127 for c in cams]
    mesh = clean_mesh(dense_surface(images, masks, cams, resolution=96), target_faces=6000)
    (tmp_path / "recon").mkdir()
    bake_texture(mesh, images, masks, cams, size=512).export(tmp_path / "recon" / "recon.obj")
    asset = import_mesh(tmp_path / "recon" / "recon.obj", "unripe", tmp_path / "berries", ripeness="unripe")
    to_source = np.linalg.inv(np.array(asset.extra["import"]["source_to_berry"]))
    top = (to_source @ np.r_[asset.top, 1.0])[:3]
    err = float(np.linalg.norm(top - truth.top))
    print(f"unripe {truth.id}: calyx {asset.extra['import']['calyx']}; top {1000 * err:.2f} mm from the truth "
          f"(stem cavity {1000 * truth.extra['synth']['params']['dimple']:.2f} mm deep)")
    assert asset.extra["import"]["calyx"].startswith("texture_green_unripe")
    assert err < 0.002

