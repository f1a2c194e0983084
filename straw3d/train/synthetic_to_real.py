"""Trained on / tested on: key point models scored on data other than what they learnt from.

``straw3d evaluate --data TEST --runs RUN...`` comes here (from :func:`straw3d.train.evaluate.evaluate`)
when the test set has key points only (photos imported with ``straw3d import-annotations``) or a
run was trained on another dataset. ``--data`` is then the test set, independent of each run's
training data (recorded in its ``run.json``). Rows of the table:

* a run trained on ``TEST`` itself (real -> real, the paper's Straw2D protocol) is scored on its
  fold's held-out photos, as ``evaluate`` always does;
* a run trained elsewhere (synthetic -> real) is scored on every sample of ``TEST``; refused when
  ``TEST`` shares berry ids with the run's training berries (that would be no test at all), unless
  ``--held-out-only`` (``held_out_only``): then only the samples of ``TEST`` whose berries are in
  the run's held-out fold are scored (a run trained on another render config of the same berries);
* that run is also scored on its own held-out berries (synthetic -> synthetic) when its training
  dataset is still where ``run.json`` says, with the same manifest hash.

Scored: Table I's e_top and e_tip (px of the 256 crop) and e_phi (deg), with phi of the ground
truth from the annotated key points where there is no pose (exactly the rendered phi where there
is, docs/conventions.md). A key point the annotation left out (absent, docs/dataset_format.md) is
left out of that point's error, and a view missing either point out of e_phi; the table says how
many were left out. There is no theta on a photo, so epsilon and the theta methods are not
computed here: nothing is filled in. The paper's Straw3D and Straw2D figures are printed beside
ours, labelled as its data.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from straw3d import atomic
from straw3d.dataset.manifest import is_keypoints_only_dataset, load_manifest
from straw3d.dataset.shards import iter_records
from straw3d.dataset.torch_data import iter_samples, manifest_hash, sample_targets, shard_paths
from straw3d.errors import InputError
from straw3d.geometry.rotations import phi_from_keypoints
from straw3d.train import metrics

# Table I, Straw2D row (median ± std), as quoted in issue 21. The paper's text gives the top's error
# on Straw2D as "19 px"; its own Table I prints 14.91 ± 9.45 px. The two disagree: we quote the
# table, whose row has its spreads, and note the text's figure beside it.
PAPER_STRAW2D = {"source": "Le Louedec & Cielniak, Table I, Straw2D row (500 real in-field berries), "
                           "as quoted in issue 21; the paper's text says 19 px for e_top, its Table I 14.91",
                 "e_tip_px": [9.25, 4.20], "e_top_px": [14.91, 9.45], "e_phi_deg": [14.53, 39.85],
                 "e_top_px_in_text": 19.0}
REAL, SYNTHETIC = "real", "synthetic"


def needs_transfer(data_dir, run_dirs) -> bool:
    """Whether ``evaluate`` must score across datasets: a key-points-only test set, or a run
    trained on another dataset than ``data_dir``."""
    if is_keypoints_only_dataset(load_manifest(data_dir)):
        return True
    mhash = manifest_hash(data_dir)
    for d in run_dirs:
        path = Path(d) / "run.json"
        if path.is_file():
            rec = json.loads(path.read_text())
            if rec.get("dataset_manifest_sha256") != mhash:
                return True
    return False


def describe_dataset(data_dir) -> dict:
    """Name, domain (real = imported photos, synthetic = rendered), note and counts of a dataset."""
    m = load_manifest(data_dir)
    extra = m.get("extra") or {}
    real = is_keypoints_only_dataset(m)
    return {"path": str(Path(data_dir).resolve()), "name": Path(data_dir).resolve().name,
            "domain": REAL if real else SYNTHETIC, "sha256": manifest_hash(data_dir),
            "note": extra.get("note", ""), "n_samples": m.get("n_samples"), "n_berries": len(m["berries"]),
            "n_masked": extra.get("n_masked") if real else m.get("n_samples"),
            "n_calyx_masked": extra.get("n_calyx_masked", 0) if real else None,
            "n_skipped": extra.get("n_skipped", 0) if real else 0}


def load_test_set(data_dir, berries=None) -> dict:
    """Images, ground-truth key points and phi of the samples of ``berries`` (None: all)."""
    samples = list(iter_samples(data_dir, berries))
    if not samples:
        raise InputError(data_dir, f"no samples{'' if berries is None else f' for berries {berries}'}")
    sizes = {s.rgb.shape for s in samples}
    if len(sizes) != 1:
        raise InputError(data_dir, f"samples have different image sizes {sorted(sizes)}")
    t = [sample_targets(s) for s in samples]
    kp = np.stack([x["keypoints"] for x in t]).astype(float)  # NaN rows: absent key points
    absent = np.stack([x["present"] for x in t]) == 0
    pose = np.array([bool(x["pose_known"]) for x in t])
    with np.errstate(invalid="ignore"):  # phi of a view with an absent point is NaN: not scored
        phi = np.where(pose, [x["angles"][0] for x in t], phi_from_keypoints(kp[:, 0], kp[:, 1]))
    return {
        "keys": [s.key for s in samples], "berry": [s.meta["berry_id"] for s in samples],
        "images": torch.from_numpy(np.stack([s.rgb for s in samples]).transpose(0, 3, 1, 2).copy()).float() / 255.0,
        "kp": kp, "absent": absent, "phi": phi.astype(float), "pose_known": pose,
        "masked": np.array([s.mask is not None for s in samples]),
        "calyx_masked": np.array([bool(s.meta.get("calyx_masked")) for s in samples]),
        "size": float(samples[0].rgb.shape[1]),
    }


def _train_keypoint_mean(data_dir, berries) -> np.ndarray | None:
    """Mean ground-truth key points (2, 2) of the training berries, from their json alone; each
    key point's mean over the views where it is annotated (absent points are null)."""
    kps = []
    wanted = set(berries)
    for path in shard_paths(data_dir, wanted):
        for _, members in iter_records(path):
            meta = json.loads(members["json"])
            if meta.get("berry_id") in wanted:
                kps.append([[np.nan if c is None else c for c in meta["keypoints"][n][:2]]
                            for n in ("top", "tip")])
    kps = np.asarray(kps, float)
    if not kps.size or np.isnan(kps).all(axis=0).any():
        return None
    return np.nanmean(kps, axis=0)


