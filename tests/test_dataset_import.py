"""``straw3d import-annotations``: COCO, LabelMe and YOLO-pose files -> key-point-only shards.

Round trips start from real Cycles renders (the training fixture's dataset): ``export-coco``, and
LabelMe / YOLO-pose files written the way those tools write them (tests/fixtures/annotations.py).
Each imported crop must give back the original key points moved by its recorded affine (0.05 px;
the issue asks for 0.5) and the original mask cut the same way (IoU >= 0.99).

Mutants each check was seen to fail on (applied one at a time, the tests called on a cached
render of the training fixture, then reverted):
* LabelMe points read without the corner -> centre shift (``x - 0.5`` -> ``x``): the LabelMe
  round trip is off by 0.74 px.
* YOLO key points read as corner coordinates (``x * W - 0.5``): the YOLO round trip is off by 0.72 px.
* Polygons filled without the -0.5 shift in ``crop.rasterise``: COCO mask IoU 0.981.
* Points tied to berries in file order (n-th top and tip -> n-th berry) instead of by geometry:
  the overlapping-boxes test gets the other berry's tip (220 px off).
* The crop affine's ``+ 0.5`` dropped (``CropWindow.affine``): the blob centroid is 2 px off.
* RLE decoded row-major (``flat.reshape(h, w)``): the RLE decode test fails.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from straw3d.cli import main
from straw3d.dataset.importers.build import import_annotations
from straw3d.dataset.importers.crop import CropWindow, cut_rgb, rasterise, resample_mask, square_window
from straw3d.dataset.manifest import load_manifest
from straw3d.dataset.torch_data import iter_samples
from straw3d.dataset.verify import verify_dataset
from straw3d.errors import InputError

from fixtures.annotations import dataset_samples, write_labelme, write_yolo

KP_TOL_PX = 0.05
REPO = Path(__file__).resolve().parents[1]
TEMPLE = REPO / "samples" / "middlebury_templeSparseRing"


@pytest.fixture(scope="session")
def rendered(train_dataset):
    return {s.key: s for s in dataset_samples(train_dataset)}


def _iou(a, b):
    a, b = a > 0, b > 0
    return float((a & b).sum()) / max(1, int((a | b).sum()))


def check_round_trip(imported_dir, originals: dict, truth: dict, expect_masked=None) -> dict:
    """Compare every imported crop with its original render; returns counts."""
    n = masked = 0
    for s in iter_samples(imported_dir):
        photo = truth[s.meta["source"]["photo"]]
        orig = originals[photo["keys"][s.meta["view_index"]]]
        off = np.asarray(photo["offsets"][s.meta["view_index"]], float)
        A = np.asarray(s.meta["crop"]["A"])
        for role in ("top", "tip"):
            u, v, vis = orig.meta["keypoints"][role]
            want = A[:2, :2] @ (np.array([u, v]) + off) + A[:2, 2]
            got = np.array(s.meta["keypoints"][role][:2])
            assert np.linalg.norm(got - want) <= KP_TOL_PX, (s.key, role, got, want)
            assert s.meta["keypoints"][role][2] == vis, (s.key, role)
        if s.meta["masked"]:
            W, H = photo["size"]
            full = np.zeros((H, W), bool)
            sz = orig.mask.shape[0]
            full[int(off[1]):int(off[1]) + sz, int(off[0]):int(off[0]) + sz] = orig.mask == 255
            x0, y0, side = s.meta["crop"]["window_px"]
            want = resample_mask(rasterise(CropWindow(x0, y0, side, 256), mask=full), 256)
            assert _iou(s.mask, want) >= 0.99, (s.key, _iou(s.mask, want))
            masked += 1
        n += 1
    if expect_masked is not None:
        assert masked == expect_masked
    return {"n": n, "masked": masked}


# ---- crop geometry -------------------------------------------------------------------------
def test_crop_affine_moves_a_pixel_exactly():
    # A smooth blob centred on pixel (210.3, 120.6): area and bilinear resampling keep its centroid.
    ys, xs = np.mgrid[:300, :400]
    blob = np.exp(-((xs - 210.3) ** 2 + (ys - 120.6) ** 2) / (2 * 5.0**2)).astype(np.float32)
    photo = np.repeat(blob[..., None], 3, axis=2)
    for win in (CropWindow(180, 90, 64, 256), CropWindow(150, 60, 512, 256), square_window((200, 100, 230, 150), 0.08, 32)):
        crop = cut_rgb(photo, win, (0, 0, 0)).astype(float)[..., 0]
        cy, cx = np.mgrid[:crop.shape[0], :crop.shape[1]]
        centroid = np.array([(crop * cx).sum(), (crop * cy).sum()]) / crop.sum()
        want = (win.affine() @ [210.3, 120.6, 1])[:2]
        assert np.linalg.norm(centroid - want) < 0.02 * max(1.0, win.scale), (win, centroid, want)
        assert np.allclose(win.to_crop([[210.3, 120.6]])[0], want)


def test_crop_past_the_edge_is_padded_and_recorded():
    win = square_window((-20, 10, 80, 90), 0.08, 64)
    assert win.padding(200, 100) == [28, 8, 0, 8]
    crop = cut_rgb(np.full((100, 200, 3), 200, np.uint8), win, (7, 8, 9))
    assert tuple(crop[32, 0]) == (7, 8, 9) and tuple(crop[32, -1]) == (200, 200, 200)


# ---- round trips ---------------------------------------------------------------------------
def test_coco_export_round_trip(train_dataset, rendered, tmp_path):
    from straw3d.dataset.coco import export_coco

    ann = export_coco(train_dataset, tmp_path / "coco" / "annotations.json", progress=False)
    out = tmp_path / "imported"
    assert main(["import-annotations", str(ann), "--format", "coco", "--top", "top", "--tip", "tip",
                 "--out", str(out)]) == 0
    assert verify_dataset(out) == []
    truth = {f"{k}.png": {"keys": [k], "offsets": [(0, 0)], "size": (256, 256)} for k in rendered}
    counts = check_round_trip(out, rendered, truth, expect_masked=len(rendered))
    assert counts["n"] == len(rendered)
    m = load_manifest(out)
    assert m["extra"]["ground_truth"] == "keypoints_only" and m["extra"]["n_masked"] == len(rendered)
    # A tight rendered crop plus the margin reaches past the 256 px "photo": padded, and said so.
    metas = [s.meta for s in iter_samples(out)]
    assert any(mt["crop"]["padded"] for mt in metas)
    assert all(mt["crop"]["padded"] == any(mt["crop"]["pad_px"]) for mt in metas)
    # Key point indices (written index:N; a bare number would be a name) work as well as names;
    # the imported set exports to COCO again.
    again = tmp_path / "by_index"
    import_annotations([ann], "coco", "index:0", "index:1", again, progress=False)
    assert [s.meta["keypoints"] for s in iter_samples(again)] == [mt["keypoints"] for mt in metas]
    doc = json.loads(export_coco(out, tmp_path / "re" / "a.json", progress=False).read_text())
    assert len(doc["annotations"]) == len(rendered) and "angles_deg" not in doc["annotations"][0]


def _rle_runs(mask) -> list[int]:
    """COCO run lengths (column-major, starting with zeros) of a 0/255 mask."""
    flat = (np.asarray(mask).T.ravel() > 0).astype(np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flat, [1 - flat[-1]]])))
    runs = np.diff(np.concatenate([[0], edges]))
    return [int(r) for r in runs] if flat[0] == 0 else [0] + [int(r) for r in runs]


def _rle_string(counts) -> str:
    """pycocotools' compressed RLE (rleToString, written from its C source's algorithm)."""
    out = []
    for i, x in enumerate(counts):
        x = int(x) - (int(counts[i - 2]) if i > 2 else 0)
        more = True
        while more:
            c = x & 0x1F
            x >>= 5
            more = (x != -1) if (c & 0x10) else (x != 0)
            out.append(chr((c | (0x20 if more else 0)) + 48))
    return "".join(out)


def test_coco_rle_masks_as_cvat_writes_them(train_dataset, rendered, tmp_path):
    """Masks as RLE: compressed strings (pycocotools) and CVAT's uncompressed lists with iscrowd = 1."""
    from straw3d.dataset.coco import export_coco

    ann = export_coco(train_dataset, tmp_path / "coco" / "annotations.json", progress=False)
    doc = json.loads(ann.read_text())
    names = {i["id"]: i["file_name"][:-4] for i in doc["images"]}
    doc["images"] = doc["images"][:8]
    doc["annotations"] = doc["annotations"][:8]
    for k, a in enumerate(doc["annotations"]):
        runs = _rle_runs(rendered[names[a["image_id"]]].mask)
        h, w = rendered[names[a["image_id"]]].mask.shape
        a["segmentation"] = {"size": [h, w], "counts": _rle_string(runs) if k % 2 else runs}
        a["iscrowd"] = 0 if k % 2 else 1
    ann.write_text(json.dumps(doc))
    out = tmp_path / "imported"
    import_annotations([ann], "coco", "top", "tip", out, progress=False)
    truth = {f"{k}.png": {"keys": [k], "offsets": [(0, 0)], "size": (256, 256)} for k in rendered}
    assert check_round_trip(out, rendered, truth, expect_masked=8)["n"] == 8
    assert {s.meta["source"]["mask"] for s in iter_samples(out)} == {"rle"}


