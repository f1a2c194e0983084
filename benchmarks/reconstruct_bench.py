"""Photogrammetry benchmark: a turntable photo session to a finished berry asset, timed per step.

    .venv/bin/python benchmarks/reconstruct_bench.py [--photos DIR] [--views 80] [--size 1024x768]
                                                     [--out build/bench_reconstruct] [--json FILE]

Without ``--photos`` the virtual rig first photographs the bundled YCB strawberry (``--views``
at ``--size``; the capture is timed apart, it is not part of the target). Then ``add-berry``
runs on the photos; the script prints the time of every step, the total against the 3-minute
target, and the accuracy against the rig's ground truth (registered photos, reprojection error,
camera centres as a fraction of the ring radius after a similarity alignment, rotation error,
Chamfer distance as a fraction of the berry's length, volume ratio).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile  # noqa: E402  (the run file: benchmarks/results/runs/reconstruct-<time>.json)

TARGET_S = 180.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photos", help="existing photo folder (default: capture one)")
    ap.add_argument("--views", type=int, default=80)
    ap.add_argument("--size", default="1024x768")
    ap.add_argument("--samples", type=int, default=12)
    ap.add_argument("--out", default=str(REPO / "build" / "bench_reconstruct"))
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--json", help="also write the figures here")
    args = ap.parse_args(argv)
    runfile = RunFile("reconstruct", parameters=vars(args))

    import logging

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    from photogrammetry.photos_to_berry import AddBerryOptions, add_berry

    out = Path(args.out)
    figures = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "cpus": os.cpu_count(),
               "python": platform.python_version(), "load_avg_start": os.getloadavg()}
    if args.photos:
        photos = Path(args.photos)
    else:
        from photogrammetry.rig_capture import capture
        from photogrammetry.rig import default_plan

        w, h = (int(x) for x in args.size.lower().split("x"))
        photos = out / "photos"
        t = time.perf_counter()
        capture(REPO / "samples" / "ycb_012_strawberry" / "textured.obj", photos,
                default_plan(views=args.views, width=w, height=h), samples=args.samples, overwrite=True)
        figures["capture_s"] = round(time.perf_counter() - t, 1)
    berries = out / "berries"
    shutil.rmtree(berries, ignore_errors=True)
    t = time.perf_counter()
    qa = add_berry(photos, "ycb_bench", berries, AddBerryOptions(resolution=args.resolution))
    total = time.perf_counter() - t
    figures.update({
        "photos": qa["photos"], "registered": qa["registered"], "size": _size(photos),
        "mean_reprojection_error_px": round(qa["mean_reprojection_error_px"], 3),
        "sparse_points": qa["sparse_points"], "steps_s": qa["timings_s"], "add_berry_s": round(total, 1),
        "target_s": TARGET_S, "load_avg_end": os.getloadavg(),
    })
    gt = qa.get("ground_truth")
    if gt:
        c, s = gt["cameras"], gt["surface"]
        figures["accuracy"] = {
            "centre_error_rel_mean": c["centre_error_rel_mean"], "centre_error_rel_max": c["centre_error_rel_max"],
            "rotation_error_deg_mean": c["rotation_error_deg_mean"], "rotation_error_deg_max": c["rotation_error_deg_max"],
            "chamfer_rel_length": s["chamfer_rel_length"], "volume_ratio": s.get("volume_ratio"),
            "scale_error_rel": s["scale_error_rel"]}
    print("\n== reconstruct_bench ==")
    print(f"photos: {figures['photos']} at {figures['size']}, registered {figures['registered']}, "
          f"reprojection {figures['mean_reprojection_error_px']} px, {figures['sparse_points']} points")
    for k, v in qa["timings_s"].items():
        print(f"  {k:22s} {v:8.1f} s")
    print(f"add-berry total: {total:.1f} s (target < {TARGET_S:.0f} s: {'met' if total < TARGET_S else 'NOT met'})")
    if "capture_s" in figures:
        print(f"capture (not in the target): {figures['capture_s']} s")
    if gt:
        a = figures["accuracy"]
        print(f"camera centres: mean {100 * a['centre_error_rel_mean']:.2f} %, max {100 * a['centre_error_rel_max']:.2f} % "
              f"of the ring radius; rotation mean {a['rotation_error_deg_mean']:.2f} deg, max "
              f"{a['rotation_error_deg_max']:.2f} deg")
        print(f"surface: Chamfer {100 * a['chamfer_rel_length']:.2f} % of the length; volume ratio {a['volume_ratio']}; "
              f"scale error {100 * a['scale_error_rel']:.2f} %")
    print(f"load average start/end: {figures['load_avg_start']} / {figures['load_avg_end']}")
    runfile.write(figures)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


def _size(photos: Path) -> str:
    from PIL import Image

    first = sorted(photos.glob("*.jpg"))[0]
    with Image.open(first) as im:
        return f"{im.size[0]}x{im.size[1]}"


if __name__ == "__main__":
    sys.exit(main())
