"""Render one berry's views and annotate them: the render stage's library entry point.

One fresh Blender worker process (``blender_scripts/render_views.py``) renders every view of the
berry; this process reads the images back and computes everything that is geometry in numpy:
the mask (from the film's alpha), the key points (projected with the stored K, R, t), their
visibility (a ray cast against the mesh) and the rest of the annotation of
docs/dataset_format.md.
"""

from __future__ import annotations

import json
import logging
import re
import tempfile
from pathlib import Path

import cv2
import numpy as np

from straw3d.berries.asset import BerryAsset, load_berry
from straw3d.berries.keypoints import KEYPOINT_NAMES
from straw3d.berries.render_mesh import RenderMesh, load_render_mesh
from straw3d.blender_jobs import RenderJob, RenderResult, RenderView
from straw3d.dataset.sample import FORMAT_VERSION, Sample, sample_key
from straw3d.errors import BerryError
from straw3d.processes import BLENDER_DEVICES, BlenderWorkerError, run_blender_script
from straw3d.render.backdrop import backdrop_image
from straw3d.render.config import RenderConfig
from straw3d.render.plan import ViewSpec, plan_views
from straw3d.render.sensor import apply_sensor
from straw3d.render.visibility import keypoint_visibility

log = logging.getLogger(__name__)

WORKER_MODULE = "blender_scripts.render_views"


def render_berry(berry_dir, config: RenderConfig, seed: int, device: str | None = None, view_indices=None,
                 log_path=None, progress=None, info: dict | None = None, probe_points=None) -> list[Sample]:
    """Render and annotate the views of the berry asset in ``berry_dir`` (or a loaded BerryAsset).

    ``seed`` is the dataset seed (each view derives its own, stored in ``meta["seed"]``);
    ``view_indices`` renders a subset of the ``config.n_views`` planned views (same plan, same
    annotations); ``device`` auto|cpu|gpu (None: ``config.device``, default auto);
    ``progress(n_done, n_total)``
    is called as views finish; the worker's output goes to ``log_path``. ``info``, when given, is
    filled with the worker's report (device used, seconds per view, RSS, and Blender's own
    projection of ``probe_points``, see :func:`render_views`).
    Raises InputError for a bad asset and BerryError when rendering fails.
    """
    asset = berry_dir if isinstance(berry_dir, BerryAsset) else load_berry(berry_dir)
    rmesh = load_render_mesh(asset.mesh_path)
    views = plan_views(asset, config, seed, vertices=rmesh.vertices)
    if view_indices is not None:
        wanted = [int(i) for i in view_indices]
        bad = [i for i in wanted if not 0 <= i < len(views)]
        if bad:
            raise ValueError(f"berry {asset.id}: view indices {bad} outside 0..{len(views) - 1}")
        views = [views[i] for i in wanted]
    holdout = asset.calyx_face_indices() if config.mask_calyx else np.zeros(0, dtype=np.int64)
    if holdout.size and (holdout.min() < 0 or holdout.max() >= len(rmesh.faces)):
        raise BerryError(asset.id, f"calyx face indices ({asset.calyx_faces}) reach outside the mesh's "
                                   f"{len(rmesh.faces)} faces: was the mesh re-exported after the labels?")
    device = device or config.device
    if device not in BLENDER_DEVICES:
        raise ValueError(f"device must be one of {BLENDER_DEVICES}, got {device!r}")
    plan = None
    if config.scene.enabled:
        from straw3d.render.scene import plan_scene

        plan = plan_scene(asset, rmesh, views, config, seed)
    rgba, report = render_views(rmesh, views, config, device=device, holdout_faces=holdout,
                                log_path=log_path, progress=progress, berry_id=asset.id,
                                probe_points=probe_points, surface=surface_hints(asset), scene=plan)
    masks = report.pop("scene_masks", None)  # images, not part of the report callers keep
    log.info("berry %s: %d views on %s in %.1f s (%.2f s/view), worker peak RSS %.0f MiB", asset.id,
             len(views), report["device"]["device"], report["total_s"],
             np.mean([v["seconds"] for v in report["views"]]), report["peak_rss_mb"])
    if info is not None:
        info.update(report)
    length = float(np.linalg.norm(asset.tip - asset.top))
    if plan is None:
        return [annotate(asset, rmesh, v, img, config, length) for v, img in zip(views, rgba)]
    from straw3d.render.scene import annotate_scene

    return [annotate_scene(annotate(asset, rmesh, v, img, config, length, masks=rec), asset, rmesh, v, vs, plan,
                           config, length)
            for v, img, rec, vs in zip(views, rgba, masks, plan.views)]