def test_labelme_round_trip(rendered, tmp_path):
    samples = list(rendered.values())[:12]
    truth = write_labelme(samples, tmp_path / "labelme")
    out = tmp_path / "imported"
    assert main(["import-annotations", str(tmp_path / "labelme" / "labels"), "--format", "labelme",
                 "--top", "top", "--tip", "tip", "--out", str(out)]) == 0
    assert verify_dataset(out) == []
    counts = check_round_trip(out, rendered, truth, expect_masked=len(truth))
    assert counts["n"] == 2 * len(truth)
    metas = {s.key: s.meta for s in iter_samples(out)}
    # The rectangle berry has no outline: no mask member, masked false.
    unmasked = [m for m in metas.values() if not m["masked"]]
    assert len(unmasked) == len(truth) and all(m["source"]["mask"] is None for m in unmasked)
    assert any(m["source"]["image"] == "embedded (imageData)" for m in metas.values())


def test_yolo_round_trip(rendered, tmp_path):
    samples = list(rendered.values())[:16]
    truth = write_yolo(samples, tmp_path / "yolo")
    out = tmp_path / "imported"
    assert main(["import-annotations", str(tmp_path / "yolo" / "data.yaml"), "--format", "yolo", "--top", "0",
                 "--tip", "1", "--masks", str(tmp_path / "yolo" / "masks"), "--out", str(out)]) == 0
    assert verify_dataset(out) == []
    check_round_trip(out, rendered, truth, expect_masked=len(samples))
    # Without --masks nothing is invented: no mask member, masked false.
    bare = tmp_path / "bare"
    import_annotations([tmp_path / "yolo" / "data.yaml"], "yolo", "0", "1", bare, progress=False)
    assert verify_dataset(bare) == []
    assert all(s.mask is None and s.meta["masked"] is False for s in iter_samples(bare))
    # Label folders with --images find the same berries.
    lab = tmp_path / "labels_only"
    shutil.copytree(tmp_path / "yolo" / "labels" / "train", lab / "labels")
    import_annotations([tmp_path / "yolo" / "data.yaml", lab / "labels"], "yolo", "0", "1", tmp_path / "l",
                       images_dir=tmp_path / "yolo" / "images" / "train", progress=False)
    assert len(list(iter_samples(tmp_path / "l"))) == sum(1 for n in range(16) if n % 4 != 3)


