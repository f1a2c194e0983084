"""The field config's levers, one off at a time, on the real greenhouse photos (issue 22, item 3).

For each lever the rendered set is made with ``straw3d render BERRIES --config CONFIG --set
COMMON... LEVER...`` (the lever's settings turned back to the plain config's; ``field`` is the
config itself) and scored by ``benchmarks/synthetic_to_real.py`` with the same seeds, fold, preset
and epochs: the ablation table of BENCHMARKS.md. Beside it the render cost per view of
``configs/straw3d.yaml`` and the field config, measured interleaved (A B A B ...) on the same
berry and views (``--cost-views`` views, ``--cost-rounds`` rounds, Blender start-up included once
per round and berry as in a build).

    .venv/bin/python benchmarks/field_ablation.py --berries FIELD_BERRIES [--plain-berries V2_BERRIES]
        --real IMPORTED [--config configs/straw3d-field.yaml] [--set render.views.count=24 ...]
        [--levers field no_backdrop ...] [--seeds 0 1 2] [--train-set KEY=VALUE ...]
        [--cost-views 12] [--cost-rounds 2] [--out build/ablation] [--results-dir benchmarks/results/runs]

``plain_berries`` (the berry lever) needs ``--plain-berries``: the same number of version-2 berries
made without ``--look field``. Rendered sets and trained runs already under ``--out`` are reused
(a set whose manifest records the same command; synthetic_to_real resumes its runs). Each lever's
synthetic_to_real run file goes to ``--out/<lever>/runs``; this script's run file
(``field_ablation-<UTC time>.json``) collects their pooled figures, the per-seed medians and the
realism statistics, with the sub-run files' names. The real crops are a test set only: the levers
were chosen before any was scored, and the table says how many settings were tried (every lever
run is in the file).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from runfile import RunFile, interleaved  # noqa: E402

PY = sys.executable
# name -> (what the row is, --set values that turn the lever off, which berries)
LEVERS = {
    "field": ("the field config (every lever on)", [], "field"),
    "views_grid": ("paper's theta grid (0..90 deg, 6 x 4 = 24 views) instead of field views",
                   ["render.views.mode=grid", "render.theta.num=6", "render.n_phi=4"], "field"),
    "calyx_masked": ("calyx masked, as the paper's crops", ["render.mask_calyx=true"], "field"),
    "no_scene": ("no scene: no peduncle, leaf or neighbour berry", ["render.scene.enabled=false"], "field"),
    "no_neighbours": ("no neighbour berries (peduncle and leaves kept)", ["render.scene.neighbours.count=[0, 0]"],
                      "field"),
    "no_backdrop": ("no backdrop: the flat black background", ["render.backdrop.mode=none"], "field"),
    "no_sensor": ("no camera post-process (sharp 256 px render)", ["render.sensor.enabled=false"], "field"),
    "no_sharpen": ("no in-camera sharpening (the rest of the sensor kept)", ["render.sensor.sharpen=[0.0, 0.0]"],
                   "field"),
    "no_crop_jitter": ("exact crop boxes", ["render.crop_jitter.enabled=false"], "field"),
    "plain_berries": ("version-2 berries without --look field (v2's own ripeness, shapes, seeds, gloss)", [], "plain"),
}
METRICS = ("e_top", "e_tip", "e_phi")
REALISM_KEYS = ("top_visible_rate", "sharpness", "sharpness_berry", "aspect", "length_px", "box_fill", "berry_L",
                "berry_a", "berry_b", "berry_saturation", "background_L", "background_L_std", "background_a",
                "background_b", "background_saturation")


def run(cmd: list[str], log: Path) -> float:
    """Run ``cmd`` with its output appended to ``log``; its wall seconds (raises on failure)."""
    t = time.perf_counter()
    with open(log, "a") as f:
        f.write("$ " + shlex.join(cmd) + "\n")
        f.flush()
        r = subprocess.run(cmd, cwd=REPO, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode:
        raise SystemExit(f"failed ({r.returncode}): {shlex.join(cmd)}; see {log}")
    return time.perf_counter() - t


def render_cmd(berries: Path, config: Path, sets: list[str], out: Path, extra=()) -> list[str]:
    cmd = [PY, "-m", "straw3d", "render", str(berries), "--config", str(config), "--out", str(out), "--overwrite",
           *extra]
    return cmd + (["--set", *sets] if sets else [])


def same_render(data: Path, berries: Path, config: Path, sets: list[str]) -> bool:
    """Whether ``data`` holds a finished render of the berries in ``berries`` with ``config`` and
    ``sets``: its manifest's render settings and berry ids are those (wherever it was made from)."""
    m = data / "manifest.json"
    if not m.is_file():
        return False
    from straw3d.berries.asset import find_berries
    from straw3d.config_file import apply_sets, read_config_file
    from straw3d.render.config import RenderConfig

    made = json.loads(m.read_text())
    doc = apply_sets(read_config_file(config, "a Straw3D config"), sets)
    want = RenderConfig.from_dict(doc.get("render") or {}).to_dict()
    ids = sorted(d.name for d in find_berries(berries))
    return made["config"].get("render") == want and sorted(b["id"] for b in made["berries"]) == ids


