"""Time and score photogrammetry steps 3-5 + QA with ground-truth cameras (isolates them from SfM).

Photos: the YCB strawberry scan ray-cast with its own texture (no lighting, no picks) from the
virtual rig's turntable cameras. Prints one JSON object and writes it to a run file,
benchmarks/results/runs/photogrammetry_dense-<time>.json (benchmarks/runfile.py).

    .venv/bin/python benchmarks/photogrammetry_dense_bench.py --views 80 --size 1024x768
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from runfile import RunFile  # noqa: E402

from photogrammetry.clean_mesh import clean_mesh
from photogrammetry.dense_surface import dense_surface
from photogrammetry.mesh_metrics import berry_length, chamfer_distance, volume_ratio
from photogrammetry.mesh_raycast import Raycaster
from photogrammetry.qa import qa_report
from photogrammetry.rig import default_plan, plan_cameras
from photogrammetry.texture_bake import bake_texture

YCB = Path(__file__).resolve().parents[1] / "samples" / "ycb_012_strawberry" / "textured.obj"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=80)
    ap.add_argument("--size", default="1024x768")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--faces", type=int, default=20000)
    ap.add_argument("--texture", type=int, default=1024)
    a = ap.parse_args()
    runfile = RunFile("photogrammetry_dense", parameters=vars(a))
    w, h = (int(x) for x in a.size.split("x"))
    true = trimesh.load(YCB, force="mesh", process=False)
    length = berry_length(true)
    cams, _ = plan_cameras(default_plan(views=a.views, width=w, height=h), true.bounds.mean(0))
    t0 = time.perf_counter()
    rc = Raycaster(true)
    shots = [rc.render(c, background=(242, 242, 242)) for c in cams]
    images, masks = [s[0] for s in shots], [s[1] for s in shots]
    out = {"views": a.views, "size": a.size, "resolution": a.resolution, "render_photos_s": time.perf_counter() - t0}

    for refine in (False, True):
        t = time.perf_counter()
        raw = dense_surface(images, masks, cams, resolution=a.resolution, refine=refine)
        dense_s = time.perf_counter() - t
        t = time.perf_counter()
        mesh = clean_mesh(raw, target_faces=a.faces)
        clean_s = time.perf_counter() - t
        key = "refined" if refine else "hull_only"
        out[key] = {"dense_s": dense_s, "dense_steps_s": raw.metadata["dense"]["timings_s"], "clean_s": clean_s,
                    "chamfer_mm": chamfer_distance(mesh, true) * 1e3,
                    "chamfer_pct_length": 100 * chamfer_distance(mesh, true) / length,
                    "volume_ratio": volume_ratio(mesh, true), "faces": len(mesh.faces),
                    "refine": raw.metadata["dense"].get("refine")}
    t = time.perf_counter()
    textured = bake_texture(mesh, images, masks, cams, size=a.texture)
    out["texture_s"] = time.perf_counter() - t
    out["texture_seen_fraction"] = textured.metadata["texture"]["seen_fraction"]
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        rep = qa_report(tmp, textured, cams, images, {"photos": a.views, "registered": a.views}, masks=masks)
        out["qa_s"] = time.perf_counter() - t
    out["qa_summary"] = rep["summary"]
    out["length_mm"] = length * 1e3
    print(json.dumps(out, indent=1))
    runfile.write(out)


if __name__ == "__main__":
    main()
