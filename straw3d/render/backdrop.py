"""What lies behind a rendered berry (``render.backdrop``, issue 22): a picture per view, composited
under the render's alpha instead of the flat ``background`` colour.

Real greenhouse crops have a blurred grey-green greenhouse behind the berry, leaves, and almost
always a neighbouring berry touching it; a flat colour teaches a model that anything not uniform
is berry. Two kinds (:class:`~straw3d.render.config.BackdropConfig`):

* ``procedural`` (:func:`procedural_backdrop`): drawn in numpy/OpenCV from one seed -- a
  low-frequency base of greens, greys and browns, leaf shapes (serration-free ellipses with a
  midrib, shaded across), stems, and red neighbouring berries whose centres lie at the crop's edge
  so that they touch the berry in the middle; then a Gaussian blur (depth of field). Nothing in it
  is measured from any photo: the colour families are generic (green foliage, grey plastic or sky,
  brown substrate, red fruit), wide on purpose.
* ``photos`` (:func:`photo_backdrop`): a square window of one of the user's background photos
  (``render.backdrop.folder``), mirrored or not, grown to the crop and blurred. Never the photos a
  model is scored on.

:func:`draw_backdrop` makes a view's record (the sample's ``backdrop``) from the view seed's own
stream ``derive_seed(view_seed, "backdrop")``, every value drawn in a fixed order whether or not
its range is degenerate; :func:`backdrop_image` rebuilds the picture from that record alone.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from straw3d import seeds
from straw3d.errors import InputError
from straw3d.render.config import BackdropConfig

STREAM = "backdrop"
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")
FIELD = "render.backdrop.folder"

# Colour families of the procedural backdrop, OpenCV HSV (H 0..179, S and V 0..255): (H, S, V)
# ranges and the weight of each family in the base layer. Generic on purpose (not fitted to photos).
_FOLIAGE = ((28, 50), (60, 200), (40, 170))
_GREY = ((0, 179), (0, 40), (70, 230))
_BROWN = ((8, 22), (60, 150), (40, 140))
_FRUIT = ((0, 7), (150, 240), (90, 210))
_BASE_FAMILIES = ((_FOLIAGE, 0.6), (_GREY, 0.3), (_BROWN, 0.1))


def photo_files(folder) -> list[Path]:
    """The background photos of ``folder`` (sorted names); InputError when there are none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "render.backdrop.mode is photos but the folder does not exist", field=FIELD)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES and p.is_file())
    if not files:
        raise InputError(folder, f"no {'/'.join(PHOTO_SUFFIXES)} photo in the backdrop folder; put background "
                                 "photos there or set render.backdrop.mode: procedural", field=FIELD)
    return files


def _uniform(rng, lo_hi) -> float:
    return float(rng.uniform(float(lo_hi[0]), float(lo_hi[1])))


def _integer(rng, lo_hi) -> int:
    return int(rng.integers(int(lo_hi[0]), int(lo_hi[1]), endpoint=True))


def draw_backdrop(config: BackdropConfig, view_seed: int, photos: list[Path] | None = None) -> dict | None:
    """One view's ``backdrop`` record (None when ``mode`` is ``none``): kind, blur and, per kind,
    the picture's seed and counts (procedural) or the photo's name, window and mirroring (photos).
    ``photos``: :func:`photo_files` of the folder (read once per berry, not per view)."""
    if config.mode == "none":
        return None
    rng = seeds.rng(view_seed, STREAM)
    blur = _uniform(rng, config.blur_px)
    seed = int(rng.integers(0, 2**31 - 1))
    leaves, stems, berries = (_integer(rng, r) for r in (config.leaves, config.stems, config.berries))
    scale = _uniform(rng, config.photo_scale)
    pick, u, v = float(rng.uniform()), float(rng.uniform()), float(rng.uniform())
    mirror = bool(rng.uniform() < 0.5)
    if config.mode == "procedural":
        return {"kind": "procedural", "seed": seed, "blur_px": blur, "leaves": leaves, "stems": stems,
                "berries": berries}
    files = photos if photos is not None else photo_files(config.folder)
    name = files[min(int(pick * len(files)), len(files) - 1)].name
    return {"kind": "photo", "file": name, "scale": scale, "position": [u, v], "mirror": mirror, "blur_px": blur}


def _hsv(rng, family) -> tuple[int, int, int]:
    return tuple(int(rng.integers(lo, hi, endpoint=True)) for lo, hi in family)