def _predict(run, images, size, bs: int = 16) -> np.ndarray:
    from straw3d.train.predict import predict_keypoints

    return np.concatenate([predict_keypoints(run, images[i:i + bs], size) for i in range(0, len(images), bs)])


def _training_dataset(run) -> Path | None:
    """The run's training dataset when it is still where run.json says, unchanged; else None."""
    d = Path(run.record.get("dataset", ""))
    try:
        return d if manifest_hash(d) == run.record["dataset_manifest_sha256"] else None
    except InputError:
        return None


def bootstrap_median(values, n_boot: int = 2000, seed: int = 0, level: float = 0.95) -> dict:
    """The median of ``values`` and a percentile bootstrap interval of it (seeded).

    ``values``: (n,) or (n, m); a row is one unit of resampling (one crop; with m columns its
    errors under m seeds, kept together, so the interval is over crops, not over seeds). Rows are
    drawn with replacement ``n_boot`` times; the median of each draw's finite values gives the
    distribution whose ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles are the interval.
    NaN (and None: an absent key point) is left out; ``n`` counts the finite values."""
    v = np.asarray([[np.nan if x is None else x for x in np.atleast_1d(row)] for row in values], float)
    if v.ndim == 1:
        v = v[:, None]
    v = v[np.isfinite(v).any(axis=1)]
    out = {"n": int(np.isfinite(v).sum()), "n_units": int(len(v)), "n_boot": int(n_boot), "seed": int(seed),
           "level": float(level), "median": None, "lo": None, "hi": None}
    if not len(v):
        return out
    idx = np.random.default_rng(int(seed)).integers(0, len(v), size=(int(n_boot), len(v)))
    meds = np.nanmedian(v[idx].reshape(int(n_boot), -1), axis=1)
    lo, hi = np.quantile(meds, [(1 - level) / 2, (1 + level) / 2])
    out.update(median=float(np.nanmedian(v)), lo=float(lo), hi=float(hi))
    return out


