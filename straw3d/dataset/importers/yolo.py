"""Ultralytics YOLO-pose labels: one ``.txt`` per image and the dataset YAML.

Each line is ``class cx cy w h x1 y1 [v1] x2 y2 [v2] ...``, everything normalised by the image's
width and height; the YAML's ``kpt_shape: [K, D]`` says how many points a line has and whether
each carries a visibility (D = 3: 0 not labelled -- written ``0 0 0`` --, 1 labelled but hidden,
2 visible; D = 2: ``0 0`` is not labelled). A key point not labelled is imported as absent and the
berry kept; a line with neither point labelled is a problem. Points are positional:
``--top``/``--tip`` are 0-based indices as Ultralytics counts, written ``2`` or ``index:2`` (names
work too when the YAML lists ``kpt_names``, and a name is taken before a bare number).
``names`` gives the class names (``--berry-label`` keeps only those classes).

Where the files are: pass the YAML (its ``path``, relative to the YAML's folder, and the image
folders or image lists under ``train``/``val``/``test``; label files are found by Ultralytics'
rule, the last ``images/`` of an image path replaced by ``labels/`` and the suffix by ``.txt``),
or the YAML and label files/folders, with ``--images DIR`` when the images are not at the
``images/`` twin of the labels' folder.

Coordinates: key points are ``x * W, y * H`` in pixel-centre coordinates, the convention of
Ultralytics' own COCO converter (which divides COCO's key points by the image size unchanged);
the box is in corner coordinates (``cx * W - w * W / 2`` ...), as COCO's. Image sizes are taken
after EXIF orientation, as Ultralytics does.
"""

from __future__ import annotations

import os
from pathlib import Path

from straw3d.dataset.importers.records import BerryRecord, KeypointMapping, PhotoRecord, Problem, oriented_size
from straw3d.errors import InputError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


def _read_yaml(path: Path) -> dict:
    import yaml

    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise InputError(path, f"not a readable YAML file: {e}") from None
    if not isinstance(doc, dict):
        raise InputError(path, "expected a mapping (an Ultralytics dataset YAML)")
    shape = doc.get("kpt_shape")
    if not (isinstance(shape, list) and len(shape) == 2 and all(isinstance(v, int) for v in shape)
            and shape[0] >= 1 and shape[1] in (2, 3)):
        raise InputError(path, f"kpt_shape must be [number of key points, 2 or 3], got {shape!r} "
                               "(is this a pose dataset YAML?)", field="kpt_shape")
    return doc


def _names(value) -> dict[int, str]:
    if isinstance(value, dict):
        return {int(k): str(v) for k, v in value.items()}
    if isinstance(value, list):
        return dict(enumerate(str(v) for v in value))
    return {}


def _label_path(image: Path) -> Path:
    s = str(image)
    a, b = f"{os.sep}images{os.sep}", f"{os.sep}labels{os.sep}"
    if a in s:
        s = b.join(s.rsplit(a, 1))
    return Path(s).with_suffix(".txt")


def _image_for_label(label: Path, images_dir) -> Path | None:
    stems = []
    if images_dir is not None:
        stems.append(Path(images_dir) / label.stem)
    s = str(label)
    a, b = f"{os.sep}labels{os.sep}", f"{os.sep}images{os.sep}"
    if a in s:
        stems.append(Path(b.join(s.rsplit(a, 1))).with_suffix(""))
    stems.append(label.with_suffix(""))
    for stem in stems:
        for suf in IMAGE_SUFFIXES + tuple(x.upper() for x in IMAGE_SUFFIXES):
            p = stem.with_name(stem.name + suf)
            if p.is_file():
                return p
    return None


def _split_images(yaml_path: Path, doc: dict) -> tuple[list[Path], list[Path]]:
    """(images listed by the YAML's splits, label files in the labels/ twins of its image folders)."""
    root = Path(doc.get("path") or ".")
    root = root if root.is_absolute() else (yaml_path.parent / root)
    out, label_dirs = [], []
    for split in ("train", "val", "test"):
        entries = doc.get(split)
        for e in entries if isinstance(entries, list) else [entries] if entries else []:
            p = Path(str(e))
            p = p if p.is_absolute() else root / p
            if p.is_dir():
                out += sorted(q for q in p.rglob("*") if q.suffix.lower() in IMAGE_SUFFIXES)
                label_dirs.append(_label_path(p / "x").parent)
            elif p.is_file() and p.suffix == ".txt":  # a list of image paths, relative to the root
                for line in p.read_text().splitlines():
                    if line.strip():
                        q = Path(line.strip())
                        out.append(q if q.is_absolute() else root / q)
            else:
                raise InputError(yaml_path, f"{split}: {p} is neither an image folder nor an image list",
                                 field=split)
    labels = sorted({q for d in label_dirs if d.is_dir() for q in d.rglob("*.txt")})
    return sorted(dict.fromkeys(out)), labels


