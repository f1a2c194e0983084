"""Sharpness of rendered crops with and without the camera post-process (``render.sensor``, issue 22).

    .venv/bin/python benchmarks/sensor_bench.py [--views 84] [--seed 20240501] [--draws 3]
        [--real build/s2r/greenhouse]

Renders the sample berry (the YCB scan, imported on the fly as `make straw3d` imports it) once with
configs/straw3d.yaml's render section on the CPU, then measures the variance of the Laplacian
(``straw3d.dataset.realism``'s: the 4-neighbour kernel on the interior of the grey crop, as the
synthetic -> real benchmark measures it) of each composited 256 px crop as rendered and after :func:`straw3d.render.sensor.apply_sensor`
with the default enabled ``render.sensor`` and a few variants (each with the views' own draws from
the dataset seed, then ``--draws`` - 1 more draws from seeds + 1, 2 ...). Also the berry's inside
(``straw3d.dataset.realism``'s ``sharpness_berry`` with ``region="proxy"``: an ellipse along the key
points, as a real crop without a mask is measured). ``--real`` measures a dataset of imported photo
crops the same way. Costs: the worker's seconds per view and the post-process's milliseconds per
view. Figures go to benchmarks/results/runs/sensor-<time>.json (benchmarks/runfile.py);
docs/render.md ("Sensor") quotes them.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile  # noqa: E402

YCB = REPO / "samples" / "ycb_012_strawberry" / "textured.obj"
_OFF = {"defocus_sigma_px": [0.0, 0.0], "motion_length_px": [0.0, 0.0], "noise_std": [0.0, 0.0],
        "shot_noise": [0.0, 0.0], "jpeg": False, "white_balance": [1.0, 1.0], "exposure_gain": [1.0, 1.0],
        "gamma": [1.0, 1.0]}
VARIANTS = {
    "the config's own sensor": None,
    "sensor defaults": {},
    "window only": _OFF,
    "no blur (window, noise, JPEG, colour)": {"defocus_sigma_px": [0.0, 0.0], "motion_length_px": [0.0, 0.0]},
    "window 89 only": {**_OFF, "window_px": [89, 89]},
    "stronger blur (defocus 0..0.6, motion 0..1.5)": {"defocus_sigma_px": [0.0, 0.6], "motion_length_px": [0.0, 1.5]},
    "sharpen 0.5..1.5": {"sharpen": [0.5, 1.5]},
    "sharpen 1..3": {"sharpen": [1.0, 3.0]},
    "sharpen 2..4": {"sharpen": [2.0, 4.0]},
}


def lap_var(rgb) -> float:
    from straw3d.dataset.realism import grey, laplacian

    return float(laplacian(grey(rgb)).var())


def quartiles(v) -> dict:
    v = np.asarray([x for x in v if np.isfinite(x)], float)
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"n": int(len(v)), "median": float(med), "q25": float(q25), "q75": float(q75), "min": float(v.min()),
            "max": float(v.max())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--views", type=int, default=84)
    ap.add_argument("--seed", type=int, default=20240501)
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--real", type=Path, default=None, help="a dataset of imported photo crops to measure alike")
    ap.add_argument("--config", type=Path, default=REPO / "configs" / "straw3d.yaml",
                    help="config whose render section renders the crops (its sensor is off for the render; "
                         "with a backdrop the crops are composited over it, as a build does)")
    ap.add_argument("--berry", type=Path, default=None, help="a berry asset folder (default: the YCB sample, "
                    "imported on the fly)")
    args = ap.parse_args()
    rf = RunFile("sensor", threads=args.threads, parameters={k: str(v) if isinstance(v, Path) else v
                                                             for k, v in vars(args).items()})
    from straw3d.berries.import_mesh import import_mesh
    from straw3d.berries.render_mesh import load_render_mesh
    from straw3d.dataset import realism
    from straw3d.render.config import RenderConfig, SensorConfig
    from straw3d.render.plan import plan_views, view_seed
    from straw3d.render.sensor import apply_sensor, draw_sensor
    from straw3d.berries.asset import load_berry
    from straw3d.render.backdrop import backdrop_image
    from straw3d.render.views import composite, render_views, surface_hints

    cfg = RenderConfig.from_yaml(args.config)
    cfg.device, cfg.threads = "cpu", args.threads
    cfg.sensor = dataclasses.replace(cfg.sensor, enabled=False)  # applied here, per variant
    cfg.scene = dataclasses.replace(cfg.scene, enabled=False)  # the berry alone (its own sharpness)
    with tempfile.TemporaryDirectory() as tmp:
        asset = load_berry(args.berry) if args.berry else import_mesh(YCB, "ycb_012", Path(tmp), ripeness="ripe")
        rmesh = load_render_mesh(asset.mesh_path)
        views = plan_views(asset, cfg, args.seed, vertices=rmesh.vertices)[: args.views]
        holdout = asset.calyx_face_indices() if cfg.mask_calyx else None
        rgba, report = render_views(rmesh, views, cfg, device="cpu", holdout_faces=holdout,
                                    surface=surface_hints(asset))
    crops = [composite(a, cfg.background if v.backdrop is None else backdrop_image(v.backdrop, a.shape[0],
                                                                                   cfg.backdrop.folder))
             for a, v in zip(rgba, views)]
    kp3 = np.stack([asset.top, asset.tip])

    def inside(rgb, mask, view) -> float:
        uv, _ = view.camera.project(kp3)
        meta = {"keypoints": {name: [float(uv[i, 0]), float(uv[i, 1]), 1] for i, name in enumerate(("top", "tip"))}}
        return realism.crop_stats(rgb, mask, meta, region="proxy")["sharpness_berry"]

    figures = {"render_s_per_view": quartiles([v["seconds"] for v in report["views"]]),
               "as_rendered": {"whole": quartiles([lap_var(c[0]) for c in crops]),
                               "berry_proxy": quartiles([inside(c[0], c[1], v) for c, v in zip(crops, views)])},
               "variants": {}}
    times = []
    for name, over in VARIANTS.items():
        sc = SensorConfig(enabled=True, **over) if over is not None else dataclasses.replace(
            RenderConfig.from_yaml(args.config).sensor, enabled=True)
        whole, berry, first = [], [], []
        for d in range(args.draws):
            for (rgb, mask), v in zip(crops, views):
                p = draw_sensor(sc, v.seed if d == 0 else view_seed(args.seed + d, asset.id, v.view_index))
                t = time.perf_counter()
                out = apply_sensor(rgb, p)
                times.append(time.perf_counter() - t)
                whole.append(lap_var(out))
                berry.append(inside(out, mask, v))
                if d == 0:
                    first.append(whole[-1])
        figures["variants"][name] = {"config": dataclasses.asdict(sc), "whole": quartiles(whole),
                                     "whole_dataset_draws": quartiles(first), "berry_proxy": quartiles(berry)}
        print(f"{name}: whole median {np.median(whole):.1f}, berry {np.nanmedian(berry):.1f}", flush=True)
    figures["sensor_ms_per_view"] = quartiles(np.asarray(times) * 1e3)
    if args.real is not None:
        from straw3d.dataset import iter_samples

        real = list(iter_samples(args.real))
        figures["real"] = {"path": str(args.real), "whole": quartiles([lap_var(s.rgb) for s in real]),
                           "berry_proxy": quartiles([realism.crop_stats(s.rgb, None, s.meta, region="proxy")
                                                     ["sharpness_berry"] for s in real]),
                           "window_px": quartiles([s.meta["crop"]["window_px"][2] for s in real])}
    print(f"as rendered: whole median {figures['as_rendered']['whole']['median']:.1f}; post-process "
          f"{figures['sensor_ms_per_view']['median']:.2f} ms/view; "
          f"render {figures['render_s_per_view']['median']:.2f} s/view")
    print(rf.write(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
