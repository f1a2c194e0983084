"""Blender worker: render a list of views of one berry mesh to RGBA PNGs.

Run as ``python -m blender_scripts.render_views JOB.json RESULT.json`` (through
``straw3d.processes.run_blender_script``). The job is a ``straw3d.blender_jobs.RenderJob`` written
by ``straw3d.render.views``: the mesh as numpy arrays (so face order is the asset's), a texture
PNG, Cycles settings, and per view the camera (a ``PinholeCamera``, OpenCV) and lighting. One
process renders every view, with persistent data, so the scene and its BVH are built once.
"""

import bpy  # noqa: I001  (first: bpy must load before anything bundling another Embree)

import json
import os
import sys
import time
from pathlib import Path

import mathutils
import numpy as np

from blender_scripts import scene as sc
from straw3d.blender_jobs import RenderedView, RenderJob, RenderResult


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj))
    os.replace(tmp, path)


class SceneObjects:
    """The occluders of a scene job (render.scene): meshes loaded once, objects placed per view
    (straw3d.render.scene made them and their poses; nothing is drawn at random here).

    A mesh may appear several times in one view (two neighbours from the same asset): the k-th use
    gets the k-th object sharing that mesh. Objects not used by a view are hidden from render.
    """

    def __init__(self, scene, job: dict):  # RenderJob.scene
        self.scene, self.job = scene, job
        self.data, self.objects, self.used = {}, {}, []
        self.materials = {}
        self.lighting = bool(job.get("occluder_lighting", True))

    def _mesh(self, name: str):
        if name not in self.data:
            m = self.job["meshes"][name]
            arrays = np.load(m["npz"], allow_pickle=False)
            obj = sc.mesh_object(name, arrays["vertices"], arrays["faces"], arrays["uv"])
            tex = m["texture"]
            if tex not in self.materials:
                self.materials[tex] = sc.texture_material(f"occluder_{len(self.materials)}", tex, "principled", 0.5)
            obj.data.materials.append(self.materials[tex])
            self.scene.collection.objects.unlink(obj)  # its data only: objects are made per use
            self.data[name] = obj.data
        return self.data[name]

    def _object(self, name: str, k: int):
        key = (name, k)
        if key not in self.objects:
            obj = bpy.data.objects.new(f"{name}.{k}", self._mesh(name))
            self.scene.collection.objects.link(obj)
            if not self.lighting:
                # Seen by camera rays only: no shadow or bounce light on the berry, so the pixels
                # that change when it is added are exactly those it covers.
                obj.visible_shadow = obj.visible_diffuse = obj.visible_glossy = False
                obj.visible_transmission = obj.visible_volume_scatter = False
            self.objects[key] = obj
        return self.objects[key]

    def show(self, occluders: list) -> None:
        for obj in self.objects.values():
            obj.hide_render = True
        counts, self.used = {}, []
        for o in occluders:
            k = counts.get(o["mesh"], 0)
            counts[o["mesh"]] = k + 1
            obj = self._object(o["mesh"], k)
            obj.matrix_world = mathutils.Matrix([list(map(float, row)) for row in o["matrix"]])
            obj.hide_render = False
            obj.is_holdout = False
            self.used.append(obj)

    def mask_passes(self, stem: Path) -> dict:
        """Two alpha-only renders of the current view: ``amodal`` (occluders invisible to camera rays)
        and ``visible`` (occluders as holdouts: they cut the berry but add no alpha of their own).
        Ray visibility, not hide_render: hiding objects re-syncs the scene (measured 3.8-4.5 s vs.
        2.5-3.0 s for the two passes at 16 samples, loaded 2-core machine)."""
        c = self.scene.cycles
        saved = {k: getattr(c, k) for k in ("samples", "use_denoising", "use_adaptive_sampling", "max_bounces")}
        c.samples, c.use_denoising, c.use_adaptive_sampling, c.max_bounces = \
            int(self.job.get("mask_samples", 4)), False, False, 0
        out = {}
        try:
            for obj in self.used:
                obj.visible_camera = False
            out["amodal_image"] = str(stem) + "_amodal.png"
            sc.render_to(self.scene, out["amodal_image"])
            for obj in self.used:
                obj.visible_camera, obj.is_holdout = True, True
            out["visible_image"] = str(stem) + "_visible.png"
            sc.render_to(self.scene, out["visible_image"])
        finally:
            for obj in self.used:
                obj.visible_camera, obj.is_holdout = True, False
            for k, v in saved.items():
                setattr(c, k, v)
        return out


