"""Render-stage benchmark: seconds per view and PSNR on fruit pixels, naive vs optimised.

    .venv/bin/python benchmarks/render_bench.py [--views 4] [--rounds 2] [--full] [--memory 500]

Every variant renders the same views of the sample berry (the YCB scan, imported on the fly),
in its own fresh worker, interleaved over ``--rounds`` rounds (the order rotates each round) so
that machine load affects all variants alike. PSNR is over fruit pixels (reference alpha >= 0.5)
of the 8-bit image composited on black, against a 512-sample, non-adaptive, Blender-default-
bounces, full-texture render of the same view (cached in build/bench_cache/).

Variant (a) is the naive loop of the render issue: 512x512 with the berry in the middle quarter,
16 samples, no denoising, Blender's default light paths, then crop to 256. Seconds per view are
the worker's own timing of each render call (scene setup, once per worker, is reported apart).
Every figure (and each view's raw seconds) goes to a run file,
benchmarks/results/runs/render-<time>.json (benchmarks/runfile.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile  # noqa: E402

from straw3d.berries.render_mesh import load_render_mesh  # noqa: E402
from straw3d.geometry.camera import PinholeCamera  # noqa: E402
from straw3d.render.config import RenderConfig  # noqa: E402
from straw3d.render.plan import plan_views  # noqa: E402
from straw3d.render.views import composite, render_berry, render_views  # noqa: E402

SEED = 20240501
# Blender's own defaults for what Straw3D's configure_cycles changes.
BLENDER_DEFAULT_PATHS = {"max_bounces": 12, "diffuse_bounces": 4, "glossy_bounces": 4}
BLENDER_DEFAULT_OVERRIDES = {"transmission_bounces": 12, "transparent_max_bounces": 8,
                             "caustics_reflective": True, "caustics_refractive": True, "use_light_tree": True,
                             "render.use_persistent_data": False}


@dataclasses.dataclass
class Variant:
    name: str
    config: RenderConfig
    overrides: dict
    naive_framing: bool = False


def variants(base: RenderConfig) -> list[Variant]:
    naive_cfg = dataclasses.replace(base, samples=16, denoise=False, adaptive=True, adaptive_threshold=0.01,
                                    texture_max_px=0, **BLENDER_DEFAULT_PATHS)
    tuned_paths = dataclasses.replace(naive_cfg)
    tuned_paths.max_bounces, tuned_paths.diffuse_bounces, tuned_paths.glossy_bounces = (
        base.max_bounces, base.diffuse_bounces, base.glossy_bounces)
    small_tex = dataclasses.replace(tuned_paths, texture_max_px=base.texture_max_px)
    undenoised = dataclasses.replace(base, samples=16, denoise=False)
    oidn_default = {"denoising_prefilter": "ACCURATE", "denoising_quality": "HIGH"}
    return [
        Variant("a_naive_512_crop", naive_cfg, BLENDER_DEFAULT_OVERRIDES, naive_framing=True),
        Variant("b_direct_256", naive_cfg, BLENDER_DEFAULT_OVERRIDES),
        Variant("c_+persistent_data", naive_cfg, {k: v for k, v in BLENDER_DEFAULT_OVERRIDES.items()
                                                  if not k.startswith("render.")}),
        Variant("d_+light_paths", tuned_paths, {}),
        Variant("e_+texture_1024", small_tex, {}),
        Variant("f_16spp_adaptive0.02", undenoised, {}),
        Variant("g_16spp+oidn_default", dataclasses.replace(undenoised, denoise=True), oidn_default),
        Variant("h_4spp+oidn_default", dataclasses.replace(base, samples=4, denoise=True), oidn_default),
        Variant("i_optimised(config)", base, {}),
        Variant("j_diffuse_material", dataclasses.replace(base, material="diffuse"), {}),
    ]


def naive_view(view):
    """The same view framed in a 512x512 image whose middle quarter is the 256 crop."""
    c = view.camera
    K = c.K.copy()
    K[0, 2] += 128
    K[1, 2] += 128
    return dataclasses.replace(view, camera=PinholeCamera(K, c.R, c.t, 512, 512))


def to8(rgba):
    return composite(rgba, [0, 0, 0])


def psnr(img, ref, mask) -> float:
    d = img[mask].astype(np.float64) - ref[mask].astype(np.float64)
    mse = float(np.mean(d**2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def reference(rmesh, views, base: RenderConfig, cache: Path):
    cfg = dataclasses.replace(base, samples=512, adaptive=False, denoise=False, texture_max_px=0,
                              **BLENDER_DEFAULT_PATHS)
    doc = [cfg.to_dict(), [v.camera.to_dict() for v in views], [v.lighting for v in views], [v.seed for v in views]]
    key = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]
    path = cache / f"ref-{key}.npz"
    if path.exists():
        return np.load(path)["rgba"], None
    t0 = time.perf_counter()
    imgs, rep = render_views(rmesh, views, cfg, device="cpu", cycles_overrides=BLENDER_DEFAULT_OVERRIDES)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, rgba=np.stack(imgs))
    print(f"reference: {len(views)} views x 512 samples in {time.perf_counter() - t0:.0f} s", flush=True)
    return np.stack(imgs), rep


def sample_berry(tmp: Path) -> Path:
    from straw3d.berries.import_mesh import import_mesh

    return import_mesh(REPO / "samples/ycb_012_strawberry/textured.obj", "ycb_012", tmp).root


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--berry", help="berry asset folder (default: the sample YCB berry, imported to a temp dir)")
    ap.add_argument("--views", type=int, default=4, help="views per variant (spread over the 84)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--only", nargs="*", help="variant name prefixes to run (default: all)")
    ap.add_argument("--full", action="store_true", help="also time all 84 views with the optimised config")
    ap.add_argument("--memory", type=int, default=0, help="also render N views at 1 sample, report RSS")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=JSON",
                    help='extra variant: {"config": {render settings}, "overrides": {cycles props}}')
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", help="write the figures here too")
    args = ap.parse_args(argv)
    runfile = RunFile("render", parameters=vars(args))

    from straw3d.berries.asset import load_berry

    with tempfile.TemporaryDirectory() as tmp:
        berry_dir = Path(args.berry) if args.berry else sample_berry(Path(tmp))
        asset = load_berry(berry_dir)
        base = RenderConfig.from_yaml(REPO / "configs/straw3d.yaml")
        base.device = args.device
        rmesh = load_render_mesh(asset.mesh_path)
        plan = plan_views(asset, base, SEED, vertices=rmesh.vertices)
        idx = np.linspace(0, len(plan) - 1, args.views).round().astype(int)
        views = [plan[i] for i in idx]
        print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}  {platform.node()}  "
              f"{platform.processor() or platform.machine()}  views {idx.tolist()}", flush=True)
        ref, _ = reference(rmesh, views, base, REPO / "build/bench_cache")
        ref8 = [to8(r) for r in ref]
        todo = [v for v in variants(base) if not args.only or any(v.name.startswith(p) for p in args.only)]
        for spec in args.variant:
            name, _, js = spec.partition("=")
            d = json.loads(js)
            cfg = RenderConfig.from_dict({**base.to_dict(), **d.get("config", {})})
            todo.append(Variant(name, cfg, d.get("overrides", {})))
        times = {v.name: [] for v in todo}
        quality = {}
        setup = {v.name: [] for v in todo}
        for rnd in range(args.rounds):
            order = todo[rnd % len(todo):] + todo[:rnd % len(todo)]
            for var in order:
                vs = [naive_view(v) for v in views] if var.naive_framing else views
                imgs, rep = render_views(rmesh, vs, var.config, device=args.device, cycles_overrides=var.overrides)
                if var.naive_framing:
                    imgs = [im[128:384, 128:384] for im in imgs]
                times[var.name] += [r["seconds"] for r in rep["views"]]
                setup[var.name].append(rep["setup_s"])
                if var.name not in quality:
                    quality[var.name] = [psnr(to8(im)[0], r8[0], r8[1] > 0) for im, r8 in zip(imgs, ref8)]
                print(f"  round {rnd} {var.name:24s} {np.mean(times[var.name][-len(vs):]):.3f} s/view "
                      f"PSNR {np.mean(quality[var.name]):.1f} dB  ({rep['device']['device']})", flush=True)
        naive = np.median(times[todo[0].name]) if todo[0].naive_framing else None
        print("\nvariant                   s/view(median)  speed-up vs (a)  PSNR dB (mean, min)  setup s")
        rows = {}
        for var in todo:
            t = float(np.median(times[var.name]))
            q = quality[var.name]
            rows[var.name] = {"s_per_view": t, "psnr_mean": float(np.mean(q)), "psnr_min": float(np.min(q)),
                              "setup_s": float(np.median(setup[var.name]))}
            sp = f"{naive / t:.2f}x" if naive else "-"
            print(f"{var.name:26s} {t:8.3f}        {sp:>8s}        {np.mean(q):5.1f}, {np.min(q):5.1f}"
                  f"        {rows[var.name]['setup_s']:.2f}")
        out = {"views": idx.tolist(), "rounds": args.rounds, "variants": rows, "raw_s_per_view": times,
               "raw_setup_s": setup, "device": args.device, "threads": base.threads,
               "naive_variant": todo[0].name if naive else None}

        if args.full:
            info = {}
            t0 = time.perf_counter()
            samples = render_berry(berry_dir, base, SEED, device=args.device, info=info)
            wall = time.perf_counter() - t0
            per = [v["seconds"] for v in info["views"]]
            print(f"\nfull berry: {len(samples)} views in {wall:.1f} s wall (render_berry, incl. worker start, "
                  f"mesh load, annotation); render calls {sum(per):.1f} s, {np.mean(per):.3f} s/view; "
                  f"worker peak RSS {info['peak_rss_mb']:.0f} MiB; device {info['device']}")
            out["full"] = {"views": len(samples), "wall_s": wall, "render_s": float(sum(per)),
                           "peak_rss_mb": info["peak_rss_mb"]}
        if args.memory:
            cfg = dataclasses.replace(base, samples=1, adaptive=False)
            many = [dataclasses.replace(plan[k % len(plan)], view_index=k) for k in range(args.memory)]
            t0 = time.perf_counter()
            _, rep = render_views(rmesh, many, cfg, device=args.device, read_images=False)
            rss = [v["rss_mb"] for v in rep["views"]]
            marks = [m for m in (1, 50, 100, 200, 300, 400, 500, 1000) if m <= len(rss)]
            print(f"\nmemory: {len(rss)} views (1 sample) in {time.perf_counter() - t0:.0f} s; RSS MiB after "
                  + ", ".join(f"{m}: {rss[m - 1]:.0f}" for m in marks) + f"; peak {rep['peak_rss_mb']:.0f}")
            out["memory"] = {"views": len(rss), "rss_after": {m: rss[m - 1] for m in marks},
                             "peak_rss_mb": rep["peak_rss_mb"]}
        runfile.write(out, threads=base.threads)
        if args.json:
            Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