def surface_hints(asset: BerryAsset) -> dict | None:
    """The asset's optional normal map (absolute path), subsurface settings and own roughness and
    specular level, for the worker (principled material only)."""
    m = asset.material
    if not m:
        return None
    out = {}
    if m.get("normal_map"):
        out["normal_map"] = str(asset.root / m["normal_map"])
        out["normal_strength"] = float(m.get("normal_strength", 1.0))
    if m.get("subsurface_weight"):
        out["subsurface"] = {"weight": float(m["subsurface_weight"]),
                             "radius": [float(x) for x in m.get("subsurface_radius", [1.0, 0.35, 0.25])],
                             "scale_m": float(m.get("subsurface_scale_m", 0.002))}
    for key in ("roughness", "specular"):
        if m.get(key) is not None:
            out[key] = float(m[key])
    return out or None


def skin_material(config: RenderConfig, surface: dict | None) -> dict:
    """The worker's material settings of the berry's skin: ``render.material`` and
    ``render.roughness``, overridden for a principled skin by the berry's own roughness and specular
    level (:func:`surface_hints`: berry.yaml ``material``, synth-berries ``--roughness/--specular``);
    without a specular level the worker uses Blender's default, 0.5."""
    material = {"kind": config.material, "roughness": float(config.roughness)}
    if surface and config.material == "principled":
        material.update({k: float(surface[k]) for k in ("roughness", "specular") if k in surface})
    return material


