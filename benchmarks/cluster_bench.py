"""What building without a shared file system costs per berry, against --shared-fs.

    .venv/bin/python benchmarks/cluster_bench.py                    # make bench-cluster
    .venv/bin/python benchmarks/cluster_bench.py --rounds 3 --synthetic 1

A real Ray cluster on this machine (``ray.cluster_utils.Cluster``: a head with no CPUs and one
worker node) builds the same berries, cold, into fresh dataset folders, alternating the two
modes in one run (A B A B ...): ``ship`` (the default: each berry's files are packed and put
into the object store, its shards come back to the driver) and ``shared`` (--shared-fs: the job
reads the berry folder and writes its shards in place). The berry is the bundled real YCB
strawberry scan imported as ``make straw3d`` imports it (optionally plus synthetic berries), with
the render settings of configs/straw3d.yaml (84 views at 256 px).

Per berry it records the bytes sent (packed asset) and returned (shards, log), the seconds of
each added step (pack on the driver, unpack on the node, pack the outputs on the node, install
on the driver), the job's own seconds (``job_s``: the job process, measured on the node) and the
driver's submit-to-installed seconds (``wall_s``); ``wall_s - job_s`` is everything around the
job (scheduling, moving bytes, packing), the figure whose difference between the modes is the
no-shared-disk overhead. The render itself (``job_s``) varies with the machine's load and is
not part of the comparison. Writes a run file (benchmarks/runfile.py).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

MODES = ("ship", "shared")
STEP_KEYS = ("spec_bytes", "sent_bytes", "returned_bytes", "log_bytes", "pack_s", "unpack_s", "pack_outputs_s", "install_s",
             "wall_s", "job_s")


def make_berries(root: Path, n_synthetic: int) -> Path:
    from straw3d.berries.import_mesh import import_mesh
    from straw3d.berries.synth import synth_berries

    berries = root / "berries"
    import_mesh(REPO / "samples" / "ycb_012_strawberry" / "textured.obj", "ycb_012", berries, ripeness="ripe",
                source="YCB google_16k scan (samples/ycb_012_strawberry)", licence="CC BY 4.0",
                attribution="YCB Object and Model Set, object 012 (Calli et al. 2015), CC BY 4.0")
    if n_synthetic:
        synth_berries(n_synthetic, berries, 0)
    return berries


def build_once(mode: str, address: str, berries: Path, render: dict, seed: int, root: Path) -> dict:
    from straw3d.dataset.manifest import load_manifest
    from straw3d.pipeline.build import build_dataset
    from straw3d.pipeline.config import BuildConfig

    out = Path(tempfile.mkdtemp(prefix=f"bench-{mode}-", dir=root))
    cfg = BuildConfig.from_dict({"seed": seed, "render": render, "build": {
        "berries": str(berries), "out": str(out), "executor": "ray", "address": address, "workers": 1,
        "shared_fs": mode == "shared"}})
    t0 = time.time()
    report = build_dataset(cfg, progress=False)
    wall = time.time() - t0
    if not report.ok:
        raise SystemExit(report.summary())
    shards = {s["name"]: s["sha256"] for s in load_manifest(out)["shards"]}
    shutil.rmtree(out)
    per_berry = {b: {k: j["transfer"].get(k, 0) for k in STEP_KEYS} | {"node": j["node"]}
                 for b, j in report.jobs.items()}
    for d in per_berry.values():
        d["around_job_s"] = d["wall_s"] - d["job_s"]
    return {"mode": mode, "build_wall_s": wall, "stage_seconds": report.stage_seconds, "berries": per_berry,
            "shards": shards}


def summarise(runs: list[dict]) -> dict:
    out = {}
    for mode in MODES:
        rows = [b for r in runs if r["mode"] == mode for b in r["berries"].values()]
        out[mode] = {k: {"median": statistics.median(r[k] for r in rows), "min": min(r[k] for r in rows),
                         "max": max(r[k] for r in rows)}
                     for k in STEP_KEYS + ("around_job_s",)}
        out[mode]["n_berry_jobs"] = len(rows)
    out["added_around_job_s_median"] = out["ship"]["around_job_s"]["median"] - out["shared"]["around_job_s"]["median"]
    first = {r["mode"]: r["shards"] for r in runs}
    out["shards_identical_between_modes"] = all(r["shards"] == first["ship"] for r in runs)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3, help="rounds of (ship, shared) builds (default 3)")
    ap.add_argument("--synthetic", type=int, default=0, help="synthetic berries besides the YCB scan")
    ap.add_argument("--node-cpus", type=int, default=2, help="CPUs of the worker node (Blender uses them all)")
    ap.add_argument("--grid", default="12x7", help="views: theta x phi (default 12x7 = 84, the config's)")
    args = ap.parse_args(argv)

    import ray
    from ray.cluster_utils import Cluster
    from runfile import RunFile, interleaved

    from straw3d.config_file import read_config_file

    rf = RunFile("cluster", threads=args.node_cpus, parameters=vars(args))
    doc = read_config_file(REPO / "configs" / "straw3d.yaml", "the default config")
    render = dict(doc["render"], device="cpu")
    n_theta, n_phi = (int(x) for x in args.grid.split("x"))
    render["theta"] = dict(render["theta"], num=n_theta)
    render["n_phi"] = n_phi
    root = Path(tempfile.mkdtemp(prefix="straw3d-cluster-bench-"))
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "object_store_memory": 200 * 2**20,
                                                            "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=args.node_cpus, object_store_memory=200 * 2**20)
        cluster.wait_for_nodes()
        berries = make_berries(root, args.synthetic)
        runs = []
        for i, mode in enumerate(interleaved(MODES, args.rounds)):
            r = build_once(mode, cluster.address, berries, render, int(doc["seed"]), root)
            r["order"] = i
            runs.append(r)
            b = next(iter(r["berries"].values()))
            print(f"{i + 1}/{2 * args.rounds} {mode:>6}: build {r['build_wall_s']:.1f} s, berry job {b['job_s']:.1f} s, "
                  f"around it {b['around_job_s']:.2f} s, sent {b['sent_bytes'] / 1e6:.2f} MB, "
                  f"returned {b['returned_bytes'] / 1e6:.2f} MB", flush=True)
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()
        shutil.rmtree(root, ignore_errors=True)
    summary = summarise(runs)
    for r in runs:
        r.pop("shards")
    print(f"ship - shared, around the job (median): {summary['added_around_job_s_median']:.2f} s per berry; "
          f"shards identical between modes: {summary['shards_identical_between_modes']}")
    rf.write({"rounds": args.rounds, "order": [r["mode"] for r in runs], "grid": args.grid,
              "render": "configs/straw3d.yaml (device cpu)",
              "berries": sorted(runs[0]["berries"]), "cluster": {"head_cpus": 0, "worker_nodes": 1,
                                                                 "worker_cpus": args.node_cpus},
              "runs": runs, "summary": summary})
    return 0


if __name__ == "__main__":
    sys.exit(main())
