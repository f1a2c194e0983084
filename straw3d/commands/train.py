"""``straw3d train``, ``evaluate``, ``pool-reports`` and ``splits``: thin wrappers over straw3d.train."""

from __future__ import annotations

import json
from pathlib import Path

from straw3d.errors import InputError


def _threads(args):
    if getattr(args, "threads", None):
        import torch

        torch.set_num_threads(int(args.threads))


def _parse_set(items) -> dict:
    """``--set KEY=VALUE ...`` of train: flat keys, values read as every ``--set`` reads them."""
    from straw3d.config_file import parse_set

    out = {}
    for item in items or []:
        (key,), value = parse_set(item, dotted=False, example="epochs=5")
        out[key] = value
    return out


def _n_a(x, fmt=".2f"):
    return "n/a" if x is None else format(x, fmt)


def preset_and_overrides(args) -> tuple[str, dict]:
    """The preset and overrides a run trains with: ``--config``'s ``train:`` section (its preset,
    its settings for this kind), then ``--preset`` and ``--set`` over it."""
    preset, overrides = args.preset, _parse_set(args.set)
    if getattr(args, "config", None):
        from straw3d.pipeline.config import Straw3DConfig

        section = Straw3DConfig.train_section(args.config)
        preset, overrides = preset or section.preset, {**getattr(section, args.kind), **overrides}
    return preset or "paper", overrides


def cmd_train(args) -> int:
    from straw3d.train.trainer import train

    preset, overrides = preset_and_overrides(args)
    _threads(args)
    out = train(args.kind, args.data, args.fold, args.out, preset=preset, seed=args.seed, resume=args.resume,
                overrides=overrides, imagenet_weights=args.imagenet_weights, device=args.device,
                splits_file=args.splits)
    rec = json.loads((out / "run.json").read_text())
    print(f"{out}: {rec['kind']} fold {rec['fold']['fold']}, {rec.get('epochs_done', len(rec['history']))} epochs, "
          f"{rec['train_s']:.0f} s, final loss {rec['history'][-1]['loss']:.4g} ({rec['status']})")
    return 0


def cmd_evaluate(args) -> int:
    from straw3d.train.evaluate import evaluate

    _threads(args)
    res = evaluate(args.data, args.runs, args.out, timing_repeats=args.timing_repeats, device=args.device,
                   held_out_only=args.held_out_only)
    if res.get("mode") == "trained_on_tested_on":  # straw3d.train.synthetic_to_real: another test set than the runs'
        print(f"{args.out}/report.md: trained-on / tested-on table")
        for line in res["summary_lines"]:
            print(line)
        return 0
    t = res["table1"]
    print(f"{args.out}/report.md: e_top {_n_a(t['e_top']['median'])} px, e_tip {_n_a(t['e_tip']['median'])} px, "
          f"e_phi {_n_a(t['e_phi']['median'])} deg over theta < 90 ({t['e_phi']['n']} views; medians over "
          f"{t['e_top']['n']} views)")
    if not res["epsilon_common_n"]:
        print("  no view was evaluated by every method: epsilon below is over each method's own views")
    table = res["epsilon"] if res["epsilon_common_n"] else res["epsilon_all_rows"]
    for m, s in table.items():
        print(f"  epsilon {m}: median {_n_a(s['median'])} deg ({s['n']} views)")
    auc = (res.get("visibility_auroc") or {}).get("p_visible")
    if auc:
        print("  visibility AUROC (p_visible), top / tip: "
              + " / ".join(_n_a(auc[n]["auroc"], ".3f") for n in ("top", "tip")))
    return 0


def cmd_pool(args) -> int:
    from straw3d import atomic
    from straw3d.train.evaluate import pool_reports
    from straw3d.train.report import pooled_markdown

    results = []
    for path in args.reports:
        p = Path(path)
        p = p / "report.json" if p.is_dir() else p
        if not p.is_file():
            raise InputError(p, "not found: give report.json files (or report folders) of `straw3d evaluate`")
        try:
            results.append(json.loads(p.read_text()))
        except json.JSONDecodeError as e:
            raise InputError(p, f"not valid JSON: {e}") from None
    pooled = pool_reports(results, labels=[str(Path(p)) for p in args.reports])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_json(out / "pooled.json", pooled)
    atomic.write_text(out / "pooled.md", pooled_markdown(pooled))
    g = pooled["gain_pct"]
    print(f"{out}/pooled.md: {pooled['n']} fold-views from {len(results)} reports; theta regressor vs baseline "
          + ("n/a" if g is None else f"{abs(g):.1f} % {'lower' if g >= 0 else 'higher'}"))
    return 0