def _err(x) -> float | None:
    """An error as report.json keeps it: None where the ground truth is absent (JSON has no NaN)."""
    return float(x) if np.isfinite(x) else None


def _score(run, test: dict, where: str, trivial_kp) -> list[dict]:
    pred = _predict(run, test["images"], test["size"])
    e = metrics.keypoint_errors(pred, test["kp"])
    e_phi = metrics.phi_errors(pred, test["phi"])
    const = None if trivial_kp is None else np.broadcast_to(trivial_kp, pred.shape)
    triv = None if const is None else metrics.keypoint_errors(const, test["kp"])
    triv_phi = None if const is None else metrics.phi_errors(const, test["phi"])
    fold = run.record["fold"]["fold"]
    absent = test["absent"]
    return [{"key": k, "berry_id": b, "run": str(run.path), "fold": fold, "tested_on": where,
             "pred_top": pred[i, 0].tolist(), "pred_tip": pred[i, 1].tolist(),
             "top_absent": bool(absent[i, 0]), "tip_absent": bool(absent[i, 1]),
             "e_top": _err(e[i, 0]), "e_tip": _err(e[i, 1]), "e_phi": _err(e_phi[i]),
             "e_top_trivial": None if triv is None else _err(triv[i, 0]),
             "e_tip_trivial": None if triv is None else _err(triv[i, 1]),
             "e_phi_trivial": None if triv_phi is None else _err(triv_phi[i]),
             "masked": bool(test["masked"][i]), "calyx_masked": bool(test["calyx_masked"][i])}
            for i, (k, b) in enumerate(zip(test["keys"], test["berry"]))]


def evaluate_transfer(data_dir, run_dirs, out_dir, progress: bool = True, device: str = "auto",
                      held_out_only: bool = False) -> dict:
    """Score key point runs on ``data_dir`` (and on their own held-out data); writes report.md,
    report.json and transfer_errors.png in ``out_dir``; returns the result.

    ``held_out_only`` (``straw3d evaluate --held-out-only``): a run trained on another dataset is
    scored only on the samples of ``data_dir`` whose berries are in that run's held-out fold (by
    berry id), e.g. a run trained on one render config scored on another config of the same
    berries. Without it such a run is refused (the other berries were its training data)."""
    from tqdm import tqdm

    from straw3d.train.predict import load_run
    from straw3d.train.trainer import resolve_device

    data_dir, out_dir = Path(data_dir), Path(out_dir)
    test_desc = describe_dataset(data_dir)
    dev = resolve_device(device).type
    runs, skipped_runs = [], []
    for d in run_dirs:
        run = load_run(d, dev)
        if run.kind != "keypoints":
            skipped_runs.append({"run": str(d), "kind": run.kind,
                                 "reason": "needs theta/V ground truth: not scored across datasets"})
        else:
            runs.append(run)
    if not runs:
        raise InputError(None, "no keypoints run among --runs: a trained-on/tested-on table scores key point "
                               "models", field="--runs")
    test_berries = {b["id"] for b in load_manifest(data_dir)["berries"]}
    cache: dict = {}

    def test_set(path: Path, berries):
        key = (str(path.resolve()), None if berries is None else tuple(sorted(berries)))
        if key not in cache:
            cache[key] = load_test_set(path, berries)
        return cache[key]

    groups: dict[tuple, dict] = {}
    rows: list[dict] = []
    for run in tqdm(runs, desc="evaluate", unit="run", disable=not progress):
        rec, fold = run.record, run.record["fold"]
        train_dir = _training_dataset(run)
        in_domain = rec["dataset_manifest_sha256"] == test_desc["sha256"]
        train_desc = test_desc if in_domain else (describe_dataset(train_dir) if train_dir else
                                                  {"name": Path(rec.get("dataset", "?")).name, "domain": "?",
                                                   "path": rec.get("dataset"), "sha256": rec["dataset_manifest_sha256"],
                                                   "note": "training dataset not found where run.json says"})
        trivial = _train_keypoint_mean(train_dir, fold["train_berries"]) if train_dir else None
        jobs = []
        if in_domain:
            jobs.append((test_desc, data_dir, fold["test_berries"], "held-out folds"))
        else:
            shared = sorted(test_berries & set(fold["train_berries"]))
            if held_out_only:  # only the berries the run never saw: its training ones are left out
                jobs += _held_out_jobs(run, fold, test_berries, train_desc, train_dir, test_desc, data_dir)
            elif shared:
                raise InputError(Path(run.path) / "run.json",
                                 f"was trained on another dataset that shares berries {shared[:5]} with the test set "
                                 f"{data_dir}: scoring it there would test on training data (to score it on the "
                                 f"berries of its held-out fold only, pass --held-out-only)", field="dataset")
            else:
                if train_dir is not None:
                    jobs.append((train_desc, train_dir, fold["test_berries"], "held-out folds"))
                jobs.append((test_desc, data_dir, None, "all samples"))
        for desc, path, berries, subset in jobs:
            label = (train_desc["sha256"], desc["sha256"], subset)
            g = groups.setdefault(label, {"trained_on": train_desc, "tested_on": desc, "subset": subset,
                                          "runs": [], "folds": [], "rows": []})
            scored = _score(run, test_set(path, berries), desc["name"], trivial)
            g["runs"].append(str(run.path))
            g["folds"].append(fold["fold"])
            g["rows"] += scored
            rows += scored
    table = [_row(g) for g in sorted(groups.values(), key=_row_order)]
    from straw3d.train.evaluate import PAPER_RESULTS

    result = {
        "mode": "trained_on_tested_on", "dataset": test_desc["path"], "dataset_manifest_sha256": test_desc["sha256"],
        "held_out_only": bool(held_out_only),
        "test_dataset": test_desc, "table": table, "skipped_runs": skipped_runs,
        "paper": {"straw3d": {k: PAPER_RESULTS[k] for k in ("source", "e_top_px", "e_tip_px", "e_phi_deg")},
                  "straw2d": PAPER_STRAW2D},
        "samples": rows,
    }
    main = next((r for r in table if r["tested_on"]["sha256"] == test_desc["sha256"]), table[0])
    # What `straw3d evaluate` prints: the row scored on the --data set.
    result["table1"] = {k: main[k] for k in ("e_top", "e_tip", "e_phi")}
    result["epsilon"] = {}
    result["summary_lines"] = [_summary_line(r) for r in table]
    out_dir.mkdir(parents=True, exist_ok=True)
    result["figures"] = {"transfer_errors": _figure(groups, out_dir / "transfer_errors.png")}
    atomic.write_json(out_dir / "report.json", result)
    atomic.write_text(out_dir / "report.md", markdown(result))
    return result


