"""The jobs the Blender workers read, and the results they write: one schema, stdlib dataclasses <-> JSON.

Two workers start Blender: the render stage's (:class:`RenderJob`, written by
``straw3d.render.views.render_views``, read by ``blender_scripts/render_views.py``) and the virtual
capture's (:class:`CaptureJob`, ``photogrammetry.rig_capture`` -> ``blender_scripts/capture.py``).
Each side goes through these classes: the writer builds the job object and sends ``to_dict()``
(JSON types only), the worker reads it back with ``from_dict()``. Every camera is a
:class:`straw3d.geometry.camera.PinholeCamera` (OpenCV, docs/conventions.md), turned into Blender's
in the worker by its ``to_blender()``, the one conversion.

A worker's result comes back the same way (:class:`RenderResult`, :class:`CaptureResult`): the
worker builds it and writes ``to_dict()``, the caller reads it with ``from_dict()`` and uses its
attributes. ``from_dict`` refuses a missing or unknown key and names it (``RenderJob.views[3]: unknown keys
['seeed']``): a key one side writes and the other never reads is a bug, not a default. Entries
that only the worker interprets (Cycles settings, materials, a scene's meshes, lighting) stay
plain JSON objects.
"""

from __future__ import annotations

import json
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path

from straw3d.geometry.camera import PinholeCamera


class JobError(ValueError):
    """A worker job that does not match its schema (a bug between writer and worker)."""


def _camera(v, where: str) -> PinholeCamera:
    try:
        return PinholeCamera.from_dict(v)
    except (TypeError, ValueError) as e:
        raise JobError(f"{where}: {e}") from None


def _items(cls):
    """A list of ``cls`` entries: decoded one by one, each named by its index."""
    return lambda v, where: [cls.from_dict(x, f"{where}[{i}]") for i, x in enumerate(v)]


def _encode(v):
    if isinstance(v, (_Schema, PinholeCamera)):
        return v.to_dict()
    if isinstance(v, (list, tuple)):
        return [_encode(x) for x in v]
    return v


@dataclass(frozen=True)
class _Schema:
    """to_dict/from_dict from the dataclass fields; a field's ``metadata["decode"]`` reads a nested entry."""

    def to_dict(self) -> dict:
        return {f.name: _encode(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_dict(cls, d, where: str | None = None):
        where = where or cls.__name__
        if not isinstance(d, dict):
            raise JobError(f"{where}: expected an object, got {type(d).__name__}")
        names = [f.name for f in fields(cls)]
        missing = [f.name for f in fields(cls)
                   if f.default is MISSING and f.default_factory is MISSING and f.name not in d]
        unknown = sorted(set(d) - set(names))
        if missing or unknown:
            raise JobError(f"{where}: missing keys {missing}, unknown keys {unknown}")
        kw = {}
        for f in fields(cls):
            if f.name in d:
                decode = f.metadata.get("decode")
                kw[f.name] = decode(d[f.name], f"{where}.{f.name}") if decode and d[f.name] is not None else d[f.name]
        return cls(**kw)

    @classmethod
    def read(cls, path):
        """The job in the JSON file ``path`` (what a worker gets as its first argument)."""
        return cls.from_dict(json.loads(Path(path).read_text()))


@dataclass(frozen=True)
class RenderView(_Schema):
    """One view of a render job: the camera (a square ``width`` x ``height`` crop), the lighting of
    ``straw3d.render.lighting.draw_lighting``, the Cycles seed, and in a scene the occluders
    (``{"mesh", "kind", "matrix"}``, placed by ``straw3d.render.scene``)."""

    view_index: int
    seed: int
    camera: PinholeCamera = field(metadata={"decode": _camera})
    lighting: dict
    occluders: list = field(default_factory=list)


@dataclass(frozen=True)
class RenderJob(_Schema):
    """Every view of one berry, rendered by one worker process (``blender_scripts/render_views.py``)."""

    mesh_npz: str  # vertices, faces, uv of the render mesh
    texture: str
    out_dir: str
    progress_path: str | None
    device: str
    threads: int
    sensor_width_mm: float
    cycles: dict  # keyword arguments of blender_scripts.scene.configure_cycles
    cycles_overrides: dict
    material: dict
    holdout_faces: list
    probe_points: list  # berry-frame points Blender projects too (a check of the camera conversion)
    views: list = field(metadata={"decode": _items(RenderView)})
    scene: dict | None = None  # straw3d.render.views._scene_job: the occluders' meshes


@dataclass(frozen=True)
class CaptureView(_Schema):
    """One photo of the virtual turntable: its camera (``name``: the photo's file name) and the sun."""

    camera: PinholeCamera = field(metadata={"decode": _camera})
    sun_direction: list


@dataclass(frozen=True)
class CaptureJob(_Schema):
    """A capture session (``blender_scripts/capture.py``); geometry decided in ``photogrammetry.rig_capture``."""

    mesh: dict  # vertices, faces, uv (.npy paths), texture (png)
    picks: list  # {"start", "end", "radius"}, world metres
    views: list = field(metadata={"decode": _items(CaptureView)})
    out_dir: str
    samples: int
    sensor_width_mm: float
    sun: dict
    sky: dict
    device: str
    scene: dict | None = None  # photogrammetry.rig_capture.plan_scene
    props: list = field(default_factory=list)  # textured flat objects (the calibration board)
    material: dict = field(default_factory=dict)  # the berry's roughness/specular (worker defaults)
    pick_rgb: list = field(default_factory=lambda: [0.72, 0.58, 0.40])


# ---- results -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class RenderedView(_Schema):
    """One rendered view: its PNG, seconds, the worker's RSS after it; in a scene the amodal and
    visible mask passes; with probe points their projection by Blender's own camera."""

    view_index: int
    image: str
    seconds: float
    rss_mb: float
    amodal_image: str | None = None
    visible_image: str | None = None
    mask_seconds: float | None = None
    probe_uv: list | None = None


@dataclass(frozen=True)
class RenderResult(_Schema):
    """What ``blender_scripts/render_views.py`` reports: the device it used (``select_device``'s
    record), threads, timings, peak RSS and each view."""

    blender_version: str
    device: dict
    threads: int
    setup_s: float
    total_s: float
    peak_rss_mb: float
    views: list = field(metadata={"decode": _items(RenderedView)})


@dataclass(frozen=True)
class CaptureResult(_Schema):
    """What ``blender_scripts/capture.py`` reports: the rendered PNGs, in the job's view order."""

    files: list
    seconds: float
    device: dict
    blender_version: str
    peak_rss_mb: float
