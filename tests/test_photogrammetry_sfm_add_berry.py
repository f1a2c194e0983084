"""``add-berry`` end to end on the virtual capture, and every kind of bad input: each fails with a
message naming the file or berry and what to do, and leaves nothing in BERRIES_DIR."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import yaml
from PIL import Image

from photogrammetry.photos_to_berry import AddBerryOptions, add_berry
from photogrammetry.photos import check_photos
from straw3d.berries.asset import load_berry
from straw3d.cli import main as cli_main
from straw3d.errors import BerryError, InputError


def _copy_photos(src, dst, names=None):
    dst.mkdir(parents=True)
    names = names or sorted(p.name for p in src.glob("*.jpg"))
    for n in names:
        shutil.copy2(src / n, dst / n)
    return names


def _assert_nothing_written(berries):
    left = list(berries.iterdir()) if berries.exists() else []
    assert left == [], f"half-written output left in BERRIES_DIR: {left}"


@pytest.mark.blender
@pytest.mark.slow
def test_add_berry_builds_a_loadable_asset_close_to_the_truth(captured_photos, tmp_path):
    berries = tmp_path / "berries"
    # One thread, as the captured_sfm fixture (the thread count's effect is tested there).
    opt = AddBerryOptions(resolution=96, target_faces=8000, texture_size=512, num_threads=1)
    qa = add_berry(captured_photos, "ycb_virtual", berries, opt)
    asset = load_berry(berries / "ycb_virtual")  # verifies the content hash too
    assert [p.name for p in berries.iterdir()] == ["ycb_virtual"]
    meta = yaml.safe_load((berries / "ycb_virtual" / "berry.yaml").read_text())
    pg = meta["photogrammetry"]
    assert pg["scale"]["method"] == "camera_distance" and pg["scale"]["value_m"] == 0.30
    assert pg["registered"] == pg["photos"] == 30
    assert json.loads((berries / "ycb_virtual" / "qa" / "qa.json").read_text())["registered"] == 30
    assert (berries / "ycb_virtual" / "qa" / "sheet.png").is_file()
    gt = qa["ground_truth"]
    print("add-berry on the 30-view capture:", json.dumps({k: gt[k] for k in ("surface",)}),
          "centre error rel mean", gt["cameras"]["centre_error_rel_mean"])
    # Scale from the rig's nominal 0.30 m distance: the true distances vary by the tripod jitter.
    assert abs(gt["surface"]["scale_error_rel"]) < 0.03
    # Measured 0.36 % under the turntable prior (free cameras: 2.3 %, 1.0-2.2 % with threads).
    assert gt["surface"]["chamfer_rel_length"] < 0.01
    length = np.linalg.norm(asset.top - asset.tip)
    assert 0.03 < length < 0.07  # the YCB berry is ~5 cm long


def test_too_few_photos(tmp_path, captured_photos):
    _copy_photos(captured_photos, tmp_path / "p", sorted(p.name for p in captured_photos.glob("*.jpg"))[:5])
    with pytest.raises(InputError, match=r"found 5 photos.*at least 8"):
        add_berry(tmp_path / "p", "b", tmp_path / "berries")
    _assert_nothing_written(tmp_path / "berries")


def test_truncated_photo_is_named(tmp_path, captured_photos):
    names = _copy_photos(captured_photos, tmp_path / "p")
    bad = tmp_path / "p" / names[4]
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])
    with pytest.raises(InputError, match=rf"{names[4]}.*cannot read this photo.*re-copy"):
        add_berry(tmp_path / "p", "b", tmp_path / "berries")
    (tmp_path / "p" / names[4]).write_bytes(b"not a jpeg at all")
    with pytest.raises(InputError, match=rf"{names[4]}.*cannot read"):
        check_photos(tmp_path / "p")
    _assert_nothing_written(tmp_path / "berries")


def test_mixed_resolutions_are_named(tmp_path, captured_photos):
    names = _copy_photos(captured_photos, tmp_path / "p")
    odd = tmp_path / "p" / names[2]
    with Image.open(odd) as im:
        im.resize((400, 300)).save(odd, quality=90)
    with pytest.raises(InputError, match=rf"{names[2]}.*different sizes.*400x300"):
        add_berry(tmp_path / "p", "b", tmp_path / "berries")
    _assert_nothing_written(tmp_path / "berries")


def test_no_exif_falls_back_and_says_so(tmp_path, captured_photos):
    names = _copy_photos(captured_photos, tmp_path / "p", sorted(p.name for p in captured_photos.glob("*.jpg"))[:8])
    for n in names:
        with Image.open(tmp_path / "p" / n) as im:
            im.load()
            im.save(tmp_path / "p" / n, quality=95)  # Pillow drops EXIF unless asked to keep it
    ps = check_photos(tmp_path / "p")
    assert ps.focal_source == "fallback" and ps.focal_px == pytest.approx(1.2 * 640)
    assert ps.warnings and "no EXIF focal length" in ps.warnings[0] and names[0] in ps.warnings[0]


def test_folder_without_a_berry(tmp_path):
    photos = tmp_path / "p"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for i in range(10):
        img = np.clip(240 + rng.normal(0, 1.5, (240, 320, 3)), 0, 255).astype(np.uint8)
        Image.fromarray(img).save(photos / f"empty_{i:02d}.jpg", quality=92)
    with pytest.raises(BerryError, match=r"berry 'b'.*no berry found in 10 of 10 photos"):
        add_berry(photos, "b", tmp_path / "berries")
    _assert_nothing_written(tmp_path / "berries")


def test_failed_reconstruction_names_berry_count_and_cause(tmp_path, captured_photos):
    # Every third photo of the lower ring and a few of the upper one: ~80 degree turns, far too
    # little overlap for structure from motion.
    names = sorted(p.name for p in captured_photos.glob("*.jpg"))
    _copy_photos(captured_photos, tmp_path / "p", names[0:15:3] + names[15:30:5])
    with pytest.raises(BerryError, match=r"berry 'sparse'.*of 8 photos registered.*[Ll]ikely cause"):
        add_berry(tmp_path / "p", "sparse", tmp_path / "berries")
    _assert_nothing_written(tmp_path / "berries")


def test_cli_reports_errors_without_traceback(tmp_path, capsys):
    (tmp_path / "p").mkdir()
    assert cli_main(["add-berry", str(tmp_path / "p"), "--id", "Bad/Id", "--out", str(tmp_path / "b")]) == 2
    assert "berry id 'Bad/Id' is not valid" in capsys.readouterr().err
    assert cli_main(["add-berry", str(tmp_path / "p"), "--id", "ok", "--out", str(tmp_path / "b")]) == 2
    assert "found 0 photos" in capsys.readouterr().err
    _assert_nothing_written(tmp_path / "b")