HELD_OUT_BERRIES = "the run's held-out berries"


def _held_out_jobs(run, fold, test_berries, train_desc, train_dir, test_desc, data_dir) -> list[tuple]:
    """--held-out-only: the run's own held-out fold (when its dataset is found) and the samples of
    ``data_dir`` of the berries in that fold; refused for a split by image (a berry's views are
    then in training too) and when ``data_dir`` has none of those berries."""
    if fold.get("grouped_by", "berry") != "berry":
        raise InputError(Path(run.path) / "run.json", "--held-out-only selects by berry id, and this run's split "
                         f"is by {fold['grouped_by']}: its held-out berries were seen in training from other views",
                         field="fold")
    held = sorted(test_berries & set(fold["test_berries"]))
    if not held:
        raise InputError(data_dir, f"--held-out-only: none of the berries held out by {run.path} "
                                   f"({fold['test_berries'][:5]}) is in this dataset", field="--held-out-only")
    jobs = [(train_desc, train_dir, fold["test_berries"], "held-out folds")] if train_dir is not None else []
    return jobs + [(test_desc, data_dir, held, HELD_OUT_BERRIES)]


def _row_order(g: dict):
    rank = {(SYNTHETIC, SYNTHETIC): 0, (SYNTHETIC, REAL): 1, (REAL, REAL): 2, (REAL, SYNTHETIC): 3}
    return rank.get((g["trained_on"]["domain"], g["tested_on"]["domain"]), 4), g["trained_on"]["name"], g["tested_on"]["name"]


