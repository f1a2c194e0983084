"""Commands of the photogrammetry stage: ``capture`` (the virtual rig) and ``add-berry``."""

from __future__ import annotations

import argparse

from photogrammetry.options import CAPTURE_BACKGROUNDS, CaptureOptions
from straw3d.commands.options_cli import add_options, add_section_options, numbers_type, options_from_args
from straw3d.config_file import default_of
from straw3d.processes import BLENDER_DEVICES

# add-berry's flags: AddBerryOptions' fields (photogrammetry/options.py declares each one's type,
# default, range or choices and help); only the spellings that are not the field's name are here.
ADD_BERRY_FLAGS = {"dense_method": "--dense", "target_faces": "--faces", "num_threads": "--threads"}
ADD_BERRY_METAVARS = {"board": "SPEC|FILE.yaml", "top": "PHOTO:U,V|X,Y,Z", "tip": "PHOTO:U,V|X,Y,Z",
                      "keep_work": "DIR"}


# capture's flags: CaptureOptions' fields and its camera's (a Rig, straw3d/camera_settings.py).
CAPTURE_FLAGS = {"elevations_deg": "--elevations", "distance_m": "--distance"}
CAPTURE_SIZE = ("width_px", "height_px")  # the camera's fields --size sets


def _add_berry_fields() -> list[str]:
    from photogrammetry.options import AddBerryOptions
    from straw3d.config_file import settings_of

    return settings_of(AddBerryOptions)


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        size = None
    if not sep or size is None or min(size) <= 0:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 1024x768, got {text!r}")
    return size


def _distortion(text: str) -> tuple[float, ...]:
    values = numbers_type(False)(text)
    if len(values) not in (1, 2, 4):
        raise argparse.ArgumentTypeError(f"expected k1, k1,k2 or k1,k2,p1,p2 (OpenCV), got {text!r}")
    return values


def register(subparsers) -> None:
    c = subparsers.add_parser(
        "capture", help="render a virtual turntable photo session of a mesh (photos + ground truth)",
        description="Photograph MESH with the virtual rig (45 mm on Four Thirds at ~30 cm, turntable views at "
                    "two or three heights, berry on two picks, sunlit): JPEGs with EXIF, plus "
                    "ground_truth/cameras.json (K, R, t, OpenCV) and the true mesh.")
    c.add_argument("mesh", help="textured mesh in metres (e.g. samples/ycb_012_strawberry/textured.obj)")
    c.add_argument("--out", required=True, help="photo folder to create")
    add_options(c, CaptureOptions, flags=CAPTURE_FLAGS, metavars={"elevations_deg": "DEG,DEG,..."})
    camera = default_of(CaptureOptions, "camera")
    c.add_argument("--size", type=_size, default=(camera.width_px, camera.height_px),
                   help=f"WIDTHxHEIGHT, px, landscape (default {camera.width_px}x{camera.height_px})")
    add_section_options(c, CaptureOptions, "camera", flags=CAPTURE_FLAGS, skip=CAPTURE_SIZE)
    c.add_argument("--background", default="white", choices=list(CAPTURE_BACKGROUNDS),
                   help="white|black: a plain sheet (default white); table: the picks on a turntable on a wooden "
                        "table; clutter: the table plus boxes and a textured wall (table and clutter also write "
                        "ground_truth/silhouettes/)")
    c.add_argument("--samples", type=int, default=24, help="Cycles samples per pixel")
    c.add_argument("--threads", type=int, default=0, help="Blender threads (0: all)")
    c.add_argument("--device", default="cpu", choices=BLENDER_DEVICES)
    c.add_argument("--board", default=None, metavar="SPEC",
                   help="lay a ChArUco board under the fruit, turning with it (add-berry --board's spec, e.g. "
                        "squares=12x12,square=15,marker=11,dict=DICT_4X4_100); default: none")
    c.add_argument("--distortion", type=_distortion, default=None, metavar="K1[,K2[,P1,P2]]",
                   help="photograph through a lens with OpenCV's radial/tangential distortion (k1, k2, p1, p2 "
                        "about the principal point; COLMAP's SIMPLE_RADIAL k is k1), e.g. --distortion=-0.1,0.01 (with "
                        "'=' when the list starts with a minus); recorded in ground_truth/cameras.json "
                        "(\"distortion\"); default: a pinhole")
    c.add_argument("--overwrite", action="store_true")
    c.set_defaults(func=_capture)

    a = subparsers.add_parser(
        "add-berry", help="reconstruct a berry asset from a folder of turntable photos",
        description="Masks, structure from motion (pycolmap, CPU), scale, dense surface, cleaning, texture, "
                    "berry frame and key points, QA: PHOTOS_DIR -> BERRIES_DIR/ID/ (written only when complete).")
    a.add_argument("photos", help="folder of photos of one berry (optional masks/ sub-folder overrides masks)")
    a.add_argument("--id", required=True, help="berry id, [a-z0-9_-]+")
    a.add_argument("--out", required=True, help="berries folder; the asset goes to OUT/ID/")
    from photogrammetry.options import AddBerryOptions

    add_options(a, AddBerryOptions, flags=ADD_BERRY_FLAGS, metavars=ADD_BERRY_METAVARS)
    a.set_defaults(func=_add_berry)


def _capture_fields() -> list[str]:
    from straw3d.config_file import section_checks, settings_of

    return settings_of(CaptureOptions) + [f"camera.{k}" for k in section_checks(CaptureOptions, "camera")
                                          if k not in CAPTURE_SIZE]


def _capture(args) -> int:
    import dataclasses

    from photogrammetry.rig_capture import capture

    plan = options_from_args(CaptureOptions, args, _capture_fields())
    plan = dataclasses.replace(plan, camera=dataclasses.replace(plan.camera, width_px=args.size[0],
                                                                height_px=args.size[1])).check()
    from photogrammetry.board import parse_board

    s = capture(args.mesh, args.out, plan, background=args.background, samples=args.samples,
                threads=args.threads or None, overwrite=args.overwrite, device=args.device,
                board=parse_board(args.board), distortion=args.distortion)
    print(f"{s['photos']} photos in {s['out_dir']} ({s['total_s']:.0f} s); ground truth in "
          f"{s['out_dir']}/ground_truth/")
    return 0


def _add_berry(args) -> int:
    from photogrammetry.photos_to_berry import AddBerryOptions, add_berry

    opt = options_from_args(AddBerryOptions, args, _add_berry_fields())
    qa = add_berry(args.photos, args.id, args.out, opt)
    print(f"berry {args.id}: {qa['registered']}/{qa['photos']} photos registered, "
          f"{qa['mean_reprojection_error_px']:.2f} px; focal length {qa['focal_px']:.0f} px ({qa['focal_source']}); "
          f"asset in {args.out}/{args.id}/ (QA: qa/qa.json)")
    if args.keep_work:
        print(f"work folder kept in {args.keep_work}")
    gt = qa.get("ground_truth")
    if gt:  # photos from the virtual rig: report the accuracy against its truth
        c, s = gt["cameras"], gt["surface"]
        print(f"vs ground truth: camera centres {100 * c['centre_error_rel_mean']:.2f} % of the ring radius (mean), "
              f"rotation {c['rotation_error_deg_mean']:.2f} deg (mean); Chamfer {100 * s['chamfer_rel_length']:.2f} % "
              f"of the length; volume ratio {s.get('volume_ratio')}")
    return 0