def newest(folder: Path, prefix: str) -> Path:
    files = sorted(folder.glob(f"{prefix}-*.json"))
    if not files:
        raise SystemExit(f"no {prefix} run file in {folder}")
    return files[-1]


def summary(run_file: Path) -> dict:
    """What the ablation table needs from one synthetic_to_real run file."""
    doc = json.loads(run_file.read_text())
    res = doc["figures"]["results"][0]

    def med(b):
        return None if not b else {k: b.get(k) for k in ("median", "lo", "hi")}

    pooled = {name: {m: med(v.get(m)) for m in METRICS} | {"n_crops": v.get("n_crops"), "n_seeds": v.get("n_seeds")}
              for name, v in res["pooled"].items()}
    per_seed = [{"seed": s["seed"], "train_s": s["synthetic_run"]["train_s"],
                 **{name: {m: med(f.get(m)) for m in METRICS} for name, f in s["figures"].items()}}
                for s in res["per_seed"]]
    rz = res["realism"]
    pick = lambda d: {k: (d[k]["median"] if isinstance(d.get(k), dict) else d.get(k)) for k in REALISM_KEYS}  # noqa: E731
    return {"run_file": str(run_file), "wall_s": doc["figures"]["wall_s"], "commit": doc["commit"],
            "synthetic_train_views": res["synthetic_train_views"], "synthetic_test_berries": res["synthetic_test_berries"],
            "pooled": pooled, "per_seed": per_seed,
            "realism": {"real": pick(rz["real"]), "rendered_as_real": pick(rz["rendered"]),
                        "rendered_mask": pick(rz["rendered_mask"]),
                        "lab_intersection": {c: rz["lab_distance"][c]["intersection"] for c in rz["lab_distance"]}}}


