"""Commands of the photogrammetry stage: ``capture`` (the virtual rig) and ``add-berry``."""

from __future__ import annotations

import argparse

from straw3d.processes import BLENDER_DEVICES


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        size = None
    if not sep or size is None or min(size) <= 0:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 1024x768, got {text!r}")
    return size


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _distortion(text: str) -> tuple[float, ...]:
    values = _floats(text)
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
    c.add_argument("--views", type=int, default=80)
    c.add_argument("--size", type=_size, default=(1024, 768), help="WIDTHxHEIGHT (default 1024x768)")
    c.add_argument("--elevations", type=_floats, default=(10.0, 30.0, 50.0),
                   help="camera heights in degrees above the turntable (default 10,30,50)")
    c.add_argument("--distance", type=float, default=0.30, help="camera distance, metres")
    c.add_argument("--background", default="white", choices=["white", "black", "table", "clutter"],
                   help="white|black: a plain sheet (default white); table: the picks on a turntable on a wooden "
                        "table; clutter: the table plus boxes and a textured wall (table and clutter also write "
                        "ground_truth/silhouettes/)")
    c.add_argument("--samples", type=int, default=24, help="Cycles samples per pixel")
    c.add_argument("--seed", type=int, default=0, help="seed of the turntable jitter (recorded)")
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
    a.add_argument("--background", default="auto", choices=["auto", "white", "black", "scene"],
                   help="white|black: a plain sheet (masks from a backdrop fitted to the border); scene: a table, "
                        "a room or a turntable in view (structure from motion on the whole photos, then each mask "
                        "seeded from the sparse points on the berry and cut by GrabCut); auto (default): a sheet "
                        "when the photos' borders are plain, else scene; with --board always a sheet (the board "
                        "reaches the border), pass scene for a board on a table")
    a.add_argument("--scale", default=None,
                   help="metric scale: camera_distance=M (default 0.30), berry_length=M (top-tip, callipers), "
                        "or factor=F (metres per SfM unit)")
    a.add_argument("--board", default=None, metavar="SPEC|FILE.yaml",
                   help="a ChArUco calibration board lies on the turntable under the fruit and turns with it: "
                        "squares=COLSxROWS,square=MM,marker=MM,dict=NAME (e.g. squares=12x12,square=15,marker=11,"
                        "dict=DICT_4X4_100) or a YAML file with those keys. Each photo's pose comes from the board "
                        "and the metric scale from its square size (instead of --scale); photos SfM misses are "
                        "placed from the board; the board is kept out of the masks")
    a.add_argument("--top", default=None, metavar="PHOTO:U,V|X,Y,Z",
                   help="the stem attachment, when the calyx cannot be found: a pixel of one photo "
                        "(photo_012.jpg:812,455, x right, y down) or a point in the coordinates of the mesh a "
                        "--keep-work folder keeps (DIR/recon/recon.obj)")
    a.add_argument("--tip", default=None, metavar="PHOTO:U,V|X,Y,Z",
                   help="the fruit's tip, same forms as --top (default: the extreme point away from the top)")
    a.add_argument("--calyx", default="auto", choices=["auto", "none"],
                   help="auto: find the calyx (green leaves) in the texture; none: the object has none (needs --top)")
    a.add_argument("--max-size-cm", type=float, default=None,
                   help="accept objects up to this size (default: a berry's 12 cm), e.g. for a test object")
    a.add_argument("--focal-px", type=float, default=None,
                   help="starting focal length in pixels, instead of EXIF (without EXIF: 1.2 x the larger side); "
                        "refined by bundle adjustment unless --intrinsics fixed")
    a.add_argument("--intrinsics", default="auto", choices=["auto", "fixed", "refine"],
                   help="focal length: auto (EXIF held fixed, otherwise refined by bundle adjustment), fixed, refine")
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--threads", type=int, default=-1,
                   help="CPU threads for SfM (-1: all; 1 gives the same model on every run)")
    a.add_argument("--resolution", type=int, default=128, help="visual hull voxels along the longest side")
    a.add_argument("--no-refine", action="store_true", help="skip the photo-consistency refinement")
    a.add_argument("--dense", default="auto", choices=["auto", "hull", "colmap"],
                   help="dense surface method (auto: COLMAP patch-match when pycolmap has CUDA, else hull)")
    a.add_argument("--faces", type=int, default=20000, help="faces after decimation")
    a.add_argument("--texture-size", type=int, default=1024)
    a.add_argument("--cultivar", default="unknown")
    a.add_argument("--ripeness", default="unknown", choices=["ripe", "unripe", "unknown"])
    a.add_argument("--licence", default="")
    a.add_argument("--attribution", default="")
    a.add_argument("--overwrite", action="store_true")
    a.add_argument("--keep-work", default=None, metavar="DIR",
                   help="work in DIR and keep it (masks, SfM model, recon/ mesh), also on failure; a rerun with "
                        "the same DIR reuses every step whose inputs did not change")
    a.set_defaults(func=_add_berry)


def _capture(args) -> int:
    from photogrammetry.capture import capture
    from photogrammetry.rig import default_plan

    plan = default_plan(views=args.views, width=args.size[0], height=args.size[1],
                        elevations_deg=tuple(args.elevations), distance_m=args.distance, seed=args.seed)
    from photogrammetry.board import parse_board

    s = capture(args.mesh, args.out, plan, background=args.background, samples=args.samples,
                threads=args.threads or None, overwrite=args.overwrite, device=args.device,
                board=parse_board(args.board), distortion=args.distortion)
    print(f"{s['photos']} photos in {s['out_dir']} ({s['total_s']:.0f} s); ground truth in "
          f"{s['out_dir']}/ground_truth/")
    return 0


def _add_berry(args) -> int:
    from photogrammetry.add_berry import AddBerryOptions, add_berry

    opt = AddBerryOptions(background=args.background, scale=args.scale, seed=args.seed, resolution=args.resolution,
                          refine=not args.no_refine, dense_method=args.dense, target_faces=args.faces,
                          texture_size=args.texture_size, cultivar=args.cultivar, ripeness=args.ripeness,
                          licence=args.licence, attribution=args.attribution, overwrite=args.overwrite,
                          keep_work=args.keep_work, top=args.top, tip=args.tip, calyx=args.calyx,
                          max_size_cm=args.max_size_cm, focal_px=args.focal_px, intrinsics=args.intrinsics,
                          num_threads=args.threads, board=args.board)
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