def _to_rgb(hsv_img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(hsv_img, cv2.COLOR_HSV2RGB)


def _shade(img: np.ndarray, region: np.ndarray, colour_rgb, rng, size: int, radial: bool = False) -> None:
    """Fill ``region`` (bool) of ``img`` with ``colour_rgb`` times a lighting ramp: linear across
    the canvas in a random direction, or radial around the region's centre (a round fruit)."""
    ys, xs = np.nonzero(region)
    if len(xs) == 0:
        return
    if radial:
        cx, cy = xs.mean(), ys.mean()
        r = np.hypot(xs - cx - 0.2 * (xs.max() - xs.min()) * rng.uniform(-1, 1),
                     ys - cy - 0.2 * (ys.max() - ys.min()) * rng.uniform(-1, 1))
        ramp = 1.15 - 0.55 * r / max(float(r.max()), 1.0)
    else:
        a = rng.uniform(0, 2 * np.pi)
        d = (xs * np.cos(a) + ys * np.sin(a)) / size
        ramp = 0.75 + 0.5 * (d - d.min()) / max(float(np.ptp(d)), 1e-6)
    img[ys, xs] = np.clip(np.asarray(colour_rgb, np.float32)[None, :] * ramp[:, None], 0, 255)


def procedural_backdrop(record: dict, size: int) -> np.ndarray:
    """The procedural backdrop of ``record`` (:func:`draw_backdrop`) as uint8 RGB (size, size, 3)."""
    rng = np.random.default_rng(int(record["seed"]))
    # Base: a 4 x 4 grid of colours from the families, grown smoothly to the crop.
    grid = np.zeros((4, 4, 3), np.uint8)
    weights = np.array([w for _, w in _BASE_FAMILIES])
    for i in range(4):
        for j in range(4):
            fam = _BASE_FAMILIES[int(rng.choice(len(weights), p=weights / weights.sum()))][0]
            grid[i, j] = _hsv(rng, fam)
    img = cv2.resize(_to_rgb(grid), (size, size), interpolation=cv2.INTER_CUBIC).astype(np.float32)
    canvas = np.zeros((size, size), np.uint8)
    for _ in range(int(record["leaves"])):  # leaves: ellipses with a midrib, anywhere (also half outside)
        cx, cy = (rng.uniform(-0.2, 1.2, size=2) * size).astype(int)
        ax = int(rng.uniform(0.15, 0.6) * size)
        ay = int(ax * rng.uniform(0.35, 0.7))
        ang = float(rng.uniform(0, 180))
        canvas[:] = 0
        cv2.ellipse(canvas, (int(cx), int(cy)), (ax, max(ay, 1)), ang, 0, 360, 255, -1)
        colour = _to_rgb(np.array([[_hsv(rng, _FOLIAGE)]], np.uint8))[0, 0]
        _shade(img, canvas > 0, colour, rng, size)
        rib = np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang))]) * ax
        cv2.line(img, (int(cx - rib[0]), int(cy - rib[1])), (int(cx + rib[0]), int(cy + rib[1])),
                 [float(c) * 0.8 for c in colour], max(1, size // 128))
    for _ in range(int(record["stems"])):  # stems: thick gently curved polylines
        p0 = rng.uniform(0, 1, size=2) * size
        d = rng.normal(size=2)
        d /= max(np.linalg.norm(d), 1e-9)
        bend = rng.normal(size=2) * 0.15 * size
        t = np.linspace(0, 1, 12)[:, None]
        pts = p0 + d * t * size * rng.uniform(0.4, 1.2) + bend * np.sin(np.pi * t)
        colour = _to_rgb(np.array([[_hsv(rng, _FOLIAGE)]], np.uint8))[0, 0]
        cv2.polylines(img, [pts.astype(np.int32)], False, [float(c) for c in colour],
                      max(1, int(rng.uniform(0.01, 0.03) * size)))
    for _ in range(int(record["berries"])):  # neighbours: red fruit centred on the crop's edge
        a = rng.uniform(0, 2 * np.pi)
        reach = rng.uniform(0.45, 0.7) * size
        cx, cy = size / 2 + reach * np.cos(a), size / 2 + reach * np.sin(a)
        ax = int(rng.uniform(0.2, 0.4) * size)
        ay = int(ax * rng.uniform(0.7, 1.0))
        canvas[:] = 0
        cv2.ellipse(canvas, (int(cx), int(cy)), (ax, max(ay, 1)), float(rng.uniform(0, 180)), 0, 360, 255, -1)
        colour = _to_rgb(np.array([[_hsv(rng, _FRUIT)]], np.uint8))[0, 0]
        _shade(img, canvas > 0, colour, rng, size, radial=True)
    out = np.clip(np.round(img), 0, 255).astype(np.uint8)
    blur = float(record["blur_px"])
    if blur > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur, borderType=cv2.BORDER_REFLECT)
    return out


def photo_backdrop(record: dict, size: int, folder) -> np.ndarray:
    """The photo backdrop of ``record``: its window of ``folder/record["file"]``, grown to ``size``."""
    path = Path(folder) / record["file"]
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(path, "background photo is not a readable image", field=FIELD)
    h, w = bgr.shape[:2]
    side = max(2, int(round(float(record["scale"]) * min(h, w))))
    u, v = record["position"]
    x0, y0 = int(round(u * (w - side))), int(round(v * (h - side)))
    win = cv2.cvtColor(bgr[y0:y0 + side, x0:x0 + side], cv2.COLOR_BGR2RGB)
    if record["mirror"]:
        win = win[:, ::-1]
    out = cv2.resize(np.ascontiguousarray(win), (size, size),
                     interpolation=cv2.INTER_AREA if side > size else cv2.INTER_LINEAR)
    blur = float(record["blur_px"])
    if blur > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur, borderType=cv2.BORDER_REFLECT)
    return out


def backdrop_image(record: dict, size: int, folder=None) -> np.ndarray:
    """The picture of a ``backdrop`` record, uint8 RGB (size, size, 3)."""
    if record["kind"] == "procedural":
        return procedural_backdrop(record, size)
    return photo_backdrop(record, size, folder)
