"""``straw3d import-annotations``: annotated photos -> a Straw3D dataset folder of key-point-only samples.

Read (one reader per format) -> check everything that can be checked before a pixel is cut (image
files exist and have the size the annotations state, every berry has its key points inside the
image, the label mapping names real points) -> per berry: the square crop, resampled to
``image_size``, key points moved by the crop's affine, the fruit mask from a polygon, an RLE or a
mask file (otherwise ``masked: false`` and no mask member) -> one shard series per photo ->
contact sheets -> manifest -> ``verify``. Everything is written to a temporary folder renamed into
place at the end, so a failed import leaves no half-written dataset.

The sample format is docs/dataset_format.md's, with ``ground_truth: "keypoints_only"``: no R, t,
angles or direction, because a photo has none (docs/real_images.md). A key point the annotation
leaves out is written ``[null, null, 0]`` (absent: not seen, and no position made up) and counted
per key point in the manifest (``extra.n_absent``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path, PurePosixPath, PureWindowsPath

import numpy as np

from straw3d import atomic
from straw3d.dataset.contact_sheet import contact_sheet
from straw3d.dataset.importers.crop import cut_rgb, rasterise, resample_mask, square_window
from straw3d.dataset.importers.options import check_crop
from straw3d.dataset.importers.records import (
    KeypointMapping, PhotoRecord, Problem, in_image, oriented_size, photo_id,
)
from straw3d.dataset.manifest import CONTACT_SHEETS_DIR, SHARDS_DIR, build_manifest, software_versions, write_manifest
from straw3d.dataset.sample import FORMAT_VERSION, KEYPOINTS_ONLY, Sample, sample_key
from straw3d.errors import InputError, Straw3DError

FORMATS = ("coco", "labelme", "yolo")
MAX_LISTED = 30


def _reader(fmt: str):
    if fmt == "coco":
        from straw3d.dataset.importers.coco import read_coco
        return read_coco
    if fmt == "labelme":
        from straw3d.dataset.importers.labelme import read_labelme
        return read_labelme
    if fmt == "yolo":
        from straw3d.dataset.importers.yolo import read_yolo
        return read_yolo
    raise InputError(None, f"unknown format {fmt!r}; expected one of {FORMATS}", field="--format")


def _expand(inputs, fmt: str) -> list[Path]:
    out = []
    for p in (Path(x) for x in inputs):
        if not p.exists():
            raise InputError(p, "no such file or folder", field="FILES_OR_DIR")
        if fmt == "yolo" or p.is_file():
            out.append(p)
        else:
            found = sorted(q for q in p.rglob("*.json") if not any(part.startswith(".") for part in q.parts))
            if not found:
                raise InputError(p, f"no .json annotation files in this folder (format {fmt})", field="FILES_OR_DIR")
            out += found
    if not out:
        raise InputError(None, "no annotation files given", field="FILES_OR_DIR")
    return list(dict.fromkeys(out))


def _actual_size(photo: PhotoRecord) -> tuple[int, int]:
    try:
        return oriented_size(photo.image_bytes if photo.image_bytes is not None else photo.image_path)
    except InputError as e:
        raise InputError(photo.label, str(e).split(": ", 1)[-1]) from None


def check_photos(photos: list[PhotoRecord], masks_dir=None) -> None:
    """Add the problems found without decoding any image: sizes, points inside, mask files."""
    for photo in photos:
        if photo.problems and not photo.berries:
            continue
        try:
            size = _actual_size(photo)
        except InputError as e:
            photo.problems.append(Problem(str(photo.annotation_file), "image", str(e)))
            photo.berries = []
            continue
        if photo.declared_size and tuple(photo.declared_size) != tuple(size):
            photo.problems.append(Problem(str(photo.annotation_file), "image size",
                                          f"{photo.label} is {size[0]}x{size[1]} but the annotations say "
                                          f"{photo.declared_size[0]}x{photo.declared_size[1]} (was it resized after "
                                          "labelling?)"))
            photo.berries = []
            continue
        photo.declared_size = size
        kept = []
        for b in photo.berries:
            out = [r for r, (u, v, _) in b.points().items() if not in_image(u, v, size)]
            if out:
                photo.problems.append(Problem(str(photo.annotation_file), b.annotation,
                                              f"point outside the image: {', '.join(out)} on a {size[0]}x{size[1]} image"))
            else:
                kept.append(b)
        photo.berries = kept
        if masks_dir is not None and any(not b.masked for b in photo.berries):
            mask_file = Path(masks_dir) / (Path(photo.name).stem + ".png")
            if not mask_file.is_file():
                photo.problems.append(Problem(str(photo.annotation_file), "mask file",
                                              f"--masks given but {mask_file} does not exist"))
                photo.berries = [b for b in photo.berries if b.masked]


def _mask_file(photo: PhotoRecord, masks_dir, size) -> tuple[np.ndarray, str]:
    import cv2

    path = Path(masks_dir) / (Path(photo.name).stem + ".png")
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise InputError(path, "not a readable mask PNG")
    if (m.shape[1], m.shape[0]) != tuple(size):
        raise InputError(path, f"mask is {m.shape[1]}x{m.shape[0]}, the photo {size[0]}x{size[1]}")
    return m > 0, f"mask file {path.name}"


def _photo_ids(photos: list[PhotoRecord]) -> list[str]:
    """Ids from the photos' file names; a clash gets a short hash of the annotation file's path.

    An id is a berry id (``[a-z0-9_-]+``, docs/dataset_format.md): it names the shards, the sample
    keys and the contact sheet's file, so it is lower-cased and sanitised (``IMG 0042.JPG`` ->
    ``img-0042``). What a person reads keeps the photo's own name: :func:`photo_display_name`."""
    base = [photo_id(p.name) for p in photos]
    out = []
    for p, b in zip(photos, base):
        if base.count(b) > 1:
            tag = hashlib.sha256(f"{p.annotation_file}:{p.name}".encode()).hexdigest()[:6]
            b = f"{b}-{tag}"
        out.append(b)
    return out