# ---- bad input -----------------------------------------------------------------------------
def _coco_case(tmp_path, train_dataset, damage):
    from straw3d.dataset.coco import export_coco

    ann = export_coco(train_dataset, tmp_path / "coco" / "annotations.json", progress=False)
    doc = json.loads(ann.read_text())
    target = damage(doc, ann.parent)
    ann.write_text(json.dumps(doc))
    return [ann], "coco", target


def _labelme_case(tmp_path, rendered, damage):
    write_labelme(list(rendered.values())[:6], tmp_path / "labelme")
    f = tmp_path / "labelme" / "labels" / "photo_001.json"
    doc = json.loads(f.read_text())
    target = damage(doc, f)
    f.write_text(json.dumps(doc, indent=2))
    return [tmp_path / "labelme" / "labels"], "labelme", target


def _yolo_case(tmp_path, rendered, damage):
    samples = list(rendered.values())[:6]
    write_yolo(samples, tmp_path / "yolo")
    f = tmp_path / "yolo" / "labels" / "train" / f"{samples[1].key}.txt"
    vals = f.read_text().split()
    target = damage(vals, f)
    if vals:
        f.write_text(" ".join(vals) + "\n")
    return [tmp_path / "yolo" / "data.yaml"], "yolo", target


def _drop_image_coco(doc, folder):
    (folder / "images" / doc["images"][1]["file_name"]).unlink()
    return doc["images"][1]["file_name"]


