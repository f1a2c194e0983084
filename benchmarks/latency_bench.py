"""Batch-1 inference time of each model at each preset (issue 6: "≤ 30 ms per image on the GPU").

Latency does not depend on the weights, so the models are built untrained from their presets
and timed through the same function `straw3d evaluate` uses (straw3d.train.evaluate.time_models):
median of REPEATS calls after warm-up, a 256 x 256 image resized to the model's input inside the
timed call, on the CPU and, when torch sees one, the GPU. Prints one line per model and device
and writes them all to a run file, benchmarks/results/runs/latency-<time>.json (benchmarks/runfile.py).

    .venv/bin/python benchmarks/latency_bench.py [--presets paper cpu-small] [--repeats 20] [--threads N]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def main() -> int:
    import torch
    from runfile import RunFile

    from straw3d.train.evaluate import time_models
    from straw3d.train.presets import KINDS, model_config
    from straw3d.train.predict import Run
    from straw3d.train.trainer import build_model

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="+", default=["paper", "cpu-small"])
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--threads", type=int, default=None)
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    runfile = RunFile("latency", threads=torch.get_num_threads(), parameters=vars(args))
    rows = []
    print(f"machine: {platform.machine()}, {torch.get_num_threads()} torch threads, torch {torch.__version__}, "
          f"GPU: {torch.cuda.get_device_name() if torch.cuda.is_available() else 'none'}")
    for preset in args.presets:
        torch.manual_seed(0)
        runs = {}
        for kind in KINDS:
            cfg = model_config(kind, preset)
            runs[kind] = Run(Path("-"), {"preset": preset, "kind": kind, "config": dataclasses.asdict(cfg)},
                             build_model(kind, cfg).eval())
        for row in time_models(runs, repeats=args.repeats):
            rows.append(row)
            print(f"{row['preset']:>9} {row['model']:>9} input {row['input_px']:>3} px  {row['device']:<28} "
                  f"median {row['median_ms']:9.2f} ms  ({row['repeats']} runs)", flush=True)
    runfile.write({"repeats": args.repeats, "presets": args.presets, "timing": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
