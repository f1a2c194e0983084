"""Commands that make berry assets: ``import-mesh`` (a textured scan) and ``synth-berries``."""

from __future__ import annotations

import argparse

from straw3d.berries.options import SyntheticConfig
from straw3d.berries.synth_options import RIPENESS_STAGES, SHAPE_FAMILIES
from straw3d.commands.options_cli import add_options
from straw3d.config_file import settings_of
from straw3d.errors import InputError

# synth-berries' flags come from berries/options.py's declarations; the version-2 options are grouped.
V2_OPTIONS = ("achene_contrast", "skin", "roughness", "specular", "look")
# N is positional; a mix is written STAGE=W,... on the command line (parsed by synth_options)
NOT_FLAGS = ("n", "ripeness", "shapes")
SYNTH_METAVARS = {"achene_contrast": "C", "roughness": "R", "specular": "S"}


def _point(text: str):
    parts = text.replace(" ", "").split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected x,y,z (three numbers), got {text!r}")
    return values


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "import-mesh", help="make a berry asset from a textured scan (.obj/.ply/.glb)",
        description="Move a textured scan to the berry frame, find (or check) its key points and calyx, "
                    "and write BERRIES_DIR/ID/ (docs/berry_asset.md).")
    p.add_argument("mesh", help="textured mesh file")
    p.add_argument("--id", required=True, help="berry id, [a-z0-9_-]+")
    p.add_argument("--out", required=True, help="berries folder; the asset goes to OUT/ID/")
    p.add_argument("--top", type=_point, help="stem attachment x,y,z in the mesh's coordinates and units")
    p.add_argument("--tip", type=_point, help="fruit tip x,y,z in the mesh's coordinates and units")
    p.add_argument("--units", default="auto", choices=["auto", "m", "cm", "mm"],
                   help="units of the mesh (auto: metres, refusing mm/cm-sized meshes with a hint)")
    p.add_argument("--calyx", default="auto", choices=["auto", "none"], help="find the calyx from the texture")
    p.add_argument("--cultivar", default="unknown")
    p.add_argument("--ripeness", default="unknown", choices=["ripe", "unripe", "unknown"])
    p.add_argument("--source", default="", help="where the scan comes from")
    p.add_argument("--licence", default="")
    p.add_argument("--attribution", default="")
    p.add_argument("--preview", action="store_true", help="also write OUT/ID/preview.png for a human to check")
    p.add_argument("--overwrite", action="store_true", help="replace an existing asset of that id")
    p.set_defaults(func=_import_mesh)

    s = subparsers.add_parser(
        "synth-berries", help="generate procedural strawberry assets with exact key points",
        description="Write N procedural berries (half unripe, half ripe) to DIR/synth_<seed>_<i>/.")
    s.add_argument("n", type=int, help="how many berries")
    s.add_argument("--out", required=True, help="berries folder")
    s.add_argument("--overwrite", action="store_true")
    add_options(s, SyntheticConfig, skip=V2_OPTIONS + NOT_FLAGS)
    v2 = s.add_argument_group(
        "version 2 options", "each left out keeps version 2's own draw (the same berries as before these options); "
                             "docs/berry_asset.md")
    v2.add_argument("--ripeness", metavar="STAGE=W,...",
                    help=f"ripeness mix, weights over {', '.join(RIPENESS_STAGES)} (e.g. ripe=0.8,turning=0.2; "
                         f"a bare name weighs 1; default: all six equally)")
    v2.add_argument("--shapes", metavar="FAMILY=W,...",
                    help=f"shape mix, weights over {', '.join(SHAPE_FAMILIES)} (heart: broad rounded shoulders, "
                         f"pointed tip; wide: wider than long; default: the first four equally)")
    add_options(v2, SyntheticConfig, skip=[f for f in settings_of(SyntheticConfig) if f not in V2_OPTIONS],
                metavars=SYNTH_METAVARS)
    s.set_defaults(func=_synth_berries)


def _import_mesh(args) -> int:
    from straw3d.berries.import_mesh import import_mesh

    asset = import_mesh(args.mesh, args.id, args.out, top=args.top, tip=args.tip, units=args.units,
                        overwrite=args.overwrite, cultivar=args.cultivar, ripeness=args.ripeness,
                        source=args.source, licence=args.licence, attribution=args.attribution, calyx=args.calyx)
    info = asset.extra.get("import", {})
    print(f"berry '{asset.id}' -> {asset.root}")
    print(f"  length {asset.extra['stats']['length_m'] * 1000:.1f} mm, top ({info['keypoints']['top']}) "
          f"{[round(float(x), 5) for x in asset.top]}, tip ({info['keypoints']['tip']}) "
          f"{[round(float(x), 5) for x in asset.tip]}")
    print(f"  centre of mass: {info['centre_of_mass']}; calyx: {info['calyx']}")
    if args.preview:
        from straw3d.berries.preview import preview_png

        print(f"  preview: {preview_png(asset, asset.root / 'preview.png')}")
    return 0


def _synth_berries(args) -> int:
    from straw3d.berries.synth import synth_berries
    from straw3d.berries.synth_options import synth_options

    from straw3d.berries.options import check

    check("n", args.n, None, "N")
    for name in ("seed", "faces", "texture_px", "version"):  # named by their flags, before anything is made
        check(name, getattr(args, name), None, "--" + name.replace("_", "-"))
    options = synth_options(args.ripeness, args.shapes, args.achene_contrast, args.skin, args.roughness,
                            args.specular, args.look, prefix="--")
    if args.version == 1 and not options.is_default():
        given = [f"--{k.replace('_', '-')}" for k in ("ripeness", "shapes") + V2_OPTIONS if getattr(args, k) is not None]
        raise InputError(None, f"{', '.join(given)} need --version 2 (version 1 has no options)", field="--version")
    assets = synth_berries(args.n, args.out, args.seed, faces=args.faces, texture_px=args.texture_px,
                           overwrite=args.overwrite, version=args.version, options=options)
    ripe = sum(a.ripeness == "ripe" for a in assets)
    print(f"{len(assets)} synthetic berries ({ripe} ripe, {len(assets) - ripe} unripe) -> {args.out}")
    return 0
