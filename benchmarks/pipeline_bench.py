"""End-to-end pipeline benchmark: N synthetic berries built with 1 and with 2 local workers, interleaved.

    .venv/bin/python benchmarks/pipeline_bench.py                 # 12 berries x 84 views, 1 2 1 2 1 2 workers
    .venv/bin/python benchmarks/pipeline_bench.py --theta-num 4 --n-phi 3   # 12 views/berry (quicker)

Each run is a cold build (fresh dataset folder) of the same berries with the render settings of
configs/straw3d-synthetic.yaml (view grid optionally reduced). The worker counts alternate,
``--repeats`` times each (A B A B ...), so load drifts affect both alike; the speed-up is given per
adjacent pair and as the ratio of the medians. Prints wall time per stage, views/s, and
extrapolates the full synthetic Straw3D (127 x 84 = 10,668 views) from the faster setting's
median views/s. With a reduced grid the per-berry start-up (job and Blender processes, mesh and
texture load, shard writing) is spread over fewer views, so the estimate errs on the slow side.
Every figure goes to a run file, benchmarks/results/runs/pipeline-<time>.json (benchmarks/runfile.py).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile, interleaved  # noqa: E402

FULL_BERRIES, FULL_VIEWS = 127, 84


def run(n_berries: int, workers: int, berries: Path, render: dict, seed: int, keep: Path | None,
        round_: int = 0) -> dict:
    from straw3d.pipeline.build import build_dataset
    from straw3d.pipeline.config import BuildConfig

    out = Path(tempfile.mkdtemp(prefix=f"straw3d-bench-w{workers}-"))
    cfg = BuildConfig.from_dict({"seed": seed, "render": render,
                                 "build": {"berries": str(berries), "out": str(out), "workers": workers}})
    t0 = time.time()
    report = build_dataset(cfg, progress=True)
    wall = time.time() - t0
    if not report.ok:
        raise SystemExit(report.summary())
    result = {"round": round_, "workers": workers, "berries": n_berries, "views": report.n_samples, "wall_s": wall,
              "stages_s": report.stage_seconds, "views_per_s": report.n_samples / wall,
              "render_views_per_s": report.n_samples / report.stage_seconds["render"]}
    print(f"RESULT {json.dumps(result)}", flush=True)
    if keep:
        shutil.rmtree(keep / f"w{workers}-r{round_}", ignore_errors=True)
        shutil.move(str(out), keep / f"w{workers}-r{round_}")
    else:
        shutil.rmtree(out)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--berries", type=int, default=12)
    ap.add_argument("--theta-num", type=int, help="reduce the view grid (default: the config's 12)")
    ap.add_argument("--n-phi", type=int, help="reduce the view grid (default: the config's 7)")
    ap.add_argument("--samples", type=int, help="Cycles samples (default: the config's)")
    ap.add_argument("--workers", default="1,2", help="worker counts to compare, alternated")
    ap.add_argument("--repeats", type=int, default=3, help="builds per worker count (interleaved; >= 3 to compare)")
    ap.add_argument("--config", default=str(REPO / "configs" / "straw3d-synthetic.yaml"))
    ap.add_argument("--keep", type=Path, help="keep the datasets here (wW-rR/)")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args(argv)
    runfile = RunFile("pipeline", parameters=vars(args))

    import yaml

    from straw3d.berries.synth import synth_berries

    doc = yaml.safe_load(Path(args.config).read_text())
    render = dict(doc.get("render") or {})
    if args.theta_num:
        render["theta"] = dict(render.get("theta") or {}, num=args.theta_num)
    if args.n_phi:
        render["n_phi"] = args.n_phi
    if args.samples:
        render["samples"] = args.samples
    render["threads"] = 0  # the build gives each job cores / workers
    syn = (doc.get("build") or {}).get("synthetic") or {}
    tmp = Path(tempfile.mkdtemp(prefix="straw3d-bench-berries-"))
    try:
        synth_berries(args.berries, tmp, int(syn.get("seed", 0)), faces=int(syn.get("faces", 4000)),
                      texture_px=int(syn.get("texture_px", 512)))
        workers = [int(w) for w in args.workers.split(",")]
        results = [run(args.berries, w, tmp, render, int(doc.get("seed", 0)), args.keep, round_=i // len(workers))
                   for i, w in enumerate(interleaved(workers, args.repeats))]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    views_per_berry = results[0]["views"] // args.berries
    print(f"\n{args.berries} berries x {views_per_berry} views = {results[0]['views']} views, "
          f"samples {render.get('samples')}, {render.get('image_size')} px, order {[r['workers'] for r in results]}")
    print(f"{'round':>5} {'workers':>7} {'wall s':>8} {'render s':>9} {'finalize s':>10} {'views/s':>8} {'s/view':>7}")
    for r in results:
        print(f"{r['round']:>5} {r['workers']:>7} {r['wall_s']:>8.1f} {r['stages_s'].get('render', 0):>9.1f} "
              f"{r['stages_s'].get('finalize', 0):>10.1f} {r['views_per_s']:>8.3f} {1 / r['views_per_s']:>7.2f}")
    summary = _summary(results, workers)
    for w, s in summary["per_workers"].items():
        print(f"workers {w}: median {s['median_views_per_s']:.3f} views/s over {s['n']} builds "
              f"(min {s['min_views_per_s']:.3f}, max {s['max_views_per_s']:.3f})")
    if "speedup_pairs" in summary:
        print(f"speed-up {workers[-1]} vs {workers[0]} workers: per round "
              + ", ".join(f"{x:.2f}x" for x in summary["speedup_pairs"])
              + f"; ratio of medians {summary['speedup_of_medians']:.2f}x")
    best_w = max(summary["per_workers"], key=lambda w: summary["per_workers"][w]["median_views_per_s"])
    # Full size: render time scales with views; finalize (contact sheets, verify, card) with views too.
    full_views = FULL_BERRIES * FULL_VIEWS
    est = full_views / summary["per_workers"][best_w]["median_views_per_s"]
    print(f"extrapolated full synthetic Straw3D ({FULL_BERRIES} x {FULL_VIEWS} = {full_views} views) at "
          f"{best_w} workers (median rate): {est / 3600:.2f} h ({est / 60:.0f} min)"
          + ("" if views_per_berry == FULL_VIEWS else
             f"  [from {views_per_berry} views/berry: per-berry start-up weighs "
             f"{FULL_VIEWS / views_per_berry:.0f}x more than at full size, so this overestimates]"))
    figures = {"results": results, "render": render, "berries": args.berries, "views_per_berry": views_per_berry,
               **summary, "extrapolated_full_s": est, "extrapolated_at_workers": best_w}
    runfile.write(figures, threads=render.get("threads"))
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


def _summary(results: list[dict], workers: list[int]) -> dict:
    """Median views/s per worker count; the speed-up of the last count over the first per round."""
    import statistics

    per = {}
    for w in workers:
        rates = [r["views_per_s"] for r in results if r["workers"] == w]
        per[w] = {"n": len(rates), "median_views_per_s": statistics.median(rates), "min_views_per_s": min(rates),
                  "max_views_per_s": max(rates)}
    out = {"per_workers": per}
    if len(workers) >= 2:
        by_round: dict[int, dict[int, float]] = {}
        for r in results:
            by_round.setdefault(r["round"], {})[r["workers"]] = r["views_per_s"]
        out["speedup_pairs"] = [rd[workers[-1]] / rd[workers[0]] for _, rd in sorted(by_round.items())
                                if workers[0] in rd and workers[-1] in rd]
        out["speedup_of_medians"] = per[workers[-1]]["median_views_per_s"] / per[workers[0]]["median_views_per_s"]
    return out


if __name__ == "__main__":
    sys.exit(main())