def _row(g: dict) -> dict:
    rows = g["rows"]
    views = {r["key"] for r in rows}
    berries = {r["berry_id"] for r in rows}
    masked = {r["key"] for r in rows if r["masked"]}
    calyx = {r["key"] for r in rows if r["calyx_masked"]}
    triv = [r for r in rows if r["e_top_trivial"] is not None]
    return {
        "trained_on": g["trained_on"], "tested_on": g["tested_on"], "subset": g["subset"],
        "runs": g["runs"], "folds": sorted(set(g["folds"])), "n_scores": len(rows), "n_views": len(views),
        "n_berries": len(berries), "n_masked": len(masked), "n_calyx_masked": len(calyx),
        **{f"e_{n}": metrics.summary_present([r[f"e_{n}"] for r in rows], [_absent(r, n) for r in rows])
           for n in ("top", "tip")},
        "e_phi": metrics.summary_present([r["e_phi"] for r in rows],
                                         [_absent(r, "top") or _absent(r, "tip") for r in rows]),
        "trivial": {n: metrics.summary([r.get(f"{n}_trivial") for r in triv]) for n in ("e_top", "e_tip", "e_phi")}
        if triv else None,
    }


def _absent(row: dict, name: str) -> bool:
    return bool(row.get(f"{name}_absent"))  # rows of reports written before absent points: none


def _left_out(r: dict) -> str:
    """'' or what a row left out for absent key points, e.g. ' (key points not labelled, left out:
    0 top, 2 tip; e_phi over 22 of 24 views)'."""
    n = {k: (r[k] or {}).get("n_absent", 0) for k in ("e_top", "e_tip", "e_phi")}
    if not any(n.values()):
        return ""
    return (f" (key points not labelled, left out: {n['e_top']} top, {n['e_tip']} tip; "
            f"e_phi over {r['n_scores'] - n['e_phi']} of {r['n_scores']} views)")


def _ms(s) -> str:
    return "n/a" if s is None or s["median"] is None else f"{s['median']:.2f} ± {s['std']:.2f}"


def _domain(desc: dict) -> str:
    word = {REAL: "real (imported photos)", SYNTHETIC: "synthetic (rendered)"}.get(desc["domain"], desc["domain"])
    return f"{word} `{desc['name']}`"


def _summary_line(r: dict) -> str:
    return (f"  trained on {r['trained_on']['domain']} {r['trained_on']['name']} -> tested on "
            f"{r['tested_on']['domain']} {r['tested_on']['name']} ({r['subset']}, {r['n_views']} views, "
            f"{r['n_masked']} masked): e_top {_ms(r['e_top'])} px, e_tip {_ms(r['e_tip'])} px, "
            f"e_phi {_ms(r['e_phi'])} deg{_left_out(r)}")


