"""add-berry time per stage, on the virtual rig's 80 photos and on the real Middlebury temple.

    .venv/bin/python benchmarks/add_berry_bench.py [--rig-photos DIR] [--threads -1] [--out build/bench_add_berry]

``--rig-photos``: an 80-photo rig capture of the YCB berry (``straw3d capture
samples/ycb_012_strawberry/textured.obj --views 80 --size 1024x768``); without it the capture is
made first (timed apart, not part of add-berry). The temple runs as a user would run it: no EXIF
(the focal length is refined from 1.2 x 640 px), ``--scale camera_distance`` measured from the
calibration, ``--max-size-cm 20``, the top as a pixel, ``--calyx none``. Each add-berry run
starts from an empty work folder. Writes the run file
``benchmarks/results/runs/add_berry-<UTC time>.json`` (``benchmarks/runfile.py``: date, commit,
uptime load, CPU model, threads) with the time of every stage and the accuracy against the rig's
ground truth and the temple's calibration.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile  # noqa: E402

TEMPLE = REPO / "samples" / "middlebury_templeSparseRing"
TEMPLE_TOP = "templeSR0001.png:180,270"


def _rig(args, out: Path) -> dict:
    from photogrammetry.photos_to_berry import AddBerryOptions, add_berry

    figures = {}
    photos = Path(args.rig_photos) if args.rig_photos else out / "rig80"
    if not args.rig_photos:
        from photogrammetry.rig_capture import capture
        from photogrammetry.rig import default_plan

        t = time.perf_counter()
        capture(REPO / "samples" / "ycb_012_strawberry" / "textured.obj", photos,
                default_plan(views=80, width=1024, height=768), samples=12, overwrite=True)
        figures["capture_s"] = time.perf_counter() - t
    shutil.rmtree(out / "rig_work", ignore_errors=True)
    shutil.rmtree(out / "rig_berries", ignore_errors=True)
    t = time.perf_counter()
    qa = add_berry(photos, "ycb_bench", out / "rig_berries",
                   AddBerryOptions(num_threads=args.threads, keep_work=str(out / "rig_work")))
    figures["add_berry_s"] = time.perf_counter() - t
    gt = qa["ground_truth"]
    figures.update(photos=qa["photos"], registered=qa["registered"], size=_size(photos),
                   mean_reprojection_error_px=qa["mean_reprojection_error_px"], stages_s=qa["timings_s"],
                   sfm_s=_sfm_detail(out / "rig_work"), focal_px=qa["focal_px"],
                   focal_source=qa["focal_source"],
                   accuracy={"centre_error_rel_mean": gt["cameras"]["centre_error_rel_mean"],
                             "centre_error_rel_max": gt["cameras"]["centre_error_rel_max"],
                             "rotation_error_deg_mean": gt["cameras"]["rotation_error_deg_mean"],
                             "rotation_error_deg_max": gt["cameras"]["rotation_error_deg_max"],
                             "chamfer_rel_length": gt["surface"]["chamfer_rel_length"],
                             "volume_ratio": gt["surface"].get("volume_ratio"),
                             "scale_error_rel": gt["surface"]["scale_error_rel"]})
    return figures


def _temple(args, out: Path) -> dict:
    import numpy as np

    from photogrammetry.photos_to_berry import AddBerryOptions, add_berry
    from photogrammetry.align import compare_cameras
    from photogrammetry.cameras import load_cameras_json, load_middlebury

    calib = load_middlebury(TEMPLE / "templeSR_par.txt")
    centre = np.array([(-0.073568 + 0.028855) / 2, (0.021728 + 0.181892) / 2, (-0.012445 + 0.062736) / 2])
    distance = float(np.median([np.linalg.norm(c.centre - centre) for c in calib]))
    shutil.rmtree(out / "temple_work", ignore_errors=True)
    shutil.rmtree(out / "temple_berries", ignore_errors=True)
    t = time.perf_counter()
    qa = add_berry(TEMPLE, "temple", out / "temple_berries",
                   AddBerryOptions(scale=f"camera_distance={distance:.4f}", max_size_cm=20, top=TEMPLE_TOP,
                                   calyx="none", num_threads=args.threads, keep_work=str(out / "temple_work")))
    total = time.perf_counter() - t
    rep = compare_cameras(load_cameras_json(out / "temple_berries" / "temple" / "qa" / "cameras.json"), calib)
    return {"add_berry_s": total, "photos": qa["photos"], "registered": qa["registered"], "size": "640x480",
            "mean_reprojection_error_px": qa["mean_reprojection_error_px"], "stages_s": qa["timings_s"],
            "sfm_s": _sfm_detail(out / "temple_work"), "focal_px": qa["focal_px"], "focal_source": qa["focal_source"],
            "focal_calibration_px": float(np.mean([calib[0].K[0, 0], calib[0].K[1, 1]])),
            "rotation_error_deg_mean": rep["rotation_error_deg_mean"],
            "rotation_error_deg_max": rep["rotation_error_deg_max"],
            "centre_error_rel_mean": rep["centre_error_rel_mean"]}


def _sfm_detail(work: Path) -> dict:
    import json

    return json.loads((work / "sfm" / "result.json").read_text())["timings"]


def _size(photos: Path) -> str:
    from PIL import Image

    with Image.open(sorted(photos.glob("*.jpg"))[0]) as im:
        return f"{im.size[0]}x{im.size[1]}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rig-photos", help="an existing 80-photo rig capture (default: capture one)")
    ap.add_argument("--threads", type=int, default=-1, help="add-berry's --threads (-1: all cores)")
    ap.add_argument("--out", default=str(REPO / "build" / "bench_add_berry"))
    args = ap.parse_args(argv)

    import logging

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run = RunFile("add_berry", threads=args.threads, parameters=vars(args))
    figures = {"temple": _temple(args, out), "rig": _rig(args, out)}
    print("\n== add_berry_bench ==")
    for name, f in figures.items():
        print(f"{name}: {f['registered']}/{f['photos']} photos at {f['size']}, add-berry {f['add_berry_s']:.1f} s; "
              f"focal {f['focal_px']:.1f} px ({f['focal_source']})")
        for stage, s in f["stages_s"].items():
            print(f"  {stage:24s} {s:8.1f} s")
    run.write(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
