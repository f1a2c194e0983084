"""Commands that make berry assets: ``import-mesh`` (a textured scan) and ``synth-berries``."""

from __future__ import annotations

import argparse

from straw3d.berries.synth_options import LOOKS, RIPENESS_STAGES, SHAPE_FAMILIES
from straw3d.berries.synth_skin import SKINS
from straw3d.errors import InputError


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
    s.add_argument("--seed", type=int, default=0, help="population seed (recorded in each berry.yaml)")
    s.add_argument("--version", type=int, default=1, choices=[1, 2],
                   help="1: the original generator (default; same files for the same seed); 2: shape families "
                        "(conic, wedge, globose, elongated), ripeness stages, achene pits (normal map), "
                        "subsurface scattering, ids synth2_s<seed>_<i>")
    s.add_argument("--faces", type=int, default=4000, help="approximate faces per berry (fruit body + calyx)")
    s.add_argument("--texture-px", type=int, default=512, help="texture image size")
    s.add_argument("--overwrite", action="store_true")
    v2 = s.add_argument_group(
        "version 2 options", "each left out keeps version 2's own draw (the same berries as before these options); "
                             "docs/berry_asset.md")
    v2.add_argument("--ripeness", metavar="STAGE=W,...",
                    help=f"ripeness mix, weights over {', '.join(RIPENESS_STAGES)} (e.g. ripe=0.8,turning=0.2; "
                         f"a bare name weighs 1; default: all six equally)")
    v2.add_argument("--shapes", metavar="FAMILY=W,...",
                    help=f"shape mix, weights over {', '.join(SHAPE_FAMILIES)} (heart: broad rounded shoulders, "
                         f"pointed tip; wide: wider than long; default: the first four equally)")
    v2.add_argument("--achene-contrast", type=float, metavar="C",
                    help="achenes as low-contrast dimples: seed colour and pit shade blended into the skin with "
                         "weight C in [0, 1] (default: v2's painted seeds and pits)")
    v2.add_argument("--skin", help=f"skin colours: {' | '.join(SKINS)} (field: the ripe stage's colours measured "
                                   f"on a real ripe berry; default v2)")
    v2.add_argument("--roughness", type=float, metavar="R",
                    help="the skin's own Principled roughness in [0, 1] (berry.yaml material.roughness; higher is "
                         "less glossy; default: the render config's)")
    v2.add_argument("--specular", type=float, metavar="S",
                    help="the skin's Specular IOR Level in [0, 1] (material.specular; lower is less waxy; default 0.5)")
    v2.add_argument("--look", help=f"a preset: {' | '.join(LOOKS)} (field: ripe only; conic, heart and wide; the "
                                   f"field skin; contrast, roughness and specular of real fruit); options given "
                                   f"beside it win")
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

    if args.n < 1:
        raise InputError(None, f"N must be at least 1, got {args.n}", field="n")
    options = synth_options(args.ripeness, args.shapes, args.achene_contrast, args.skin, args.roughness,
                            args.specular, args.look, prefix="--")
    if args.version == 1 and not options.is_default():
        given = [f"--{k.replace('_', '-')}" for k in ("ripeness", "shapes", "achene_contrast", "skin", "roughness",
                                                       "specular", "look") if getattr(args, k) is not None]
        raise InputError(None, f"{', '.join(given)} need --version 2 (version 1 has no options)", field="--version")
    assets = synth_berries(args.n, args.out, args.seed, faces=args.faces, texture_px=args.texture_px,
                           overwrite=args.overwrite, version=args.version, options=options)
    ripe = sum(a.ripeness == "ripe" for a in assets)
    print(f"{len(assets)} synthetic berries ({ripe} ripe, {len(assets) - ripe} unripe) -> {args.out}")
    return 0