def _point_outside_coco(doc, folder):
    doc["annotations"][2]["keypoints"][0] = 300.0
    return f"annotation {doc['annotations'][2]['id']}"


def _no_point_coco(doc, folder):
    # Neither point labelled (one alone is an absent point: tests/test_dataset_import_labels.py).
    doc["annotations"][3]["keypoints"][0:6] = [0, 0, 0, 0, 0, 0]
    return f"annotation {doc['annotations'][3]['id']}"


def _image_gone_labelme(doc, f):
    doc["imagePath"], doc["imageData"] = "..\\images\\nowhere.png", None
    return "nowhere.png"


def _point_outside_labelme(doc, f):
    pt = next(i for i, s in enumerate(doc["shapes"]) if s["shape_type"] == "point")
    doc["shapes"][pt]["points"] = [[doc["imageWidth"] + 3.0, 10.0]]
    return f"shape {pt}"


def _no_point_labelme(doc, f):
    # The first tip and the first top of photo_001 are the same berry's (tips are listed first).
    for label in ("tip", "top"):
        del doc["shapes"][next(i for i, s in enumerate(doc["shapes"]) if s["label"] == label)]
    return "without key points"


def _image_gone_yolo(vals, f):
    img = f.parents[2] / "images" / "train" / f.with_suffix(".png").name
    img.unlink()
    return f.name


def _point_outside_yolo(vals, f):
    vals[5] = "1.2"
    return "line 1"


def _no_point_yolo(vals, f):
    vals[5:11] = ["0"] * 6
    return "line 1"


CASES = {
    "coco": (_coco_case, {"missing image": _drop_image_coco, "point outside the image": _point_outside_coco,
                          "without key points": _no_point_coco}),
    "labelme": (_labelme_case, {"not found": _image_gone_labelme, "point outside the image": _point_outside_labelme,
                                "without key points": _no_point_labelme}),
    "yolo": (_yolo_case, {"no image": _image_gone_yolo, "point outside the image": _point_outside_yolo,
                          "without key points": _no_point_yolo}),
}


@pytest.mark.parametrize("fmt,problem", [(f, p) for f, (_, d) in CASES.items() for p in d])
def test_bad_input_is_named_or_skipped(fmt, problem, tmp_path, train_dataset, rendered):
    make, damages = CASES[fmt]
    inputs, fmt_, target = make(tmp_path, train_dataset if fmt == "coco" else rendered, damages[problem])
    out = tmp_path / "out"
    top, tip = ("0", "1") if fmt == "yolo" else ("top", "tip")
    with pytest.raises(InputError) as e:
        import_annotations(inputs, fmt_, top, tip, out, progress=False)
    msg = str(e.value)
    reason = "not found" if problem in ("missing image",) else problem
    assert reason in msg and target in msg and "--skip-bad" in msg, msg
    assert not out.exists() and not list(tmp_path.glob(".out.*"))  # never a half-written dataset
    res = import_annotations(inputs, fmt_, top, tip, out, skip_bad=True, progress=False)
    assert verify_dataset(out) == []
    skipped = load_manifest(out)["extra"]["skipped"]
    assert len(skipped) == len(res["skipped"]) >= 1 and any(reason in s["reason"] for s in skipped), skipped


@pytest.mark.parametrize("fmt", ["coco", "labelme", "yolo"])
def test_unknown_label_mapping_always_stops(fmt, tmp_path, train_dataset, rendered):
    make, _ = CASES[fmt]
    inputs, fmt_, _ = make(tmp_path, train_dataset if fmt == "coco" else rendered, lambda *a: "")
    top = "7" if fmt == "yolo" else "stem"
    for skip in (False, True):
        with pytest.raises(InputError, match="unknown label mapping") as e:
            import_annotations(inputs, fmt_, top, "1" if fmt == "yolo" else "tip", tmp_path / "o", skip_bad=skip,
                               progress=False)
        assert "--top" in str(e.value)
    assert not (tmp_path / "o").exists()


