"""What occluder scenes buy (issue 16): a 2 x 2 of key point models trained on a clean and on an
occluded training set, each tested on the clean and the occluded views of the same held-out berries.

    python benchmarks/occlusion_robustness.py --clean DATA_A --occluded DATA_B      # two rendered datasets
    python benchmarks/occlusion_robustness.py --build 6 [--theta-num 4 --n-phi 3]   # render both here

``--build N`` synthesises N berries and renders them twice, with ``configs/straw3d.yaml`` and
``configs/straw3d-occluded.yaml`` (their view grid and Cycles samples replaced by the options
below, everything else as configured, the same dataset seed). Both datasets must hold the same
berries: one berry-grouped split of them (``--folds``, ``--split-seed``) is written to OUT/splits.json
and both models train on fold ``--fold``'s training berries with it and are scored on its test
berries, so no test berry is seen in training on either side. ``--fold 0 1 2`` trains and scores
every fold named (each berry then tested once, by the models that did not see it) and adds the
pooled cells over all their test views. Each model trains a fixed number of
epochs (``--epochs``; no time limit: the figures must not depend on the machine's load) from
``--seed``. ``--size cpu-small`` is the cpu-small preset (with its visibility head);
``--size tiny`` shrinks it to check the script in a minute; ``--set KEY=VALUE ...`` changes single
settings as ``straw3d train --set`` does (recorded in the run file's ``overrides``). ``--resume``
keeps the training runs already in OUT: a finished one is reused, an interrupted one continues from
its last epoch (bit-identical, straw3d.train.trainer), and one whose dataset, config, seed or fold
differ is refused; without it OUT's runs are trained again from scratch.

Per cell: the median (± std) e_top and e_tip [px at 256], the errors per visibility status, the
AUROC of p_visible and of the heatmap confidence per key point, and the error-vs-confidence curve
(straw3d.train.evaluate.keypoint_summary). Everything goes to a run file,
benchmarks/results/runs/occlusion-robustness-<time>.json (benchmarks/runfile.py), and the table to
OUT/robustness.md (each fold's cells also to OUT/fold-<k>.json as soon as they are scored). Passing the same dataset as --clean and --occluded runs the script end to end
without an occluded dataset (the run file says so: ``same_dataset``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from runfile import RunFile  # noqa: E402

from straw3d.errors import InputError  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CONFIGS = {"clean": REPO / "configs" / "straw3d.yaml", "occluded": REPO / "configs" / "straw3d-occluded.yaml"}
ARMS = ("clean", "occluded")
# --size tiny: a toy detector that trains in seconds (the script's own check, not a result).
TINY = {"n_stacks": 1, "channels": 16, "depth": 2, "input_size": 64, "heatmap_size": 16, "sigma": 0.5}


def _render(berries: Path, config: Path, out: Path, args) -> Path:
    """Render ``berries`` with ``config``, its view grid and samples replaced by the options."""
    if not config.is_file():
        raise InputError(config, "missing: --build renders with it (or pass rendered datasets with --clean/--occluded)")
    doc = yaml.safe_load(config.read_text())
    render = doc.setdefault("render", {})
    render["theta"] = {"start": 0.0, "stop": 90.0, "num": args.theta_num}
    render.update(n_phi=args.n_phi, samples=args.samples, device="cpu", threads=args.threads or 0)
    derived = out.with_suffix(".yaml")
    derived.write_text(yaml.safe_dump(doc, sort_keys=False))
    subprocess.run([sys.executable, "-m", "straw3d", "render", *sorted(str(p) for p in berries.iterdir() if p.is_dir()),
                    "--out", str(out), "--config", str(derived), "--seed", str(args.data_seed), "--device", "cpu",
                    "--overwrite"], check=True)
    return out


def _build(args) -> dict[str, Path]:
    out = Path(args.out)
    berries = out / "berries"
    subprocess.run([sys.executable, "-m", "straw3d", "synth-berries", str(args.build), "--out", str(berries),
                    "--seed", str(args.data_seed), "--faces", "3000", "--texture-px", "512", "--overwrite"], check=True)
    return {arm: _render(berries, CONFIGS[arm], out / f"dataset-{arm}", args) for arm in ARMS}


def _overrides(args) -> dict:
    from straw3d.commands.train import _parse_set

    over = dict(TINY) if args.size == "tiny" else {}
    over.update(epochs=args.epochs, max_train_s=None)
    over.update(_parse_set(args.set))
    return over


def _table(cells: dict) -> list[str]:
    """The 2 x 2 as Markdown: rows = trained on, columns = tested on."""
    def auc(c, field, k):
        a = (c["visibility_auroc"] or {}).get(field, {}).get(k, {})
        return "n/a" if a.get("auroc") is None else f"{a['auroc']:.3f}"

    def occ(c, n):
        s = ((c["per_visibility_class"] or {}).get("occluded") or {}).get(f"e_{n}") or {}
        return "–" if not s.get("n") else f"{s['median']:.2f} ({s['n']})"

    lines = ["| trained on → tested on | views | e_top median [px] | e_tip median [px] | "
             "occluded key points: e_top / e_tip median [px] (n) | "
             "AUROC p_visible top / tip | AUROC confidence top / tip |", "|---|---|---|---|---|---|---|"]
    for tr in ARMS:
        for te in ARMS:
            c = cells[f"{tr}->{te}"]
            lines.append(f"| {tr} → {te} | {c['n']} | {c['e_top']['median']:.2f} | {c['e_tip']['median']:.2f} | "
                         f"{occ(c, 'top')} / {occ(c, 'tip')} | {auc(c, 'p_visible', 'top')} / {auc(c, 'p_visible', 'tip')} | "
                         f"{auc(c, 'confidence', 'top')} / {auc(c, 'confidence', 'tip')} |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clean", help="rendered dataset without occluders")
    ap.add_argument("--occluded", help="rendered dataset of the same berries with occluders")
    ap.add_argument("--build", type=int, metavar="N", help="synthesise N berries and render both datasets here")
    ap.add_argument("--theta-num", type=int, default=6)
    ap.add_argument("--n-phi", type=int, default=4)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--data-seed", type=int, default=0)
    ap.add_argument("--size", choices=["tiny", "cpu-small"], default="cpu-small")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--set", nargs="*", metavar="KEY=VALUE", help="more preset overrides, as `straw3d train --set`")
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--fold", type=int, nargs="+", default=[0], help="fold(s) to train and score (pooled when several)")
    ap.add_argument("--resume", action="store_true", help="reuse or continue the training runs already in --out")
    ap.add_argument("--split-seed", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0, help="training seed (both arms)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default="build/occlusion_robustness")
    args = ap.parse_args(argv)
    if bool(args.build) == bool(args.clean or args.occluded) or (not args.build and not (args.clean and args.occluded)):
        ap.error("give either --build N or both --clean and --occluded")
    if len(set(args.fold)) != len(args.fold) or not all(0 <= f < args.folds for f in args.fold):
        ap.error(f"--fold: distinct folds in 0..{args.folds - 1} (--folds {args.folds}), got {args.fold}")

    import torch

    from straw3d import atomic
    from straw3d.dataset import splits as sp
    from straw3d.dataset.torch_data import manifest_hash
    from straw3d.train.evaluate import keypoint_rows, keypoint_summary
    from straw3d.train.predict import load_run
    from straw3d.train.trainer import train

    torch.set_num_threads(args.threads)
    rf = RunFile("occlusion-robustness", threads=args.threads, parameters=vars(args))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data = _build(args) if args.build else {"clean": Path(args.clean), "occluded": Path(args.occluded)}
    build_s = time.perf_counter() - t0
    berries = {arm: sp.dataset_berries(d) for arm, d in data.items()}
    if berries["clean"] != berries["occluded"]:
        raise InputError(data["occluded"], f"holds other berries than {data['clean']} "
                                           f"({sorted(set(berries['clean']) ^ set(berries['occluded']))}): "
                                           "render both from the same berry folder")
    splits = sp.make_splits(berries["clean"], k=args.folds, seed=args.split_seed)
    splits_file = out / "splits.json"
    atomic.write_json(splits_file, splits)
    over = _overrides(args)

    train_rec, per_fold, all_rows = {}, {}, {f"{tr}->{te}": [] for tr in ARMS for te in ARMS}
    for k in args.fold:
        fold = sp.fold_members(splits, k)
        runs = {}
        for arm in ARMS:
            # One folder per fold; fold 0 alone keeps the layout of single-fold runs.
            run_dir = out / f"keypoints-{arm}" if args.fold == [0] else out / f"fold-{k}" / f"keypoints-{arm}"
            if run_dir.exists() and not args.resume:
                import shutil

                shutil.rmtree(run_dir)
            train("keypoints", data[arm], k, run_dir, "cpu-small", seed=args.seed, overrides=over,
                  progress=False, device="cpu", splits_file=splits_file, resume=args.resume)
            rec = json.loads((run_dir / "run.json").read_text())
            train_rec[f"fold-{k}/{arm}"] = {
                "run": str(run_dir), "dataset": str(data[arm]), "fold": k, "seed": rec["seed"],
                "train_s": rec["train_s"], "epochs_done": rec["epochs_done"], "final_loss": rec["history"][-1]["loss"],
                "status": rec["status"], "config": rec["config"]}
            runs[arm] = load_run(run_dir)
            print(f"fold {k}: trained on {arm}: {rec['epochs_done']} epochs, {rec['train_s']:.0f} s", flush=True)
        cells = {}
        for tr in ARMS:
            for te in ARMS:
                rows = keypoint_rows(data[te], runs[tr], fold["test_berries"])
                all_rows[f"{tr}->{te}"] += rows
                cells[f"{tr}->{te}"] = keypoint_summary(rows)
        per_fold[k] = {"train_berries": fold["train_berries"], "test_berries": fold["test_berries"], "cells": cells}
        atomic.write_json(out / f"fold-{k}.json", per_fold[k])
    pooled = {key: keypoint_summary(rows) for key, rows in all_rows.items()}
    cells = pooled if len(args.fold) > 1 else per_fold[args.fold[0]]["cells"]
    test_berries = sorted(b for f in per_fold.values() for b in f["test_berries"])
    figures = {
        "datasets": {arm: {"path": str(d.resolve()), "manifest_sha256": manifest_hash(d)} for arm, d in data.items()},
        "same_dataset": data["clean"].resolve() == data["occluded"].resolve(),
        "split": {"k": args.folds, "split_seed": args.split_seed, "folds": args.fold, "grouped_by": "berry",
                  "per_fold": {str(k): {"train_berries": f["train_berries"], "test_berries": f["test_berries"]}
                               for k, f in per_fold.items()}},
        "size": args.size, "overrides": over, "training_seed": args.seed, "data_seed": args.data_seed,
        "built": bool(args.build), "view_grid": {"theta_num": args.theta_num, "n_phi": args.n_phi,
                                                 "samples": args.samples} if args.build else None,
        "train": train_rec, "cells": cells, "pooled_over_folds": len(args.fold) > 1,
        "per_fold_cells": {str(k): f["cells"] for k, f in per_fold.items()} if len(args.fold) > 1 else None,
        "table": {k: {"n": c["n"], "e_top_median": c["e_top"]["median"], "e_tip_median": c["e_tip"]["median"],
                      "auroc_p_visible": {n: (c["visibility_auroc"] or {}).get("p_visible", {}).get(n, {}).get("auroc")
                                          for n in ("top", "tip", "both")},
                      "auroc_confidence": {n: (c["visibility_auroc"] or {}).get("confidence", {}).get(n, {}).get("auroc")
                                           for n in ("top", "tip", "both")}} for k, c in cells.items()},
        "wall_s": {"build": round(build_s, 1), "total": round(time.perf_counter() - t0, 1)},
    }
    path = rf.write(figures)
    md = ["# Occlusion robustness (2 × 2)", "", f"Run file: `{path.relative_to(REPO) if path.is_relative_to(REPO) else path}`; "
          f"fold(s) {' '.join(map(str, args.fold))} of {args.folds} grouped by berry (split seed {args.split_seed})"
          f"{', pooled' if len(args.fold) > 1 else ''}, {len(test_berries)} test berries; {args.size}, "
          f"{args.epochs} epochs, seed {args.seed}.", ""]
    if figures["same_dataset"]:
        md += ["**The same dataset on both sides** (a check of the script, not the robustness result).", ""]
    md += _table(cells) + [""]
    if len(args.fold) > 1:
        for k, f in per_fold.items():
            md += [f"Fold {k} alone ({len(f['test_berries'])} test berries):", ""] + _table(f["cells"]) + [""]
    atomic.write_text(out / "robustness.md", "\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