def _reduced_normal_map(path, max_px: int) -> np.ndarray:
    """A normal map (BGR as OpenCV reads it) shrunk like the texture, its vectors renormalised."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise BerryError(Path(path).parent.name, f"normal map {path} is not a readable image")
    h, w = img.shape[:2]
    if not max_px or max(h, w) <= max_px:
        return img
    s = max_px / float(max(h, w))
    small = cv2.resize(img.astype(np.float32) / 127.5 - 1.0, (max(1, round(w * s)), max(1, round(h * s))),
                       interpolation=cv2.INTER_AREA)
    small /= np.maximum(np.linalg.norm(small, axis=-1, keepdims=True), 1e-6)
    return np.clip(np.round((small + 1.0) * 127.5), 0, 255).astype(np.uint8)


def render_views(rmesh: RenderMesh, views: list[ViewSpec], config: RenderConfig, device: str = "auto",
                 holdout_faces=None, log_path=None, progress=None, berry_id: str = "berry",
                 probe_points=None, cycles_overrides: dict | None = None,
                 read_images: bool = True, surface: dict | None = None,
                 scene=None) -> tuple[list[np.ndarray], dict]:
    """Render ``views`` of ``rmesh`` in one worker; (RGBA float32 images with straight alpha, report).

    The lower-level call behind :func:`render_berry`, also used by the benchmark and the tests:
    views may have any ``image_size``. ``probe_points`` (berry frame) are projected by Blender's
    own camera code too (``report["views"][i]["probe_uv"]``) to check the camera conversion.
    ``cycles_overrides`` sets further ``scene.cycles`` properties by name (benchmark variants);
    ``read_images=False`` skips reading the images back (memory benchmarks over many views).
    ``surface``: :func:`surface_hints` of the asset (normal map, subsurface), principled only.
    ``scene``: a :class:`straw3d.render.scene.ScenePlan` for ``views`` (occluders rendered with the
    berry); then ``report["scene_masks"][i]`` holds view i's ``amodal`` and ``visible`` masks
    (uint8 0/255) from the worker's two alpha passes.
    """
    if not views:
        return [], {"device": {"device": "none"}, "total_s": 0.0, "peak_rss_mb": 0.0, "views": []}
    with tempfile.TemporaryDirectory(prefix=f"straw3d-render-{berry_id}-") as tmp:
        tmp = Path(tmp)
        np.savez(tmp / "mesh.npz", vertices=rmesh.vertices, faces=rmesh.faces, uv=rmesh.uv)
        texture = tmp / "texture.png"
        cv2.imwrite(str(texture), cv2.cvtColor(rmesh.texture_reduced(config.texture_max_px), cv2.COLOR_RGB2BGR))
        material = skin_material(config, surface)
        if surface and config.material == "principled":
            if surface.get("normal_map"):
                cv2.imwrite(str(tmp / "normal.png"), _reduced_normal_map(surface["normal_map"], config.texture_max_px))
                material.update(normal_map=str(tmp / "normal.png"), normal_strength=surface["normal_strength"])
            if surface.get("subsurface"):
                material["subsurface"] = surface["subsurface"]
        progress_path = tmp / "progress.json"
        job = RenderJob(
            mesh_npz=str(tmp / "mesh.npz"),
            texture=str(texture),
            out_dir=str(tmp / "out"),
            progress_path=str(progress_path),
            device=device,
            threads=int(config.threads),
            sensor_width_mm=float(config.camera.sensor_width_mm),
            cycles={
                "samples": config.samples, "adaptive": config.adaptive,
                "adaptive_threshold": config.adaptive_threshold, "denoise": config.denoise,
                "denoiser": config.denoiser, "denoise_prefilter": config.denoise_prefilter,
                "denoise_quality": config.denoise_quality, "max_bounces": config.max_bounces,
                "diffuse_bounces": config.diffuse_bounces, "glossy_bounces": config.glossy_bounces,
            },
            cycles_overrides=dict(cycles_overrides or {}),
            material=material,
            holdout_faces=[int(i) for i in (holdout_faces if holdout_faces is not None else [])],
            probe_points=[list(map(float, p)) for p in probe_points] if probe_points is not None else [],
            views=[RenderView(view_index=v.view_index, seed=v.seed, camera=v.camera, lighting=v.lighting,
                              occluders=[o.to_job() for o in scene.views[i].occluders] if scene is not None else [])
                   for i, v in enumerate(views)],
            scene=_scene_job(scene, tmp, config) if scene is not None else None,
        )
        poll = None
        if progress is not None:
            last = [-1]

            def poll():
                try:
                    done = json.loads(progress_path.read_text())["done"]
                except (OSError, ValueError, KeyError):
                    return
                if done != last[0]:
                    last[0] = done
                    progress(done, len(views))

        try:
            report = run_blender_script(WORKER_MODULE, job.to_dict(), timeout_s=config.worker_timeout_s,
                                        threads=config.threads or None, log_path=log_path, poll=poll)
        except BlenderWorkerError as e:
            # Lead with the worker's own exception line (e.g. "RuntimeError: ... no GPU"), then the log.
            errors = [ln for ln in str(e).splitlines() if re.match(r"^\w+(Error|Exception): ", ln)]
            raise BerryError(berry_id, f"rendering failed: {errors[-1] if errors else 'see log'}\n{e}") from e
        result = RenderResult.from_dict(report, "the render worker's result")
        images = [read_rgba(v.image) for v in result.views] if read_images else []
        report = result.to_dict()
        if scene is not None and read_images:
            report["scene_masks"] = [{"amodal": alpha_mask(read_rgba(v.amodal_image)),
                                      "visible": alpha_mask(read_rgba(v.visible_image))} for v in result.views]
    return images, report


def _scene_job(scene, tmp: Path, config: RenderConfig) -> dict:
    """Write the scene's meshes and textures beside the job; the job's ``scene`` entry."""
    d = tmp / "scene"
    d.mkdir()
    textures = {}
    for key, img in scene.textures.items():
        textures[key] = str(d / f"{key}.png")
        cv2.imwrite(textures[key], cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    meshes = {}
    for name, m in scene.meshes.items():
        path = d / f"{name}.npz"
        np.savez(path, vertices=m.vertices, faces=m.faces, uv=m.uv)
        if isinstance(m.texture, str):
            tex = textures[m.texture]
        else:
            tex = str(d / f"{name}.png")
            cv2.imwrite(tex, cv2.cvtColor(m.texture, cv2.COLOR_RGB2BGR))
        meshes[name] = {"npz": str(path), "texture": tex, "kind": m.kind}
    return {"meshes": meshes, "mask_samples": int(config.scene.mask_samples),
            "occluder_lighting": bool(config.scene.occluder_lighting)}


def alpha_mask(rgba: np.ndarray) -> np.ndarray:
    """uint8 mask, 255 where the film's alpha is >= 0.5 (the one mask rule of the render stage)."""
    return np.where(rgba[..., 3] >= 0.5, 255, 0).astype(np.uint8)