def photo_display_name(photo: PhotoRecord, pid: str) -> str:
    """The photo's file name as its owner knows it (``IMG_0042.JPG``: case and characters kept,
    folders dropped, Windows paths too); ``pid`` when the annotation names no file."""
    name = str(photo.name or "")
    return (PureWindowsPath(name).name if "\\" in name else PurePosixPath(name).name) or pid


def sheet_title(photo: PhotoRecord, pid: str, n_berries: int) -> str:
    """A photo's contact sheet title: its own file name, how many berries, and its id (the shard
    and sample key prefix, and the sheet's file name) when that is not simply the name's stem."""
    name = photo_display_name(photo, pid)
    title = f"{name}: {n_berries} {'berry' if n_berries == 1 else 'berries'}"
    return title if pid in (name, PurePosixPath(name).stem) else f"{title}, id {pid}"


def crop_berries(photo: PhotoRecord, pid: str, rgb: np.ndarray, margin: float, out: int, background,
                 masks_dir=None, fmt: str = "", root: Path | None = None) -> list[Sample]:
    """The samples of one photo's berries (view_index in annotation order)."""
    size = (rgb.shape[1], rgb.shape[0])
    file_mask = None
    samples = []
    bg = np.asarray(background, np.uint8)
    for i, b in enumerate(photo.berries):
        win = square_window(b.extent(), margin, out)
        crop = cut_rgb(rgb, win, background)
        mask_source = b.mask_source
        m = None
        if b.masked:
            m = resample_mask(rasterise(win, b.polygons, b.holes, b.mask, b.box), out)
        elif masks_dir is not None:
            if file_mask is None:
                file_mask = _mask_file(photo, masks_dir, size)
            m = resample_mask(rasterise(win, holes=b.holes, mask=file_mask[0], box=b.box), out)
            mask_source = file_mask[1]
        if m is not None:
            if not m.any():
                raise InputError(photo.annotation_file, f"{b.annotation}: the mask is empty in its crop")
            crop[m == 0] = bg
        outline = b.box if b.box is not None else b.extent()
        box = win.corners_to_crop([outline[:2], outline[2:]]).ravel()
        pad = win.padding(*size)
        meta = {
            "format_version": FORMAT_VERSION, "berry_id": pid, "view_index": i, "image_size": [out, out],
            "ground_truth": KEYPOINTS_ONLY,
            "keypoints": {r: _crop_keypoint(win, p) for r, p in (("top", b.top), ("tip", b.tip))},
            "masked": m is not None, "calyx_masked": bool(b.holes and m is not None),
            "background": [int(c) for c in background],
            "box": [float(v) for v in box],
            "crop": {"A": win.affine().tolist(), "window_px": [win.x0, win.y0, win.side], "padded": any(pad),
                     "pad_px": pad, "margin": float(margin)},
            "source": {"format": fmt, "photo": photo.name, "annotation_file": _rel(photo.annotation_file, root),
                       "image": _rel(photo.image_path, root) if photo.image_path is not None else "embedded (imageData)",
                       "annotation": b.annotation, "photo_size": list(size), "mask": mask_source if m is not None else None,
                       "keypoints_px": {r: None if p is None else [float(p[0]), float(p[1])]
                                        for r, p in (("top", b.top), ("tip", b.tip))}},
        }
        # Only when the file had them (a Straw3D export of a scene dataset): other imports unchanged.
        if b.picking_point is not None:
            meta["source"]["picking_point_px"] = [float(b.picking_point[0]), float(b.picking_point[1]),
                                                  int(b.picking_point[2])]
        if b.occlusion is not None:
            meta["source"]["occlusion"] = b.occlusion
        samples.append(Sample(sample_key(pid, i), crop, m, meta))
    return samples


