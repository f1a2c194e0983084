"""``straw3d build``: the whole pipeline, photos and berry assets -> a verified dataset."""

from __future__ import annotations

import sys

from straw3d.errors import InputError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "build", help="reconstruct, render, shard, verify and document a dataset (incremental, resumable)",
        description="Bring a dataset folder up to date: photo sets without an asset are reconstructed, "
                    "berries whose inputs changed are rendered, then manifest, verify and dataset card. "
                    "Give --config, or --berries and --out (command-line values override the config).")
    p.add_argument("--config", help="a Straw3D config (configs/straw3d.yaml): seed, render and build sections")
    p.add_argument("--berries", help="folder of berry assets (reconstructed assets are added here)")
    p.add_argument("--out", help="the dataset folder")
    p.add_argument("--photos", help="folder with one sub-folder of photos per berry")
    p.add_argument("--workers", type=int, help="berries in flight at once (default: config, else 1)")
    p.add_argument("--executor", choices=("local", "ray"), help="local worker processes (default) or Ray tasks")
    p.add_argument("--address", help="Ray cluster address (default: a private local Ray instance)")
    p.add_argument("--shared-fs", action="store_true", default=None, dest="shared_fs",
                   help="ray: every node sees the berries and dataset folders at the same path, so jobs "
                        "read and write them in place (default: each job's files travel with it)")
    p.add_argument("--seed", type=int, help="dataset seed")
    p.add_argument("--retries", type=int, help="extra attempts for a failed berry (default 1)")
    p.add_argument("--timeout", type=float, dest="timeout_s", help="seconds one berry's job may take")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--set", nargs="+", default=[], metavar="SECTION.KEY=VALUE",
                   help="change a config setting for this build, e.g. --set render.lighting.randomise=false "
                        "render.theta.num=5 (VALUE is YAML; checked as the file is; the manifest records it)")
    p.set_defaults(func=run_build)


def run_build(args) -> int:
    from straw3d.config_file import apply_sets, sets_source
    from straw3d.pipeline.build import build_dataset
    from straw3d.pipeline.config import BuildConfig

    overrides = {k: getattr(args, k) for k in ("berries", "out", "photos", "workers", "executor", "address",
                                               "shared_fs", "seed", "retries", "timeout_s")}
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
