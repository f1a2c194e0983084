"""``straw3d verify``, ``straw3d export-coco`` and ``straw3d import-annotations``: checking,
converting and importing dataset folders."""

from __future__ import annotations

import dataclasses
import sys

from straw3d.commands.options_cli import add_options, add_overrides, options_from_args
from straw3d.config_file import settings_of
from straw3d.dataset.importers.options import FORMATS, CropSettings, ImportOptions


def register(subparsers) -> None:
    v = subparsers.add_parser(
        "verify", help="check a dataset folder: checksums, members, annotations, counts",
        description="Exit 0 when DATASET_DIR is clean, 1 with a list of problems otherwise "
                    "(the checks of docs/dataset_format.md, 'Verification').")
    v.add_argument("dataset_dir", metavar="DATASET_DIR")
    v.add_argument("--max-problems", type=int, default=200, help="print at most this many problems")
    v.set_defaults(func=_verify)

    c = subparsers.add_parser(
        "export-coco", help="write COCO-keypoints JSON and images (for MMPose)",
        description="Write DATASET_DIR/coco/annotations.json (or --out) and the images beside it in images/.")
    c.add_argument("dataset_dir", metavar="DATASET_DIR")
    c.add_argument("--out", help="JSON path (default DATASET_DIR/coco/annotations.json)")
    c.set_defaults(func=_export_coco)

    i = subparsers.add_parser(
        "import-annotations", help="annotated photos (COCO, LabelMe, YOLO-pose) -> a key-points-only dataset",
        description="Cut each annotated berry out of its photo (the render stage's square crop, resized to "
                    "IMAGE_SIZE), move its top/tip key points with the crop, mask it from its outline when there "
                    "is one, and write the same shards, manifest and contact sheets as `straw3d render`. "
                    "See docs/real_images.md.")
    i.add_argument("inputs", nargs="+", metavar="FILES_OR_DIR",
                   help="COCO/LabelMe JSON files or folders of them; for YOLO the dataset YAML (+ label files/folders)")
    i.add_argument("--format", required=True, choices=FORMATS, dest="fmt")
    which = ("a point label (LabelMe), a key point name (COCO; YOLO with kpt_names), or index:N for the N-th point, "
             "0-based. A number is a label first: LabelMe files often label points '1'..'5', and --top 2 then means "
             "the point labelled '2'. YOLO-pose has no labels: there a bare number is the index, as is index:N")
    i.add_argument("--top", required=True, help=f"the top (stem) key point: {which}")
    i.add_argument("--tip", required=True, help="the tip key point, as --top")
    i.add_argument("--out", required=True, help="the dataset folder to write")
    i.add_argument("--images", default=None, metavar="DIR", help="where the photos are, when the annotation "
                   "files do not carry or point at them")
    i.add_argument("--masks", default=None, metavar="DIR", help="fruit masks <photo stem>.png (non-zero = fruit) for "
                   "berries without an outline")
    i.add_argument("--config", default=None, help="take crop_margin, image_size and background from this config's "
                   "render section (default: the render defaults, as configs/straw3d.yaml)")
    # --margin / --image-size: over --config's render section, as the declarations give them
    add_overrides(i, CropSettings, ["crop_margin", "image_size"], flags={"crop_margin": "--margin"})
    i.add_argument("--berry-label", nargs="+", default=None, metavar="NAME",
                   help="only boxes/outlines (LabelMe), categories (COCO) or classes (YOLO) of these names are berries")
    add_options(i, ImportOptions)
    i.set_defaults(func=_import_annotations)


def _verify(args) -> int:
    from pathlib import Path

    from straw3d.dataset.manifest import load_manifest
    from straw3d.dataset.verify import verify_dataset
    from straw3d.errors import InputError

    if not Path(args.dataset_dir).is_dir():
        raise InputError(args.dataset_dir, "no such folder (give a dataset folder of `straw3d render`)")
    problems = verify_dataset(args.dataset_dir, progress=True)
    if problems:
        print(f"{args.dataset_dir}: {len(problems)} problem(s):", file=sys.stderr)
        for p in problems[: args.max_problems]:
            print(f"  - {p}", file=sys.stderr)
        if len(problems) > args.max_problems:
            print(f"  ... and {len(problems) - args.max_problems} more", file=sys.stderr)
        return 1
    m = load_manifest(args.dataset_dir)
    print(f"{args.dataset_dir}: clean ({m['n_samples']} samples, {m['n_shards']} shards, "
          f"{len(m['berries'])} berries)")
    return 0


def _export_coco(args) -> int:
    from straw3d.dataset.coco import export_coco

    out = export_coco(args.dataset_dir, args.out)
    print(f"COCO keypoints: {out} (images in {out.parent / 'images'})")
    return 0


def _import_annotations(args) -> int:
    from collections import Counter

    from straw3d.dataset.importers.build import import_annotations
    from straw3d.render.config import RenderConfig

    # The crop follows the render stage's settings, so real and rendered crops frame a berry alike.
    cfg = RenderConfig.from_yaml(args.config) if args.config else RenderConfig()
    opt = options_from_args(ImportOptions, args, settings_of(ImportOptions))
    res = import_annotations(
        args.inputs, args.fmt, args.top, args.tip, args.out, images_dir=args.images, masks_dir=args.masks,
        margin=cfg.crop_margin if args.crop_margin is None else args.crop_margin,
        image_size=cfg.image_size if args.image_size is None else args.image_size, background=cfg.background,
        berry_labels=set(args.berry_label) if args.berry_label else None, **dataclasses.asdict(opt))
    from straw3d.pipeline.card import write_dataset_card

    card = write_dataset_card(res["dataset"])
    print(f"{res['dataset']}: {res['n_samples']} berries from {res['n_photos']} photos, {res['n_masked']} masked "
          f"(key points only: no 3D ground truth); card {card}")
    if any(res["n_absent"].values()):
        print("not labelled, imported as absent (manifest.json extra.n_absent): "
              + ", ".join(f"{n} {name}" for name, n in res["n_absent"].items() if n))
    if res["skipped"]:
        reasons = Counter(s["reason"].split(":")[0] for s in res["skipped"])
        print(f"skipped {len(res['skipped'])} (manifest.json extra.skipped): "
              + "; ".join(f"{n} x {r}" for r, n in reasons.most_common()))
    return 0
