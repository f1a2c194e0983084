"""Model choices on a validation split of one fold's training berries (issue 11).

    .venv/bin/python benchmarks/train_choices.py --data DATASET [--fold 0] [--val-folds 5] [--rounds 3]
                                                 [--keypoints] [--threads 2] [--tiny]

The pooling of each VGG16 regressor (global average vs a 2 x 2 grid) and augmentation were first
chosen on the *test* berries of fold 0; this script makes such choices without looking at them:
``straw3d.dataset.splits.validation_splits`` splits fold ``--fold``'s training berries into
``--val-folds`` folds grouped by berry, every variant trains on all but validation fold 0 and is
scored on validation fold 0's berries. Variants are trained in turn, ``--rounds`` times each with
the round as the seed (A B C A B C ...), fixed epochs, no time limit.

Scores: the theta regressor is given the *ground-truth* key points of the validation views (theta
alone; V from their phi and its theta), the baseline its own V, both as median epsilon; the key
point detector (``--keypoints``) median e_top and e_tip. Every figure goes to a run file,
benchmarks/results/runs/train_choices-<time>.json; the printed table gives each variant's median
over the rounds and the rounds' values.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile, interleaved  # noqa: E402

AUG = {"aug_mirror": True, "aug_rotate_deg": 20.0, "aug_gain": 0.2}
# name -> (kind, overrides of the preset); the first of each kind is the preset's own setting.
VARIANTS = {
    "theta: global pool": ("theta", {"grid": 1}),
    "theta: 2x2 grid": ("theta", {"grid": 2}),
    "theta: global pool + aug": ("theta", {"grid": 1, **AUG}),
    "baseline: 2x2 grid": ("baseline", {"grid": 2}),
    "baseline: global pool": ("baseline", {"grid": 1}),
    "baseline: 2x2 grid + aug": ("baseline", {"grid": 2, **AUG}),
}
KEYPOINT_VARIANTS = {"keypoints: no aug": ("keypoints", {}), "keypoints: aug": ("keypoints", dict(AUG))}
TINY = {"keypoints": {"n_stacks": 1, "channels": 16, "depth": 2, "input_size": 64, "heatmap_size": 16, "sigma": 0.5,
                      "epochs": 2},
        "theta": {"input_size": 32, "epochs": 2}, "baseline": {"input_size": 32, "epochs": 2}}


def validation_set(data_dir, berries):
    import numpy as np
    import torch

    from straw3d.dataset.torch_data import iter_samples, sample_targets

    samples = list(iter_samples(data_dir, berries))
    t = [sample_targets(s) for s in samples]
    return {"images": torch.from_numpy(np.stack([s.rgb for s in samples]).transpose(0, 3, 1, 2).copy()).float() / 255,
            "kp": np.stack([x["keypoints"] for x in t]).astype(float),
            "V": np.stack([x["direction"] for x in t]).astype(float), "n": len(samples)}


def score(run_dir, val) -> dict:
    import numpy as np

    from straw3d.train import metrics
    from straw3d.train.predict import load_run, predict_direction, predict_keypoints, predict_theta_deg

    run = load_run(run_dir)
    batches = range(0, val["n"], 32)
    if run.kind == "keypoints":
        pred = np.concatenate([predict_keypoints(run, val["images"][i:i + 32]) for i in batches])
        e = metrics.keypoint_errors(pred, val["kp"])
        return {"e_top_median": float(np.median(e[:, 0])), "e_tip_median": float(np.median(e[:, 1]))}
    if run.kind == "theta":
        theta = np.concatenate([predict_theta_deg(run, val["images"][i:i + 32], val["kp"][i:i + 32]) for i in batches])
        v = metrics.direction_from_keypoints_theta(val["kp"], theta)
    else:
        v = np.concatenate([predict_direction(run, val["images"][i:i + 32]) for i in batches])
    eps = metrics.orientation_errors(v, val["V"])
    return {"epsilon_median": float(np.median(eps)), "epsilon_mean": float(np.mean(eps))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="dataset with splits.json (grouped by berry)")
    ap.add_argument("--fold", type=int, default=0, help="the fold whose training berries are split")
    ap.add_argument("--val-folds", type=int, default=5)
    ap.add_argument("--val-seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=3, help="trainings per variant (seeds 0..rounds-1), interleaved")
    ap.add_argument("--preset", default="cpu-small")
    ap.add_argument("--keypoints", action="store_true", help="also compare the key point detector with/without aug")
    ap.add_argument("--only", nargs="*", help="variant name prefixes (default: all)")
    ap.add_argument("--tiny", action="store_true", help="toy model sizes and 2 epochs: checks the script")
    ap.add_argument("--threads", type=int)
    ap.add_argument("--out", default=str(REPO / "build" / "train_choices"))
    args = ap.parse_args(argv)

    import shutil

    import torch

    from straw3d import atomic
    from straw3d.dataset import splits as sp
    from straw3d.train.trainer import train

    if args.threads:
        torch.set_num_threads(args.threads)
    runfile = RunFile("train_choices", threads=torch.get_num_threads(), parameters=vars(args))
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    splits = sp.load_splits(args.data)
    n_train = len(sp.fold_berries(splits, args.fold)[0])
    if n_train < max(2, args.val_folds):
        raise SystemExit(f"error: fold {args.fold} has {n_train} training berries: pass --val-folds {n_train} or fewer")
    val_splits = sp.validation_splits(splits, args.fold, k=args.val_folds, seed=args.val_seed)
    atomic.write_json(out / "validation_splits.json", val_splits)
    train_b, val_b = sp.fold_berries(val_splits, 0)
    print(f"fold {args.fold}'s {len(train_b) + len(val_b)} training berries: train on {len(train_b)}, "
          f"validate on {val_b}", flush=True)
    val = validation_set(args.data, val_b)
    variants = {**VARIANTS, **(KEYPOINT_VARIANTS if args.keypoints else {})}
    if args.only:
        variants = {n: v for n, v in variants.items() if any(n.startswith(p) for p in args.only)}
    runs = []
    for i, name in enumerate(interleaved(list(variants), args.rounds)):
        rnd = i // len(variants)
        kind, over = variants[name]
        over = {**(TINY[kind] if args.tiny else {}), **over}
        run_dir = out / "runs" / f"{i:03d}"
        train(kind, args.data, 0, run_dir, args.preset, seed=rnd, overrides=over, progress=False,
              splits_file=out / "validation_splits.json", device="cpu")
        s = score(run_dir, val)
        runs.append({"variant": name, "round": rnd, "seed": rnd, "kind": kind, "overrides": over, **s})
        print(f"round {rnd} {name:28s} " + ", ".join(f"{k} {v:.2f}" for k, v in s.items()), flush=True)

    summary = {}
    for name in variants:
        mine = [r for r in runs if r["variant"] == name]
        keys = [k for k in mine[0] if k.endswith("_median") or k.endswith("_mean")]
        summary[name] = {k: {"median_of_rounds": statistics.median(r[k] for r in mine), "rounds": [r[k] for r in mine]}
                         for k in keys}
    print("\nvariant                       median over rounds (rounds)")
    for name, s in summary.items():
        print(f"{name:28s}  " + "; ".join(f"{k} {v['median_of_rounds']:.2f} ({', '.join(f'{x:.2f}' for x in v['rounds'])})"
                                         for k, v in s.items()))
    runfile.write({"data": str(Path(args.data).resolve()), "fold": args.fold, "validation_splits": val_splits,
                   "train_berries": train_b, "validation_berries": val_b, "validation_views": val["n"],
                   "preset": args.preset, "tiny": args.tiny, "rounds": args.rounds, "runs": runs, "summary": summary})
    return 0


if __name__ == "__main__":
    sys.exit(main())
