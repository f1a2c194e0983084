"""COCO-keypoints export, so MMPose (and any COCO tool) can train on a Straw3D dataset.

Coordinates: COCO key points use pixel-index coordinates (the centre of the top-left pixel is
(0, 0)), which is Straw3D's convention, so ``u, v`` are copied unchanged. COCO boxes and
polygons use corner coordinates (pixel ``i`` spans ``[i, i + 1]``), so the bbox of mask columns
``x0..x1`` is ``[x0, y0, x1 - x0 + 1, y1 - y0 + 1]``. Visibility: 2 = visible, 1 = labelled but
hidden (``self_occluded`` or ``occluded``), 0 = absent: outside the image, or a key point the sample
has not (stored as ``[0, 0, 0]``, as COCO asks).

Occlusion labels (samples rendered with a scene, docs/dataset_format.md "Occlusion labels"):
``segmentation``/``bbox``/``area`` stay the *visible* mask, what COCO evaluators and MMPose crop by;
the amodal mask goes alongside as ``a_segm``/``a_bbox``/``a_area``: the names of KINS's COCO-style
annotation files (Qi et al., "Amodal Instance Segmentation with KINS Dataset", CVPR 2019), which
carry the amodal polygon, box and area as ``a_segm``/``a_bbox``/``a_area`` beside the visible ones
``i_segm``/``i_bbox``/``i_area`` -- as the KINS readers of amodal-segmentation code bases read them
(``ann['a_segm']``, ``ann['i_segm']``; COCOA's detectron conversion instead keeps the amodal mask in
``segmentation`` and adds ``visible_mask``, which would change what ``segmentation`` means here). The
rest is in one extra field ``occlusion``: ``occluded_fraction``, ``keypoint_status`` and
``occluded_by`` as the sample stores them. ``picking_point`` becomes the category's third key point
(skeleton top-tip, top-picking point) when any sample has it. A dataset without occlusion labels
exports as before issue 16: two key points, no extra field.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from straw3d import atomic
from straw3d.dataset.manifest import SHARDS_DIR, load_manifest
from straw3d.dataset.sample import Sample, keypoint_status
from straw3d.dataset.shards import iter_shard

KEYPOINTS = ["top", "tip"]
SKELETON = [[1, 2]]  # COCO skeletons are 1-based
CATEGORY = {"id": 1, "name": "strawberry", "supercategory": "fruit", "keypoints": KEYPOINTS, "skeleton": SKELETON}
PICKING_POINT = "picking_point"  # the cutting point on the stem (render.scene.peduncle)
# With the picking point: the stem runs from the top to it.
CATEGORY_PICKING = {**CATEGORY, "keypoints": KEYPOINTS + [PICKING_POINT], "skeleton": SKELETON + [[1, 3]]}


def coco_keypoints(meta: dict, names=KEYPOINTS) -> tuple[list[float], int]:
    """``[u, v, flag] * len(names)`` and the number labelled (flag > 0): 2 = status ``visible``,
    1 = ``self_occluded``/``occluded`` (or a photo's "labelled but hidden"), 0 = outside the image,
    not a key point of this sample, or absent (a photo's point that was not labelled). The status
    is ``sample.keypoint_status`` (stored, or derived from the visible flags)."""
    w, h = meta["image_size"]
    status = keypoint_status(meta)
    out, n = [], 0
    for name in names:
        kp = meta["keypoints"].get(name)
        # An absent photo key point ([null, null, 0]: not labelled) is COCO's unlabelled [0, 0, 0].
        if kp is not None and kp[0] is not None and -0.5 <= kp[0] <= w - 0.5 and -0.5 <= kp[1] <= h - 0.5:
            out += [float(kp[0]), float(kp[1]), 2 if status[name] == "visible" else 1]
            n += 1
        else:
            out += [0.0, 0.0, 0]
    return out, n


def mask_annotation(mask: np.ndarray) -> dict:
    """bbox, area and polygon segmentation of a 255 = fruit mask, in COCO corner coordinates."""
    fruit = mask == 255
    ys, xs = np.nonzero(fruit)
    if xs.size == 0:
        return {"bbox": [0.0, 0.0, 0.0, 0.0], "area": 0.0, "segmentation": []}
    x0, x1, y0, y1 = int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max())
    contours, _ = cv2.findContours(fruit.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    # findContours returns pixel centres of boundary pixels; +0.5 moves them to COCO's corner frame.
    polys = [(c.reshape(-1, 2) + 0.5).ravel().tolist() for c in contours if len(c) >= 3]
    return {"bbox": [float(x0), float(y0), float(x1 - x0 + 1), float(y1 - y0 + 1)],
            "area": float(fruit.sum()), "segmentation": polys}


def _entries(sample: Sample, image_id: int) -> tuple[dict, dict]:
    m = sample.meta
    w, h = m["image_size"]
    image = {"id": image_id, "file_name": f"{sample.key}.png", "width": int(w), "height": int(h),
             "berry_id": m["berry_id"], "view_index": m["view_index"]}
    if sample.mask is not None:
        region = mask_annotation(sample.mask)
    else:  # an unmasked photo crop: its annotated box (corner coordinates), no outline
        x0, y0, x1, y1 = m["box"]
        region = {"bbox": [float(x0), float(y0), float(x1 - x0), float(y1 - y0)],
                  "area": float((x1 - x0) * (y1 - y0)), "segmentation": []}
    # keypoints / num_keypoints are filled in once the category's key points are known (export_coco).
    ann = {"id": image_id, "image_id": image_id, "category_id": CATEGORY["id"], "iscrowd": 0,
           "keypoints": None, "num_keypoints": None, **region}
    if "angles_deg" in m:
        # Straw3D's pose ground truth, for orientation heads; COCO tools ignore unknown fields.
        ann.update(angles_deg=m["angles_deg"], direction_cam=m["direction_cam"])
    if sample.amodal is not None:  # a scene sample: the whole berry's outline too (KINS's names)
        a = mask_annotation(sample.amodal)
        ann.update(a_segm=a["segmentation"], a_bbox=a["bbox"], a_area=a["area"])
    if "keypoint_status" in m:
        ann["occlusion"] = {"occluded_fraction": m["occluded_fraction"], "keypoint_status": m["keypoint_status"],
                            "occluded_by": m["occluded_by"]}
    return image, ann


def export_coco(dataset_dir, out_path=None, progress: bool = True) -> Path:
    """Write COCO-keypoints JSON (default ``dataset_dir/coco/annotations.json``) and the images.

    Images go to ``images/`` beside the JSON (``file_name`` is relative to it), replaced in one
    rename; image and annotation ids follow the sorted sample keys, so an export is reproducible.
    """
    dataset_dir = Path(dataset_dir)
    manifest = load_manifest(dataset_dir)
    out_path = Path(out_path) if out_path else dataset_dir / "coco" / "annotations.json"
    pairs = []
    with atomic.atomic_dir(out_path.parent / "images", overwrite=True) as img_dir:
        samples_iter = (s for shard in sorted(manifest["shards"], key=lambda s: s["name"])
                        for s in iter_shard(dataset_dir / SHARDS_DIR / shard["name"]))
        for sample in tqdm(samples_iter, total=manifest.get("n_samples"), unit="img", desc="export-coco",
                           disable=not progress):
            ok, buf = cv2.imencode(".png", cv2.cvtColor(sample.rgb, cv2.COLOR_RGB2BGR))
            if not ok:
                raise RuntimeError(f"OpenCV could not encode {sample.key}")
            (img_dir / f"{sample.key}.png").write_bytes(buf.tobytes())
            pairs.append((sample.key, *_entries(sample, 0), sample.meta))
    pairs.sort(key=lambda p: p[0])
    category = CATEGORY_PICKING if any(PICKING_POINT in p[3]["keypoints"] for p in pairs) else CATEGORY
    for i, (_, image, ann, meta) in enumerate(pairs, start=1):
        image["id"] = ann["id"] = ann["image_id"] = i
        ann["keypoints"], ann["num_keypoints"] = coco_keypoints(meta, category["keypoints"])
    doc = {
        "info": {"description": "Straw3D (COCO-keypoints export)", "version": str(manifest.get("format_version", 1)),
                 "software": manifest.get("software", {})},
        "licenses": [{"id": i + 1, "name": b.get("licence", ""), "berry_id": b["id"],
                      "attribution": b.get("attribution", "")} for i, b in enumerate(manifest["berries"])],
        "categories": [category],
        "images": [p[1] for p in pairs],
        "annotations": [p[2] for p in pairs],
    }
    atomic.write_json(out_path, doc, indent=None)
    return out_path
