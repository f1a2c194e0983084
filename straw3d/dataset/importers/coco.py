"""COCO keypoints JSON (as CVAT, MMPose, Label Studio and ``straw3d export-coco`` write it).

Read: ``images`` (``id``, ``file_name``, ``width``, ``height``), ``categories`` (``keypoints``: the
point names ``--top``/``--tip`` name; ``index:N`` for the N-th, 0-based; a bare number is a name,
never an index, so a category whose points are called "1".."5" maps as its labels say) and
``annotations`` (``keypoints`` as ``[x, y, v] * K`` with v = 0 not labelled -- that key point is
imported as absent, the berry kept; a berry with neither point labelled is a problem --, 1
labelled but hidden, 2 visible; ``bbox``
``[x, y, w, h]``; ``segmentation`` as polygons or RLE, compressed or not; ``iscrowd``: CVAT
marks its RLE masks so, which is why a crowd annotation with key points still counts as a berry).

A file written by ``export-coco`` from a scene dataset (docs/dataset_format.md, "COCO export") may
have a ``picking_point`` key point and an ``occlusion`` field per annotation: both are kept in the
crop's ``source`` (``picking_point_px``, ``occlusion``); files without them read as before.

Coordinates: COCO key points are pixel-centre coordinates (what ``export-coco`` writes and
detectron2 assumes), boxes and polygons corner coordinates. Annotations of a category named like
``--calyx-label`` (default ``calyx``) are cut out of the berry whose box holds their centre.
Images are looked for at ``--images DIR/file_name``, beside the JSON, and in ``images/`` beside
it (``export-coco``'s layout), by their path and by their base name.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from straw3d.dataset.coco import PICKING_POINT
from straw3d.dataset.importers.assign import Owner, assign_nearest
from straw3d.dataset.importers.records import BerryRecord, KeypointMapping, PhotoRecord, Problem, in_image, resolve_image
from straw3d.errors import InputError


def _load(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(path, f"not a readable JSON file: {e}") from None
    if not isinstance(doc, dict) or not all(isinstance(doc.get(k), list) for k in ("images", "annotations", "categories")):
        raise InputError(path, "not a COCO file: expected lists 'images', 'annotations' and 'categories' "
                               "(is this a LabelMe file? pass --format labelme)")
    return doc


def rle_counts(counts) -> list[int]:
    """Run lengths of a COCO RLE: a list of ints, or the compressed string pycocotools writes."""
    if isinstance(counts, list):
        return [int(c) for c in counts]
    s, out, p = str(counts), [], 0
    while p < len(s):
        x, k, more = 0, 0, True
        while more:
            c = ord(s[p]) - 48
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p += 1
            k += 1
            if not more and (c & 0x10):
                x |= -1 << (5 * k)
        if len(out) > 2:
            x += out[-2]
        out.append(x)
    return out


def rle_decode(rle: dict) -> np.ndarray:
    """(h, w) bool mask of a COCO RLE (runs alternate 0, 1, ... in column-major order)."""
    h, w = (int(v) for v in rle["size"])
    flat = np.zeros(h * w, bool)
    pos, val = 0, False
    for n in rle_counts(rle["counts"]):
        if n < 0 or pos + n > h * w:
            raise ValueError("run lengths do not fit the mask size")
        if val:
            flat[pos:pos + n] = True
        pos += n
        val = not val
    return flat.reshape(w, h).T


def _polygons(seg) -> list[np.ndarray]:
    return [np.asarray(p, float).reshape(-1, 2) for p in seg if isinstance(p, list) and len(p) >= 6]


def read_coco(paths, mapping: KeypointMapping, images_dir=None, berry_labels=None,
              calyx_label: str = "calyx") -> tuple[list[PhotoRecord], list[Problem]]:
    """Every photo of the COCO files ``paths``; (photos, ignored) where ``ignored`` lists what was
    deliberately left out (crowd annotations)."""
    photos, ignored = [], []
    for path in paths:
        path = Path(path)
        doc = _load(path)
        cats = {c.get("id"): c for c in doc["categories"] if isinstance(c, dict)}
        berry_cats = {cid: c for cid, c in cats.items() if isinstance(c.get("keypoints"), list) and c["keypoints"]
                      and (not berry_labels or c.get("name") in berry_labels)}
        if not berry_cats:
            raise InputError(path, "unknown label mapping: no category with key points"
                             + (f" named {sorted(berry_labels)}" if berry_labels else "")
                             + f" (categories: {[c.get('name') for c in cats.values()]})", field="categories")
        index = {cid: mapping.indices(c["keypoints"], len(c["keypoints"]), f"{path}: category {c.get('name')!r}")
                 for cid, c in berry_cats.items()}
        picking = {cid: _picking_index(c["keypoints"], index[cid]) for cid, c in berry_cats.items()}
        calyx_cats = {cid for cid, c in cats.items() if c.get("name") == calyx_label and cid not in berry_cats}
        by_image: dict = {}
        for ann in doc["annotations"]:
            if isinstance(ann, dict):
                by_image.setdefault(ann.get("image_id"), []).append(ann)
        for img in sorted((i for i in doc["images"] if isinstance(i, dict)), key=lambda i: str(i.get("id"))):
            name = str(img.get("file_name", ""))
            anns = sorted(by_image.get(img.get("id"), []), key=lambda a: str(a.get("id")))
            berries_anns = [a for a in anns if a.get("category_id") in berry_cats]
            if not berries_anns:
                continue
            size = (int(img.get("width") or 0), int(img.get("height") or 0))
            image = resolve_image(name, [images_dir, path.parent, path.parent / "images"])
            photo = PhotoRecord(annotation_file=path, image_path=image, name=name,
                                declared_size=size if all(size) else None)
            photos.append(photo)
            if image is None:
                looked = ", ".join(str(d) for d in (images_dir, path.parent, path.parent / "images") if d is not None)
                photo.problems.append(Problem(str(path), f"image {img.get('id')} {name!r}",
                                              f"image file not found (looked in {looked}): pass --images DIR"))
                continue
            calyx = [a for a in anns if a.get("category_id") in calyx_cats]
            for ann in berries_anns:
                rec = _berry(ann, index[ann["category_id"]], size, path, photo, ignored, picking[ann["category_id"]])
                if rec is not None:
                    photo.berries.append(rec)
            _cut_calyx(photo, calyx, size)
    return photos, ignored


def _picking_index(names, idx) -> int | None:
    """Index of the key point named ``picking_point`` (export-coco's third point), unless it is
    mapped to the top or the tip."""
    i = names.index(PICKING_POINT) if PICKING_POINT in names else None
    return None if i in idx else i


def _berry(ann, idx, size, path, photo, ignored, picking=None) -> BerryRecord | None:
    what = f"annotation {ann.get('id')} (image {ann.get('image_id')})"
    kps = ann.get("keypoints")
    # CVAT writes a mask as an RLE with iscrowd = 1; a crowd annotation with labelled key points is
    # a berry, one without is a crowd region.
    if ann.get("iscrowd") and not (isinstance(kps, list) and any(float(v) > 0 for v in kps[2::3])):
        ignored.append(Problem(str(path), what, "crowd annotation (iscrowd = 1) without key points"))
        return None
    if not isinstance(kps, list) or len(kps) % 3 or len(kps) < 3 * (max(idx) + 1):
        photo.problems.append(Problem(str(path), what, f"keypoints is not [x, y, v] * K for the category's "
                                                       f"key points: {kps!r:.80}"))
        return None
    pts = {}
    for role, i in zip(("top", "tip"), idx):
        x, y, v = (float(t) for t in kps[3 * i:3 * i + 3])
        if v <= 0:  # not labelled: the key point is absent, the berry is still data
            pts[role] = None
            continue
        if size[0] and size[1] and not in_image(x, y, size):
            photo.problems.append(Problem(str(path), what, f"point outside the image: {role} ({x:.1f}, {y:.1f}) "
                                                           f"on a {size[0]}x{size[1]} image"))
            return None
        pts[role] = (x, y, 1 if v >= 2 else 0)
    if pts["top"] is None and pts["tip"] is None:
        photo.problems.append(Problem(str(path), what, f"berry without key points: neither top (key point {idx[0]}) "
                                                       f"nor tip (key point {idx[1]}) is labelled (v = 0)"))
        return None
    box = None
    if isinstance(ann.get("bbox"), list) and len(ann["bbox"]) == 4:
        bx, by, bw, bh = (float(t) for t in ann["bbox"])
        box = (bx, by, bx + bw, by + bh)
    rec = BerryRecord(annotation=what, top=pts["top"], tip=pts["tip"], box=box)
    if picking is not None and len(kps) >= 3 * (picking + 1):
        x, y, v = (float(t) for t in kps[3 * picking:3 * picking + 3])
        if v > 0:  # v = 0: outside the image or not labelled, nothing to keep
            rec.picking_point = (x, y, 1 if v >= 2 else 0)
    if isinstance(ann.get("occlusion"), dict):
        rec.occlusion = ann["occlusion"]
    seg = ann.get("segmentation")
    try:
        if isinstance(seg, list) and _polygons(seg):
            rec.polygons, rec.mask_source = _polygons(seg), "polygon"
        elif isinstance(seg, dict) and "counts" in seg and "size" in seg:
            rec.mask, rec.mask_source = rle_decode(seg), "rle"
    except (ValueError, TypeError) as e:
        photo.problems.append(Problem(str(path), what, f"segmentation is not a polygon list or an RLE: {e}"))
        return None
    if rec.absent and box is None and not rec.masked:
        # Both points alone frame a crop; one point alone does not.
        photo.problems.append(Problem(str(path), what, f"berry without a box: no bbox or segmentation, and its "
                                                       f"{rec.absent[0]} is not labelled (v = 0)"))
        return None
    return rec


def _cut_calyx(photo: PhotoRecord, calyx_anns, size) -> None:
    if not calyx_anns or not photo.berries:
        return
    owners = [Owner(box=b.box or b.extent()) for b in photo.berries]
    for ann in calyx_anns:
        polys = _polygons(ann.get("segmentation") or [])
        if not polys:
            continue
        centre = np.concatenate(polys).mean(0)
        j = assign_nearest([centre], owners)[0]
        if j is not None:
            photo.berries[j].holes += polys
