"""LabelMe JSON (one file per photo, as the LabelMe application saves it).

Fields read: ``shapes`` (``label``, ``points``, ``shape_type``, ``group_id``, ``flags``, ``mask``),
``imagePath``, ``imageData``, ``imageHeight``, ``imageWidth``; ``version`` and unknown keys are
ignored. Berries are ``rectangle``, ``polygon``, ``circle`` or ``mask`` shapes (every such shape
not labelled as a key point or as the calyx, or only those named by ``--berry-label``); key points
are ``point`` shapes labelled ``--top``/``--tip``; ``polygon`` shapes labelled ``--calyx-label``
(default ``calyx``) are cut out of the berry holding their centre.

``--top``/``--tip`` are point *labels*, also when they look like numbers: real files label their
points "1".."5" (the greenhouse files of ``../shared/data/strawberrypose_greenhouse``: "2" is the
top, "3" the tip), and reading ``--top 2`` as an index took the wrong point of every berry
(issue 21). ``--top index:N`` takes the N-th point (0-based) inside each berry in file order.
A berry with no point of one label inside it keeps that key point as *absent* (the annotator
left it out); a berry with neither is a problem.

What real files look like, and how each is handled:

* ``group_id`` is usually ``null``: a point belongs to the berry whose shape contains it
  (:mod:`straw3d.dataset.importers.assign`: by geometry, one top and one tip per berry, the
  nearest owner where boxes overlap -- never by file order). When a point and exactly one berry
  shape share a ``group_id``, that pairing is used.
* ``imageData`` holds the image (base64) or is ``null``; then ``imagePath`` is relative to the
  JSON file and may be a Windows path (``..\\images\\IMG_0042.JPG``); the image is also looked
  for by its base name beside the JSON and in ``--images DIR``.
* Coordinates are LabelMe's canvas coordinates, in which pixel ``i`` spans ``[i, i + 1]``
  (corner coordinates, like COCO polygons): a point at ``x`` is at pixel-centre ``x - 0.5``.
* A point shape with a flag ``occluded`` or ``hidden`` set (LabelMe's per-shape flags) is stored as
  not visible; LabelMe has no visibility of its own.
* LabelMe applies the JPEG's EXIF orientation before showing it; so does this reader.
"""

from __future__ import annotations

import base64
import io
import json
from pathlib import Path

import numpy as np

from straw3d.dataset.importers.assign import Owner, assign_nearest, assign_pairs, assign_unique
from straw3d.dataset.importers.records import BerryRecord, KeypointMapping, PhotoRecord, Problem, in_image, resolve_image
from straw3d.errors import InputError

OWNER_TYPES = ("rectangle", "polygon", "circle", "mask")
HIDDEN_FLAGS = ("occluded", "hidden")


