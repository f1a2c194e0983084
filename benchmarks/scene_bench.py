"""Render cost of the scene around the berry (issue 16): seconds per view with and without it.

    .venv/bin/python benchmarks/scene_bench.py [--views 6] [--rounds 2] [--threads 2]

Renders the same views of the sample berry (the YCB scan, imported on the fly) with the render
section of configs/straw3d.yaml ("plain") and of configs/straw3d-occluded.yaml ("scene"), each in
its own fresh worker, interleaved over ``--rounds`` rounds so machine load affects both alike.
Seconds per view are the worker's own timing of each view (for "scene": the picture and its two
mask passes); the scene's numpy draws (``plan_scene``) are timed apart, in this process. Figures go
to benchmarks/results/runs/scene-<time>.json (benchmarks/runfile.py).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile, interleaved  # noqa: E402

from straw3d.render.config import RenderConfig  # noqa: E402
from straw3d.render.views import render_berry  # noqa: E402

SEED = 20240501
YCB = REPO / "samples" / "ycb_012_strawberry" / "textured.obj"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=6, help="views per variant (spread over the 84)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    rf = RunFile("scene", threads=args.threads, parameters=vars(args))

    from straw3d.berries.asset import load_berry
    from straw3d.berries.import_mesh import import_mesh
    from straw3d.berries.render_mesh import load_render_mesh
    from straw3d.render.plan import plan_views
    from straw3d.render.scene import plan_scene

    configs = {}
    for name, file in (("plain", "straw3d.yaml"), ("scene", "straw3d-occluded.yaml")):
        cfg = RenderConfig.from_yaml(REPO / "configs" / file)
        cfg.device, cfg.threads = "cpu", args.threads
        configs[name] = cfg
    views = [int(i) for i in np.linspace(0, configs["plain"].n_views - 1, args.views).round()]
    figures = {"views": views, "mask_samples": configs["scene"].scene.mask_samples, "seconds_per_view": {n: [] for n in configs}, "wall_s": {n: [] for n in configs},
               "occluded_fraction": []}
    with tempfile.TemporaryDirectory() as tmp:
        asset = import_mesh(YCB, "ycb_012", Path(tmp), source="YCB", licence="CC BY 4.0", attribution="YCB")
        for name in interleaved(list(configs), args.rounds):
            t0 = time.perf_counter()
            info = {}
            samples = render_berry(asset.root, configs[name], SEED, view_indices=views, info=info)
            figures["wall_s"][name].append(time.perf_counter() - t0)
            figures["seconds_per_view"][name] += [v["seconds"] for v in info["views"]]
            if name == "scene" and not figures["occluded_fraction"]:
                figures["occluded_fraction"] = [s.meta["occluded_fraction"] for s in samples]
        a = load_berry(asset.root)
        mesh = load_render_mesh(a.mesh_path)
        planned = plan_views(a, configs["scene"], SEED, vertices=mesh.vertices)
        t0 = time.perf_counter()
        plan = plan_scene(a, mesh, planned, configs["scene"], SEED)
        figures["plan_scene_s_all_views"] = time.perf_counter() - t0
        figures["plan_scene_tries"] = [v.tries for v in plan.views]
        figures["plan_scene_within_target"] = sum(v.within_target for v in plan.views)
    for name in configs:
        figures[f"median_s_per_view_{name}"] = float(np.median(figures["seconds_per_view"][name]))
    figures["scene_over_plain"] = figures["median_s_per_view_scene"] / figures["median_s_per_view_plain"]
    path = rf.write(figures)
    print(f"plain {figures['median_s_per_view_plain']:.2f} s/view, scene {figures['median_s_per_view_scene']:.2f} "
          f"s/view (x{figures['scene_over_plain']:.2f}); plan_scene {figures['plan_scene_s_all_views']:.1f} s for "
          f"{len(planned)} views; run file {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
