"""Render a virtual turntable capture session: RGBA PNGs of a berry on two picks, one per camera.

Run as ``python -m blender_scripts.capture JOB.json RESULT.json`` (through
``straw3d.processes.run_blender_script``); ``photogrammetry.rig_capture`` writes the job and turns
the PNGs into photos (background, sensor noise, JPEG, EXIF). Everything geometric (cameras, picks,
sun directions) is decided there in numpy; this script only builds and renders the scene.

Job: a ``straw3d.blender_jobs.CaptureJob``: the mesh (``vertices``, ``faces``, ``uv`` .npy paths,
``texture`` png), the picks, per photo its camera (a ``PinholeCamera`` named for the photo) and
sun direction, samples, sun and sky; ``props`` (``[{"name", "vertices", "faces", "uv", "texture",
"roughness"}]``): textured flat objects (the calibration board) fixed to the berry's frame; optional
``scene`` (``photogrammetry.rig_capture.plan_scene``): a textured table, a turntable disc, boxes and a
backdrop wall around the berry, rendered opaque instead of on a transparent film and denoised
(OpenImageDenoise): at 10 samples the light bounced off the boxes and the wall is grain, and
SIFT spends its features on grain.
"""

import bpy  # noqa: I001  (first import: see blender_scripts/scene.py)

import json
import os
import sys
import time
from pathlib import Path

import mathutils
import numpy as np

from blender_scripts import scene as sc
from straw3d.blender_jobs import CaptureJob, CaptureResult


def _pick(name: str, start, end, radius: float, material):
    """A thin cylinder from ``start`` to ``end`` (world, metres)."""
    a, b = np.asarray(start, float), np.asarray(end, float)
    d = b - a
    bpy.ops.mesh.primitive_cylinder_add(vertices=16, radius=float(radius), depth=float(np.linalg.norm(d)),
                                        location=[float(x) for x in (a + b) / 2.0])
    obj = bpy.context.active_object
    obj.name = name
    obj.rotation_mode = "QUATERNION"
    obj.rotation_quaternion = mathutils.Vector([float(x) for x in d]).normalized().to_track_quat("Z", "Y")
    obj.data.materials.append(material)
    return obj


def _box(name: str, centre, size, yaw_deg: float, material):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=[float(x) for x in centre])
    obj = bpy.context.active_object
    obj.name = name
    obj.scale = [float(x) for x in size]
    obj.rotation_euler = (0.0, 0.0, float(np.deg2rad(yaw_deg)))
    obj.data.materials.append(material)
    return obj


def _material(name: str, spec: dict):
    return sc.procedural_material(name, spec["pattern"], spec["rgb_a"], spec["rgb_b"], spec["scale"],
                                  seed=spec.get("seed", 0.0), roughness=spec.get("roughness", 0.6))


def build_scene(spec: dict) -> None:
    """The table, turntable, boxes and backdrop of ``photogrammetry.rig_capture.plan_scene``."""
    t = spec["table"]
    bpy.ops.mesh.primitive_plane_add(size=float(t["size"]), location=(float(t["centre"][0]), float(t["centre"][1]),
                                                                      float(t["z"])))
    table = bpy.context.active_object
    table.name = "table"
    table.data.materials.append(_material("table", t["material"]))
    tt = spec.get("turntable")
    if tt:
        bpy.ops.mesh.primitive_cylinder_add(vertices=64, radius=float(tt["radius"]), depth=float(tt["height"]),
                                            location=(float(tt["centre"][0]), float(tt["centre"][1]),
                                                      float(tt["z_top"]) - float(tt["height"]) / 2.0))
        disc = bpy.context.active_object
        disc.name = "turntable"
        disc.data.materials.append(_material("turntable", tt["material"]))
    for i, b in enumerate(spec.get("boxes", [])):
        _box(f"box_{i}", b["centre"], b["size"], b["yaw_deg"], _material(f"box_{i}", b["material"]))
    w = spec.get("backdrop")
    if w:
        bpy.ops.mesh.primitive_cylinder_add(vertices=96, radius=float(w["radius"]), depth=float(w["height"]),
                                            end_fill_type="NOTHING",
                                            location=(float(w["centre"][0]), float(w["centre"][1]),
                                                      float(w["z"]) + float(w["height"]) / 2.0))
        wall = bpy.context.active_object
        wall.name = "backdrop"
        wall.data.materials.append(_material("backdrop", w["material"]))


def main(job_path: str, result_path: str) -> None:
    job = CaptureJob.read(job_path)
    views = job.views
    scene = sc.reset_scene("CYCLES")
    threads = int(os.environ.get("STRAW3D_BLENDER_THREADS", "0") or 0)
    sc.configure_cycles(scene, width=views[0].camera.width, height=views[0].camera.height,
                        samples=int(job.samples), adaptive=True, adaptive_threshold=0.02, denoise=bool(job.scene),
                        threads=threads, transparent=not job.scene)
    device = sc.select_device(scene, job.device)
    sc.set_png_output(scene, "8")

    m = job.mesh
    mat = job.material
    berry = sc.mesh_object("berry", np.load(m["vertices"]), np.load(m["faces"]), uv=np.load(m["uv"]))
    berry.data.materials.append(sc.texture_material("berry", m["texture"], kind="principled",
                                                    roughness=float(mat.get("roughness", 0.45)),
                                                    specular=float(mat.get("specular", 0.5))))
    wood = sc.flat_material("pick", job.pick_rgb, roughness=0.7)
    for i, p in enumerate(job.picks):
        _pick(f"pick_{i}", p["start"], p["end"], p["radius"], wood)

    if job.scene:
        build_scene(job.scene)
    for p in job.props:
        obj = sc.mesh_object(p["name"], np.array(p["vertices"]), np.array(p["faces"]), uv=np.array(p["uv"]),
                             smooth=False)
        obj.data.materials.append(sc.texture_material(p["name"], p["texture"], kind="principled",
                                                      roughness=float(p.get("roughness", 0.8)), specular=0.3))

    light = sc.OutdoorLight(scene)
    cam = sc.camera_object(scene)
    sun, sky = job.sun, job.sky
    out_dir = Path(job.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files, t0 = [], time.perf_counter()
    for v in views:
        sc.set_camera(scene, cam, v.camera.to_blender(sensor_width_mm=float(job.sensor_width_mm)))
        light.set(v.sun_direction, sun["strength"], sun["color"], sun["angle_deg"], sky["color"], sky["strength"])
        path = out_dir / (Path(v.camera.name).stem + ".png")
        sc.render_to(scene, str(path))
        files.append(str(path))
    result = CaptureResult(files=files, seconds=time.perf_counter() - t0, device=device,
                           blender_version=bpy.app.version_string, peak_rss_mb=sc.peak_rss_mb())
    Path(result_path).write_text(json.dumps(result.to_dict()))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