def cmd_splits(args) -> int:
    from straw3d import atomic
    from straw3d.dataset import splits as sp

    if args.validation_of is not None:
        if not args.out:
            raise InputError(None, "--validation-of writes a separate splits file: give --out FILE", field="--out")
        if args.by != "berry":
            raise InputError(None, "validation splits are grouped by berry (drop --by image)", field="--by")
        s = sp.validation_splits(sp.load_splits(args.dataset), args.validation_of, k=args.folds, seed=args.seed)
        if Path(args.out).exists() and not args.overwrite:
            raise InputError(args.out, "exists; pass --overwrite to replace it")
        atomic.write_json(args.out, s)
        print(f"{args.out}: {s['k']} validation folds of the training berries of fold {args.validation_of} "
              f"(seed {s['seed']}): " + ", ".join(str(len(f)) for f in s["folds"]) + " berries per fold; "
              f"train with `straw3d train ... --splits {args.out}`")
        return 0
    if args.out:
        raise InputError(None, "--out is for --validation-of; the splits of a dataset go to DATASET/splits.json",
                         field="--out")
    s = sp.write_splits(args.dataset, k=args.folds, seed=args.seed, overwrite=args.overwrite, by=args.by)
    unit = "berries" if args.by == "berry" else "views"
    print(f"{args.dataset}/splits.json: {s['k']} folds grouped by {args.by} (seed {s['seed']}): "
          + ", ".join(str(len(f)) for f in s["folds"]) + f" {unit} per fold")
    return 0


def register(subparsers) -> None:
    from straw3d.train.presets import DEVICES, KINDS, PRESETS

    p = subparsers.add_parser("train", help="train the key point detector, the theta regressor or the baseline")
    p.add_argument("kind", choices=KINDS)
    p.add_argument("--data", required=True, help="dataset folder (shards/, manifest.json, splits.json)")
    p.add_argument("--fold", type=int, required=True, help="test fold K of DATASET/splits.json (trains on the others)")
    p.add_argument("--out", required=True, help="run folder (run.json, checkpoint.pt, model.pt)")
    p.add_argument("--preset", default=None, choices=sorted(PRESETS["keypoints"]),
                   help="paper (default) or cpu-small; default: the --config's train.preset")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="a Straw3D config whose train: section gives the preset and settings (--set overrides)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.pt")
    p.add_argument("--splits", default=None, metavar="FILE",
                   help="splits file instead of DATASET/splits.json (e.g. `straw3d splits --validation-of`)")
    p.add_argument("--imagenet-weights", default=None,
                   help="local torchvision VGG16 state dict (theta/baseline); random init otherwise")
    p.add_argument("--set", nargs="*", metavar="KEY=VALUE", help="override preset settings, e.g. epochs=5")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--device", default="auto", choices=DEVICES, help="auto: the GPU if torch sees one")
    p.set_defaults(func=cmd_train)

    p = subparsers.add_parser("evaluate", help="evaluate training runs on their test folds: Markdown, PNG, JSON")
    p.add_argument("--data", required=True, help="the test set: the runs' own dataset (their held-out folds), or "
                   "another one, e.g. imported photos (a trained-on/tested-on table, docs/real_images.md)")
    p.add_argument("--runs", nargs="+", required=True, help="run folders (any kinds and folds)")
    p.add_argument("--out", required=True, help="report folder")
    p.add_argument("--held-out-only", action="store_true",
                   help="score a run trained on another dataset only on the samples of --data whose berries are in "
                        "that run's held-out fold (by berry id): e.g. a run trained on one render config, scored on "
                        "another config of the same berries (refused without this option)")
    p.add_argument("--timing-repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--device", default="auto", choices=DEVICES,
                   help="where the models run for the metrics (timing: CPU always, GPU too when present)")
    p.set_defaults(func=cmd_evaluate)

    p = subparsers.add_parser("pool-reports", help="pool several evaluations of one dataset (e.g. two draws of "
                                                   "splits and seeds): epsilon and the θ regressor's gain")
    p.add_argument("reports", nargs="+", help="report.json files (or report folders) of `straw3d evaluate`")
    p.add_argument("--out", required=True, help="folder for pooled.md and pooled.json")
    p.set_defaults(func=cmd_pool)

    # `splits` belongs to the dataset command group in the plan; add it only if nobody has.
    if "splits" not in subparsers.choices:
        p = subparsers.add_parser("splits", help="write DATASET/splits.json: k folds grouped by berry (or image)")
        from straw3d.commands.options_cli import add_options
        from straw3d.dataset.splits import SplitOptions

        p.add_argument("dataset")
        add_options(p, SplitOptions)
        p.add_argument("--validation-of", type=int, default=None, metavar="FOLD",
                       help="instead: split fold FOLD's training berries into --folds validation folds, to --out")
        p.add_argument("--out", default=None, metavar="FILE", help="where --validation-of writes its splits")
        p.add_argument("--overwrite", action="store_true")
        p.set_defaults(func=cmd_splits)