def read_yolo(paths, mapping: KeypointMapping, images_dir=None, berry_labels=None,
              calyx_label: str = "calyx") -> tuple[list[PhotoRecord], list[Problem]]:
    """Every labelled image of a YOLO-pose dataset; (photos, ignored lines)."""
    paths = [Path(p) for p in paths]
    yamls = [p for p in paths if p.suffix in (".yaml", ".yml")]
    for d in (p for p in paths if p.is_dir()):
        yamls += sorted(d.glob("*.yaml")) + sorted(d.glob("*.yml"))
    if len(yamls) != 1:
        raise InputError(paths[0] if paths else None,
                         f"YOLO-pose needs exactly one dataset YAML (with kpt_shape) among the inputs, found "
                         f"{len(yamls)}: {[str(y) for y in yamls]}", field="FILES_OR_DIR")
    yaml_path = yamls[0]
    doc = _read_yaml(yaml_path)
    k, dim = doc["kpt_shape"]
    names = _names(doc.get("names"))
    kpt_names = doc.get("kpt_names")
    if isinstance(kpt_names, dict):  # per class in newer Ultralytics YAMLs; one list for all here
        kpt_names = next(iter(kpt_names.values()), None)
    i_top, i_tip = mapping.indices([str(n) for n in kpt_names] if isinstance(kpt_names, list) else None, k,
                                   f"{yaml_path}: kpt_shape {doc['kpt_shape']}", positional=True)
    keep = None
    if berry_labels:
        keep = {c for c, n in names.items() if n in berry_labels}
        if not keep:
            raise InputError(yaml_path, f"unknown label mapping: no class named {sorted(berry_labels)} "
                                        f"(names: {names})", field="--berry-label")
    labels = []
    for p in paths:
        if p.is_file() and p.suffix == ".txt":
            labels.append(p)
        elif p.is_dir():
            labels += sorted(q for q in p.rglob("*.txt") if q.name not in ("classes.txt",))
    if labels:
        pairs = [(_image_for_label(lab, images_dir), lab) for lab in sorted(dict.fromkeys(labels))]
    else:
        images, label_files = _split_images(yaml_path, doc)
        pairs = [(img, _label_path(img)) for img in images]
        pairs = [(img, lab) for img, lab in pairs if lab.is_file()]  # unlabelled images: no berries
        # A label file whose image is missing is a problem, not silence (Ultralytics would skip it).
        have = {lab for _, lab in pairs}
        pairs += [(None, lab) for lab in label_files if lab not in have and _image_for_label(lab, images_dir) is None]
    photos, ignored = [], []
    n_vals = 5 + k * dim
    for image, label in pairs:
        photo = PhotoRecord(annotation_file=label, image_path=image, name=(image or label).name)
        photos.append(photo)
        if image is None:
            photo.problems.append(Problem(str(label), "image", "no image for this label file (looked at the "
                                                               "labels/ -> images/ twin and --images): pass --images DIR"))
            continue
        size = oriented_size(image)
        photo.declared_size = size
        w, h = size
        for n, line in enumerate(label.read_text().splitlines(), start=1):
            if not line.strip():
                continue
            what = f"line {n}"
            try:
                vals = [float(t) for t in line.split()]
            except ValueError:
                photo.problems.append(Problem(str(label), what, f"not numbers: {line[:60]!r}"))
                continue
            if len(vals) != n_vals:
                photo.problems.append(Problem(str(label), what, f"{len(vals)} values, expected {n_vals} for "
                                                                f"kpt_shape [{k}, {dim}] (class, box, key points)"))
                continue
            cls = int(vals[0])
            if keep is not None and cls not in keep:
                ignored.append(Problem(str(label), what, f"class {cls} ({names.get(cls)}) is not a berry here"))
                continue
            cx, cy, bw, bh = vals[1:5]
            kp = vals[5:]
            pts, bad = {}, False
            for role, i in (("top", i_top), ("tip", i_tip)):
                x, y = kp[dim * i], kp[dim * i + 1]
                v = kp[dim * i + 2] if dim == 3 else (0.0 if x == 0 and y == 0 else 2.0)
                if v <= 0:  # not labelled: absent, the berry is still data
                    pts[role] = None
                    continue
                if not (0.0 <= x <= 1.0 and 0.0 <= y <= 1.0):
                    photo.problems.append(Problem(str(label), what, f"point outside the image: {role} at normalised "
                                                                    f"({x:.4f}, {y:.4f})"))
                    bad = True
                    break
                pts[role] = (x * w, y * h, 1 if v >= 2 else 0)
            if bad:
                continue
            if pts["top"] is None and pts["tip"] is None:
                photo.problems.append(Problem(str(label), what, f"berry without key points: neither top (key point "
                                                                f"{i_top}) nor tip (key point {i_tip}) is labelled"))
                continue
            box = ((cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h)
            photo.berries.append(BerryRecord(annotation=f"{what} (class {cls})", top=pts["top"], tip=pts["tip"], box=box))
    return photos, ignored
