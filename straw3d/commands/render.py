"""``straw3d render`` (berry assets -> a verified dataset folder) and ``straw3d demo``."""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

from straw3d import REPO_ROOT

DEFAULT_CONFIG = REPO_ROOT / "configs" / "straw3d.yaml"
DEMO_MESH = REPO_ROOT / "samples" / "ycb_012_strawberry" / "textured.obj"
DEMO_ID = "ycb_012"
DEMO_ATTRIBUTION = ("YCB Object and Model Set, object 012 (strawberry), CC BY 4.0; "
                    "B. Calli et al., 'The YCB object and model set', 2015")


def _seed_and_device(p) -> None:
    """--seed and --device over the config's (pipeline/config.py and render/config.py declare them)."""
    from straw3d.commands.options_cli import add_overrides
    from straw3d.pipeline.config import Straw3DConfig
    from straw3d.render.config import RenderConfig

    add_overrides(p, Straw3DConfig, ["seed"])
    add_overrides(p, RenderConfig, ["device"])


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "render", help="render berry assets into a verified dataset of shards",
        description="Render every view of each berry asset, write WebDataset shards, manifest, berry copies "
                    "and contact sheets to DATASET_DIR (docs/dataset_format.md), then verify it.")
    p.add_argument("berry_dirs", nargs="+", metavar="BERRY_DIR",
                   help="berry asset folders (berries/<id>/) or folders of them")
    p.add_argument("--out", required=True, metavar="DATASET_DIR")
    p.add_argument("--config", help=f"Straw3D config file, read as `straw3d build` reads it (seed, render, build; "
                                    f"default {DEFAULT_CONFIG.name} when present, else built-in defaults)")
    _seed_and_device(p)
    p.add_argument("--views", help="render only these view indices, e.g. 0,5,40 (a quick look)")
    p.add_argument("--overwrite", action="store_true", help="replace DATASET_DIR if it exists")
    _set_option(p)
    p.set_defaults(func=_render)

    d = subparsers.add_parser(
        "demo", help="import the bundled YCB strawberry, render its 84 views, verify",
        description="make demo: import samples/ycb_012_strawberry (YCB Object and Model Set, CC BY 4.0), "
                    "render its views with configs/straw3d.yaml, verify, and print where everything is.")
    d.add_argument("--out", required=True, metavar="DIR", help="output folder (replaced if it exists)")
    d.add_argument("--config", help=f"config file (default {DEFAULT_CONFIG.relative_to(REPO_ROOT)})")
    _seed_and_device(d)
    d.add_argument("--views", help="only these view indices (default: all)")
    _set_option(d)
    d.set_defaults(func=_demo)


def _set_option(p) -> None:
    p.add_argument("--set", nargs="+", default=[], metavar="SECTION.KEY=VALUE",
                   help="change a config setting, e.g. --set render.lighting.randomise=false render.theta.num=5 "
                        "(VALUE is YAML; checked as the file is; the manifest records it)")


def _build_config(args, berries: Path, out: Path):
    """(BuildConfig, config path or None): what ``straw3d build --config C --berries B --out D``
    would use, less what only a build does (photo sets, procedural berries)."""
    from straw3d.config_file import apply_sets, read_config_file, sets_source
    from straw3d.pipeline.config import BuildConfig

    path = Path(args.config) if args.config else (DEFAULT_CONFIG if DEFAULT_CONFIG.is_file() else None)
    overrides = {"berries": berries, "out": out, "seed": args.seed}
    if path is None:
        print("note: no configs/straw3d.yaml; using the built-in render defaults")
        doc, source = {}, sets_source("command line", args.set)
    else:
        doc = read_config_file(path, "a mapping with 'seed:', 'render:' and 'build:' sections", empty_ok=True)
        if isinstance(doc.get("build"), dict):  # (anything else: the build config names the problem)
            doc["build"] = {k: v for k, v in doc["build"].items() if k not in ("photos", "synthetic")}
        source = sets_source(path, args.set)
    doc = apply_sets(doc, args.set)
    if args.device:  # set before the config is read, so that it is checked and held in one place
        doc["render"] = {**(doc.get("render") or {}), "device": args.device}
    cfg = BuildConfig.from_dict(doc, source=source, **overrides)
    return cfg, path


def _views(text):
    from straw3d.errors import InputError

    if not text:
        return None
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(None, f"expected comma-separated view indices, got {text!r}", field="--views") from None


def _berry_dirs(paths) -> list[Path]:
    from straw3d.berries.asset import find_berries
    from straw3d.errors import InputError

    out = []
    for p in paths:
        found = find_berries(p)
        if not found:
            raise InputError(p, "no berry asset here (expected berry.yaml, or sub-folders with one)")
        out += found
    return out


def _report(dataset_dir: Path, seconds: float) -> None:
    from straw3d.dataset.manifest import load_manifest

    m = load_manifest(dataset_dir)
    print(f"dataset {dataset_dir}: {m['n_samples']} samples in {m['n_shards']} shards, verified clean "
          f"({seconds:.0f} s)")
    print(f"  shards:         {dataset_dir / 'shards'}")
    print(f"  manifest:       {dataset_dir / 'manifest.json'}")
    for b in m["berries"]:
        print(f"  contact sheet:  {dataset_dir / b['contact_sheet']}")


def _build(cfg, berry_dirs, views, replace: bool) -> int:
    """Render the berries through the pipeline's one orchestrator; print where the dataset is."""
    from straw3d.errors import InputError
    from straw3d.pipeline.build import build_dataset

    bad = [v for v in views or [] if not 0 <= v < cfg.render.n_views]
    if bad:
        raise InputError(None, f"view indices {bad} outside 0..{cfg.render.n_views - 1} (the config plans "
                               f"{cfg.render.n_views} views per berry)", field="--views")
    if cfg.out.exists():
        if not replace:
            raise InputError(cfg.out, "dataset folder exists: pass --overwrite to replace it")
        shutil.rmtree(cfg.out)
    t0 = time.perf_counter()
    report = build_dataset(cfg, berry_dirs=berry_dirs, view_indices=views)
    if not report.ok:
        print(report.summary(), file=sys.stderr)
        return 1
    _report(cfg.out, time.perf_counter() - t0)
    return 0


def _render(args) -> int:
    # One folder (of berries, or a berry) is the build's berries folder, so `straw3d render B --out D`
    # and `straw3d build --berries B --out D` write the same dataset; several: their common parent.
    given = [Path(p) for p in args.berry_dirs]
    berries = given[0] if len(given) == 1 else Path(os.path.commonpath([p.resolve() for p in given]))
    cfg, _ = _build_config(args, berries, Path(args.out))
    return _build(cfg, _berry_dirs(args.berry_dirs), _views(args.views), replace=args.overwrite)


def _demo(args) -> int:
    from straw3d.berries.import_mesh import import_mesh

    views = _views(args.views)  # checked before the import, which takes seconds
    out = Path(args.out)
    cfg, path = _build_config(args, out / "berries", out / "dataset")
    print(f"importing {DEMO_MESH.relative_to(REPO_ROOT)} as berry '{DEMO_ID}' ({DEMO_ATTRIBUTION})")
    asset = import_mesh(DEMO_MESH, DEMO_ID, out / "berries", overwrite=True, ripeness="ripe",
                        source="YCB google_16k scan, samples/ycb_012_strawberry", licence="CC BY 4.0",
                        attribution=DEMO_ATTRIBUTION)
    n = len(views) if views is not None else cfg.render.n_views
    print(f"rendering {n} views with {path or 'built-in defaults'} (seed {cfg.seed})")
    return _build(cfg, [asset.root], views, replace=True)