def main(job_path: str, result_path: str) -> None:
    t_start = time.perf_counter()
    job = RenderJob.read(job_path)
    out_dir = Path(job.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    progress = Path(job.progress_path) if job.progress_path else None

    scene = sc.reset_scene("CYCLES")
    threads = int(job.threads or os.environ.get("STRAW3D_BLENDER_THREADS") or 0)
    first = job.views[0].camera
    sc.configure_cycles(scene, width=first.width, height=first.height, threads=threads,
                        overrides=job.cycles_overrides, **job.cycles)
    device = sc.select_device(scene, job.device)
    print(f"straw3d render_views: device {device}", flush=True)
    sc.set_png_output(scene, "16")

    arrays = np.load(job.mesh_npz, allow_pickle=False)
    berry = sc.mesh_object("berry", arrays["vertices"], arrays["faces"], arrays["uv"])
    mat = job.material
    berry.data.materials.append(sc.texture_material("fruit", job.texture, mat["kind"], mat["roughness"],
                                                    specular=mat.get("specular", 0.5),
                                                    normal_map=mat.get("normal_map"),
                                                    normal_strength=mat.get("normal_strength", 1.0),
                                                    subsurface=mat.get("subsurface")))
    calyx = np.asarray(job.holdout_faces, dtype=np.int64)
    if calyx.size:
        berry.data.materials.append(sc.holdout_material("calyx_holdout"))
        sc.set_face_materials(berry, calyx, 1)

    light = sc.OutdoorLight(scene)
    sc.apply_overrides(scene, job.cycles_overrides)  # again, now that the world exists
    cam = sc.camera_object(scene)
    probe = job.probe_points
    setup_s = time.perf_counter() - t_start

    scene_objs = SceneObjects(scene, job.scene) if job.scene else None

    results = []
    for n, view in enumerate(job.views):
        sc.set_camera(scene, cam, view.camera.to_blender(sensor_width_mm=float(job.sensor_width_mm)))
        L = view.lighting
        light.set(L["sun_direction_obj"], L["sun_strength"], L["sun_color_rgb"], L["sun_angle_deg"],
                  L["sky_color_rgb"], L["sky_strength"])
        # Noise pattern from the view's seed: the same job renders the same pixels.
        scene.cycles.seed = int(view.seed) & 0x7FFFFFFF
        path = out_dir / f"view_{int(view.view_index):04d}.png"
        t0 = time.perf_counter()
        if scene_objs is not None:
            scene_objs.show(view.occluders)
        sc.render_to(scene, path)
        rec = {"view_index": int(view.view_index), "image": str(path)}
        if scene_objs is not None:
            t1 = time.perf_counter()
            rec.update(scene_objs.mask_passes(out_dir / f"view_{int(view.view_index):04d}"))
            rec["mask_seconds"] = time.perf_counter() - t1
        dt = time.perf_counter() - t0
        rec.update(seconds=dt, rss_mb=sc.rss_mb())
        if probe:
            rec["probe_uv"] = sc.project_points_bpy(scene, cam, probe)
        results.append(RenderedView(**rec))
        if progress is not None:
            _write_json(progress, {"done": n + 1, "total": len(job.views)})

    _write_json(Path(result_path), RenderResult(
        blender_version=bpy.app.version_string, device=device, threads=scene.render.threads, setup_s=setup_s,
        total_s=time.perf_counter() - t_start, peak_rss_mb=sc.peak_rss_mb(), views=results).to_dict())


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
