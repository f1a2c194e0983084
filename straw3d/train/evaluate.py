"""``straw3d evaluate``: every method on the same test folds -> Markdown + PNG + JSON.

For each fold that has a key point run, the fold's test views (recorded in the run) are evaluated
by: the key point detector (Table I: e_top, e_tip, e_phi), the numerical method (each variant of
the theta formula, paper and calibrated parameters), the theta regressor (when a ``theta`` run of
that fold is given) and the baseline (a ``baseline`` run of that fold). The numerical method and
the theta regressor both use the *detected* key points; the numerical method's contour comes from
the dataset's **ground-truth fruit mask** (the paper segments the fruit; its mask errors are not
modelled, which favours the numerical method).

``report.json`` keeps, per view, every prediction (key points, theta, V per method) and the ground
truth it was scored against, so every table can be recomputed from it (tests do). A calyx-side view
(theta < 0, docs/conventions.md "Folded theta") is scored folded: ``theta_gt`` is |theta| and
epsilon compares with V_gt mirrored onto the tip side; ``V_gt`` itself keeps the sign (V_z > 0).

Beyond the paper (issue 16): each view also carries, per key point, its visibility status (visible,
self_occluded, occluded), the detector's heatmap confidence and spread and the visibility head's
p_visible (:mod:`straw3d.train.uncertainty`); the report adds e_top / e_tip per status, the AUROC of
p_visible (and of the heatmap confidence) for telling seen from hidden key points, and the error of
the most confident x % of the key points.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from straw3d import atomic
from straw3d.dataset.sample import KEYPOINT_STATUSES, keypoint_status
from straw3d.dataset.torch_data import KEYPOINT_NAMES, iter_samples, manifest_hash, sample_targets
from straw3d.errors import InputError
from straw3d.geometry.theta_formula import DEFAULT_VARIANT, PAPER_PARAMS, VARIANTS
from straw3d.train import metrics
from straw3d.train.predict import (Run, load_run, predict_direction, predict_theta_deg,
                                   resize_images)
from straw3d.train.uncertainty import predict_keypoints_uncertainty

log = logging.getLogger(__name__)

SUPERVISED, BASELINE = metrics.SUPERVISED, metrics.BASELINE
# The paper's own figures (Table I, Sec. IV), as quoted in issue 11 and the earlier issues. The
# GPU's name is not transcribed: issue 11 asks for it as printed and no quote of it is at hand.
PAPER_RESULTS = {
    "source": "Le Louedec & Cielniak, Table I and Sec. IV, on the paper's own Straw3D "
              "(10-fold cross-validation, 90 % / 10 %)",
    "e_tip_px": [7.61, 2.61], "e_top_px": [8.60, 3.21], "e_phi_deg": [12.18, 27.05],
    "epsilon_supervised_deg": 8.0, "epsilon_baseline_deg": 11.0,
    "latency_ms": {"keypoints": 30.0, "theta": 1.4, "device": "the paper's GPU (name not transcribed)"},
}
FIG9_EXAMPLES = 4


def _group_runs(run_dirs, mhash, device="cpu"):
    folds: dict[int, dict[str, Run]] = defaultdict(dict)
    split_hash = None
    for d in run_dirs:
        run = load_run(d, device)
        rec = run.record
        if rec["dataset_manifest_sha256"] != mhash:
            raise InputError(Path(d) / "run.json", "was trained on another dataset (manifest hash differs)",
                             field="dataset_manifest_sha256")
        sh = rec["fold"]["splits_sha256"]
        if split_hash not in (None, sh):
            raise InputError(Path(d) / "run.json", "uses other splits than the runs before it", field="fold")
        split_hash = sh
        fold = rec["fold"]["fold"]
        if run.kind in folds[fold]:
            raise InputError(d, f"two {run.kind} runs for fold {fold}")
        folds[fold][run.kind] = run
    return dict(sorted(folds.items()))


def _load_test(data_dir, berries, keys=None):
    samples = list(iter_samples(data_dir, berries, keys))
    if not samples:
        raise InputError(data_dir, f"no samples for test berries {berries}")
    t = [sample_targets(s) for s in samples]
    return {
        "keys": [s.key for s in samples],
        "berry": [s.meta["berry_id"] for s in samples],
        "images": torch.from_numpy(np.stack([s.rgb for s in samples]).transpose(0, 3, 1, 2).copy()).float() / 255.0,
        "masks": [s.mask for s in samples],
        "kp": np.stack([x["keypoints"] for x in t]).astype(float),
        "visible": np.stack([x["visible"] for x in t]),
        "status": [[keypoint_status(s.meta)[n] for n in KEYPOINT_NAMES] for s in samples],
        "phi": np.array([x["angles"][0] for x in t], float),
        # The paper's theta (|theta|: a calyx-side view is scored as its tip-side mirror, metrics.py).
        "theta": metrics.paper_theta([x["angles"][1] for x in t]),
        "V": np.stack([x["direction"] for x in t]).astype(float),
        "size": float(samples[0].rgb.shape[1]),
    }


def _batched(fn, images, bs=16):
    return np.concatenate([fn(images[i:i + bs]) for i in range(0, len(images), bs)])


def _calibration_features(data_dir, berries, keys=None):
    """Contour features, ground-truth theta and key points (N, 2, 2) of the training views:
    one pass over their shards for both the calibration and the trivial predictor."""
    masks, kps, thetas = [], [], []
    for s in iter_samples(data_dir, berries, keys):
        t = sample_targets(s)
        masks.append(s.mask)
        kps.append(t["keypoints"])
        thetas.append(float(t["angles"][1]))
    return metrics.contour_features(masks, kps), metrics.paper_theta(thetas), np.stack(kps)


def _numerical_directions(pred, feats, calibrated, size) -> tuple[dict, dict]:
    """theta and V of every variant of the numerical method, paper and calibrated parameters."""
    theta, direction = {}, {}
    for variant in VARIANTS:
        for label, params in (("paper", PAPER_PARAMS), ("calibrated", calibrated[variant])):
            name = f"numerical {variant} ({label} params)"
            theta[name] = metrics.numerical_theta(feats, params, variant, int(size))
            direction[name] = metrics.direction_from_keypoints_theta(pred, theta[name])
    return theta, direction


def _learned_directions(runs, test, pred) -> tuple[dict, dict]:
    """theta and V of the theta regressor and the baseline, for the runs the fold has."""
    theta, direction = {}, {}
    if "theta" in runs:
        theta[SUPERVISED] = predict_theta_deg(runs["theta"], test["images"], pred, test["size"])
        direction[SUPERVISED] = metrics.direction_from_keypoints_theta(pred, theta[SUPERVISED])
    if "baseline" in runs:
        direction[BASELINE] = _batched(lambda x: predict_direction(runs["baseline"], x), test["images"])
    return theta, direction


def _per_keypoint(values, i):
    """{"top": .., "tip": ..} of row ``i`` of a (N, 2) array; None where there are no values."""
    return None if values is None else {n: float(values[i][k]) for k, n in enumerate(KEYPOINT_NAMES)}


def _rows(test, fold, pred, e_trivial, theta_pred, direction, unc=None) -> list[dict]:
    """One record per test view: ground truth, every prediction and every error (``unc``: the
    detector's confidence, spread and p_visible, :func:`predict_keypoints_uncertainty`)."""
    unc = unc or {}
    e_kp = metrics.keypoint_errors(pred, test["kp"])
    e_phi = metrics.phi_errors(pred, test["phi"])
    eps = {m: metrics.orientation_errors(v, test["V"]) for m, v in direction.items()}
    rows = []
    for i, key in enumerate(test["keys"]):
        rows.append({
            "key": key, "berry_id": test["berry"][i], "fold": fold,
            "phi_gt": float(test["phi"][i]), "theta_gt": float(test["theta"][i]),
            "top_visible": bool(test["visible"][i, 0]), "tip_visible": bool(test["visible"][i, 1]),
            "gt_top": test["kp"][i, 0].tolist(), "gt_tip": test["kp"][i, 1].tolist(), "V_gt": test["V"][i].tolist(),
            "pred_top": pred[i, 0].tolist(), "pred_tip": pred[i, 1].tolist(),
            "e_top": float(e_kp[i, 0]), "e_tip": float(e_kp[i, 1]), "e_phi": float(e_phi[i]),
            "e_top_trivial": float(e_trivial[i, 0]), "e_tip_trivial": float(e_trivial[i, 1]),
            "epsilon": {m: float(v[i]) for m, v in eps.items()},
            "theta_pred": {m: float(v[i]) for m, v in theta_pred.items()},
            "V_pred": {m: [float(x) for x in v[i]] for m, v in direction.items()},
            "status": dict(zip(KEYPOINT_NAMES, test["status"][i])),
            "confidence": _per_keypoint(unc.get("confidence"), i), "spread_px": _per_keypoint(unc.get("spread_px"), i),
            "p_visible": _per_keypoint(unc.get("p_visible"), i),
        })
    return rows


def evaluate_fold(data_dir, runs: dict[str, Run], progress=None) -> tuple[list[dict], dict]:
    """Per-view results of one fold's test views, and the fold's calibrated parameters."""
    kp_run = runs["keypoints"]
    fold = kp_run.record["fold"]
    test = _load_test(data_dir, fold["test_berries"], fold.get("test_keys"))
    size = test["size"]
    unc = predict_keypoints_uncertainty(kp_run, test["images"], size)
    pred = unc["keypoints"]
    # The trivial predictor: the mean key points of the training views (what a model must beat).
    train_feats, train_theta, train_kp = _calibration_features(data_dir, fold["train_berries"], fold.get("train_keys"))
    e_trivial = metrics.keypoint_errors(np.broadcast_to(train_kp.mean(0), pred.shape), test["kp"])
    calibrated = metrics.calibrate_variants(train_feats, train_theta, int(size))
    theta_pred, direction = _numerical_directions(pred, metrics.contour_features(test["masks"], pred), calibrated, size)
    learned = _learned_directions(runs, test, pred)
    theta_pred.update(learned[0])
    direction.update(learned[1])
    rows = _rows(test, fold["fold"], pred, e_trivial, theta_pred, direction, unc)
    return rows, {v: p.to_dict() for v, p in calibrated.items()}


# ---- tables from the per-view rows (pure: unit-tested with hand-computed rows) ----------------
def _phi_rows(rows):
    return [r for r in rows if metrics.phi_defined(r["theta_gt"])]


def table1(rows: list[dict]) -> dict:
    """Table I pooled over every row (all folds): e_top, e_tip, e_phi over theta < 90 deg and
    e_phi over all views (``e_phi_all``)."""
    out = {name: metrics.summary([r[name] for r in rows]) for name in ("e_top", "e_tip")}
    out["e_phi"] = metrics.summary([r["e_phi"] for r in _phi_rows(rows)])
    out["e_phi_all"] = metrics.summary([r["e_phi"] for r in rows])
    return out


def common_rows(rows: list[dict], methods) -> list[dict]:
    """The rows every method was evaluated on (methods are compared on the same views)."""
    return [r for r in rows if all(m in r["epsilon"] for m in methods)]


def epsilon_tables(rows: list[dict], folds) -> dict:
    """epsilon per method: on the common rows (pooled and per fold) and on all of each method's rows."""
    methods = sorted({m for r in rows for m in r["epsilon"]})
    common = common_rows(rows, methods)
    return {
        "methods": methods,
        "methods_per_fold": {f: sorted({m for r in rows if r["fold"] == f for m in r["epsilon"]}) for f in folds},
        "epsilon_common_n": len(common),
        "epsilon": {m: metrics.summary([r["epsilon"][m] for r in common]) for m in methods},
        "epsilon_all_rows": {m: metrics.summary([r["epsilon"].get(m, np.nan) for r in rows]) for m in methods},
        # Per fold too: with few test berries per fold the ranking of methods can flip between folds.
        "epsilon_per_fold": {f: {m: metrics.summary([r["epsilon"][m] for r in common if r["fold"] == f])
                                 for m in methods} for f in folds},
    }


def theta_levels(rows) -> np.ndarray:
    return np.unique(np.round([r["theta_gt"] for r in rows], 1))


def per_theta(rows: list[dict], methods) -> list[dict]:
    """Median key point errors, e_phi and epsilon per ground-truth theta (the paper's Fig. 5b and
    Fig. 7 views): one entry per theta value of the grid; e_phi is None at theta = 90 deg."""
    out = []
    for t in theta_levels(rows):
        sub = [r for r in rows if np.round(r["theta_gt"], 1) == t]
        med = lambda vals: metrics.summary(vals)["median"]  # noqa: E731
        out.append({"theta": float(t), "n": len(sub), "e_top": med([r["e_top"] for r in sub]),
                    "e_tip": med([r["e_tip"] for r in sub]), "e_phi": med([r["e_phi"] for r in _phi_rows(sub)]),
                    "epsilon": {m: med([r["epsilon"][m] for r in sub if m in r["epsilon"]]) for m in methods}})
    return out


# ---- uncertainty (issue 16): per key point, pooled over every test view ---------------------
def per_visibility_class(rows: list[dict]) -> dict | None:
    """e_top and e_tip per visibility status of that key point (visible, self_occluded,
    occluded); None for rows without statuses (reports written before issue 16)."""
    if not rows or any("status" not in r for r in rows):
        return None
    return {c: {f"e_{n}": metrics.summary([r[f"e_{n}"] for r in rows if r["status"][n] == c]) for n in KEYPOINT_NAMES}
            for c in KEYPOINT_STATUSES}


def _scored(rows, field):
    """Per key point and pooled ("both"): (scores, labels = seen in the image) of ``field``."""
    out = {}
    for n in KEYPOINT_NAMES:
        out[n] = ([r[field][n] for r in rows], [r["status"][n] == "visible" for r in rows])
    out["both"] = tuple(sum((list(out[n][j]) for n in KEYPOINT_NAMES), []) for j in (0, 1))
    return out


def visibility_auroc(rows: list[dict]) -> dict | None:
    """AUROC of telling a seen key point (positive) from a hidden one (self-occluded or
    occluded), for the visibility head's p_visible and for the heatmap confidence; per key point
    and both pooled. Without the head, p_visible's AUROC is None with the reason."""
    if not rows or any("status" not in r for r in rows):
        return None
    out = {}
    for field in ("p_visible", "confidence"):
        if any(r.get(field) is None for r in rows):
            why = ("the key point runs have no visibility head (visibility_weight = 0)" if field == "p_visible"
                   else "no heatmap confidence in the rows")
            out[field] = {k: {"auroc": None, "reason": why} for k in (*KEYPOINT_NAMES, "both")}
            continue
        out[field] = {k: metrics.auroc(*v) for k, v in _scored(rows, field).items()}
    return out


def confidence_curves(rows: list[dict]) -> dict | None:
    """Error of the most confident x % of each key point's predictions, ranked by the heatmap
    confidence and by p_visible (where the runs have the head)."""
    if not rows or any(r.get("confidence") is None for r in rows):
        return None
    out = {}
    for field in ("confidence", "p_visible"):
        if any(r.get(field) is None for r in rows):
            continue
        out[field] = {n: metrics.error_vs_confidence([r[f"e_{n}"] for r in rows], [r[field][n] for r in rows])
                      for n in KEYPOINT_NAMES}
    return out


def keypoint_rows(data_dir, kp_run: Run, berries, keys=None) -> list[dict]:
    """The key point detector alone on the views of ``berries`` of ``data_dir`` (any dataset with
    those berries, e.g. the same berries with and without occluders): per view its statuses,
    e_top / e_tip, confidence, spread and p_visible -- the fields the uncertainty tables read."""
    test = _load_test(data_dir, berries, keys)
    unc = predict_keypoints_uncertainty(kp_run, test["images"], test["size"])
    e = metrics.keypoint_errors(unc["keypoints"], test["kp"])
    return [{"key": k, "berry_id": test["berry"][i], "status": dict(zip(KEYPOINT_NAMES, test["status"][i])),
             "e_top": float(e[i, 0]), "e_tip": float(e[i, 1]), "confidence": _per_keypoint(unc["confidence"], i),
             "spread_px": _per_keypoint(unc["spread_px"], i), "p_visible": _per_keypoint(unc["p_visible"], i)}
            for i, k in enumerate(test["keys"])]


def keypoint_summary(rows: list[dict]) -> dict:
    """e_top / e_tip over the rows and the uncertainty tables (what a cell of a robustness table shows)."""
    return {"n": len(rows), **{n: metrics.summary([r[n] for r in rows]) for n in ("e_top", "e_tip")},
            "per_visibility_class": per_visibility_class(rows), "visibility_auroc": visibility_auroc(rows),
            "error_vs_confidence": confidence_curves(rows)}


def summarise(rows: list[dict], folds) -> dict:
    """Every table of the report from the per-view rows."""
    eps = epsilon_tables(rows, folds)
    return {
        "table1": table1(rows),
        "trivial": {name: metrics.summary([r[name + "_trivial"] for r in rows]) for name in ("e_top", "e_tip")},
        **eps,
        "per_theta": per_theta(rows, eps["methods"]),
        "phi_theta_cutoff_deg": metrics.PHI_THETA_CUTOFF_DEG,
        "per_visibility_class": per_visibility_class(rows),
        "visibility_auroc": visibility_auroc(rows),
        "error_vs_confidence": confidence_curves(rows),
    }


def figure9_keys(rows: list[dict], methods, n: int = FIG9_EXAMPLES) -> list[str]:
    """``n`` views every method saw, spread over theta (sorted by theta, then key; evenly spaced)."""
    common = sorted(common_rows(rows, methods), key=lambda r: (r["theta_gt"], r["key"]))
    if not common:
        return []
    idx = np.unique(np.linspace(0, len(common) - 1, min(n, len(common))).round().astype(int))
    return [common[i]["key"] for i in idx]


def _crops(data_dir, rows, keys) -> dict:
    """The 256 x 256 RGB crops of ``keys`` (for Fig. 9)."""
    berries = sorted({r["berry_id"] for r in rows if r["key"] in keys})
    return {s.key: s.rgb for s in iter_samples(data_dir, berries, keys)}


def _init_weights(folds) -> dict:
    """kind -> the initial weights its runs recorded ("random" or "imagenet:..."), over all folds."""
    out = defaultdict(set)
    for runs in folds.values():
        for kind, run in runs.items():
            out[kind].add(run.record.get("init_weights", "random"))
    return {k: sorted(v) for k, v in sorted(out.items())}


def time_models(runs: dict[str, Run], size: int = 256, repeats: int = 20) -> list[dict]:
    """Inference time per image at batch 1 (median of ``repeats`` after warm-up), CPU and GPU."""
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    out = []
    for kind, run in runs.items():
        home = next(run.model.parameters()).device
        for dev in devices:
            model = run.model.to(dev)
            x = torch.rand(1, 3, size, size, device=dev)
            kp = torch.rand(1, 4, device=dev)

            def call():
                xi = resize_images(x, run.cfg.input_size)
                with torch.no_grad():
                    return model(xi, kp) if kind == "theta" else model(xi)

            for _ in range(3):
                call()
            times = []
            for _ in range(repeats):
                if dev == "cuda":
                    torch.cuda.synchronize()
                t0 = time.perf_counter()
                call()
                if dev == "cuda":
                    torch.cuda.synchronize()
                times.append(time.perf_counter() - t0)
            name = torch.cuda.get_device_name() if dev == "cuda" else f"CPU, {torch.get_num_threads()} torch threads"
            out.append({"model": kind, "preset": run.record["preset"], "input_px": run.cfg.input_size, "device": name,
                        "median_ms": 1e3 * float(np.median(times)), "repeats": repeats,
                        "times_ms": [round(1e3 * t, 4) for t in times]})
            run.model.to(home)
    return out


def _time_numerical(data_dir, berries, repeats=20):
    s = next(iter_samples(data_dir, berries))
    kp = sample_targets(s)["keypoints"][None].astype(float)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f = metrics.contour_features([s.mask], kp)
        metrics.numerical_theta(f, PAPER_PARAMS, DEFAULT_VARIANT)
        times.append(time.perf_counter() - t0)
    return {"model": "numerical theta (contour + formula)", "preset": "-", "input_px": 256, "device": "CPU, numpy",
            "median_ms": 1e3 * float(np.median(times)), "repeats": repeats}


def evaluate(data_dir, run_dirs, out_dir, timing_repeats: int = 20, progress: bool = True,
             device: str = "auto", held_out_only: bool = False) -> dict:
    """Evaluate runs on their folds' test views; writes report.md, report.json and PNGs.

    ``held_out_only``: a run trained on another dataset (e.g. another render config of the same
    berries) is scored on the samples of ``data_dir`` whose berries are in its held-out fold
    (:func:`straw3d.train.synthetic_to_real.evaluate_transfer`); runs trained on ``data_dir`` itself are
    scored on their held-out folds in any case."""
    from tqdm import tqdm

    from straw3d.train import report as report_mod
    from straw3d.train.trainer import resolve_device

    data_dir, out_dir = Path(data_dir), Path(out_dir)
    from straw3d.train import synthetic_to_real

    # --data is the test set: photos (key points only) or runs trained elsewhere -> trained on / tested on.
    if synthetic_to_real.needs_transfer(data_dir, run_dirs):
        return synthetic_to_real.evaluate_transfer(data_dir, run_dirs, out_dir, progress=progress, device=device,
                                                   held_out_only=held_out_only)
    mhash = manifest_hash(data_dir)
    folds = _group_runs(run_dirs, mhash, resolve_device(device).type)
    no_kp = [f for f, r in folds.items() if "keypoints" not in r]
    if no_kp:
        raise InputError(None, f"folds {no_kp} have no keypoints run: the numerical method and the theta "
                               "regressor need detected key points", field="--runs")
    rows, calib = [], {}
    for fold, runs in tqdm(folds.items(), desc="evaluate", unit="fold", disable=not progress):
        r, c = evaluate_fold(data_dir, runs)
        rows += r
        calib[fold] = c
    first = next(iter(folds.values()))
    fold0 = first["keypoints"].record["fold"]
    timing = time_models(first, repeats=timing_repeats)
    timing.append(_time_numerical(data_dir, fold0["test_berries"]))
    result = {
        "dataset": str(data_dir.resolve()), "dataset_manifest_sha256": mhash,
        "runs": {f: {k: str(r.path) for k, r in runs.items()} for f, runs in folds.items()},
        "presets": sorted({r.record["preset"] for runs in folds.values() for r in runs.values()}),
        "init_weights": _init_weights(folds),
        "folds": list(folds),
        "split": {**{k: fold0[k] for k in ("k", "split_seed", "splits_sha256")},
                  "grouped_by": fold0.get("grouped_by", "berry"),
                  **({"validation_of": fold0["validation_of"]} if "validation_of" in fold0 else {})},
        **summarise(rows, list(folds)),
        "calibrated_params": calib, "timing": timing, "paper": PAPER_RESULTS, "samples": rows,
    }
    result["figure9_keys"] = figure9_keys(rows, result["methods"])
    out_dir.mkdir(parents=True, exist_ok=True)
    result["figures"] = report_mod.write_figures(result, out_dir, crops=_crops(data_dir, rows, result["figure9_keys"]))
    atomic.write_json(out_dir / "report.json", result)
    atomic.write_text(out_dir / "report.md", report_mod.markdown(result))
    return result


def pool_reports(results: list[dict], labels=None) -> dict:
    """Several evaluations (e.g. two draws of splits and seeds on one dataset) pooled: epsilon per
    method over the union of their common views, the theta regressor's gain over the baseline
    pooled and per draw. A view tested in two draws counts twice (once per draw)."""
    if len(results) < 2:
        raise InputError(None, "pooling needs at least two report.json files")
    labels = labels or [f"draw {i}" for i in range(len(results))]
    hashes = {r["dataset_manifest_sha256"] for r in results}
    if len(hashes) > 1:
        raise InputError(None, "the reports are of different datasets (manifest hashes differ)")
    methods = sorted(set.intersection(*(set(r["methods"]) for r in results)))
    rows = [dict(row, fold=f"{label}/{row['fold']}") for label, r in zip(labels, results)
            for row in common_rows(r["samples"], r["methods"])]
    eps = {m: metrics.summary([row["epsilon"][m] for row in rows]) for m in methods}
    per_draw = {label: {m: metrics.summary([row["epsilon"][m] for row in common_rows(r["samples"], r["methods"])])
                        for m in methods} for label, r in zip(labels, results)}
    gain = lambda e: metrics.gain_pct((e.get(SUPERVISED) or {}).get("median"), (e.get(BASELINE) or {}).get("median"))  # noqa: E731
    return {"dataset_manifest_sha256": hashes.pop(), "draws": labels, "methods": methods, "n": len(rows),
            "table1": table1(rows), "epsilon": eps, "gain_pct": gain(eps),
            "per_draw": {label: {"epsilon": e, "gain_pct": gain(e), "split": r["split"], "presets": r["presets"]}
                         for (label, e), r in zip(per_draw.items(), results)}}
