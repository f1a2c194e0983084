"""The one job schema of the Blender workers (``straw3d.blender_jobs``): JSON round trips and keys
refused by name.

Mutants rejected (tried once each, reverted): ``_Schema.from_dict`` ignoring unknown keys (the
misspelt ``seeed`` passes); ``RenderView.camera`` without its decoder (the camera comes back a
dict, not a PinholeCamera); ``straw3d/blender_jobs.py`` left out of the render code hash
(``pipeline.fingerprint._CODE_DIRS``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from straw3d.blender_jobs import CaptureJob, CaptureView, JobError, RenderJob, RenderView
from straw3d.geometry.camera import PinholeCamera, intrinsics
from straw3d.pipeline import fingerprint


def _camera(name=None, size=(64, 64)) -> PinholeCamera:
    return PinholeCamera(intrinsics(80.0, 31.5, 31.5), np.eye(3), [0.0, 0.0, 0.3], *size, name)


def _render_job() -> RenderJob:
    views = [RenderView(view_index=i, seed=100 + i, camera=_camera(), lighting={"sun_strength": 3.0},
                        occluders=[{"mesh": "leaf_0", "kind": "leaf", "matrix": np.eye(4).tolist()}] if i else [])
             for i in range(2)]
    return RenderJob(mesh_npz="/tmp/m.npz", texture="/tmp/t.png", out_dir="/tmp/out", progress_path=None,
                     device="cpu", threads=1, sensor_width_mm=36.0, cycles={"samples": 2}, cycles_overrides={},
                     material={"kind": "principled", "roughness": 0.4}, holdout_faces=[3, 4],
                     probe_points=[[0.0, 0.0, 0.0]], views=views)


def test_render_job_round_trips_through_json():
    job = _render_job()
    d = json.loads(json.dumps(job.to_dict()))
    assert d["views"][0]["camera"] == _camera().to_dict() and d["scene"] is None
    back = RenderJob.from_dict(d)
    assert isinstance(back.views[1], RenderView) and isinstance(back.views[1].camera, PinholeCamera)
    assert back.views[1].occluders == job.views[1].occluders and back.views[0].occluders == []
    assert back.to_dict() == job.to_dict()


def test_capture_job_round_trips_with_the_photo_names():
    job = CaptureJob(mesh={"vertices": "v.npy"}, picks=[], out_dir="/tmp/r", samples=8, sensor_width_mm=17.3,
                     sun={}, sky={}, device="cpu",
                     views=[CaptureView(camera=_camera("photo_000.jpg", (80, 60)), sun_direction=[0.0, 0.0, 1.0])])
    back = CaptureJob.from_dict(json.loads(json.dumps(job.to_dict())))
    cam = back.views[0].camera
    assert (cam.name, cam.width, cam.height) == ("photo_000.jpg", 80, 60)
    assert back.props == [] and back.pick_rgb == [0.72, 0.58, 0.40]  # the worker's defaults, written once
    assert back.to_dict() == job.to_dict()


def test_unknown_and_missing_keys_are_refused_by_name():
    d = _render_job().to_dict()
    d["views"][1]["seeed"] = 7
    with pytest.raises(JobError, match=r"RenderJob\.views\[1\]: missing keys \[\], unknown keys \['seeed'\]"):
        RenderJob.from_dict(d)
    d = _render_job().to_dict()
    del d["sensor_width_mm"]
    with pytest.raises(JobError, match=r"RenderJob: missing keys \['sensor_width_mm'\]"):
        RenderJob.from_dict(d)
    d = _render_job().to_dict()
    d["views"][0]["camera"]["f"] = 80.0
    with pytest.raises(JobError, match=r"RenderJob\.views\[0\]\.camera: .*unknown keys \['f'\]"):
        RenderJob.from_dict(d)


def test_a_worker_result_is_read_by_its_schema():
    """The render worker's result is typed like its job (straw3d.blender_jobs.RenderResult): a key
    the worker writes and the reader does not know, or one missing, is named."""
    from straw3d.blender_jobs import RenderedView, RenderResult

    res = RenderResult(blender_version="5.0", device={"device": "CPU"}, threads=2, setup_s=0.1, total_s=1.0,
                       peak_rss_mb=400.0, views=[RenderedView(view_index=3, image="v.png", seconds=0.5, rss_mb=1.0)])
    back = RenderResult.from_dict(json.loads(json.dumps(res.to_dict())))
    assert back == res and back.views[0].image == "v.png" and back.views[0].probe_uv is None
    d = res.to_dict()
    d["views"][0]["imag"] = "x"
    with pytest.raises(JobError, match=r"RenderResult\.views\[0\]: missing keys \[\], unknown keys \['imag'\]"):
        RenderResult.from_dict(d)


def test_what_the_workers_import_is_in_the_render_code_hash():
    """A change to the job schema (or anything else a worker imports) re-renders every berry."""
    from test_layers import ROOT, imported_files

    seen, todo = set(), sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "blender_scripts").glob("*.py"))
    while todo:
        rel = todo.pop()
        if rel not in seen:
            seen.add(rel)
            todo += [target for _, _, target in imported_files(ROOT / rel)]
    covered = [rel for rel in seen if any(rel == d or rel.startswith(d + "/") for d in fingerprint._CODE_DIRS)]
    assert "straw3d/blender_jobs.py" in seen and sorted(seen) == sorted(covered)
