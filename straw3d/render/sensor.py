"""The camera after the render (``render.sensor``, issue 22): a seeded per-view post-process of the
composited RGB crop, so that a rendered crop looks like one cut from a greenhouse photo.

Real greenhouse crops come from 58-115 photo-pixel windows (median 89) grown to 256 px by
``straw3d import-annotations``; they are far softer than a 256 px render (median variance of the
Laplacian 11 against 303; with the default ``render.sensor`` 9.9: docs/render.md, "Sensor and
detector crops"). Per view, in this order:

1. **window**: the crop is shrunk to ``window_px`` x ``window_px`` (area average: the photo's own,
   coarser pixels); everything below happens at that resolution, in photo pixels;
2. **defocus**: a Gaussian of ``defocus_sigma_px``; **motion blur**: a line kernel of
   ``motion_length_px`` at ``motion_angle_deg`` (from the image's +u axis towards +v);
3. **exposure**: ``exposure_gain`` times per-channel ``white_balance`` gains, then ``out = in **
   gamma`` on 0..1 values;
4. **sensor noise**: Gaussian with standard deviation ``sqrt(noise_std^2 + shot_noise^2 * x)``
   (8-bit levels; ``x`` the 0..1 value: read noise plus Poisson-like shot noise, ``shot_noise`` the
   standard deviation at white), drawn from ``noise_seed``; rounded to 8 bits;
5. **sharpening**: ``x + sharpen * (x - G1(x))`` (an unsharp mask of radius 1 photo px, as
   cameras sharpen before writing; 0 = none, the default);
6. **JPEG** at ``jpeg_quality`` (OpenCV's libjpeg, 4:2:0), as a camera writes the photo;
7. the window grown back to the crop's size exactly as the importer grows a photo window
   (:func:`straw3d.dataset.importers.crop.resize_square`: bilinear, the same pixel-centre mapping
   both ways), so the crop's frame, K and the key points are unchanged.

Only the RGB image changes: the mask stays the true berry mask (not blurred), and pixels outside
it are no longer exactly the background colour (``straw3d verify`` skips that check on samples
with ``sensor``). Every draw comes from the view seed's own stream, ``derive_seed(view_seed,
"sensor")``, in a fixed order (each range is drawn whether or not it is degenerate, so changing one
range leaves the others' draws alone); :func:`apply_sensor` is a function of the image and the
recorded parameters alone (no global random state; OpenCV's filters give the same bytes whatever
its thread count). Pure numpy/OpenCV.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from straw3d import seeds
from straw3d.render.config import SensorConfig

STREAM = "sensor"


def _uniform(rng: np.random.Generator, lo_hi) -> float:
    lo, hi = float(lo_hi[0]), float(lo_hi[1])
    return float(rng.uniform(lo, hi))  # one draw even when lo == hi (the later draws do not move)


def _integer(rng: np.random.Generator, lo_hi) -> int:
    return int(rng.integers(int(lo_hi[0]), int(lo_hi[1]), endpoint=True))


def draw_sensor(config: SensorConfig, view_seed: int) -> dict:
    """One view's sensor parameters (the sample's ``sensor`` record), from ``derive_seed(view_seed,
    "sensor")``: window, defocus, motion length and angle, read and shot noise, JPEG quality (None
    when ``jpeg`` is off), white balance gains (r, g, b), exposure gain, gamma, sharpening, and the
    noise field's seed."""
    rng = seeds.rng(view_seed, STREAM)
    window = _integer(rng, config.window_px)
    defocus = _uniform(rng, config.defocus_sigma_px)
    length = _uniform(rng, config.motion_length_px)
    angle = float(rng.uniform(0.0, 180.0))
    read = _uniform(rng, config.noise_std)
    shot = _uniform(rng, config.shot_noise)
    quality = _integer(rng, config.jpeg_quality)
    wb = [_uniform(rng, config.white_balance) for _ in range(3)]
    exposure = _uniform(rng, config.exposure_gain)
    gamma = _uniform(rng, config.gamma)
    sharpen = _uniform(rng, config.sharpen)  # drawn last: the draws above are those of before it existed
    return {"window_px": window, "defocus_sigma_px": defocus, "motion_length_px": length,
            "motion_angle_deg": angle, "noise_std": read, "shot_noise": shot,
            "jpeg_quality": quality if config.jpeg else None, "white_balance": wb,
            "exposure_gain": exposure, "gamma": gamma, "sharpen": sharpen,
            "noise_seed": seeds.derive_seed(view_seed, STREAM, "noise")}