def test_points_tied_by_geometry_not_file_order(rendered, tmp_path):
    """Two berries with overlapping boxes; all points listed before the boxes, in shuffled order,
    no group_id: each berry still gets its own top and tip."""
    write_labelme(list(rendered.values())[:2], tmp_path / "lm", offset=(120, 30))
    f = tmp_path / "lm" / "labels" / "photo_000.json"
    doc = json.loads(f.read_text())
    shapes = doc["shapes"]
    pts = [s for s in shapes if s["shape_type"] == "point"]
    boxes = [s for s in shapes if s["shape_type"] != "point"]
    r0, r1 = (np.asarray(b["points"]) for b in boxes)
    assert r0[:, 0].min() < r1[:, 0].max() and r1[:, 0].min() < r0[:, 0].max()  # the boxes overlap
    doc["shapes"] = [pts[3], pts[0], boxes[1], pts[2], boxes[0], pts[1]]
    f.write_text(json.dumps(doc))
    truth = {"photo_000.png": {"keys": [], "offsets": [], "size": (256 + 120, 256 + 30)}}
    # Berry order in the file is now boxes[1] (polygon, the first sample) then boxes[0] (rectangle).
    a, b = list(rendered.values())[:2]
    truth["photo_000.png"].update(keys=[a.key, b.key], offsets=[(0, 0), (120, 30)])
    import_annotations([f], "labelme", "top", "tip", tmp_path / "out", progress=False)
    check_round_trip(tmp_path / "out", rendered, truth)


# ---- real photos ---------------------------------------------------------------------------
def test_real_photos_with_hand_made_labelme_files(tmp_path):
    """Middlebury temple photos (real, 640x480) with LabelMe files written by hand for this test:
    Windows imagePath, no group_id, a calyx outline cut out, two overlapping berries in one
    photo, crops padded where they pass the photo's edge. Not strawberries: the point is that
    real photo files take the same path."""
    out = tmp_path / "temple"
    # templeSR0009.json names its image by an absolute Windows path: found through --images.
    assert main(["import-annotations", str(TEMPLE / "labelme"), "--format", "labelme", "--top", "top",
                 "--tip", "tip", "--out", str(out), "--images", str(TEMPLE),
                 "--licence", "Middlebury MVS data, see samples/README.md"]) == 0
    assert verify_dataset(out) == []
    samples = list(iter_samples(out))
    m = load_manifest(out)
    files = sorted((TEMPLE / "labelme").glob("*.json"))
    n_berries = sum(sum(s["shape_type"] in ("polygon", "rectangle") and s["label"] != "calyx"
                        for s in json.loads(f.read_text())["shapes"]) for f in files)
    assert len(samples) == n_berries == m["n_samples"] and m["extra"]["n_photos"] == len(files)
    assert any(s.meta["crop"]["padded"] for s in samples)
    assert any(s.meta["calyx_masked"] for s in samples)
    card = (out / "README.md").read_text()  # the dataset card, written by the command
    assert "no 3D pose" in card and f"| photos | {len(files)} |" in card and "1 with the calyx cut out" in card
    for s in samples:
        # The hand-placed points, moved by the recorded affine, are where the crop says they are.
        A = np.asarray(s.meta["crop"]["A"])
        for role in ("top", "tip"):
            p = np.asarray(s.meta["source"]["keypoints_px"][role])
            assert np.allclose(A[:2, :2] @ p + A[:2, 2], s.meta["keypoints"][role][:2], atol=1e-6)
        photo = cv2.cvtColor(cv2.imread(str(TEMPLE / Path(s.meta["source"]["image"]).name)), cv2.COLOR_BGR2RGB)
        x0, y0, side = s.meta["crop"]["window_px"]
        raw = cut_rgb(photo, CropWindow(x0, y0, side, 256), s.meta["background"])
        if s.meta["masked"]:
            inside = s.mask == 255
            assert inside.mean() > 0.1
            assert np.array_equal(s.rgb[inside], raw[inside])  # the photo's own pixels inside the mask
        else:
            assert np.array_equal(s.rgb, raw)


def test_rle_decode_column_major_both_forms():
    from straw3d.dataset.importers.coco import rle_decode

    rng = np.random.default_rng(0)
    mask = np.zeros((7, 11), np.uint8)
    mask[2:6, 3:9] = 255
    mask[rng.random((7, 11)) < 0.2] = 255  # ragged, so a transposed or shifted decode differs
    runs = _rle_runs(mask)
    for counts in (runs, _rle_string(runs)):
        assert np.array_equal(rle_decode({"size": [7, 11], "counts": counts}), mask > 0)
