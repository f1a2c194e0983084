"""``straw3d build``: the whole pipeline, photos and berry assets -> a verified dataset."""

from __future__ import annotations

import sys

from straw3d.errors import InputError


# The build: section's settings a command line may override (pipeline/config.py declares each).
BUILD_FLAGS = ("berries", "out", "photos", "workers", "executor", "address", "shared_fs", "retries", "timeout_s")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "build", help="reconstruct, render, shard, verify and document a dataset (incremental, resumable)",
        description="Bring a dataset folder up to date: photo sets without an asset are reconstructed, "
                    "berries whose inputs changed are rendered, then manifest, verify and dataset card. "
                    "Give --config, or --berries and --out (command-line values override the config).")
    p.add_argument("--config", help="a Straw3D config (configs/straw3d.yaml): seed, render and build sections")
    from straw3d.commands.options_cli import add_overrides
    from straw3d.pipeline.config import BuildConfig, Straw3DConfig

    add_overrides(p, BuildConfig, BUILD_FLAGS, flags={"timeout_s": "--timeout"})
    add_overrides(p, Straw3DConfig, ["seed"])
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--set", nargs="+", default=[], metavar="SECTION.KEY=VALUE",
                   help="change a config setting for this build, e.g. --set render.lighting.randomise=false "
                        "render.theta.num=5 (VALUE is YAML; checked as the file is; the manifest records it)")
    p.set_defaults(func=run_build)


def run_build(args) -> int:
    from straw3d.config_file import apply_sets, sets_source
    from straw3d.pipeline.build import build_dataset
    from straw3d.pipeline.config import BuildConfig

    overrides = {k: getattr(args, k) for k in (*BUILD_FLAGS, "seed")}
    if (args.address or args.shared_fs) and not args.executor:
        overrides["executor"] = "ray"
    if args.config:
        cfg = BuildConfig.from_yaml(args.config, sets=args.set, **overrides)
    else:
        if not (args.berries and args.out):
            raise InputError(None, "give --config FILE, or both --berries BERRIES_DIR and --out DATASET_DIR",
                             field="--berries/--out")
        cfg = BuildConfig.from_dict(apply_sets({}, args.set), source=sets_source("command line", args.set),
                                    **overrides)
    report = build_dataset(cfg, progress=not args.no_progress)
    print(report.summary(), file=sys.stderr if not report.ok else sys.stdout)
    return 0 if report.ok else 1