def _load(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(path, f"not a readable JSON file: {e}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("shapes"), list):
        raise InputError(path, "not a LabelMe file: expected a 'shapes' list "
                               "(is this a COCO file? pass --format coco)")
    return doc


def _owner_geometry(shape: dict, size) -> tuple[Owner, BerryRecord]:
    """(region for assignment, berry record without key points) of a berry shape."""
    pts = np.asarray(shape["points"], float).reshape(-1, 2)
    kind = shape.get("shape_type") or "polygon"
    rec = BerryRecord(annotation="", top=(0, 0, 0), tip=(0, 0, 0))
    if kind == "polygon":
        if len(pts) < 3:
            raise ValueError(f"a polygon needs 3 points, has {len(pts)}")
        rec.polygons, rec.mask_source = [pts], "polygon"
        box = (*pts.min(0), *pts.max(0))
        owner = Owner(polygon=pts)
    elif kind == "circle":
        if len(pts) != 2:
            raise ValueError("a circle is [centre, point on the rim]")
        r = float(np.linalg.norm(pts[1] - pts[0]))
        a = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        poly = pts[0] + r * np.stack([np.cos(a), np.sin(a)], 1)
        rec.polygons, rec.mask_source = [poly], "polygon (circle)"
        box = (*poly.min(0), *poly.max(0))
        owner = Owner(polygon=poly)
    elif kind == "mask":
        if not shape.get("mask") or len(pts) != 2:
            raise ValueError("a mask shape needs its bounding box (2 points) and a base64 'mask' PNG")
        from PIL import Image

        with Image.open(io.BytesIO(base64.b64decode(shape["mask"]))) as im:
            local = np.asarray(im.convert("L")) > 0
        x1, y1 = int(pts[:, 0].min()), int(pts[:, 1].min())
        full = np.zeros((size[1], size[0]), bool)
        h = max(0, min(local.shape[0], size[1] - y1))
        w = max(0, min(local.shape[1], size[0] - x1))
        full[y1:y1 + h, x1:x1 + w] = local[:h, :w]
        rec.mask, rec.mask_source = full, "labelme mask"
        box = (float(x1), float(y1), float(x1 + local.shape[1]), float(y1 + local.shape[0]))
        owner = Owner(box=box)
    else:  # rectangle: two opposite corners (any order), or four in newer versions
        if len(pts) < 2:
            raise ValueError("a rectangle needs two corners")
        box = (*pts.min(0), *pts.max(0))
        owner = Owner(box=box)
    rec.box = tuple(float(v) for v in box)
    return owner, rec


def read_labelme(paths, mapping: KeypointMapping, images_dir=None, berry_labels=None,
                 calyx_label: str = "calyx") -> tuple[list[PhotoRecord], list[Problem]]:
    """Every LabelMe file of ``paths`` as a photo; (photos, ignored shapes)."""
    photos, ignored = [], []
    index = {role: mapping.index_of(spec, role) for role, spec in mapping.specs()}
    names_mode = index["top"] is None and index["tip"] is None
    if not names_mode and None in index.values():
        raise InputError(None, "give --top and --tip both as point labels or both as indices (index:N)", field="--tip")
    if not names_mode and index["top"] == index["tip"]:
        raise InputError(None, f"--top and --tip both name point index:{index['top']}", field="--tip")
    labels: dict[Path, list[str]] = {}
    for path in paths:
        path = Path(path)
        doc = _load(path)
        labels[path] = sorted({str(s["label"]) for s in doc["shapes"] if isinstance(s, dict)
                               and s.get("shape_type") == "point" and s.get("label") is not None}, key=_label_order)
        photos.append(_photo(path, doc, mapping, names_mode, index, images_dir, berry_labels, calyx_label, ignored))
    if names_mode:
        for role, name in mapping.specs():
            if photos and not any(name in ls for ls in labels.values()):
                raise InputError(photos[0].annotation_file if len(photos) == 1 else photos[0].annotation_file.parent,
                                 _unknown_label(role, name, labels), field=f"--{role}")
    return photos, ignored


def _label_order(label: str):
    """Numbers in numeric order ("2" before "10"), then the other labels alphabetically."""
    return (0, int(label), "") if label.isdigit() else (1, 0, label)


def _unknown_label(role: str, name: str, labels: dict) -> str:
    """The message for a --top/--tip label that no file has: the labels each file has, and what to pass."""
    listed = [f"{p.name}: {ls}" for p, ls in list(labels.items())[:5]]
    if len(labels) > 5:
        listed.append(f"... and {len(labels) - 5} more files")
    every = sorted({l for ls in labels.values() for l in ls}, key=_label_order)
    hint = f"pass --{role} with one of those labels" + (f", e.g. --{role} {every[0]}" if every else "")
    if name.strip().isdigit():
        hint += f"; for the point at 0-based position {name} inside each berry (file order), --{role} index:{name}"
    return (f"unknown label mapping: no point shape is labelled {name!r} in any file (point labels per file: "
            f"{'; '.join(listed)}); {hint}")


def _photo(path, doc, mapping, names_mode, index, images_dir, berry_labels, calyx_label, ignored) -> PhotoRecord:
    where = str(path)
    size = (int(doc.get("imageWidth") or 0), int(doc.get("imageHeight") or 0))
    image_path_field = doc.get("imagePath") or ""
    photo = PhotoRecord(annotation_file=path, declared_size=size if all(size) else None,
                        name=Path(str(image_path_field).replace("\\", "/")).name or path.name)
    if doc.get("imageData"):
        try:
            photo.image_bytes = base64.b64decode(doc["imageData"])
        except (ValueError, TypeError) as e:
            photo.problems.append(Problem(where, "imageData", f"not base64 image data: {e}"))
            return photo
    else:
        photo.image_path = resolve_image(str(image_path_field), [path.parent, images_dir])
        if photo.image_path is None:
            photo.problems.append(Problem(where, f"imagePath {image_path_field!r}",
                                          f"image not found beside {path.name} (and no imageData): pass --images DIR"))
            return photo
    shapes = [s for s in doc["shapes"] if isinstance(s, dict)]
    point_names = {mapping.top, mapping.tip} if names_mode else set()
    owners, recs, points, calyx = [], [], [], []
    for i, s in enumerate(shapes):
        kind, label = s.get("shape_type") or "polygon", s.get("label")
        what = f"shape {i} ({kind} {label!r})"
        if kind == "point":
            if names_mode and label not in point_names:
                ignored.append(Problem(where, what, "point with another label"))
                continue
            if label == calyx_label:
                continue
            points.append((i, s, what))
        elif kind in OWNER_TYPES and label == calyx_label:
            calyx.append(np.asarray(s.get("points"), float).reshape(-1, 2))
        elif kind in OWNER_TYPES and (berry_labels is None or label in berry_labels) and label not in point_names:
            try:
                owner, rec = _owner_geometry(s, size)
            except (ValueError, TypeError, OSError) as e:
                photo.problems.append(Problem(where, what, f"unreadable {kind}: {e}"))
                continue
            rec.annotation = what
            owners.append((owner, s.get("group_id")))
            recs.append(rec)
        else:
            ignored.append(Problem(where, what, f"{kind} shape is not a berry here"))
    # Key points: pixel-centre coordinates, inside the image, then tied to their berry.
    pts = []
    for i, s, what in points:
        try:
            (x, y), = np.asarray(s["points"], float).reshape(1, 2)
        except (ValueError, TypeError, KeyError):
            photo.problems.append(Problem(where, what, f"a point needs one [x, y], got {s.get('points')!r}"))
            continue
        u, v = x - 0.5, y - 0.5
        if photo.declared_size and not in_image(u, v, photo.declared_size):
            photo.problems.append(Problem(where, what, f"point outside the image: ({x:.1f}, {y:.1f}) on a "
                                                       f"{size[0]}x{size[1]} image"))
            continue
        flags = s.get("flags") or {}
        visible = 0 if any(flags.get(f) for f in HIDDEN_FLAGS) else 1
        pts.append({"what": what, "label": s.get("label"), "xy": (x, y), "uv": (u, v, visible),
                    "group": s.get("group_id")})
    found = [dict() for _ in recs]
    regions = [o for o, _ in owners]
    if names_mode:
        _tie_named(pts, mapping, owners, found, where, photo)
    else:
        owner_of = assign_nearest([p["xy"] for p in pts], regions)
        for j in range(len(recs)):
            mine = [p for p, o in zip(pts, owner_of) if o == j]  # file order within the berry
            for role, i in index.items():
                if i < len(mine):
                    found[j][role] = mine[i]["uv"]
    for rec, got in zip(recs, found):
        if not got:
            what = (f"no {mapping.top!r} or {mapping.tip!r} point inside it" if names_mode
                    else "no point inside it")
            photo.problems.append(Problem(where, rec.annotation, f"berry without key points: {what}"))
            continue
        # One point missing: the berry is kept and that key point is marked absent (None).
        rec.top, rec.tip = got.get("top"), got.get("tip")
        photo.berries.append(rec)
    if calyx and photo.berries:
        kept = [Owner(box=b.box) for b in photo.berries]
        for poly, j in zip(calyx, assign_nearest([c.mean(0) for c in calyx], kept)):
            if j is not None:
                photo.berries[j].holes.append(poly)
    return photo


def _tie_named(pts, mapping, owners, found, where, photo) -> None:
    """Fill ``found[owner] = {"top": uv, "tip": uv}``: explicit group_ids first, then geometry."""
    regions = [o for o, _ in owners]
    by_role = {"top": [p for p in pts if p["label"] == mapping.top],
               "tip": [p for p in pts if p["label"] == mapping.tip]}
    used: set[int] = set()
    for role, plist in by_role.items():
        for p, o in zip(plist, _explicit_groups(plist, owners)):
            if o is not None and role not in found[o]:
                found[o][role] = p["uv"]
                used.add(id(p))
    free = {r: [p for p in plist if id(p) not in used] for r, plist in by_role.items()}
    empty = [j for j in range(len(regions)) if not found[j]]
    for i, k, j in assign_pairs([p["xy"] for p in free["top"]], [p["xy"] for p in free["tip"]],
                                [regions[j] for j in empty]):
        found[empty[j]].update(top=free["top"][i]["uv"], tip=free["tip"][k]["uv"])
        used |= {id(free["top"][i]), id(free["tip"][k])}
    # Points not in a pair: to a berry that lacks that role (one given by group_id, or a berry whose
    # other point the annotator left out), at most one per berry, by geometry.
    for role in ("top", "tip"):
        rest = [p for p in by_role[role] if id(p) not in used]
        lacking = [j for j in range(len(regions)) if role not in found[j]]
        for p, g in zip(rest, assign_unique([p["xy"] for p in rest], [regions[j] for j in lacking])):
            if g is not None:
                found[lacking[g]][role] = p["uv"]
                used.add(id(p))
    for role in ("top", "tip"):
        for p in by_role[role]:
            if id(p) not in used:
                photo.problems.append(Problem(where, p["what"], f"{role} point lies in no berry's box or outline "
                                                                "(or in one that already has its pair)"))


def _explicit_groups(points: list[dict], owners) -> list[int | None]:
    """Owner index of each point whose group_id is shared with exactly one berry shape."""
    out = []
    for p in points:
        g = p["group"]
        match = [j for j, (_, og) in enumerate(owners) if g is not None and og == g]
        out.append(match[0] if len(match) == 1 else None)
    return out