def read_rgba(path) -> np.ndarray:
    """A Blender RGBA PNG as float32 (H, W, 4) in [0, 1]; Blender writes PNG with straight alpha."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 3 or img.shape[2] != 4:
        raise BlenderWorkerError(f"worker output {path} is not an RGBA image")
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    return cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA).astype(np.float32) / scale


def composite(rgba: np.ndarray, background) -> tuple[np.ndarray, np.ndarray]:
    """(rgb uint8 over the background, mask uint8 with 255 = fruit: alpha >= 0.5). ``background``:
    an [r, g, b] colour, or a uint8 (H, W, 3) picture (``render.backdrop``)."""
    a = rgba[..., 3:4]
    bg8 = np.asarray(background, dtype=np.uint8)
    bg = bg8.astype(np.float32) / 255.0
    rgb = rgba[..., :3] * a + bg * (1.0 - a)
    rgb8 = np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)
    mask = alpha_mask(rgba)
    # Masked means masked: every pixel outside the mask is exactly the background, so no
    # anti-aliased fringe (or a sepal edge bleeding past a held-out calyx) leaks into training.
    rgb8[mask == 0] = bg8 if bg8.ndim == 1 else bg8[mask == 0]
    return rgb8, mask


def annotate(asset: BerryAsset, rmesh: RenderMesh, view: ViewSpec, rgba: np.ndarray, config: RenderConfig,
             length_m: float | None = None, masks: dict | None = None) -> Sample:
    """The Sample of one rendered view: image, mask and the full json annotation.

    With ``view.sensor`` (``render.sensor``) the composited picture goes through the camera of
    :mod:`straw3d.render.sensor`; the mask and key points do not.
    ``masks`` (a scene view): the worker's ``amodal`` and ``visible`` masks; the sample's mask is
    then the visible one and ``amodal`` is kept (the occlusion labels are added by
    :func:`straw3d.render.scene.annotate_scene`)."""
    c = view.camera
    size = c.width
    if rgba.shape[:2] != (size, size):
        raise BerryError(asset.id, f"view {view.view_index}: rendered {rgba.shape[1]}x{rgba.shape[0]}, "
                                   f"expected {size}x{size}")
    background = view.background if view.background is not None else [int(x) for x in config.background]
    behind = background if view.backdrop is None else backdrop_image(view.backdrop, size, config.backdrop.folder)
    rgb, mask = composite(rgba, behind)
    if view.sensor is not None:  # render.sensor: the camera's blur, noise, JPEG ... on the picture only
        rgb = apply_sensor(rgb, view.sensor)
    amodal = None
    if masks is not None:
        # rgb keeps the occluders (everything the film covers); the mask is the berry's visible part.
        mask, amodal = masks["visible"], masks["amodal"]
    kp3 = np.stack([asset.keypoints_3d[k] for k in KEYPOINT_NAMES])
    uv, _ = c.project(kp3)
    if length_m is None:
        length_m = float(np.linalg.norm(asset.tip - asset.top))
    vis = keypoint_visibility(kp3, c.R, c.t, rmesh.vertices, rmesh.faces,
                              tolerance_m=config.visibility_tolerance * length_m)
    inside = (uv >= -0.5).all(axis=1) & (uv <= size - 0.5).all(axis=1)
    meta = {
        "format_version": FORMAT_VERSION,
        "berry_id": asset.id,
        "view_index": int(view.view_index),
        "image_size": [int(size), int(size)],
        "K": c.K.tolist(),
        "R_obj2cam": c.R.tolist(),
        "t_obj2cam": c.t.tolist(),
        "keypoints": {name: [float(uv[i, 0]), float(uv[i, 1]), int(bool(vis[i] and inside[i]))]
                      for i, name in enumerate(KEYPOINT_NAMES)},
        "angles_deg": view.angles_deg,
        "direction_cam": [float(x) for x in view.direction_cam],
        "seed": int(view.seed),
        "lighting": view.lighting,
        "calyx_masked": bool(config.mask_calyx and asset.calyx_faces),
        "background": [int(x) for x in background],
    }
    if view.view is not None:  # a plan that may reach the calyx side (render.views, theta below 0)
        meta["view"] = dict(view.view)
    if view.crop_jitter is not None:  # render.crop_jitter
        meta["crop_jitter"] = dict(view.crop_jitter)
    if view.sensor is not None:  # render.sensor
        meta["sensor"] = dict(view.sensor)
    if view.backdrop is not None:  # render.backdrop
        meta["backdrop"] = dict(view.backdrop)
    depth = None
    if config.write_depth:
        from straw3d.render.raster import depth_map

        depth = depth_map(c.K, c.R, c.t, rmesh.vertices, rmesh.faces, size)
        depth[mask == 0] = 0.0
    return Sample(key=sample_key(asset.id, view.view_index), rgb=rgb, mask=mask, meta=meta, depth=depth,
                  amodal=amodal)
