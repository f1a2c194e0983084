"""How often the top is visible: the default theta grid vs field views of a hanging berry (issue 22).

    .venv/bin/python benchmarks/field_views_bench.py [--views 2000] [--seed 20240501]

Plans (numpy only, no render) the views of the sample berry (the YCB scan, imported on the fly as
`make straw3d` imports it) with the default render config and with field views
(``render.views.mode: field``) over several elevation ranges, and labels the top and tip as the
render stage does: the visible flag of a sample without a scene (a ray cast against the fruit,
``visibility_tolerance``) and, with the berry's stem (``scene.peduncle``), the status of
``straw3d.render.scene.keypoint_status``. Real greenhouse crops show the top in 100 %. Figures go
to benchmarks/results/runs/field_views-<time>.json (benchmarks/runfile.py); docs/render.md quotes them.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from runfile import RunFile  # noqa: E402

YCB = REPO / "samples" / "ycb_012_strawberry" / "textured.obj"
STEM = {"enabled": True, "peduncle": {"enabled": True}}


def rates(asset, rmesh, overrides: dict, seed: int, stem: bool) -> dict:
    """Top and tip visible fractions (visible flag: seen and inside the crop) of one plan."""
    from straw3d.render import scene as sc
    from straw3d.render.config import RenderConfig
    from straw3d.render.plan import plan_views
    from straw3d.render.visibility import keypoint_visibility

    cfg = RenderConfig.from_dict({**overrides, **({"scene": STEM} if stem else {})})
    length = float(np.linalg.norm(asset.tip - asset.top))
    tol = cfg.visibility_tolerance * length
    kp = np.stack([asset.top, asset.tip])
    geo = []
    if stem:
        ped = sc.peduncle(seed, asset.id, asset.top, cfg).mesh
        geo = [("peduncle", ped.vertices, ped.faces)]
    vis, theta, by = [], [], {}
    for v in plan_views(asset, cfg, seed, vertices=rmesh.vertices):
        uv, _ = v.camera.project(kp)
        inside = (uv >= -0.5).all(1) & (uv <= v.camera.width - 0.5).all(1)
        if stem:
            st = sc.keypoint_status(kp, v.camera.R, v.camera.t, rmesh.vertices, rmesh.faces, tol, geo)
            seen = np.array([s[0] == "visible" for s in st])
            by[str(st[0][1])] = by.get(str(st[0][1]), 0) + 1
        else:
            seen = keypoint_visibility(kp, v.camera.R, v.camera.t, rmesh.vertices, rmesh.faces, tol)
        vis.append(seen & inside)
        theta.append(v.theta_deg)
    vis, theta = np.array(vis), np.array(theta)
    out = {"n": len(theta), "n_top_visible": int(vis[:, 0].sum()), "top_visible": float(vis[:, 0].mean()),
           "tip_visible": float(vis[:, 1].mean()), "end_on_fraction": float((np.abs(theta) >= 60).mean()),
           "theta_range": [float(theta.min()), float(theta.max())]}
    if stem:
        out["top_occluded_by"] = by
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=2000, help="field views per elevation range (besides 84)")
    ap.add_argument("--seed", type=int, default=20240501, help="dataset seed (configs/straw3d.yaml's)")
    args = ap.parse_args(argv)
    rf = RunFile("field_views", threads=1, parameters=vars(args))

    from straw3d.berries.import_mesh import import_mesh
    from straw3d.berries.render_mesh import load_render_mesh

    field = lambda lo, hi, n: {"views": {"mode": "field", "count": n, "elevation_deg": [lo, hi]}}  # noqa: E731
    plans = {"default grid": {}, "field -30..30 (84 views)": field(-30.0, 30.0, 84),
             "field -30..30": field(-30.0, 30.0, args.views), "field 0..30 (above)": field(0.0, 30.0, args.views),
             "field 10..30 (above)": field(10.0, 30.0, args.views),
             "field -30..0 (below)": field(-30.0, 0.0, args.views),
             "grid -90..90 (13 x 7)": {"theta": {"start": -90.0, "stop": 90.0, "num": 13}}}
    with_stem = ("default grid", "field -30..30 (84 views)", "field -30..30", "grid -90..90 (13 x 7)")
    figures = {"real_greenhouse_top_visible": 1.0, "no_scene": {}, "with_stem": {}}
    with tempfile.TemporaryDirectory() as tmp:
        asset = import_mesh(YCB, "ycb_012", Path(tmp), source="YCB", licence="CC BY 4.0", attribution="YCB",
                            ripeness="ripe")
        rmesh = load_render_mesh(asset.mesh_path)
        for name, overrides in plans.items():
            figures["no_scene"][name] = rates(asset, rmesh, overrides, args.seed, stem=False)
            print(name, figures["no_scene"][name], flush=True)
        for name in with_stem:
            figures["with_stem"][name] = rates(asset, rmesh, plans[name], args.seed, stem=True)
            print("with stem:", name, figures["with_stem"][name], flush=True)
    print(rf.write(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