def motion_kernel(length_px: float, angle_deg: float) -> np.ndarray:
    """A normalised line kernel (odd square, float32) of ``length_px`` centred on its middle pixel,
    at ``angle_deg`` from +u towards +v; the segment is sampled every 1/8 px and splatted bilinearly
    (a sub-pixel length stays a sub-pixel blur)."""
    half = max(float(length_px), 0.0) / 2.0
    k = 2 * int(math.ceil(half)) + 1
    c = k // 2
    t = np.linspace(-half, half, max(2, int(math.ceil(length_px * 8)) + 1))
    a = math.radians(angle_deg)
    x, y = c + t * math.cos(a), c + t * math.sin(a)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    ker = np.zeros((k + 1, k + 1), np.float64)
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(ker, (y0 + dy, x0 + dx), w)
    ker = ker[:k, :k]
    return (ker / ker.sum()).astype(np.float32)


def jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    """An RGB uint8 image through a JPEG encode and decode at ``quality`` (1..100)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("OpenCV could not encode a JPEG")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def apply_sensor(rgb: np.ndarray, params: dict) -> np.ndarray:
    """The (S, S, 3) uint8 crop ``rgb`` as the camera of ``params`` (:func:`draw_sensor`) sees it;
    same size, same frame (module docstring)."""
    from straw3d.dataset.importers.crop import resize_square

    rgb = np.asarray(rgb)
    size = rgb.shape[0]
    if rgb.ndim != 3 or rgb.shape[1] != size or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected a square RGB uint8 image, got {rgb.dtype} {rgb.shape}")
    n = min(int(params["window_px"]), size)
    x = (resize_square(rgb, n) if n < size else rgb).astype(np.float32) / 255.0
    sigma = float(params["defocus_sigma_px"])
    if sigma > 0:
        x = cv2.GaussianBlur(x, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT_101)
    length = float(params["motion_length_px"])
    if length > 0:
        x = cv2.filter2D(x, -1, motion_kernel(length, float(params["motion_angle_deg"])),
                         borderType=cv2.BORDER_REFLECT_101)
    gains = np.asarray(params["white_balance"], np.float32) * np.float32(params["exposure_gain"])
    x = np.clip(x * gains, 0.0, 1.0) ** np.float32(params["gamma"])
    read, shot = float(params["noise_std"]) / 255.0, float(params["shot_noise"]) / 255.0
    if read > 0 or shot > 0:
        std = np.sqrt(np.float32(read * read) + np.float32(shot * shot) * x)
        x = x + np.random.default_rng(int(params["noise_seed"])).standard_normal(x.shape, dtype=np.float32) * std
    amount = float(params.get("sharpen", 0.0))
    if amount > 0:  # the camera's own sharpening (unsharp mask, radius 1 photo px), before it writes the JPEG
        x = x + np.float32(amount) * (x - cv2.GaussianBlur(x, (0, 0), sigmaX=1.0, sigmaY=1.0,
                                                             borderType=cv2.BORDER_REFLECT_101))
    out = np.clip(np.round(x * 255.0), 0, 255).astype(np.uint8)
    if params.get("jpeg_quality") is not None:
        out = jpeg(out, int(params["jpeg_quality"]))
    return resize_square(out, size) if n < size else out