def render_cost(berry: Path, configs: dict[str, Path], common: dict[str, list[str]], views: int, rounds: int,
                out: Path, log: Path) -> dict:
    """Seconds per view of each config on ``berry``, rendered interleaved in ``rounds`` rounds."""
    picks = ",".join(str(i) for i in range(views))
    times = {name: [] for name in configs}
    for name in interleaved(list(configs), rounds):
        with tempfile.TemporaryDirectory(dir=out) as tmp:
            cmd = render_cmd(berry, configs[name], common[name], Path(tmp) / "d", extra=["--views", picks])
            times[name].append(run(cmd, log) / views)
    return {name: {"s_per_view": v, "median_s_per_view": sorted(v)[len(v) // 2]} for name, v in times.items()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--berries", type=Path, required=True, help="field-look berries (synth-berries --look field ...)")
    p.add_argument("--plain-berries", type=Path, default=None, help="version-2 berries without --look field")
    p.add_argument("--real", type=Path, required=True, help="imported real crops (straw3d import-annotations)")
    p.add_argument("--config", type=Path, default=REPO / "configs" / "straw3d-field.yaml")
    p.add_argument("--plain-config", type=Path, default=REPO / "configs" / "straw3d.yaml",
                   help="today's default config, for the render cost beside the field config's")
    p.add_argument("--set", nargs="*", default=["render.views.count=24"], metavar="SECTION.KEY=VALUE",
                   help="settings for every lever's render (default: 24 field views a berry)")
    p.add_argument("--levers", nargs="+", default=list(LEVERS), choices=list(LEVERS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--train-set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="preset overrides for every training (default none: the preset's own epochs)")
    p.add_argument("--preset", default="cpu-small")
    p.add_argument("--cost-views", type=int, default=12, help="views per render-cost measurement (0: none)")
    p.add_argument("--cost-rounds", type=int, default=2)
    p.add_argument("--cost-berry", type=Path, default=None, help="berry for the render cost (default: the first "
                   "of --berries)")
    p.add_argument("--out", type=Path, default=REPO / "build" / "ablation")
    p.add_argument("--results-dir", type=Path, default=REPO / "benchmarks" / "results" / "runs")
    args = p.parse_args(argv)
    if "plain_berries" in args.levers and args.plain_berries is None:
        p.error("the plain_berries lever needs --plain-berries DIR (or leave it out of --levers)")
    for path, what in ((args.berries, "--berries"), (args.real, "--real"), (args.config, "--config")):
        if not path.exists():
            p.error(f"{what} {path} does not exist")

    rf = RunFile("field_ablation", parameters=vars(args))
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "field_ablation.log"
    t0 = time.perf_counter()
    rows = {}
    for name in args.levers:
        what, sets, berries = LEVERS[name]
        bdir = args.berries if berries == "field" else args.plain_berries
        lever_dir = args.out / name
        lever_dir.mkdir(parents=True, exist_ok=True)
        data = lever_dir / "data"
        cmd = render_cmd(bdir, args.config, [*args.set, *sets], data)
        render_s = None
        if same_render(data, bdir, args.config, [*args.set, *sets]):
            print(f"{name}: reusing {data}", flush=True)
        else:
            print(f"{name}: rendering {data}", flush=True)
            render_s = run(cmd, log)
        n_views = json.loads((data / "manifest.json").read_text())["n_samples"]
        s2r = [PY, str(REPO / "benchmarks" / "synthetic_to_real.py"), "--synthetic", str(data), "--real", str(args.real),
               "--seeds", *map(str, args.seeds), "--preset", args.preset, "--out", str(lever_dir / "s2r"),
               "--results-dir", str(lever_dir / "runs")] + (["--set", *args.train_set] if args.train_set else [])
        print(f"{name}: synthetic -> real", flush=True)
        run(s2r, log)
        rows[name] = {"what": what, "sets": sets, "berries": str(bdir), "render_command": shlex.join(cmd),
                      "render_wall_s": render_s, "n_views": n_views,
                      **summary(newest(lever_dir / "runs", "synthetic_to_real"))}
        p_ = rows[name]["pooled"].get("synthetic_to_real", {})
        print(f"{name}: " + ", ".join(f"{m} {p_.get(m, {}).get('median')}" for m in METRICS), flush=True)
    cost = None
    if args.cost_views:
        berry = args.cost_berry or sorted(d for d in args.berries.iterdir() if (d / "berry.yaml").is_file())[0]
        cost = {"berry": str(berry), "views": args.cost_views, "rounds": args.cost_rounds,
                **render_cost(berry, {"plain": args.plain_config, "field": args.config},
                              {"plain": [], "field": list(args.set)}, args.cost_views, args.cost_rounds, args.out, log)}
        cost["field_over_plain"] = cost["field"]["median_s_per_view"] / cost["plain"]["median_s_per_view"]
        print(f"render cost: {cost['field_over_plain']:.2f}x the plain config's per view", flush=True)
    path = rf.write({"wall_s": time.perf_counter() - t0, "n_settings_tried": len(rows), "levers": rows,
                     "render_cost": cost}, out_dir=args.results_dir)
    print(f"run file {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
