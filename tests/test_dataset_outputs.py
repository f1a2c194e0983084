"""What finalize_dataset and export_coco write: manifest, berry copies, contact sheet, COCO JSON."""

import hashlib
import json

import cv2
import numpy as np
import pytest

from straw3d.berries.asset import load_berry
from straw3d.dataset.coco import export_coco
from straw3d.dataset.contact_sheet import (
    HEADER_H, LABEL_H, TIP_COLOUR, TOP_COLOUR, contact_sheet, header_height, header_lines,
)
from straw3d.dataset.shards import iter_shard


def test_manifest_content(ellipsoid_dataset_master, ellipsoid_asset, ellipsoid_samples):
    root = ellipsoid_dataset_master
    m = json.loads((root / "manifest.json").read_text())
    assert m["n_samples"] == len(ellipsoid_samples) == len(m["samples"])
    assert set(m["samples"]) == {s.key for s in ellipsoid_samples}
    for shard in m["shards"]:
        data = (root / shard["path"]).read_bytes()
        assert shard["sha256"] == "sha256:" + hashlib.sha256(data).hexdigest()
        keys = [s.key for s in iter_shard(root / shard["path"])]
        assert shard["n_samples"] == len(keys)
        assert all(m["samples"][k] == shard["name"] for k in keys)
    (berry,) = m["berries"]
    assert berry["id"] == ellipsoid_asset.id and berry["content_hash"] == ellipsoid_asset.content_hash
    assert berry["licence"] == "CC0" and berry["source"] == ellipsoid_asset.source
    copy = load_berry(root / berry["path"])  # verifies the copy's content hash
    np.testing.assert_array_equal(copy.tip, ellipsoid_asset.tip)
    assert m["config"] == {"render": {"samples": 1}} and m["seeds"] == {"dataset_seed": 11}
    sw = m["software"]
    assert sw["straw3d"] and sw["numpy"] == np.__version__ and sw["python"].startswith("3.") and sw["platform"]
    assert (root / berry["contact_sheet"]).is_file()


def test_contact_sheet_size_and_markers(tmp_path, ellipsoid_samples):
    out = contact_sheet(ellipsoid_samples, tmp_path / "sheet.png", cols=4, tile=64)
    img = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    # 256 px is too narrow for the header on one line: it wraps, LINE_H per further line.
    lines = header_lines(ellipsoid_samples, 4 * 64)
    head = header_height(len(lines))
    assert len(lines) > 1 and head > HEADER_H and "hollow = hidden" in " ".join(lines)
    assert img.shape == (head + 2 * (64 + LABEL_H), 4 * 64, 3)
    # The tiles are at native size here: a visible key point is a filled dot at its own pixel, a
    # hidden one a ring whose centre keeps the image's colour.
    seen = set()
    for i, s in enumerate(ellipsoid_samples):
        r, c = divmod(i, 4)
        for name, colour in (("top", TOP_COLOUR), ("tip", TIP_COLOUR)):
            u, v, visible = s.meta["keypoints"][name]
            px = img[head + r * (64 + LABEL_H) + int(round(v)), c * 64 + int(round(u))].astype(int)
            assert (np.abs(px - colour).max() <= 40) == bool(visible), (s.key, name, px)
            seen.add(visible)
    assert seen == {0, 1}


def test_coco_export(ellipsoid_dataset, ellipsoid_samples):
    out = export_coco(ellipsoid_dataset, progress=False)
    assert out == ellipsoid_dataset / "coco" / "annotations.json"
    doc = json.loads(out.read_text())
    (cat,) = doc["categories"]
    assert cat["keypoints"] == ["top", "tip"] and cat["skeleton"] == [[1, 2]]
    assert len(doc["images"]) == len(doc["annotations"]) == len(ellipsoid_samples)
    by_key = {s.key: s for s in ellipsoid_samples}
    images = {im["id"]: im for im in doc["images"]}
    for ann in doc["annotations"]:
        im = images[ann["image_id"]]
        s = by_key[im["file_name"].removesuffix(".png")]
        assert (im["width"], im["height"]) == (64, 64)
        rgb = cv2.cvtColor(cv2.imread(str(out.parent / "images" / im["file_name"])), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(rgb, s.rgb)
        kp = s.meta["keypoints"]
        assert ann["keypoints"] == [kp["top"][0], kp["top"][1], 2 if kp["top"][2] else 1,
                                    kp["tip"][0], kp["tip"][1], 2 if kp["tip"][2] else 1]
        assert ann["num_keypoints"] == 2
        ys, xs = np.nonzero(s.mask)
        assert ann["bbox"] == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]
        assert ann["area"] == pytest.approx(len(xs))
        assert ann["angles_deg"] == s.meta["angles_deg"] and ann["iscrowd"] == 0
        # The polygon, filled back, covers the mask (corner coordinates: shift back by half a pixel).
        poly = (np.array(ann["segmentation"][0]).reshape(-1, 2) - 0.5).round().astype(np.int32)
        refill = np.zeros_like(s.mask)
        cv2.fillPoly(refill, [poly], 255)
        assert (refill == s.mask).mean() > 0.97
    assert sorted(im["id"] for im in doc["images"]) == list(range(1, len(ellipsoid_samples) + 1))
    flags = [f for a in doc["annotations"] for f in a["keypoints"][2::3]]
    assert 1 in flags and 2 in flags  # the fixture has hidden and visible tops


def test_coco_visibility_flags_follow_the_keypoint_status():
    """v = 2 visible, 1 labelled but hidden (self-occluded or occluded), 0 absent (outside the image,
    or a key point the sample has not); a sample without stored statuses maps its visible flags."""
    from straw3d.dataset.coco import CATEGORY_PICKING, coco_keypoints

    meta = {"image_size": [64, 64],
            "keypoints": {"top": [10.0, 12.0, 1], "tip": [30.0, 40.0, 0], "picking_point": [20.0, 5.0, 0]},
            "keypoint_status": {"top": "visible", "tip": "self_occluded", "picking_point": "occluded"}}
    kps, n = coco_keypoints(meta, CATEGORY_PICKING["keypoints"])
    assert kps == [10.0, 12.0, 2, 30.0, 40.0, 1, 20.0, 5.0, 1] and n == 3
    meta["keypoints"]["picking_point"] = [20.0, -3.0, 0]  # the stem leaves the crop
    assert coco_keypoints(meta, CATEGORY_PICKING["keypoints"])[0][6:] == [0.0, 0.0, 0]
    plain = {"image_size": [64, 64], "keypoints": {"top": [10.0, 12.0, 0], "tip": [30.0, 40.0, 1]}}
    assert coco_keypoints(plain) == ([10.0, 12.0, 1, 30.0, 40.0, 2], 2)
    assert coco_keypoints(plain, CATEGORY_PICKING["keypoints"])[0][6:] == [0.0, 0.0, 0]  # no picking point


def test_coco_export_without_occlusion_labels_is_as_before(ellipsoid_dataset):
    """A dataset without a scene: the category and the annotation fields (names and order) of the
    export before issue 16; no amodal or occlusion field."""
    doc = json.loads(export_coco(ellipsoid_dataset, progress=False).read_text())
    assert doc["categories"] == [{"id": 1, "name": "strawberry", "supercategory": "fruit",
                                  "keypoints": ["top", "tip"], "skeleton": [[1, 2]]}]
    for ann in doc["annotations"]:
        assert list(ann) == ["id", "image_id", "category_id", "iscrowd", "keypoints", "num_keypoints", "bbox",
                             "area", "segmentation", "angles_deg", "direction_cam"]
