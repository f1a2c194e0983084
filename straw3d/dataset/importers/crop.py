"""The square crop of one annotated berry: window, resampling, key point and mask transform.

Pure numpy/OpenCV, no I/O. Coordinates (docs/conventions.md): key points are in pixel-centre
coordinates (the centre of the top-left pixel is (0, 0)); boxes and polygons arrive in corner
coordinates (pixel ``i`` spans ``[i, i + 1]``), as COCO, LabelMe and YOLO store them.

The crop is the render stage's: a square around the berry's extent with ``margin`` of the side
free on each side (``render.crop_margin``), resampled to ``out`` pixels. The window is snapped to
whole photo pixels so that OpenCV's resize (which maps pixel centres as
``src = (dst + 0.5) * side / out - 0.5``) is exactly the recorded affine::

    u_crop = (u_photo + 0.5 - x0) * out / side - 0.5        (pixel-centre coordinates)

i.e. ``[u_crop, v_crop, 1] = A @ [u_photo, v_photo, 1]``; for any photo intrinsics K,
``K_crop = A @ K``. A window reaching past the photo's edge is padded with the background colour
and says so (``padded``, ``pad_px``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class CropWindow:
    """Photo pixels ``[x0, x0 + side) x [y0, y0 + side)`` resampled to ``out`` x ``out``."""

    x0: int
    y0: int
    side: int
    out: int

    @property
    def scale(self) -> float:
        return self.out / float(self.side)

    def affine(self) -> np.ndarray:
        """3x3 ``A``: photo pixel-centre coordinates -> crop pixel-centre coordinates."""
        s = self.scale
        return np.array([[s, 0.0, s * (0.5 - self.x0) - 0.5],
                         [0.0, s, s * (0.5 - self.y0) - 0.5],
                         [0.0, 0.0, 1.0]])

    def to_crop(self, uv) -> np.ndarray:
        """(N, 2) photo pixel-centre points -> crop pixel-centre points."""
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        return (uv + 0.5 - [self.x0, self.y0]) * self.scale - 0.5

    def corners_to_crop(self, xy) -> np.ndarray:
        """(N, 2) photo corner-coordinate points -> crop corner coordinates."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        return (xy - [self.x0, self.y0]) * self.scale

    def padding(self, width: int, height: int) -> list[int]:
        """[left, top, right, bottom] photo pixels of the window outside a width x height photo."""
        return [max(0, -self.x0), max(0, -self.y0), max(0, self.x0 + self.side - width),
                max(0, self.y0 + self.side - height)]


def square_window(extent, margin: float, out: int) -> CropWindow:
    """The render stage's square crop (``straw3d.geometry.camera.square_crop_box``) around
    ``extent = (x0, y0, x1, y1)`` in corner coordinates, snapped to whole pixels.

    The side is ``max(w, h) * (1 + 2 margin)`` rounded to an integer (at least 2 px) and the
    window is centred on the extent to the nearest pixel, so the berry sits within half a photo
    pixel of the centre.
    """
    x0, y0, x1, y1 = (float(v) for v in extent)
    side = max(2, int(round(max(x1 - x0, y1 - y0) * (1.0 + 2.0 * margin))))
    left = int(round((x0 + x1) / 2.0 - side / 2.0))
    top = int(round((y0 + y1) / 2.0 - side / 2.0))
    return CropWindow(left, top, side, int(out))


def _window_pixels(img: np.ndarray, win: CropWindow, fill) -> np.ndarray:
    """The window's photo pixels (side x side), padded with ``fill`` outside the photo."""
    h, w = img.shape[:2]
    l, t, r, b = win.padding(w, h)
    sub = img[max(0, win.y0):min(h, win.y0 + win.side), max(0, win.x0):min(w, win.x0 + win.side)]
    if l or t or r or b:
        sub = cv2.copyMakeBorder(np.ascontiguousarray(sub), t, b, l, r, cv2.BORDER_CONSTANT, value=fill)
    return sub


def resize_square(img: np.ndarray, out: int) -> np.ndarray:
    """A square image resampled to ``out`` x ``out``, as every crop is: area average when
    shrinking, bilinear when growing (also the render's ``render.sensor`` window, so a rendered
    crop is resampled exactly as an imported one)."""
    # INTER_AREA averages when shrinking (no aliasing of photo detail); both it and INTER_LINEAR
    # follow the pixel-centre mapping of the module docstring.
    interp = cv2.INTER_AREA if img.shape[0] > out else cv2.INTER_LINEAR
    return cv2.resize(img, (out, out), interpolation=interp)


def cut_rgb(photo_rgb: np.ndarray, win: CropWindow, fill) -> np.ndarray:
    """(out, out, 3) uint8 crop of an RGB photo; outside the photo: ``fill``."""
    fill = tuple(int(c) for c in fill)
    return resize_square(_window_pixels(photo_rgb, win, fill), win.out)


def rasterise(win: CropWindow, polygons=(), holes=(), mask=None, box=None) -> np.ndarray:
    """The berry's fruit mask in the window at photo resolution (side x side, bool).

    ``polygons``/``holes``: (N, 2) corner-coordinate outlines filled / cut out (a calyx).
    ``mask``: a full-photo bool mask (an RLE or a mask file), restricted to ``box`` (corner
    coordinates) when given so that a neighbouring berry in the margin is not counted.
    Polygons are filled with OpenCV's rule (pixels whose centres are inside or on the outline),
    to 1/256 px: a COCO polygon through boundary pixel centres gives back exactly those pixels.
    """
    shift = 8
    canvas = np.zeros((win.side, win.side), np.uint8)

    def fill(polys, value):
        pts = [np.round((np.asarray(p, float) - 0.5 - [win.x0, win.y0]) * (1 << shift)).astype(np.int32)
               for p in polys if len(p) >= 3]
        if pts:
            cv2.fillPoly(canvas, pts, value, lineType=cv2.LINE_8, shift=shift)

    if mask is not None:
        m = _window_pixels(np.asarray(mask, np.uint8), win, 0)
        if box is not None:
            keep = np.zeros_like(m)
            bx0, by0, bx1, by1 = box
            # Pixels whose centres lie inside the box (corner coordinates).
            c0, r0 = int(np.ceil(bx0 - 0.5)) - win.x0, int(np.ceil(by0 - 0.5)) - win.y0
            c1, r1 = int(np.floor(bx1 - 0.5)) - win.x0, int(np.floor(by1 - 0.5)) - win.y0
            keep[max(0, r0):max(0, r1 + 1), max(0, c0):max(0, c1 + 1)] = 1
            m = m * keep
        canvas[m > 0] = 1
    fill(polygons, 1)
    fill(holes, 0)
    return canvas.astype(bool)


def resample_mask(window_mask: np.ndarray, out: int) -> np.ndarray:
    """(out, out) uint8 0/255: a crop pixel is fruit when at least half of it is."""
    return np.where(resize_square(window_mask.astype(np.float32), out) >= 0.5, 255, 0).astype(np.uint8)