def markdown(result: dict) -> str:
    t = result["test_dataset"]
    real = t["domain"] == REAL
    lines = ["# Straw3D evaluation: trained on / tested on", ""]
    if real:
        lines += [f"Test set `{t['path']}`: **{t['n_samples']} real berries** cut from {t['n_berries']} annotated photos "
                  f"(`straw3d import-annotations`), **{t['n_masked']} of them masked** (background set to the "
                  f"background colour outside the annotated outline or mask; calyx cut out of {t['n_calyx_masked']}; the others "
                  "are unmasked crops)"
                  + (f", {t['n_skipped']} annotations skipped on import" if t["n_skipped"] else "") + ". "
                  "Key points only: there is no θ ground truth on a photo, so ε and the θ methods are not computed, "
                  "and e_φ compares with φ of the annotated key points.", ""]
    else:
        lines += [f"Test set `{t['path']}` ({t['n_samples']} rendered samples, {t['n_berries']} berries).", ""]
    if t.get("note"):
        lines += [f"**Note on the test set:** {t['note']}", ""]
    if result.get("held_out_only"):
        lines += [f"**Held-out berries only** (`--held-out-only`): a run trained on another dataset is scored on the "
                  f"samples of this one whose berries are in its own held-out fold (rows \"{HELD_OUT_BERRIES}\"), "
                  "never on the berries it was trained on.", ""]
    lines += ["## Table I by training and test data (median ± std over all scored views)", "",
              "| trained on | tested on | views | berries / photos | masked | folds | e_top [px] | e_tip [px] | "
              "e_φ [deg] | trivial e_top / e_tip [px] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["table"]:
        triv = r["trivial"]
        tcell = f"{_ms(triv['e_top'])} / {_ms(triv['e_tip'])}" if triv else "–"
        lines.append(f"| {_domain(r['trained_on'])} | {_domain(r['tested_on'])}, {r['subset']} | {r['n_views']} | "
                     f"{r['n_berries']} | {r['n_masked']} of {r['n_views']} | {r['folds']} | {_ms(r['e_top'])} | "
                     f"{_ms(r['e_tip'])} | {_ms(r['e_phi'])} | {tcell} |")
    p3, p2 = result["paper"]["straw3d"], result["paper"]["straw2d"]
    domains = {r["tested_on"]["domain"] for r in result["table"]}
    if SYNTHETIC in domains:
        lines.append(f"| paper: its Straw3D (real scans, rendered) | its Straw3D, split not grouped by berry | | | | | "
                     f"{p3['e_top_px'][0]:.2f} ± {p3['e_top_px'][1]:.2f} | {p3['e_tip_px'][0]:.2f} ± "
                     f"{p3['e_tip_px'][1]:.2f} | {p3['e_phi_deg'][0]:.2f} ± {p3['e_phi_deg'][1]:.2f} | |")
    if REAL in domains:
        lines.append(f"| paper: its Straw2D (500 real in-field berries) | its Straw2D | | | | | "
                     f"{p2['e_top_px'][0]:.2f} ± {p2['e_top_px'][1]:.2f} (text: {p2['e_top_px_in_text']:.0f}) | "
                     f"{p2['e_tip_px'][0]:.2f} ± {p2['e_tip_px'][1]:.2f} | "
                     f"{p2['e_phi_deg'][0]:.2f} ± {p2['e_phi_deg'][1]:.2f} | |")
    lines += ["", "**Different data.** The paper's rows are on *its* datasets (Straw3D: its own scans and renders, "
              "a 10-fold split over images; Straw2D: 500 in-field berries, background and calyx masked; the "
              "Straw2D figures are Table I's row; the paper's text gives e_top as 19 px, its table 14.91). Ours are on the data named in each row. "
              "Compare trends, not digits.", "",
              "The trivial predictor is the mean key point of the run's training berries, placed on every test "
              "view: what a model has to beat. Views are the 256 × 256 crops; a real photo's crop is the render "
              "stage's square crop around the annotated berry (docs/real_images.md).", ""]
    left = [f"{_domain(r['tested_on'])} ({r['subset']}){_left_out(r)}" for r in result["table"] if _left_out(r)]
    if left:
        lines += ["**Absent key points.** A key point the annotators did not label (docs/dataset_format.md, "
                  "absent) has no ground truth: it is left out of that point's error, and the view out of e_φ, "
                  "which needs both. " + "; ".join(left) + ".", ""]
    if result["skipped_runs"]:
        lines += ["Runs not scored here: " + "; ".join(f"`{s['run']}` ({s['kind']}: {s['reason']})"
                                                      for s in result["skipped_runs"]), ""]
    lines += ["![key point and in-plane angle errors per row](transfer_errors.png)", ""]
    return "\n".join(lines)


def _figure(groups: dict, path: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ordered = sorted(groups.values(), key=_row_order)  # the table's order
    labels = [f"{g['trained_on']['domain']} → {g['tested_on']['domain']}\n({g['subset']}, "
              f"{len({r['key'] for r in g['rows']})} views)" for g in ordered]
    fig, axes = plt.subplots(1, 3, figsize=(12, 0.7 * len(ordered) + 2.2))
    for ax, name, unit in zip(axes, ("e_top", "e_tip", "e_phi"), ("px", "px", "deg")):
        data = [[r[name] for r in g["rows"] if r[name] is not None] for g in ordered]  # absent: not scored
        ax.boxplot(data, orientation="horizontal", showmeans=True, widths=0.6,
                   medianprops={"color": "C3", "linewidth": 2})
        ax.set_yticks(range(1, len(ordered) + 1), labels if ax is axes[0] else [""] * len(ordered), fontsize=7)
        ax.set_xlabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle("trained on → tested on: key point errors (red: median, ▲: mean)", fontsize=9)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path.name
