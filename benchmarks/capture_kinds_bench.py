"""Registration rate and Chamfer per capture kind: rig strawberry, rig orange (smooth peel), rig
orange on the ChArUco board, and the real Middlebury temple.

    .venv/bin/python benchmarks/capture_kinds_bench.py [--views 30] [--threads 1] \
        [--strawberry DIR] [--orange DIR] [--orange-board DIR] [--out build/bench_capture_kinds]

Each rig capture is 640x480, two rings (15 and 40 deg), seed 3: the strawberry from 30 cm, the
orange (7.2 cm) from 40 cm so it fits the frame, the board ``squares=12x12,square=15,marker=11,
dict=DICT_4X4_100`` under it. A capture is rendered first unless its folder is given (made with
the same settings, e.g. by an earlier run: ``OUT/<kind>/``). add-berry runs with ``--calyx none``
and the top as a pixel for the orange and the temple, resolution 128, 5000 faces; the orange
without the photo-consistency refinement (``--no-refine``: it moved the smooth peel's surface). Writes
``benchmarks/results/runs/capture_kinds-<UTC time>.json`` (benchmarks/runfile.py) with, per
kind: photos, registered, Chamfer / length and scale error (rig: against the truth), camera
errors, the SfM timings (``retry``: the second matching with the looser ratio test) and the board
alignment.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile  # noqa: E402

BOARD = "squares=12x12,square=15,marker=11,dict=DICT_4X4_100"
KINDS = {  # mesh, camera distance, board
    "strawberry": ("samples/ycb_012_strawberry/textured.obj", 0.30, None),
    "orange": ("samples/ycb_017_orange/textured.obj", 0.40, None),
    "orange_board": ("samples/ycb_017_orange/textured.obj", 0.40, BOARD),
}


def _capture(kind: str, views: int, out: Path) -> Path:
    from photogrammetry.board import parse_board
    from photogrammetry.rig_capture import capture
    from photogrammetry.rig import default_plan

    mesh, dist, board = KINDS[kind]
    plan = default_plan(views=views, width=640, height=480, elevations_deg=(15.0, 40.0), seed=3, distance_m=dist)
    capture(REPO / mesh, out, plan, background="white", samples=10, overwrite=True,
            board=parse_board(board) if board else None)
    return out


def _top_pixel(photos: Path) -> str:
    import numpy as np
    import trimesh

    from photogrammetry.cameras import load_cameras_json

    cap = json.loads((photos / "ground_truth" / "capture.json").read_text())
    mesh = trimesh.load(photos / "ground_truth" / cap["mesh"], force="mesh", process=False)
    cam = load_cameras_json(photos / "ground_truth" / "cameras.json")[-1]
    uv, _ = cam.project(mesh.vertices[np.argmax(mesh.vertices[:, 2])][None])
    return f"{cam.name}:{uv[0, 0]:.1f},{uv[0, 1]:.1f}"


def _rig(kind: str, photos: Path, args, out: Path) -> dict:
    from photogrammetry.photos_to_berry import AddBerryOptions, add_berry

    _, dist, board = KINDS[kind]
    extra = {"board": board} if board else {"scale": f"camera_distance={dist}"}
    if kind != "strawberry":
        extra.update(calyx="none", top=_top_pixel(photos), refine=False)
    work = out / f"{kind}_work"
    shutil.rmtree(work, ignore_errors=True)
    t = time.perf_counter()
    qa = add_berry(photos, kind.replace("_", "-"), out / f"{kind}_berries",
                   AddBerryOptions(num_threads=args.threads, resolution=128, target_faces=5000, texture_size=512,
                                   keep_work=str(work), overwrite=True, **extra))
    gt = qa["ground_truth"]
    return {"photos": qa["photos"], "registered": qa["registered"], "add_berry_s": time.perf_counter() - t,
            "chamfer_rel_length": gt["surface"]["chamfer_rel_length"],
            "scale_error_rel": gt["surface"]["scale_error_rel"], "scale": qa["scale"],
            "centre_error_rel_max": gt["cameras"]["centre_error_rel_max"],
            "rotation_error_deg_max": gt["cameras"]["rotation_error_deg_max"],
            "sfm": json.loads((work / "sfm" / "result.json").read_text())["timings"], "board": qa.get("board"),
            "refine": extra.get("refine", True)}


def _temple(args, out: Path) -> dict:
    from add_berry_bench import _temple as temple_run

    f = temple_run(args, out)
    return {k: f[k] for k in ("photos", "registered", "add_berry_s", "rotation_error_deg_max",
                              "centre_error_rel_mean")} | {"sfm": f["sfm_s"], "chamfer_rel_length": None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1, help="add-berry's --threads (1: reproducible)")
    for kind in KINDS:
        ap.add_argument(f"--{kind.replace('_', '-')}", help=f"an existing {kind} capture (default: render one)")
    ap.add_argument("--out", default=str(REPO / "build" / "bench_capture_kinds"))
    args = ap.parse_args(argv)

    import logging

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run = RunFile("capture_kinds", threads=args.threads, parameters=vars(args))
    figures = {"views": args.views, "size": "640x480"}
    for kind in KINDS:
        given = getattr(args, kind)
        photos = Path(given) if given else _capture(kind, args.views, out / kind)
        figures[kind] = {"photos_dir": str(photos), **_rig(kind, photos, args, out)}
    figures["temple"] = _temple(args, out)
    print("\n== capture_kinds_bench ==")
    for kind in (*KINDS, "temple"):
        f = figures[kind]
        cd = f["chamfer_rel_length"]
        print(f"{kind:13s} {f['registered']}/{f['photos']} registered, Chamfer "
              f"{'-' if cd is None else f'{100 * cd:.2f} %'} of the length, add-berry {f['add_berry_s']:.0f} s")
    run.write(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
