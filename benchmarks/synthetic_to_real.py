"""Synthetic -> real: does a key point model trained on rendered shards work on annotated photos?

The measuring stick (issue 22, item 1). For each seed the same key point model (``--preset``,
fixed epochs, no time limit unless ``--set max_train_s=...``) is trained on the training berries
of ``--fold`` of the rendered set and scored with ``straw3d evaluate`` on every crop of each real
set (synthetic -> real), beside:

* the **constant guess**: the rendered training crops' mean top and tip placed on every real crop
  (what a model has to beat);
* **real -> real**: the same model trained on the real set's own photos, ``--real-folds`` folds
  grouped by photo (2: trained on one photo's berries, tested on the other's, both ways), so every
  real crop is scored once per seed by a model that never saw its photo;
* synthetic -> synthetic: the rendered fold's held-out berries (a sanity check).

e_top, e_tip (px of the 256 crop) and e_phi (deg) are given as medians with a seeded percentile
bootstrap 95 % interval over the crops, per seed and pooled over the seeds (crops resampled with
all their seeds' errors). Beside them, realism statistics of the rendered training crops and the
real crops (straw3d.dataset.realism: top-visible rate, sharpness, Lab colour of the berry and the
histogram distances, aspect ratio, background). The real photos are a test set only: nothing is
chosen on them (epochs are the preset's, there are no thresholds).

    .venv/bin/python benchmarks/synthetic_to_real.py --synthetic DATASET --real IMPORTED [IMPORTED ...]
        [--seeds 0 1 2] [--fold 0] [--synthetic-folds 5] [--split-seed 0] [--real-folds 2]
        [--preset cpu-small] [--set KEY=VALUE ...] [--bootstrap 2000] [--bootstrap-seed 0]
        [--realism-max-crops 400] [--stand-in] [--out build/synthetic_to_real] [--results-dir benchmarks/results/runs]

``--real`` takes datasets written by ``straw3d import-annotations``. ``--stand-in`` (when no real
photos are at hand) exports the rendered fold's held-out berries with ``export-coco`` and imports
them again as if they were photos: the output says so on every line it concerns. Runs already in
``--out/runs`` with the same settings are reused (resumed). ``--out`` gets ``report.md`` and its
PNGs: the predictions drawn over the real crops and real beside rendered crops. They show the
photos: keep them out of the repository when the photos have no licence that allows it. The raw
figures (no image, no annotated coordinate; every argument, date, commit, load, CPU) go to
``RESULTS_DIR/synthetic_to_real-<UTC time>.json`` (benchmarks/runfile.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from runfile import RunFile  # noqa: E402  (benchmarks/ is on sys.path when this script runs)

STAND_IN_NOTE = ("STAND-IN, not real photos: rendered berries (the synthetic runs' held-out fold) exported with "
                 "export-coco and imported again with import-annotations")
METRICS = ("e_top", "e_tip", "e_phi")
SYN_REAL, REAL_REAL, SYN_SYN = "synthetic_to_real", "real_to_real", "synthetic_to_synthetic"
CONST_SYN, CONST_REAL = "constant_guess_synthetic", "constant_guess_real"
ROW_NAMES = {SYN_REAL: "synthetic → real (every real crop)",
             CONST_SYN: "constant guess: the rendered training crops' mean top and tip, on every real crop",
             REAL_REAL: "real → real (trained on the other photos' berries)",
             CONST_REAL: "constant guess: the other photos' mean top and tip",
             SYN_SYN: "synthetic → synthetic (held-out rendered berries)"}
# The realism statistics the report's table shows (straw3d.dataset.realism), with their units.
REALISM_ROWS = (("top_visible_rate", "top-visible rate", ""),
                ("sharpness", "sharpness: var of Laplacian, whole crop", ""),
                ("sharpness_berry", "sharpness: var of Laplacian, berry inside", ""),
                ("aspect", "aspect L / W (key points + box)", ""), ("length_px", "top–tip length", "px"),
                ("box_fill", "berry box / crop area", ""),
                ("berry_L", "berry L*", ""), ("berry_a", "berry a*", ""), ("berry_b", "berry b*", ""),
                ("berry_saturation", "berry saturation", ""), ("background_L", "background L* mean", ""),
                ("background_L_std", "background L* std", ""), ("background_a", "background a*", ""),
                ("background_b", "background b*", ""), ("background_saturation", "background saturation", ""))


def _parse_set(items) -> dict:
    from straw3d.commands.train import _parse_set as parse

    return parse(items)


def stand_in(synthetic: Path, test_berries: list[str], out: Path) -> Path:
    """The synthetic set's ``test_berries`` exported to COCO and imported again (not real photos)."""
    from straw3d.dataset.coco import export_coco
    from straw3d.dataset.importers.build import import_annotations

    ann = export_coco(synthetic, out / "coco" / "annotations.json", progress=False)
    doc = json.loads(ann.read_text())
    keep = {i["id"] for i in doc["images"] if i.get("berry_id") in set(test_berries)}
    doc["images"] = [i for i in doc["images"] if i["id"] in keep]
    doc["annotations"] = [a for a in doc["annotations"] if a["image_id"] in keep]
    ann.write_text(json.dumps(doc))
    import_annotations([ann], "coco", "top", "tip", out / "imported", overwrite=True, note=STAND_IN_NOTE,
                       progress=False)
    return out / "imported"


