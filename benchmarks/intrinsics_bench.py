"""Focal length without EXIF: which bundle adjustment after mapping recovers it (accuracy only).

    .venv/bin/python benchmarks/intrinsics_bench.py [--rig-photos DIR] [--out build/bench_intrinsics]

For each photo set -- a 30-view 640x480 rig capture of the YCB berry (made unless ``--rig-photos``
is given; true f 1665 px) and the Middlebury temple (calibrated f 1520/1526 px) -- and each
starting focal length (a fraction of the truth), SfM maps with that focal length held fixed, then
each variant runs on a copy of the mapped model:

* ``f``: focal length free, squared loss;
* ``f_cauchy``: focal length free, Cauchy loss (what ``photogrammetry.intrinsics`` does first);
* ``f_cauchy_then_k``: then k alone (what it tries second; kept only when it pays);
* ``fk_cauchy``: focal length and k free together.

Reported per run: the focal length's error, k, the mean reprojection error, and the cameras'
errors against the truth after a similarity alignment. Single-threaded (deterministic). Writes
``benchmarks/results/runs/intrinsics-<UTC time>.json``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile  # noqa: E402

STARTS = (0.46, 0.8, 0.9, 1.1, 1.2)
VARIANTS = ("mapped", "f", "f_cauchy", "f_cauchy_then_k", "fk_cauchy")


def _variant(rec, name: str):
    import pycolmap

    from photogrammetry.intrinsics import bundle_adjust

    def ba(focal, extra, cauchy):
        if cauchy:
            bundle_adjust(rec, focal=focal, extra=extra, num_threads=1)
            return
        o = pycolmap.BundleAdjustmentOptions()
        o.refine_focal_length, o.refine_extra_params, o.refine_principal_point = focal, extra, False
        o.print_summary = False
        o.ceres.solver_options.num_threads = 1
        pycolmap.bundle_adjustment(rec, o)

    if name == "f":
        ba(True, False, False)
    elif name == "f_cauchy":
        ba(True, False, True)
    elif name == "f_cauchy_then_k":
        ba(True, False, True)
        ba(False, True, True)
    elif name == "fk_cauchy":
        ba(True, True, True)
    return rec


def _runs(photos_dir: Path, truth, f_true: float, out: Path, starts) -> list[dict]:
    import pycolmap

    from photogrammetry.align import compare_cameras
    from photogrammetry.masks import compute_masks
    from photogrammetry.photos import check_photos
    from photogrammetry.sfm import SfmOptions, cameras_from_reconstruction, run_sfm
    from straw3d.errors import BerryError

    rows = []
    for ratio in starts:
        work = out / f"{photos_dir.name}_{ratio:g}"
        shutil.rmtree(work, ignore_errors=True)
        photos = check_photos(photos_dir, focal_px=ratio * f_true)
        compute_masks(photos.paths, work / "masks", "auto", "bench")
        try:
            run_sfm(photos, work / "masks", work / "sfm", "bench", SfmOptions(seed=0, num_threads=1))
        except BerryError as e:
            rows.append({"start_ratio": ratio, "error": str(e)})
            continue
        for name in VARIANTS:
            rec = _variant(pycolmap.Reconstruction(str(work / "sfm" / "model")), name)
            cams, k = cameras_from_reconstruction(rec)
            rep = compare_cameras(cams, truth)
            f = float(cams[0].K[0, 0])
            rows.append({"start_ratio": ratio, "variant": name, "focal_px": f, "focal_error_rel": f / f_true - 1,
                         "k": k, "reprojection_error_px": rec.compute_mean_reprojection_error(),
                         "centre_error_rel_mean": rep["centre_error_rel_mean"],
                         "rotation_error_deg_mean": rep["rotation_error_deg_mean"],
                         "rotation_error_deg_max": rep["rotation_error_deg_max"]})
            r = rows[-1]
            print(f"{photos_dir.name} start {ratio:.2f} {name:16s} f {100 * r['focal_error_rel']:+6.2f} % k {k:+.3f} "
                  f"err {r['reprojection_error_px']:.3f} px centres {100 * r['centre_error_rel_mean']:.2f} % "
                  f"rot {r['rotation_error_deg_mean']:.2f}/{r['rotation_error_deg_max']:.2f} deg", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rig-photos", help="a rig capture with ground_truth/ (default: capture 30 views)")
    ap.add_argument("--out", default=str(REPO / "build" / "bench_intrinsics"))
    args = ap.parse_args(argv)
    import numpy as np

    from photogrammetry.cameras import load_cameras_json, load_middlebury

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run = RunFile("intrinsics", threads=1, parameters=vars(args))
    rig = Path(args.rig_photos) if args.rig_photos else out / "rig30"
    if not args.rig_photos and not (rig / "ground_truth").is_dir():
        from photogrammetry.rig_capture import capture
        from photogrammetry.rig import default_plan

        capture(REPO / "samples" / "ycb_012_strawberry" / "textured.obj", rig,
                default_plan(views=30, width=640, height=480, elevations_deg=(15.0, 40.0), seed=3),
                background="white", samples=10, overwrite=True)
    rig_truth = load_cameras_json(rig / "ground_truth" / "cameras.json")
    temple = REPO / "samples" / "middlebury_templeSparseRing"
    calib = load_middlebury(temple / "templeSR_par.txt")
    f_calib = float(np.mean([calib[0].K[0, 0], calib[0].K[1, 1]]))
    figures = {
        "rig": {"photos": str(rig), "true_focal_px": float(rig_truth[0].K[0, 0]),
                "runs": _runs(rig, rig_truth, float(rig_truth[0].K[0, 0]), out, STARTS)},
        # 768 px = 1.2 x 640, the no-EXIF fallback: 0.505 of the calibration.
        "temple": {"photos": str(temple), "true_focal_px": f_calib,
                   "runs": _runs(temple, calib, f_calib, out, (768.0 / f_calib, 0.9, 1.1))},
    }
    run.write(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
