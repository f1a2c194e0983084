"""Masks and registration per background kind (issue 12, item 3): clean sheet, table, clutter, temple.

For each rig capture of the YCB strawberry (``capture(background=white|table|clutter)``, seeded):
the registration rate of SfM and the mask IoU against the rig's true silhouettes, for the path
``add-berry --background auto`` picks (a sheet: ``masks.compute_masks`` then SfM in the masks;
a scene: SfM on the whole photos, then ``scene_masks.compute_scene_masks``) and, as a reference,
the scene path without the check across views (``grabcut_only``) and without GrabCut (the seeds'
hull, ``seeds_hull``), and the sheet masks on the scenes
(what add-berry did before). For the real Middlebury temple (black cloth, no true silhouettes):
registration and the IoU of the scene path's masks against the sheet masks. Optionally
(``--add-berry``) the whole of add-berry on each rig capture, for its Chamfer distance.

    .venv/bin/python benchmarks/backgrounds_bench.py [--views 24] [--add-berry] [--captures DIR]

The default capture is the one tests/test_photogrammetry_backgrounds.py renders (24 views at
640x480, rings at 15 and 40 deg, seed 3); ``--captures DIR`` keeps the renders in DIR/<kind>/ and
reuses them on the next run (they are the expensive part).

Writes ``benchmarks/results/runs/backgrounds-<UTC>.json`` (benchmarks/runfile.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "benchmarks")]

from runfile import RunFile  # noqa: E402

from photogrammetry import scene_masks  # noqa: E402
from photogrammetry.rig_capture import capture, load_true_silhouettes  # noqa: E402
from photogrammetry.masks import classify_background, compute_masks  # noqa: E402
from photogrammetry.photos import check_photos  # noqa: E402
from photogrammetry.rig import default_plan  # noqa: E402
from photogrammetry.sfm import SfmOptions, run_sfm  # noqa: E402
from straw3d.errors import Straw3DError  # noqa: E402

YCB = REPO / "samples" / "ycb_012_strawberry" / "textured.obj"
TEMPLE = REPO / "samples" / "middlebury_templeSparseRing"


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def _read(mask_dir: Path, names) -> dict:
    return {n: cv2.imread(str(mask_dir / (n + ".png")), cv2.IMREAD_GRAYSCALE) > 127 for n in names}


def _stats(values) -> dict:
    v = np.asarray(values, float)
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()), "n": int(len(v))}


def run_kind(photos_dir: Path, work: Path, truth: dict | None, threads: int, scene_path: bool = False) -> dict:
    photos = check_photos(photos_dir)
    kind, spreads = classify_background(photos.paths)
    out = {"auto": kind, "border_spread": spreads, "photos": len(photos.paths)}
    t = time.perf_counter()
    sheet_ok = True
    try:
        sheet = compute_masks(photos.paths, work / "sheet", "auto" if kind == "scene" else kind, "bench")
        out["sheet_background"] = sheet["background"]
    except Straw3DError as e:
        sheet_ok, out["sheet_error"] = False, str(e)
    if sheet_ok and truth:
        m = _read(work / "sheet", photos.names)
        out["sheet_iou"] = _stats([_iou(m[n], truth[n]) for n in photos.names])
    if kind != "scene":
        try:
            sfm = run_sfm(photos, work / "sheet", work / "sfm_sheet", "bench", SfmOptions(seed=0, num_threads=threads))
            out["registered"] = len(sfm.registered)
        except Straw3DError as e:
            out["registered"], out["sfm_error"] = 0, str(e)
        out["seconds"] = time.perf_counter() - t
    if kind != "scene" and not scene_path:
        return out
    # The scene path (on a sheet: what --background scene would give there).
    t = time.perf_counter()
    scene_masks.whole_frame_masks(photos.paths, work / "full")
    try:
        sfm = run_sfm(photos, work / "full", work / "sfm_full", "bench", SfmOptions(seed=0, num_threads=threads))
    except Straw3DError as e:
        out["scene_error"] = str(e)
        return out
    out["scene_registered"] = len(sfm.registered)
    t_sfm = time.perf_counter() - t
    for refine, consensus, tag in ((True, True, "scene"), (True, False, "grabcut_only"), (False, False, "seeds_hull")):
        t = time.perf_counter()
        st = scene_masks.compute_scene_masks(photos.paths, sfm.cameras, sfm.model_dir, work / tag, "bench",
                                             refine=refine, consensus=consensus)
        if tag == "scene":
            out["consensus"] = st["consensus"]
        out[f"{tag}_seconds"] = time.perf_counter() - t
        m = _read(work / tag, sfm.registered)
        if truth:
            out[f"{tag}_iou"] = _stats([_iou(m[n], truth[n]) for n in sfm.registered])
        elif sheet_ok:
            ref = _read(work / "sheet", sfm.registered)
            out[f"{tag}_iou_vs_sheet"] = _stats([_iou(m[n], ref[n]) for n in sfm.registered])
        out["cluster"] = st["cluster"]
    out["scene_sfm_seconds"] = t_sfm
    return out


def run_add_berry(photos_dir: Path, work: Path, threads: int) -> dict:
    from photogrammetry.photos_to_berry import AddBerryOptions, add_berry

    t = time.perf_counter()
    try:
        qa = add_berry(photos_dir, "bench", work / "berries",
                       AddBerryOptions(num_threads=threads, keep_work=str(work / "keep"), resolution=96,
                                       target_faces=5000, texture_size=512))
    except Straw3DError as e:
        return {"error": str(e), "seconds": time.perf_counter() - t}
    gt = qa.get("ground_truth", {})
    return {"registered": qa["registered"], "chamfer_rel_length": gt.get("surface", {}).get("chamfer_rel_length"),
            "masks_background": qa.get("masks", {}).get("background"), "seconds": time.perf_counter() - t}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=24)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--elevations", default="15,40")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--captures", default=None, help="keep (and reuse) the rig captures in this folder")
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--kinds", default="white,table,clutter,temple")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--scene-everywhere", action="store_true", help="also run the scene path on the white sheet")
    ap.add_argument("--add-berry", action="store_true", help="also run add-berry on each rig capture (Chamfer)")
    args = ap.parse_args(argv)
    w, h = (int(x) for x in args.size.split("x"))
    elev = tuple(float(x) for x in args.elevations.split(","))
    rf = RunFile("backgrounds", threads=args.threads, parameters=vars(args))
    figures = {"views": args.views, "size": [w, h], "elevations_deg": list(elev), "samples": args.samples,
               "seed": args.seed, "kinds": {}}
    with tempfile.TemporaryDirectory(prefix="straw3d-bg-bench-") as tmp:
        tmp = Path(tmp)
        for kind in args.kinds.split(","):
            work = tmp / kind
            work.mkdir()
            if kind == "temple":
                photos_dir, truth, render_s = TEMPLE, None, 0.0
            else:
                photos_dir = (Path(args.captures) if args.captures else work) / kind
                render_s = None  # reused
                if not (photos_dir / "ground_truth" / "capture.json").is_file():
                    plan = default_plan(views=args.views, width=w, height=h, elevations_deg=elev, seed=args.seed)
                    t = time.perf_counter()
                    capture(YCB, photos_dir, plan, background=kind, samples=args.samples, overwrite=True)
                    render_s = time.perf_counter() - t
                truth = load_true_silhouettes(photos_dir)
            res = run_kind(photos_dir, work, truth, args.threads, scene_path=kind == "temple" or args.scene_everywhere)
            res["render_seconds"] = render_s
            if kind != "temple":
                cap = json.loads((photos_dir / "ground_truth" / "capture.json").read_text())
                res["capture"] = {"plan": cap["plan"], "background": cap["background"], "samples": cap["samples"]}
            if args.add_berry and kind != "temple":
                res["add_berry"] = run_add_berry(photos_dir, work, args.threads)
            figures["kinds"][kind] = res
            print(kind, {k: v for k, v in res.items() if k != "cluster"}, flush=True)
    path = rf.write(figures)
    print("wrote", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
