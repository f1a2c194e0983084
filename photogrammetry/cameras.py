"""Calibrated photo cameras shared by every photogrammetry step (OpenCV convention, metres).

A :class:`Camera` is :class:`straw3d.geometry.camera.PinholeCamera`, the one camera type; this
module reads and writes them. It maps a world point X to the camera frame as ``R @ X + t`` and to
pixels as ``K @ X_cam / z`` (docs/conventions.md, "Camera frame"): x right, y down, z forward,
pixel centres at integer coordinates. "World" is whatever frame the cameras were estimated in: the
berry frame for ground truth, an arbitrary SfM frame (no scale) before :mod:`photogrammetry.scale`
and :mod:`photogrammetry.align`.

Files: ``ground_truth/cameras.json`` (written by the virtual rig) and ``cameras.json`` from SfM
share one format::

    {"format_version": 1, "convention": "opencv", "units": "m",
     "cameras": [{"name": "photo_000.jpg", "width": W, "height": H,
                  "K": [[...], [...], [...]], "R": [[...], ...], "t": [x, y, z]}, ...]}
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from straw3d import atomic
from straw3d.errors import InputError
from straw3d.geometry.camera import PinholeCamera

FORMAT_VERSION = 1


# The photogrammetry cameras are the one camera type; ``Camera`` is its name here.
Camera = PinholeCamera


def _camera_from_dict(d, path: Path, i: int) -> Camera:
    try:
        if not isinstance(d, dict) or "name" not in d:
            raise ValueError("no name")
        cam = Camera.from_dict(d)
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(path, f"camera {i} is malformed ({e}); expected name, width, height, K 3x3, "
                         f"R 3x3, t 3", field=f"cameras[{i}]") from None
    if not (np.all(np.isfinite(cam.K)) and np.all(np.isfinite(cam.R)) and np.all(np.isfinite(cam.t))):
        raise InputError(path, "non-finite K, R or t", field=f"cameras[{i}]")
    if abs(np.linalg.det(cam.R) - 1.0) > 1e-4:
        raise InputError(path, f"R is not a rotation (det {np.linalg.det(cam.R):.4f})", field=f"cameras[{i}].R")
    return cam


def save_cameras_json(path, cams: list[Camera], extra: dict | None = None) -> None:
    """Write cameras atomically in the format above; ``extra`` adds top-level fields."""
    doc = {"format_version": FORMAT_VERSION, "convention": "opencv", "units": "m"}
    doc.update(extra or {})
    doc["cameras"] = [c.to_dict() for c in cams]
    atomic.write_json(path, doc)


def load_cameras_json(path) -> list[Camera]:
    """Read a cameras.json written by :func:`save_cameras_json`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "cameras file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(path, f"not valid JSON: {e}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cameras"), list):
        raise InputError(path, "expected an object with a 'cameras' list", field="cameras")
    if doc.get("convention", "opencv") != "opencv":
        raise InputError(path, f"expected convention 'opencv', got {doc.get('convention')!r}", field="convention")
    return [_camera_from_dict(d, path, i) for i, d in enumerate(doc["cameras"])]


def load_middlebury(par_txt, image_size: tuple[int, int] | None = None) -> list[Camera]:
    """Cameras of a Middlebury multi-view set (``*_par.txt``: ``name k11..k33 r11..r33 t1 t2 t3``).

    The projection is ``K [R | t]`` with the image origin top-left (Seitz et al. 2006), which is
    our convention. The file does not give the image size: it is read from the first image next
    to the file unless ``image_size`` (W, H) is given.
    """
    path = Path(par_txt)
    try:
        lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    except FileNotFoundError:
        raise InputError(path, "Middlebury camera file not found") from None
    if not lines:
        raise InputError(path, "empty file")
    try:
        n = int(lines[0][0])
    except ValueError:
        raise InputError(path, "first line must be the number of images") from None
    rows = lines[1:]
    if len(rows) != n:
        raise InputError(path, f"header says {n} images, found {len(rows)} lines")
    if image_size is None:
        image_size = _image_size(path.parent / rows[0][0])
    cams = []
    for i, row in enumerate(rows):
        if len(row) != 22:
            raise InputError(path, f"line {i + 2}: expected name + 21 numbers, got {len(row)} fields")
        v = np.array([float(x) for x in row[1:]])
        cams.append(Camera(K=v[:9], R=v[9:18], t=v[18:21], width=image_size[0], height=image_size[1], name=row[0]))
    return cams


def _image_size(image_path: Path) -> tuple[int, int]:
    from PIL import Image

    try:
        with Image.open(image_path) as im:
            return im.size
    except (FileNotFoundError, OSError) as e:
        raise InputError(image_path, f"cannot read the image to get its size ({e})") from None