def write_splits_file(dataset: Path, k: int, seed: int, path: Path, what: str) -> dict:
    """k folds grouped by berry (for an imported set: by photo) written to ``path`` (not into the dataset)."""
    from straw3d import atomic
    from straw3d.dataset.splits import dataset_berries, make_splits
    from straw3d.errors import InputError

    ids = dataset_berries(dataset)
    if len(ids) < k:
        raise InputError(dataset, f"{len(ids)} {what} cannot fill {k} folds", field="--real-folds"
                         if what == "photos" else "--synthetic-folds")
    splits = make_splits(ids, k=k, seed=seed)
    atomic.write_json(path, splits)
    return splits


# ---- figures of one evaluation -----------------------------------------------------------------
def _group_rows(res: dict) -> dict[str, list[dict]]:
    """The per-crop rows of an evaluate_transfer result, by which comparison they belong to."""
    name = res["test_dataset"]["name"]
    out = {SYN_REAL: [], REAL_REAL: [], SYN_SYN: []}
    kinds = {}
    for r in res["table"]:
        dom = (r["trained_on"]["domain"], r["tested_on"]["domain"])
        for run in r["runs"]:
            kinds.setdefault((run, r["tested_on"]["name"]), dom)
    for row in res["samples"]:
        dom = kinds.get((row["run"], row["tested_on"]))
        if row["tested_on"] == name and dom == ("synthetic", "real"):
            out[SYN_REAL].append(row)
        elif row["tested_on"] == name and dom == ("real", "real"):
            out[REAL_REAL].append(row)
        elif dom == ("synthetic", "synthetic"):
            out[SYN_SYN].append(row)
    return out


def _errors(rows: list[dict], field: str) -> dict[str, float | None]:
    return {r["key"]: r.get(field) for r in rows}


def seed_figures(res: dict, n_boot: int, boot_seed: int) -> dict:
    """Per comparison: per-crop errors (by key) and the bootstrap median of each metric."""
    from straw3d.train.synthetic_to_real import bootstrap_median

    groups = _group_rows(res)
    out = {}
    for name, rows in groups.items():
        if not rows:
            continue
        errs = {m: _errors(rows, m) for m in METRICS}
        out[name] = {"n_crops": len(rows), "errors": errs,
                     **{m: bootstrap_median(list(errs[m].values()), n_boot, boot_seed) for m in METRICS}}
    for name, src in ((CONST_SYN, SYN_REAL), (CONST_REAL, REAL_REAL)):
        rows = [r for r in groups[src] if r.get("e_top_trivial") is not None]
        if rows:
            errs = {m: _errors(rows, f"{m}_trivial") for m in METRICS}
            out[name] = {"n_crops": len(rows), "errors": errs,
                         **{m: bootstrap_median(list(errs[m].values()), n_boot, boot_seed) for m in METRICS}}
    return out


