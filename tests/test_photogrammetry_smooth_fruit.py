"""Smooth fruit and the calibration board (issue 12), on the real YCB orange scan photographed by
the virtual rig (``orange_photos``, ``orange_board_photos``: 30 views at 640x480 from 40 cm).

* Without a board: a smooth peel gives SIFT pores that all look alike; with COLMAP's ratio test
  (0.8) a photo can keep no match at all, so ``sfm.run_sfm`` matches again with 0.9 when photos
  stay unregistered. The orange must register >= 90 % and come out within 1 % of its length.
* With ``--board``: the ChArUco board under the fruit gives every photo's pose and the metric
  scale (no ``--scale`` at all); the board stays out of the masks and the mesh.

Both run add-berry without the photo-consistency refinement (``--no-refine``): on the smooth peel
it moved the hull's surface away from the truth (Chamfer 0.83 % -> 0.39 % of the length without
it; with the board 1.48 % -> 0.40 %), see docs/photogrammetry.md.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import trimesh
from fixtures.photogrammetry import ORANGE_BOARD, ORANGE_DISTANCE_M, assert_hints_exist

from photogrammetry.photos_to_berry import AddBerryOptions, add_berry
from photogrammetry.board import BoardSpec, parse_board
from photogrammetry.cameras import load_cameras_json
from straw3d.cli import main as cli_main
from straw3d.errors import InputError


def _top_pixel(photos) -> str:
    """The orange's highest point as a pixel of the last photo (upper ring: well inside the fruit)."""
    cap = json.loads((photos / "ground_truth" / "capture.json").read_text())
    mesh = trimesh.load(photos / "ground_truth" / cap["mesh"], force="mesh", process=False)
    cam = load_cameras_json(photos / "ground_truth" / "cameras.json")[-1]
    uv, _ = cam.project(mesh.vertices[np.argmax(mesh.vertices[:, 2])][None])
    return f"{cam.name}:{uv[0, 0]:.1f},{uv[0, 1]:.1f}"


def _add_orange(photos, tmp_path, **kw) -> dict:
    opt = AddBerryOptions(num_threads=1, resolution=128, refine=False, target_faces=5000, texture_size=512,
                          calyx="none", top=_top_pixel(photos), keep_work=str(tmp_path / "work"), **kw)
    return add_berry(photos, "orange", tmp_path / "berries", opt)


def test_board_spec_parsing():
    spec = parse_board("squares=12x12,square=15,marker=11,dict=DICT_4X4_100")
    assert spec == BoardSpec() and spec.size_m == pytest.approx((0.18, 0.18))
    assert parse_board(spec.describe()) == spec
    for bad, what in (("squares=12,square=15", "COLSxROWS"), ("square=15,marker=20", "marker < square"),
                      ("dict=DICT_9X9_1", "dictionary"), ("size=3", "unknown key"),
                      ("squares=20x20,dict=DICT_4X4_50", "do not fit")):
        with pytest.raises(InputError, match=what):
            parse_board(bad)


@pytest.mark.blender
def test_smooth_orange_registers_and_reconstructs(orange_photos, tmp_path):
    """Measured (1 thread): 30/30 registered, Chamfer 0.388 % of the length; bound: the issue's 1 %
    target. At 30 photos COLMAP's ratio 0.8 registers all of them already (the second matching
    at 0.9 is needed with 20, docs/photogrammetry.md). Mutant rejected: a stricter ratio test
    (``match_max_ratio = retry_match_max_ratio = 0.6``): 26/30 registered."""
    qa = _add_orange(orange_photos, tmp_path, scale=f"camera_distance={ORANGE_DISTANCE_M}")
    surf = qa["ground_truth"]["surface"]
    print(f"orange: {qa['registered']}/{qa['photos']} registered, Chamfer {100 * surf['chamfer_rel_length']:.3f} % "
          f"of the length, centre error max {100 * qa['ground_truth']['cameras']['centre_error_rel_max']:.2f} %")
    assert qa["registered"] >= 0.9 * qa["photos"], qa["unregistered"]
    assert surf["chamfer_rel_length"] < 0.010, surf
    # The peel is what a registration failure would be blamed on: its SIFT features per 1000 mask
    # pixels are under the weak-texture line (measured median 10.4, max 12.7; the strawberry scan 16.8, min 15.0), and
    # the cause then names the remedies that exist for a featureless skin (issue 23, item 6).
    from photogrammetry.sfm import FEW_FEATURES_PER_KPX, registration_failure_cause

    assert qa["features"]["median_per_kpx"] < FEW_FEATURES_PER_KPX, qa["features"]
    cause = registration_failure_cause(1, sorted(qa["features"]["per_photo"]), qa["features"])
    assert cause.startswith("few features on the fruit") and {"--board", "--background"} <= set(
        assert_hints_exist(cause))


@pytest.mark.blender
def test_board_gives_poses_and_metric_scale(orange_board_photos, tmp_path):
    """The scale comes from the board alone. Measured (1 thread): 30/30 registered, board in 30,
    Chamfer 0.399 %, scale error +0.0004 % (-0.003 % and -0.012 % on two other captures); bound
    0.2 %. Mutants rejected: the board's squares given as 16 mm instead of 15 (scale error +6.7 %);
    `--background auto` judging the board capture a scene (Chamfer 2.65 %, seen at the merge)."""
    qa = _add_orange(orange_board_photos, tmp_path, board=ORANGE_BOARD)
    surf, board = qa["ground_truth"]["surface"], qa["board"]
    print(f"orange + board: {qa['registered']}/{qa['photos']} registered ({len(board['added'])} from the board "
          f"alone), board in {board['photos_with_board']} photos; Chamfer {100 * surf['chamfer_rel_length']:.3f} %, "
          f"scale error {100 * surf['scale_error_rel']:+.3f} %")
    assert qa["scale"]["method"] == "board" and qa["scale"]["how"].startswith("from the board")
    assert qa["registered"] >= 0.9 * qa["photos"], qa["unregistered"]
    assert board["photos_with_board"] >= 0.8 * qa["photos"], board
    assert surf["chamfer_rel_length"] < 0.010, surf
    assert abs(surf["scale_error_rel"]) < 0.002, surf
    # The board is kept out of the masks: no mask reaches the bottom corners, where only the
    # board and the backdrop are.
    for m in sorted((tmp_path / "work" / "masks").glob("*.png"))[::5]:
        mask = cv2.imread(str(m), cv2.IMREAD_GRAYSCALE) > 0
        assert not mask[-40:, :60].any() and not mask[-40:, -60:].any(), m.name


@pytest.mark.blender
def test_board_not_found_names_the_count_and_the_option(orange_board_photos, tmp_path, capsys):
    wrong = ORANGE_BOARD.replace("DICT_4X4_100", "DICT_5X5_100")
    rc = cli_main(["add-berry", str(orange_board_photos), "--id", "orange", "--out", str(tmp_path / "b"),
                   "--board", wrong, "--calyx", "none", "--top", "photo_000.jpg:320,240"])
    err = capsys.readouterr().err
    assert rc != 0 and "Traceback" not in err
    assert "board" in err and "found in 0 of 30 photos" in err and "--board" in err and "--scale" in err, err