def _crop_keypoint(win, p) -> list:
    """``[u, v, visible]`` in the crop; an absent point (None) is ``[None, None, 0]``: not seen
    (visibility 0, as COCO and YOLO-pose mark an unlabelled point) and no coordinates, because
    none was annotated and any number written there would be read as a position."""
    if p is None:
        return [None, None, 0]
    (u, v), = win.to_crop([p[:2]])
    return [float(u), float(v), int(p[2])]


def _rel(path, root: Path | None) -> str:
    """A path as recorded: relative to ``root`` (the working folder) when inside it."""
    p = Path(path).resolve()
    return p.relative_to(root).as_posix() if root is not None and p.is_relative_to(root) else p.as_posix()


def _problem_report(problems: list[Problem]) -> str:
    lines = [f"  {p}" for p in problems[:MAX_LISTED]]
    if len(problems) > MAX_LISTED:
        lines.append(f"  ... and {len(problems) - MAX_LISTED} more")
    return "\n".join(lines)


def import_annotations(inputs, fmt: str, top: str, tip: str, out_dir, images_dir=None, masks_dir=None,
                       margin: float = 0.08, image_size: int = 256, background=(0, 0, 0), berry_labels=None,
                       calyx_label: str = "calyx", skip_bad: bool = False, overwrite: bool = False,
                       licence: str = "", attribution: str = "", note: str = "", progress: bool = True) -> dict:
    """Import annotated photos into the dataset folder ``out_dir``; returns a summary dict
    (``n_photos``, ``n_samples``, ``n_masked``, ``n_absent``: per key point name the berries whose
    point was not labelled, ``skipped``: the problems skipped under ``skip_bad``).

    A berry with one key point not labelled is imported with that point absent: it is what the
    annotator saw, not a broken annotation. Without ``skip_bad`` any problem (missing image, point
    outside the image, a berry with no key point at all, an unreadable annotation) raises
    :class:`InputError` listing all of them and nothing is written; with it, the affected photos
    or berries are left out, counted, and listed in the manifest (``extra.skipped``). An unknown
    label mapping always raises.
    """
    from tqdm import tqdm

    from straw3d.dataset.verify import verify_dataset
    from straw3d.dataset.writer import write_berry_shards

    check_crop(image_size, margin)
    out_dir = Path(out_dir)
    if out_dir.exists() and not overwrite:
        raise InputError(out_dir, "dataset folder exists: pass --overwrite to replace it", field="--out")
    for d, opt in ((images_dir, "--images"), (masks_dir, "--masks")):
        if d is not None and not Path(d).is_dir():
            raise InputError(d, "not a folder", field=opt)
    mapping = KeypointMapping(str(top), str(tip))
    files = _expand(inputs, fmt)
    photos, ignored = _reader(fmt)(files, mapping, images_dir=images_dir, berry_labels=berry_labels,
                                   calyx_label=calyx_label)
    check_photos(photos, masks_dir)
    problems = [p for ph in photos for p in ph.problems]
    if problems and not skip_bad:
        raise InputError(files[0] if len(files) == 1 else Path(files[0]).parent,
                         f"{len(problems)} annotation problem(s); nothing was written. Fix them, or pass "
                         f"--skip-bad to leave those berries out (they are counted in the manifest):\n"
                         + _problem_report(problems))
    photos_ids = [(p, i) for p, i in zip(photos, _photo_ids(photos)) if p.berries]
    if not photos_ids:
        raise InputError(files[0], "no berry to import" + (f" ({len(problems)} skipped):\n" + _problem_report(problems)
                                                          if problems else ""))
    root = Path.cwd().resolve()
    n_samples = n_masked = n_calyx = 0
    n_absent = {r: sum(r in b.absent for p, _ in photos_ids for b in p.berries) for r in ("top", "tip")}
    with atomic.atomic_dir(out_dir, overwrite=overwrite) as tmp:
        infos, berries = [], []
        for photo, pid in tqdm(photos_ids, desc="import", unit="photo", disable=not progress):
            samples = crop_berries(photo, pid, photo.load_rgb(), margin, int(image_size), background, masks_dir,
                                   fmt, root)
            infos += write_berry_shards(samples, tmp / SHARDS_DIR, pid)
            sheet = f"{CONTACT_SHEETS_DIR}/{pid}.png"
            contact_sheet(samples, tmp / sheet, title=sheet_title(photo, pid, len(samples)))
            digest = (hashlib.sha256(photo.image_bytes).hexdigest() if photo.image_bytes is not None
                      else hashlib.sha256(photo.image_path.read_bytes()).hexdigest())
            n_samples += len(samples)
            n_masked += sum(s.meta["masked"] for s in samples)
            n_calyx += sum(s.meta["calyx_masked"] for s in samples)
            berries.append({
                "id": pid, "kind": "photo", "source": samples[0].meta["source"]["image"],
                "annotation_file": samples[0].meta["source"]["annotation_file"], "photo_sha256": f"sha256:{digest}",
                "licence": licence, "attribution": attribution, "cultivar": None, "ripeness": None,
                "n_samples": len(samples), "contact_sheet": sheet,
            })
        skipped = [p.to_dict() for p in problems]
        extra = {"source": "import-annotations", "ground_truth": KEYPOINTS_ONLY, "format": fmt,
                 "n_photos": len(photos_ids), "n_masked": n_masked, "n_calyx_masked": n_calyx,
                 "n_absent": n_absent,
                 "n_skipped": len(skipped), "skipped": skipped, "n_ignored": len(ignored), "ignored": [p.to_dict() for p in ignored[:1000]]}
        if note:
            extra["note"] = note
        config = {"import": {"format": fmt, "top": str(top), "tip": str(tip), "crop_margin": float(margin),
                             "image_size": int(image_size), "background": [int(c) for c in background],
                             "berry_labels": sorted(berry_labels) if berry_labels else None,
                             "calyx_label": calyx_label, "skip_bad": bool(skip_bad),
                             "inputs": [str(f) for f in files], "images": str(images_dir) if images_dir else None,
                             "masks": str(masks_dir) if masks_dir else None}}
        manifest = build_manifest(
            [{"name": i.name, "sha256": i.sha256, "n_samples": i.n_samples, "berry_id": i.berry_id, "keys": i.keys}
             for i in infos],
            berries, config, {"note": "import-annotations draws nothing at random"}, software_versions(), extra)
        write_manifest(tmp, manifest)
        found = verify_dataset(tmp)
        if found:
            raise Straw3DError(f"the imported dataset failed verification ({len(found)} problems), nothing was "
                               "written:\n  " + "\n  ".join(found[:MAX_LISTED]))
    return {"dataset": str(out_dir), "n_photos": len(photos_ids), "n_samples": n_samples, "n_masked": n_masked,
            "n_absent": n_absent, "skipped": skipped, "n_ignored": len(ignored)}