def pooled_figures(per_seed: list[dict], n_boot: int, boot_seed: int) -> dict:
    """Each comparison over all seeds: a crop's errors under every seed resampled together."""
    from straw3d.train.synthetic_to_real import bootstrap_median

    out = {}
    for name in ROW_NAMES:
        have = [s["figures"][name] for s in per_seed if name in s["figures"]]
        if len(have) != len(per_seed):
            continue
        keys = sorted(set.intersection(*(set(h["errors"]["e_top"]) for h in have)))
        out[name] = {"n_crops": len(keys), "n_seeds": len(have),
                     **{m: bootstrap_median([[h["errors"][m][k] for h in have] for k in keys], n_boot, boot_seed)
                        for m in METRICS}}
    return out


# ---- the report ---------------------------------------------------------------------------------
def _ci(b: dict | None, unit: str = "") -> str:
    if not b or b.get("median") is None:
        return "n/a"
    return f"{b['median']:.1f} [{b['lo']:.1f}, {b['hi']:.1f}]{unit}"


def _q(s: dict | None, fmt: str = ".3g") -> str:
    if s is None:
        return "n/a"
    if not isinstance(s, dict):
        return format(s, fmt)
    if s.get("median") is None:
        return "n/a"
    return f"{format(s['median'], fmt)} ({format(s['q25'], fmt)}–{format(s['q75'], fmt)})"


def realism_figures(real: Path, synthetic: Path, train_berries: list[str], max_crops: int | None) -> dict:
    """Realism statistics of the real crops and of the rendered training crops, measured alike."""
    from straw3d.dataset import realism

    r = realism.dataset_realism(real)
    like = "proxy" if r["n_masked"] < r["n_crops"] else "mask"
    rendered = realism.dataset_realism(synthetic, train_berries, region=like, max_crops=max_crops)
    rendered_mask = realism.dataset_realism(synthetic, train_berries, region="auto", max_crops=max_crops)
    drop = lambda d: {k: v for k, v in d.items() if k != "keys"}  # noqa: E731
    return {"real": drop(r), "rendered": drop(rendered), "rendered_mask": drop(rendered_mask),
            "rendered_region": like, "n_rendered_measured": rendered["n_crops"],
            "lab_distance": realism.compare(r, rendered), "lab_distance_mask": realism.compare(r, rendered_mask)}


def markdown(res: dict, args) -> str:
    t = res["test_set"]
    lines = [f"# Synthetic → real: `{t['name']}`", "",
             f"Real set `{t['path']}`: {t['n_samples']} crops from {t['n_berries']} photos, {t['n_masked']} masked.",
             ""]
    if t.get("note"):
        lines += [f"**Note on the test set:** {t['note']}", ""]
    lines += [f"Rendered training set `{args.synthetic}`, fold {args.fold} of {args.synthetic_folds} (split seed "
              f"{args.split_seed}): {res['synthetic_train_views']} training views of {len(res['synthetic_train_berries'])} "
              f"berries. Model: `--preset {args.preset}`" + (f" `--set {' '.join(args.set)}`" if args.set else "")
              + f", fixed epochs; seeds {args.seeds}. Real → real: {args.real_folds} folds grouped by photo. "
              "The real crops are a test set only: nothing was chosen on them.", "",
              f"Medians with a seeded percentile bootstrap {100 * 0.95:.0f} % interval over the crops "
              f"({args.bootstrap} draws, seed {args.bootstrap_seed}); px of the 256 crop, e_φ in degrees. "
              "\"all seeds\" resamples crops with their errors under every seed.", "",
              "| comparison | seed | crops | e_top [px] | e_tip [px] | e_φ [deg] |", "|---|---|---|---|---|---|"]
    for name, label in ROW_NAMES.items():
        for s in res["per_seed"]:
            f = s["figures"].get(name)
            if f and not (name.startswith("constant") and s is not res["per_seed"][0]):
                seed = s["seed"] if not name.startswith("constant") else "(any: no training)"
                lines.append(f"| {label} | {seed} | {f['n_crops']} | " + " | ".join(_ci(f[m]) for m in METRICS) + " |")
        p = res["pooled"].get(name)
        if p and not name.startswith("constant"):
            lines.append(f"| {label} | all seeds | {p['n_crops']} × {p['n_seeds']} | "
                         + " | ".join(_ci(p[m]) for m in METRICS) + " |")
    rz = res["realism"]
    lines += ["", "## Realism: rendered training crops beside the real crops", "",
              f"`straw3d.dataset.realism`; median (quartiles) over the crops. Rendered: {rz['n_rendered_measured']} "
              f"of the training crops, measured as the real ones are (berry pixels: `{rz['rendered_region']}`"
              + ("; the real crops have no mask, so the berry is an ellipse inside the annotated box along the key "
                 "points and the background what lies outside the box" if rz["rendered_region"] == "proxy" else "")
              + ") and with their mask. The real top-visible rate is \"labelled and not flagged hidden\", not a "
              "ray cast.", "",
              "| statistic | real | rendered (as real) | rendered (mask) |", "|---|---|---|---|"]
    for key, label, unit in REALISM_ROWS:
        lines.append(f"| {label}{f' [{unit}]' if unit else ''} | {_q(rz['real'][key])} | {_q(rz['rendered'][key])} | "
                     f"{_q(rz['rendered_mask'][key])} |")
    lines += ["", "Lab histograms of the berry pixels, real against rendered (intersection: 1 = the same; "
              "earth mover's distance in Lab units):", "", "| channel | intersection (as real) | EMD (as real) | "
              "intersection (mask) | EMD (mask) |", "|---|---|---|---|---|"]
    for c in ("L", "a", "b"):
        d, dm = rz["lab_distance"].get(c, {}), rz["lab_distance_mask"].get(c, {})
        lines.append(f"| {c} | {_q(d.get('intersection'), '.3f')} | {_q(d.get('emd'), '.2f')} | "
                     f"{_q(dm.get('intersection'), '.3f')} | {_q(dm.get('emd'), '.2f')} |")
    lines += ["", "## Figures (they show the photos: not for the repository)", ""]
    for name, fig in res["figures"].items():
        lines += [f"![{name}]({fig})", ""]
    return "\n".join(lines)


