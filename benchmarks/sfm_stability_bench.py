"""How stable is structure from motion? Free cameras vs the turntable prior, interleaved.

A test that passes on one machine and fails on the next measures its input's luck, not the code.
Another CPU's floating-point path changes SIFT's features by tiny amounts; so does a 5 % change in
the SIFT peak threshold. This benchmark makes such perturbations on purpose -- peak thresholds
around the default, 1 and 2 threads, several capture seeds of the virtual rig -- and records, for
free SfM (``--turntable off``) and for the turntable prior (``auto``), interleaved, the camera
errors against the rig's truth. The real Middlebury temple (published calibration) is run too.

    .venv/bin/python benchmarks/sfm_stability_bench.py [--seeds 3 4 5] [--peaks 0.0018 ... ]

Writes ``benchmarks/results/runs/sfm_stability-<time>.json`` (runfile.py).
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from runfile import RunFile, interleaved  # noqa: E402

from photogrammetry.align import compare_cameras  # noqa: E402
from photogrammetry.cameras import load_cameras_json, load_middlebury  # noqa: E402
from photogrammetry.rig_capture import capture  # noqa: E402
from photogrammetry.masks import compute_masks  # noqa: E402
from photogrammetry.photos import check_photos  # noqa: E402
from photogrammetry.rig import default_plan  # noqa: E402
from photogrammetry.sfm import SfmOptions, run_sfm  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
YCB = REPO / "samples" / "ycb_012_strawberry" / "textured.obj"
TEMPLE = REPO / "samples" / "middlebury_templeSparseRing"


def one(photos, masks, work: Path, truth, turntable: str, peak: float, threads: int, seed: int = 0) -> dict:
    t = time.perf_counter()
    opt = SfmOptions(seed=seed, num_threads=threads, peak_threshold=peak, turntable=turntable)
    res = run_sfm(photos, masks, work, "bench", opt)
    rep = compare_cameras(res.cameras, truth)
    return {"turntable": turntable, "peak_threshold": peak, "threads": threads, "seed": seed,
            "registered": len(res.registered), "photos": len(photos.names),
            "reprojection_px": res.mean_reproj_error_px,
            "centre_error_rel_mean": rep["centre_error_rel_mean"], "centre_error_rel_max": rep["centre_error_rel_max"],
            "rotation_error_deg_mean": rep["rotation_error_deg_mean"], "rotation_error_deg_max": rep["rotation_error_deg_max"],
            "turntable_accepted": bool(res.turntable and res.turntable["accepted"]),
            "seconds": time.perf_counter() - t, "sfm_timings_s": res.timings}


def summarise(rows: list[dict]) -> dict:
    out = {}
    for mode in ("off", "auto"):
        r = [x for x in rows if x["turntable"] == mode]
        if r:
            cmax = np.array([x["centre_error_rel_max"] for x in r])
            out[mode] = {"runs": len(r), "centre_error_rel_max": {"min": cmax.min(), "median": float(np.median(cmax)),
                                                                   "max": cmax.max()},
                         "rotation_error_deg_max_max": max(x["rotation_error_deg_max"] for x in r),
                         "registered_min": min(x["registered"] for x in r)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 4, 5], help="capture seeds of the 30-view rig session")
    ap.add_argument("--peaks", type=float, nargs="+", default=[0.0018, 0.0019, 0.002, 0.0021, 0.0022])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--work", default=None, help="keep captures and models here")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    rf = RunFile("sfm_stability", threads=a.threads, parameters=vars(a))
    work = Path(a.work or tempfile.mkdtemp(prefix="straw3d-sfm-stab-"))
    rig_rows, temple_rows = [], []
    for seed in a.seeds:
        cap = work / f"capture_{seed}"
        if not cap.exists():
            # The test fixture's session (tests/fixtures/photogrammetry.py) at other rig seeds.
            plan = default_plan(views=30, width=640, height=480, elevations_deg=(15.0, 40.0), seed=seed)
            capture(YCB, cap, plan, background="white", samples=10)
        photos = check_photos(cap)
        masks = work / f"masks_{seed}"
        if not masks.exists():
            compute_masks(photos.paths, masks, "auto", "bench")
        truth = load_cameras_json(cap / "ground_truth" / "cameras.json")
        for peak in a.peaks:
            for thr in a.threads:
                for mode in interleaved(["off", "auto"], 1):
                    row = one(photos, masks, work / f"sfm_{seed}_{peak}_{thr}_{mode}", truth, mode, peak, thr)
                    row["capture_seed"] = seed
                    rig_rows.append(row)
                    print(f"rig seed {seed} peak {peak} threads {thr} turntable {mode}: {row['registered']}/30, "
                          f"centre max {100 * row['centre_error_rel_max']:.2f} % mean "
                          f"{100 * row['centre_error_rel_mean']:.2f} %, rotation max "
                          f"{row['rotation_error_deg_max']:.2f} deg", flush=True)
    calib = load_middlebury(TEMPLE / "templeSR_par.txt")
    tphotos = check_photos(TEMPLE, focal_px=float(np.mean([calib[0].K[0, 0], calib[0].K[1, 1]])))
    tmasks = work / "temple_masks"
    compute_masks(tphotos.paths, tmasks, "auto", "temple")
    for thr in a.threads:
        for mode in interleaved(["off", "auto"], 1):
            row = one(tphotos, tmasks, work / f"temple_{thr}_{mode}", calib, mode, SfmOptions().peak_threshold, thr)
            temple_rows.append(row)
            print(f"temple threads {thr} turntable {mode}: {row['registered']}/16, rotation max "
                  f"{row['rotation_error_deg_max']:.2f} mean {row['rotation_error_deg_mean']:.2f} deg, centre mean "
                  f"{100 * row['centre_error_rel_mean']:.2f} % max {100 * row['centre_error_rel_max']:.2f} %", flush=True)
    figures = {"rig": {"capture": "30 views 640x480, rings at 15 and 40 deg, YCB 012 scan, 10 spp",
                       "rows": rig_rows, "summary": summarise(rig_rows)},
               "temple": {"rows": temple_rows, "summary": summarise(temple_rows)}}
    rf.write(figures)
    for k, v in figures.items():
        print(k, v["summary"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
