"""Metric scale for an SfM reconstruction, which has none (pure numpy).

Sources, chosen with ``--scale`` (or ``--board``) and written into ``berry.yaml`` (``photogrammetry.scale``):

* ``camera_distance=D`` (default ``camera_distance=0.30``, the paper's rig): the median distance
  from the camera centres to the berry's centre is D metres. As good as D is known: the tripod
  is set up by hand, so expect a few per cent.
* ``berry_length=L``: the top-tip length, measured with callipers, is L metres (best).
* ``factor=F``: metres per SfM unit, when the user has another reference.
* from a calibration board (``add-berry --board``, :mod:`photogrammetry.board`): the method
  "board", the factor fitted by aligning the SfM cameras to the board's poses; not a ``--scale``.

The scale is a single factor applied to the cameras and the mesh about the world origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from photogrammetry.cameras import Camera
from straw3d.errors import InputError

DEFAULT_CAMERA_DISTANCE_M = 0.30
METHODS = ("camera_distance", "berry_length", "factor")


@dataclass(frozen=True)
class ScaleSpec:
    method: str
    value: float

    def to_dict(self) -> dict:
        if self.method in ("factor", "board"):
            return {"method": self.method, "value": float(self.value)}
        return {"method": self.method, "value_m": float(self.value)}


def parse_scale(text: str | None) -> ScaleSpec:
    """``camera_distance=0.30`` | ``berry_length=0.042`` | ``factor=0.01`` | a bare number (= berry_length)."""
    if text is None or text == "":
        return ScaleSpec("camera_distance", DEFAULT_CAMERA_DISTANCE_M)
    key, sep, val = str(text).partition("=")
    if not sep:
        key, val = "berry_length", key
    key = key.strip()
    if key not in METHODS:
        raise InputError(None, f"unknown scale reference {key!r}: use one of {', '.join(m + '=VALUE' for m in METHODS)}",
                         field="scale")
    try:
        v = float(val)
    except ValueError:
        raise InputError(None, f"expected a number after '{key}=', got {val!r}", field="scale") from None
    if not np.isfinite(v) or v <= 0:
        raise InputError(None, f"{key} must be positive, got {v}", field="scale")
    if key in ("camera_distance", "berry_length") and v > 5.0:
        raise InputError(None, f"{key}={v} m is implausible: lengths are in metres (0.30, not 300)", field="scale")
    return ScaleSpec(key, v)


def object_centre(points: np.ndarray) -> np.ndarray:
    """Robust centre of the berry's sparse points: the per-axis median."""
    pts = np.asarray(points, float).reshape(-1, 3)
    if len(pts) == 0:
        raise ValueError("no points to find the berry's centre from")
    return np.median(pts, axis=0)


def factor_from_camera_distance(cams: list[Camera], centre: np.ndarray, distance_m: float) -> float:
    d = np.linalg.norm(np.array([c.centre for c in cams]) - np.asarray(centre)[None], axis=1)
    return float(distance_m / np.median(d))


def scale_cameras(cams: list[Camera], factor: float, origin=None) -> list[Camera]:
    """Cameras of the world scaled by ``factor`` about ``origin`` (then moved so origin -> 0)."""
    o = np.zeros(3) if origin is None else np.asarray(origin, float)
    out = []
    for c in cams:
        C = (c.centre - o) * factor
        out.append(Camera(K=c.K, R=c.R, t=-c.R @ C, width=c.width, height=c.height, name=c.name))
    return out
