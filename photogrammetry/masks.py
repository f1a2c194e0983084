"""Fruit masks from photos on a plain backdrop (OpenCV): the berry, without its picks.

Per photo: model the backdrop as a smooth brightness field fitted to the image border (real
backdrops are lit unevenly), threshold the colour distance from it (Otsu, with a floor), fill
holes, then remove the picks by a morphological opening sized to the fruit (a pick is a few %
of the fruit's width, so it vanishes while the fruit survives), keep the largest component, and
grow it back onto the original outline so the fruit's edge is not eroded.

Manual masks win: ``PHOTOS_DIR/masks/<photo stem>.png`` or ``<photo name>.png`` (255 = fruit).
Masks are written for COLMAP as ``<photo name>.png`` (``ImageReaderOptions.mask_path``: features
are only extracted where the mask is non-zero).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from straw3d.errors import BerryError, InputError

BACKGROUND_CHOICES = ("white", "black", "auto")  # what segment() takes
# A sheet's border, after the smooth backdrop fit, varies by sensor noise and JPEG ringing (a few
# grey levels); a table or a room by tens. Measured (robust spread, grey levels): rig white
# sheet 0.71-0.74, temple black cloth 0.34-2.67, rig table and clutter 20.8-33.5
# (benchmarks/results/runs/backgrounds-20261215T124030Z.json).
PLAIN_BORDER_SPREAD = 6.0
MIN_FRUIT_FRACTION = 0.002  # of the image: below this there is no berry in the photo
MAX_FRUIT_FRACTION = 0.8  # above: the backdrop was not found (wrong --background?)


def _border(img: np.ndarray, frac: float = 0.04) -> np.ndarray:
    h, w = img.shape[:2]
    b = max(2, int(round(frac * min(h, w))))
    m = np.zeros((h, w), bool)
    m[:b], m[-b:], m[:, :b], m[:, -b:] = True, True, True, True
    return m


def detect_background(rgb: np.ndarray) -> str:
    """'white' or 'black' from the median brightness of the image border."""
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    return "white" if float(np.median(grey[_border(rgb)])) > 127 else "black"


def border_spread(rgb: np.ndarray) -> float:
    """Robust spread (1.4826 x MAD, grey levels) of the image border about the smooth backdrop
    fitted to it: a few levels on a plain sheet, tens on a table or in a room."""
    border = _border(rgb)
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[..., None].repeat(3, axis=-1)
    resid = (grey.astype(np.float32) - backdrop_model(grey, border))[..., 0][border]
    return float(1.4826 * np.median(np.abs(resid - np.median(resid))))


def classify_background(photos: list[Path], samples: int = 5) -> tuple[str, list[float]]:
    """What ``--background auto`` resolves to: 'white' or 'black' when the photos' borders are a
    plain sheet (median :func:`border_spread` of a few photos below PLAIN_BORDER_SPREAD), else
    'scene'. Returns the choice and the spreads measured."""
    idx = np.unique(np.linspace(0, len(photos) - 1, min(samples, len(photos))).round().astype(int))
    rgbs = [read_rgb(photos[i]) for i in idx]
    spreads = [border_spread(x) for x in rgbs]
    if float(np.median(spreads)) >= PLAIN_BORDER_SPREAD:
        return "scene", spreads
    return detect_background(rgbs[len(rgbs) // 2]), spreads


def backdrop_model(rgb: np.ndarray, border_mask: np.ndarray) -> np.ndarray:
    """Per-channel quadratic in (x, y) fitted to the border pixels: the backdrop everywhere."""
    h, w = rgb.shape[:2]
    ys, xs = np.nonzero(border_mask)
    step = max(1, len(ys) // 20000)  # a few thousand border pixels determine six coefficients
    ys, xs = ys[::step], xs[::step]
    x, y = xs / w - 0.5, ys / h - 0.5
    A = np.stack([np.ones_like(x), x, y, x * x, y * y, x * y], axis=-1)
    gx = (np.arange(w) / w - 0.5)[None, :]
    gy = (np.arange(h) / h - 0.5)[:, None]
    out = np.empty(rgb.shape, np.float32)
    for ch in range(3):
        v = rgb[ys, xs, ch].astype(np.float64)
        keep = np.ones(len(v), bool)
        # Picks and fruit can reach the border: a robust second pass drops them from the fit.
        for _ in range(2):
            coef, *_ = np.linalg.lstsq(A[keep], v[keep], rcond=None)
            resid = np.abs(v - A @ coef)
            keep = resid < max(6.0, 3.0 * 1.4826 * float(np.median(resid[keep])))
        c = coef
        out[..., ch] = c[0] + c[1] * gx + c[2] * gy + c[3] * gx * gx + c[4] * gy * gy + c[5] * gx * gy
    return out


def _disc(r: int) -> np.ndarray:
    r = max(1, int(r))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def fill_holes(mask: np.ndarray) -> np.ndarray:
    cnts, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = np.zeros_like(mask)
    cv2.drawContours(out, cnts, -1, 255, thickness=cv2.FILLED)
    return out


def largest_component(mask: np.ndarray) -> np.ndarray:
    n, labels, stats, _ = cv2.connectedComponentsWithStats((mask > 0).astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(mask)
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return np.where(labels == k, 255, 0).astype(np.uint8)


def segment(rgb: np.ndarray, background: str = "auto", pick_fraction: float = 0.12,
            not_fruit: np.ndarray | None = None) -> np.ndarray:
    """uint8 mask (255 = fruit) of one RGB photo on a plain backdrop, picks removed.

    ``pick_fraction``: the opening's diameter as a fraction of the fruit's equivalent diameter;
    picks thinner than that are cut off. ``not_fruit`` (bool, optional): pixels known to be
    something else (a calibration board's, ``photogrammetry.board.board_pixels``): left out of the
    backdrop fit and of the mask.
    """
    if background not in BACKGROUND_CHOICES:
        raise ValueError(f"background must be one of {BACKGROUND_CHOICES}, got {background!r}")
    if background == "auto":
        background = detect_background(rgb)
    border = _border(rgb)
    if not_fruit is not None and (border & ~not_fruit).sum() > 0.2 * border.sum():
        border = border & ~not_fruit
    bg = backdrop_model(rgb, border)
    diff = np.abs(rgb.astype(np.float32) - bg).max(axis=-1)
    diff8 = np.clip(diff, 0, 255).astype(np.uint8)
    diff8 = cv2.GaussianBlur(diff8, (5, 5), 0)
    otsu, _ = cv2.threshold(diff8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    # The floor keeps sensor noise and JPEG ringing on the backdrop out when the fruit is small.
    noise = float(np.median(np.abs(diff[border] - np.median(diff[border])))) * 1.4826
    thr = max(float(otsu) * 0.6, 12.0, 6.0 * noise)
    raw = np.where(diff8 > thr, 255, 0).astype(np.uint8)
    if not_fruit is not None:
        raw[not_fruit] = 0
    raw = cv2.morphologyEx(raw, cv2.MORPH_CLOSE, _disc(2))
    raw = fill_holes(largest_component(raw) if raw.any() else raw)
    return remove_picks(raw, pick_fraction)


def _component(mask: np.ndarray, keep: np.ndarray | None) -> np.ndarray:
    """The largest component, or with ``keep`` (pixels (N, 2), x y) the one holding most of them."""
    if keep is None or len(keep) == 0:
        return largest_component(mask)
    n, labels = cv2.connectedComponents((mask > 0).astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(mask)
    hits = np.bincount(labels[keep[:, 1], keep[:, 0]], minlength=n)[1:]
    if hits.max() == 0:
        return largest_component(mask)
    return np.where(labels == 1 + int(np.argmax(hits)), 255, 0).astype(np.uint8)


def remove_picks(raw: np.ndarray, pick_fraction: float = 0.12, keep: np.ndarray | None = None) -> np.ndarray:
    """The fruit of a raw fruit-and-picks mask: an opening sized to the fruit cuts the picks off
    (a pick is a few % of the fruit's width, so it vanishes while the fruit survives), then the
    fruit is grown back onto the raw outline. ``keep``: seed pixels (N, 2) of the fruit, whose
    component is kept instead of the largest (a turntable can be larger than the berry)."""
    raw = fill_holes(_component(raw, keep) if raw.any() else raw)
    area = int((raw > 0).sum())
    if area == 0:
        return raw
    k = max(1, int(round(pick_fraction * np.sqrt(4.0 * area / np.pi) / 2.0)))
    body = _component(cv2.morphologyEx(raw, cv2.MORPH_OPEN, _disc(k)), keep)
    # Grow back onto the raw outline: the opening rounds the fruit's corners; only a stub of a
    # pick (about k/2 long) comes back with them.
    grown = cv2.dilate(body, _disc(max(1, k // 2)))
    return fill_holes(_component(cv2.bitwise_and(raw, grown), keep))


def read_rgb(path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(path, "cannot read this photo; re-copy it from the camera or remove it")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def manual_mask_path(photo: Path) -> Path | None:
    d = photo.parent / "masks"
    for cand in (d / (photo.stem + ".png"), d / (photo.name + ".png")):
        if cand.is_file():
            return cand
    return None


def read_manual_mask(photo: Path) -> np.ndarray | None:
    """The user's mask for ``photo`` (``masks/`` beside it), binarised to 0/255 uint8; None if none."""
    manual = manual_mask_path(photo)
    if manual is None:
        return None
    m = cv2.imread(str(manual), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise InputError(manual, "cannot read this manual mask (expected an 8-bit PNG, 255 = fruit)")
    return np.where(m > 127, 255, 0).astype(np.uint8)


def compute_masks(photos: list[Path], out_dir, background: str = "auto", berry_id: str = "?",
                  not_fruit=None) -> dict:
    """Write ``out_dir/<photo name>.png`` for every photo; returns per-photo stats.

    ``not_fruit``: optional callable (photo name, RGB) -> bool mask of pixels that are not fruit
    (the calibration board's), or None; manual masks are used as they are.

    Raises :class:`BerryError` when the photos show no berry (or the backdrop is not plain).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stats, empty, full = {}, [], []
    chosen = None
    for p in photos:
        m = read_manual_mask(p)
        if m is not None:
            source = "manual"
        else:
            rgb = read_rgb(p)
            bgk = background if background != "auto" else detect_background(rgb)
            chosen = chosen or bgk
            m = segment(rgb, bgk, not_fruit=not_fruit(p.name, rgb) if not_fruit else None)
            source = f"auto:{bgk}"
        frac = float((m > 0).mean())
        if frac < MIN_FRUIT_FRACTION:
            empty.append(p.name)
        elif frac > MAX_FRUIT_FRACTION:
            full.append(p.name)
        cv2.imwrite(str(out_dir / (p.name + ".png")), m)
        stats[p.name] = {"source": source, "fruit_fraction": frac}
    n = len(photos)
    if len(empty) > 0.3 * n:
        raise BerryError(berry_id, f"no berry found in {len(empty)} of {n} photos (e.g. {photos[0].parent / empty[0]}): "
                         f"expected a berry on a plain {background if background != 'auto' else 'white or black'} "
                         f"backdrop; check the folder, pass --background white|black to match the backdrop "
                         f"(--background scene if a table or a room is in view), or give masks in "
                         f"{photos[0].parent / 'masks'}/")
    if len(full) > 0.3 * n:
        raise BerryError(berry_id, f"the backdrop was not separated in {len(full)} of {n} photos (e.g. "
                         f"{photos[0].parent / full[0]}: {100 * stats[full[0]]['fruit_fraction']:.0f}% of it "
                         f"is 'fruit'); pass --background white|black to match the backdrop, --background scene if a "
                         f"table or a room is in view, or give masks in {photos[0].parent / 'masks'}/")
    return {"photos": stats, "background": chosen or "manual", "empty": empty, "full": full}