def _draw_predictions(real: Path, rows: list[dict], path: Path, title: str) -> str:
    """A grid of the real crops with truth (green) and prediction (red) of top (o) and tip (^)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from straw3d.dataset.realism import _samples

    by_key = {r["key"]: r for r in rows}
    samples = [s for s in _samples(real) if s.key in by_key]
    cols = min(8, max(1, len(samples)))
    nrows = int(np.ceil(len(samples) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(2 * cols, 2.2 * nrows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, s in zip(axes.flat, samples):
        r, kp = by_key[s.key], s.meta["keypoints"]
        ax.imshow(s.rgb)
        for name, marker in (("top", "o"), ("tip", "^")):
            pred = r[f"pred_{name}"]
            ax.plot(*pred, marker, mec="red", mfc="none", ms=7, mew=1.5)
            if kp[name][0] is not None:
                ax.plot(*kp[name][:2], marker, mec="lime", mfc="none", ms=7, mew=1.5)
                ax.plot([kp[name][0], pred[0]], [kp[name][1], pred[1]], "-", color="yellow", lw=0.8)
        e = lambda v: "–" if v is None else f"{v:.0f}"  # noqa: E731
        ax.set_title(f"{s.key}\ntop {e(r['e_top'])} tip {e(r['e_tip'])} px", fontsize=6)
    fig.suptitle(f"{title}: truth green, prediction red; top o, tip ^", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path.name


def _draw_side_by_side(real: Path, synthetic: Path, keys: list[str], train_berries, path: Path, n: int = 8) -> str:
    """Real crops (first row) above rendered training crops (two rows), evenly spaced."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from straw3d.dataset.realism import _samples, evenly

    real_s = evenly(sorted(_samples(real), key=lambda s: s.key), n)
    want = set(evenly(sorted(keys), 2 * n))
    syn_s = sorted((s for s in _samples(synthetic, train_berries) if s.key in want), key=lambda s: s.key)
    fig, axes = plt.subplots(3, n, figsize=(1.6 * n, 5.2), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, s in zip(axes[0], real_s):
        ax.imshow(s.rgb)
        ax.set_title(f"real {s.key}", fontsize=6)
    for ax, s in zip(list(axes[1]) + list(axes[2]), syn_s):
        ax.imshow(s.rgb)
        ax.set_title(f"rendered {s.key}", fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path.name


def dataset_record(data_dir: Path) -> dict:
    """How a dataset was made, from its manifest: the command, the config and seeds it records."""
    from straw3d.dataset.manifest import load_manifest

    m = load_manifest(data_dir)
    return {"path": str(data_dir), "command": m.get("command"), "config": m.get("config"), "seeds": m.get("seeds"),
            "n_samples": m.get("n_samples"), "berries": [b["id"] for b in m.get("berries", [])]}


def _strip(res: dict) -> list[dict]:
    """The table rows of an evaluation without paths of the runs (they are in per_seed)."""
    return [{k: v for k, v in r.items() if k != "runs"} for r in res["table"]]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--synthetic", required=True, type=Path, help="rendered dataset the synthetic runs train on")
    p.add_argument("--real", nargs="*", type=Path, default=[], help="imported datasets (straw3d import-annotations)")
    p.add_argument("--stand-in", action="store_true", help="also test on the synthetic held-out berries exported "
                   "to COCO and re-imported (when no real photos are at hand; labelled as such)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds (one model each)")
    p.add_argument("--fold", type=int, default=0, help="fold of the rendered set's splits the synthetic runs train on")
    p.add_argument("--synthetic-folds", type=int, default=5, help="k of the rendered set's berry-grouped splits")
    p.add_argument("--split-seed", type=int, default=0, help="seed of both splits (rendered and real)")
    p.add_argument("--real-folds", type=int, default=2, help="k of the real sets' photo-grouped splits (real -> real)")
    p.add_argument("--preset", default="cpu-small")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="preset overrides for every run trained")
    p.add_argument("--bootstrap", type=int, default=2000, help="bootstrap draws of the medians' intervals")
    p.add_argument("--bootstrap-seed", type=int, default=0)
    p.add_argument("--realism-max-crops", type=int, default=400, help="rendered crops measured (evenly spaced)")
    p.add_argument("--out", type=Path, default=ROOT / "build" / "synthetic_to_real")
    p.add_argument("--results-dir", type=Path, default=ROOT / "benchmarks" / "results" / "runs")
    p.add_argument("--threads", type=int, default=None)
    args = p.parse_args(argv)

    import torch

    from straw3d import atomic
    from straw3d.dataset.sample import parse_key
    from straw3d.dataset.splits import dataset_keys, fold_members
    from straw3d.errors import Straw3DError
    from straw3d.train.synthetic_to_real import evaluate_transfer
    from straw3d.train.trainer import train

    if args.threads:
        torch.set_num_threads(args.threads)
    overrides = _parse_set(args.set)
    t0 = time.perf_counter()
    rf = RunFile("synthetic_to_real", threads=torch.get_num_threads(), parameters=vars(args))
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    try:
        syn_splits_path = out / "splits_synthetic.json"
        syn_splits = write_splits_file(args.synthetic, args.synthetic_folds, args.split_seed, syn_splits_path, "berries")
        members = fold_members(syn_splits, args.fold)
        real_sets = list(args.real)
        if args.stand_in:
            real_sets.append(stand_in(args.synthetic, members["test_berries"], out / "stand_in"))
            print(f"stand-in test set {real_sets[-1]}: {STAND_IN_NOTE}")
        if not real_sets:
            p.error("give --real IMPORTED (or --stand-in)")
        names = [r.name for r in real_sets]
        if len(set(names)) != len(names):
            p.error(f"--real: two sets with the same folder name {names}")
        real_splits = {r.name: (out / f"splits_{r.name}.json") for r in real_sets}
        for r in real_sets:
            write_splits_file(r, args.real_folds, args.split_seed, real_splits[r.name], "photos")

        def fit(data, fold, run_dir, seed, splits_file):
            t = time.perf_counter()
            path = train("keypoints", data, fold, run_dir, args.preset, seed=seed, overrides=overrides,
                         progress=False, resume=True, splits_file=splits_file)
            rec = json.loads((path / "run.json").read_text())
            print(f"  trained {path.name}: {rec.get('epochs_done')} epochs, train_s {rec['train_s']:.0f} "
                  f"({time.perf_counter() - t:.0f} s now)", flush=True)
            return path, {"run": str(path), "train_s": rec["train_s"], "epochs_done": rec.get("epochs_done"),
                          "status": rec["status"], "final_loss": rec["history"][-1]["loss"] if rec["history"] else None}

        per_set = {r.name: [] for r in real_sets}
        for seed in args.seeds:
            print(f"seed {seed}:", flush=True)
            syn_run, syn_info = fit(args.synthetic, args.fold, out / "runs" / f"synthetic_f{args.fold}_s{seed}", seed,
                                    syn_splits_path)
            for real in real_sets:
                real_runs, infos = [], []
                for f in range(args.real_folds):
                    run, info = fit(real, f, out / "runs" / f"real_{real.name}_f{f}_s{seed}", seed, real_splits[real.name])
                    real_runs.append(run)
                    infos.append(info)
                res = evaluate_transfer(real, [syn_run, *real_runs], out / f"report_{real.name}" / f"seed{seed}",
                                        progress=False)
                per_set[real.name].append({"seed": seed, "synthetic_run": syn_info, "real_runs": infos, "result": res,
                                           "figures": seed_figures(res, args.bootstrap, args.bootstrap_seed)})
        results = []
        for real in real_sets:
            runs = per_set[real.name]
            res0 = runs[0]["result"]
            test_set = res0["test_dataset"]
            pooled = pooled_figures(runs, args.bootstrap, args.bootstrap_seed)
            realism = realism_figures(real, args.synthetic, members["train_berries"], args.realism_max_crops)
            syn_keys = [k for k in dataset_keys(args.synthetic) if parse_key(k)[0] in set(members["train_berries"])]
            rep_dir = out / f"report_{real.name}"
            figures = {
                "synthetic → real predictions, seed %d" % runs[0]["seed"]:
                    _draw_predictions(real, _group_rows(res0)[SYN_REAL], rep_dir / "predictions_synthetic_to_real.png",
                                      f"trained on rendered `{args.synthetic.name}`, seed {runs[0]['seed']}"),
                "real → real predictions, seed %d" % runs[0]["seed"]:
                    _draw_predictions(real, _group_rows(res0)[REAL_REAL], rep_dir / "predictions_real_to_real.png",
                                      f"trained on the other photos' berries, seed {runs[0]['seed']}"),
                "real crops (top row) beside rendered training crops":
                    _draw_side_by_side(real, args.synthetic, syn_keys, members["train_berries"],
                                       rep_dir / "real_vs_rendered.png"),
            }
            entry = {"test_set": test_set, "report": str(rep_dir / "report.md"),
                     "real_splits": str(real_splits[real.name]), "real_set_made_by": dataset_record(real)["command"],
                     "synthetic_set": dataset_record(args.synthetic),
                     "synthetic_train_berries": members["train_berries"],
                     "synthetic_test_berries": members["test_berries"],
                     "synthetic_train_views": len(syn_keys),
                     "per_seed": [{"seed": s["seed"], "synthetic_run": s["synthetic_run"], "real_runs": s["real_runs"],
                                   "figures": s["figures"], "table": _strip(s["result"])} for s in runs],
                     "pooled": pooled, "realism": realism, "figures": figures}
            atomic.write_text(rep_dir / "report.md", markdown(entry, args))
            note = test_set.get("note")
            print(f"\n{real}: {test_set['n_samples']} crops from {test_set['n_berries']} photos, "
                  f"{test_set['n_masked']} masked" + (f"\n  NOTE: {note}" if note else ""))
            for name, label in ROW_NAMES.items():
                for s in runs:
                    f = s["figures"].get(name)
                    if f and not (name.startswith("constant") and s is not runs[0]):
                        which = "" if name.startswith("constant") else f", seed {s['seed']}"
                        print(f"  {label}{which}: " + ", ".join(f"{m} {_ci(f[m])}" for m in METRICS))
                if name in pooled and not name.startswith("constant"):
                    print(f"  {label}, all seeds: " + ", ".join(f"{m} {_ci(pooled[name][m])}" for m in METRICS))
            rz = realism
            print("  realism (real | rendered as real): " + "; ".join(
                f"{k} {_q(rz['real'][k])} | {_q(rz['rendered'][k])}" for k in ("top_visible_rate", "sharpness", "aspect",
                                                                             "background_L_std"))
                  + "; Lab intersection " + ", ".join(f"{c} {rz['lab_distance'][c]['intersection']:.3f}"
                                                      for c in rz["lab_distance"]))
            print(f"  report: {rep_dir / 'report.md'}")
            results.append(entry)
    except Straw3DError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rf.write({"wall_s": time.perf_counter() - t0, "results": results}, out_dir=args.results_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
