"""Realism statistics of crops: how rendered 256 x 256 crops differ from real ones (pure numpy).

What the synthetic -> real comparison (benchmarks/synthetic_to_real.py) puts beside the key point
errors, one number per property, each measured the same way on both sets:

* **top-visible rate**: the share of crops whose top key point is seen. Rendered: the ray cast
  (or the scene's key point status); a photo: labelled and not flagged hidden by the annotator,
  which is not the same test (an annotator clicks a top hidden under the calyx as well);
* **sharpness**: the variance of the 4-neighbour Laplacian of the grey crop (ITU-R 601 luma,
  0..255), over the whole crop and over the berry's inside (its region eroded by 2 px, so the
  outline against the background does not count);
* **colour**: CIE Lab (sRGB, D65) histograms of the berry's pixels, each crop's histogram
  normalised and then averaged over the crops (every crop weighs the same), compared between two
  sets per channel by the histogram intersection (1 = the same) and the earth mover's distance
  (1-D: the L1 distance of the cumulative histograms times the bin width, in Lab units);
* **berry aspect ratio**: length over width of the berry as seen. The length is the key points'
  distance ``L = |tip - top|`` (px), the width ``W = sqrt(w^2 + h^2 - L^2)`` from the berry's box
  ``w x h`` (for an ellipse of axes L and W at any angle its bounding box has
  ``w^2 + h^2 = L^2 + W^2``). The box is the mask's where there is a mask, else the annotated
  one, so a rendered and a photo crop are measured alike. With a mask also the moment ratio
  ``sqrt(l1 / l2)`` of the mask's pixel covariance. Both are of the projection (a berry seen
  along its axis is round);
* **background**: mean and std of L*, mean a*, b* and the mean HSV saturation of the pixels that
  are not the berry, and the berry's own mean saturation.

Which pixels are the berry: the mask where the crop has one (``region="mask"``). A photo crop
imported from a box alone has none; then (``region="proxy"``, also forced with that argument on
masked crops so that two sets are measured alike) the berry is an ellipse centred on the box,
along the key point axis, with length L and width W as above, both shrunk to 90 % so that it
stays inside the fruit, and the background is every pixel outside the box.
"""

from __future__ import annotations

import numpy as np

from straw3d.dataset.sample import is_keypoints_only, keypoint_status

REGIONS = ("auto", "mask", "proxy")
PROXY_SHRINK = 0.9
ERODE_PX = 2
LAB_RANGES = {"L": (0.0, 100.0), "a": (-110.0, 110.0), "b": (-110.0, 110.0)}
LAB_BINS = 44  # 2.27 L* units, 5 a*/b* units a bin


# ---- pixels -----------------------------------------------------------------------------------
def srgb_to_lab(rgb) -> np.ndarray:
    """CIE Lab (D65 white) of sRGB colours, uint8 or float in [0, 255]; shape (..., 3): scikit-image's
    conversion, the one straw3d.berries.skin_stats measures the scans' skin with."""
    from skimage.color import rgb2lab

    return rgb2lab(np.asarray(rgb, float) / 255.0, channel_axis=-1)


def grey(rgb) -> np.ndarray:
    """ITU-R 601 luma of an (H, W, 3) image, float 0..255."""
    c = np.asarray(rgb, float)
    return 0.299 * c[..., 0] + 0.587 * c[..., 1] + 0.114 * c[..., 2]


def laplacian(img) -> np.ndarray:
    """The 4-neighbour Laplacian of a 2-D image on its interior ((H - 2, W - 2))."""
    g = np.asarray(img, float)
    return g[:-2, 1:-1] + g[2:, 1:-1] + g[1:-1, :-2] + g[1:-1, 2:] - 4 * g[1:-1, 1:-1]


def saturation(rgb) -> np.ndarray:
    """HSV saturation (max - min) / max, 0 for black; shape (...)."""
    c = np.asarray(rgb, float)
    hi, lo = c.max(axis=-1), c.min(axis=-1)
    return np.where(hi > 0, (hi - lo) / np.where(hi > 0, hi, 1), 0.0)


def erode(region: np.ndarray, px: int) -> np.ndarray:
    """A boolean region eroded by ``px`` pixels (4-neighbourhood, outside the image = outside)."""
    r = np.asarray(region, bool)
    for _ in range(int(px)):
        p = np.pad(r, 1, constant_values=False)
        r = p[1:-1, 1:-1] & p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    return r


# ---- berry geometry -----------------------------------------------------------------------------
def mask_box(mask) -> list[float] | None:
    """[x0, y0, x1, y1] in corner coordinates (pixel i spans [i, i + 1]) of a mask's pixels."""
    ys, xs = np.nonzero(np.asarray(mask))
    if not len(xs):
        return None
    return [float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)]


def box_width(box, length: float) -> float:
    """The width W of an ellipse of length ``length`` whose bounding box is ``box``:
    ``sqrt(w^2 + h^2 - L^2)`` (NaN when the box is too small for that length)."""
    w, h = box[2] - box[0], box[3] - box[1]
    q = w * w + h * h - length * length
    return float(np.sqrt(q)) if q > 0 and np.isfinite(q) else float("nan")


def moment_aspect(mask) -> float:
    """sqrt(l1 / l2) of the covariance of a mask's pixel coordinates (NaN under 3 pixels)."""
    ys, xs = np.nonzero(np.asarray(mask))
    if len(xs) < 3:
        return float("nan")
    ev = np.linalg.eigvalsh(np.cov(np.stack([xs, ys]).astype(float)))
    return float(np.sqrt(ev[1] / ev[0])) if ev[0] > 0 else float("nan")


def proxy_region(shape, box, top, tip, shrink: float = PROXY_SHRINK) -> np.ndarray | None:
    """The stand-in berry region of an unmasked crop: an ellipse centred on ``box``, along top -> tip,
    of length L and width W (:func:`box_width`), both times ``shrink``; None without both key points."""
    top, tip = np.asarray(top, float), np.asarray(tip, float)
    if not (np.isfinite(top).all() and np.isfinite(tip).all()):
        return None
    axis = tip - top
    length = float(np.hypot(*axis))
    width = box_width(box, length)
    if length <= 0 or not np.isfinite(width):  # a berry seen along its axis: the box's inscribed ellipse
        a, b, u = (box[2] - box[0]) / 2, (box[3] - box[1]) / 2, np.array([1.0, 0.0])
    else:
        a, b, u = length / 2, width / 2, axis / length
    a, b = a * shrink, b * shrink
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float)  # pixel centres (docs/conventions.md)
    cx, cy = (box[0] + box[2]) / 2 - 0.5, (box[1] + box[3]) / 2 - 0.5
    dx, dy = xx - cx, yy - cy
    along, across = dx * u[0] + dy * u[1], -dx * u[1] + dy * u[0]
    return (along / max(a, 1e-9)) ** 2 + (across / max(b, 1e-9)) ** 2 <= 1.0


def box_outside(shape, box) -> np.ndarray:
    """Pixels whose centre lies outside ``box`` (corner coordinates)."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float) + 0.5
    return ~((xx >= box[0]) & (xx <= box[2]) & (yy >= box[1]) & (yy <= box[3]))


def _keypoints(meta) -> tuple[np.ndarray, np.ndarray]:
    kp = meta["keypoints"]
    xy = lambda n: np.array(kp[n][:2] if kp[n][0] is not None else [np.nan, np.nan], float)  # noqa: E731
    return xy("top"), xy("tip")


def regions(rgb, mask, meta, region: str = "auto") -> tuple[np.ndarray | None, np.ndarray | None, str]:
    """(berry pixels, background pixels, which: "mask" or "proxy") of one crop."""
    if region not in REGIONS:
        raise ValueError(f"region {region!r}: expected one of {REGIONS}")
    shape = np.asarray(rgb).shape[:2]
    if mask is not None and region in ("auto", "mask"):
        m = np.asarray(mask) > 0
        return m, ~m, "mask"
    if region == "mask":
        return None, None, "mask"
    top, tip = _keypoints(meta)
    box = meta.get("box") if mask is None else mask_box(mask)
    if box is None:
        return None, None, "proxy"
    return proxy_region(shape, box, top, tip), box_outside(shape, box), "proxy"


# ---- one crop -----------------------------------------------------------------------------------
def lab_histograms(lab_pixels, bins: int = LAB_BINS) -> dict[str, np.ndarray]:
    """Normalised histograms (sum 1) of L, a, b over (N, 3) Lab pixels (zeros when N = 0)."""
    out = {}
    for i, (name, (lo, hi)) in enumerate(LAB_RANGES.items()):
        h, _ = np.histogram(np.clip(lab_pixels[:, i], lo, hi), bins=bins, range=(lo, hi))
        out[name] = h / h.sum() if h.sum() else h.astype(float)
    return out


def crop_stats(rgb, mask, meta, region: str = "auto", bins: int = LAB_BINS) -> dict:
    """Every statistic of one crop (NaN where it cannot be measured) and its Lab histograms."""
    rgb = np.asarray(rgb)
    berry, background, used = regions(rgb, mask, meta, region)
    top, tip = _keypoints(meta)
    length = float(np.hypot(*(tip - top)))
    box = mask_box(mask) if mask is not None else meta.get("box")
    status = keypoint_status(meta)
    lap = laplacian(grey(rgb))
    lab = srgb_to_lab(rgb)
    sat = saturation(rgb)
    nan = float("nan")
    out = {"region": used, "masked": mask is not None,
           "top_present": bool(np.isfinite(top).all()), "top_visible": status.get("top") == "visible",
           "keypoints_only": is_keypoints_only(meta),
           "sharpness": float(lap.var()), "sharpness_berry": nan,
           "length_px": length, "aspect": nan, "aspect_moments": moment_aspect(mask) if mask is not None else nan,
           "berry_L": nan, "berry_a": nan, "berry_b": nan, "berry_saturation": nan,
           "background_L": nan, "background_L_std": nan, "background_a": nan, "background_b": nan,
           "background_saturation": nan, "box_fill": nan, "hist": None}
    if box is not None:
        w = box_width(box, length)
        out["aspect"] = length / w if np.isfinite(w) and w > 0 else nan
        out["box_fill"] = float((box[2] - box[0]) * (box[3] - box[1]) / (rgb.shape[0] * rgb.shape[1]))
    if berry is not None and berry.any():
        inner = erode(berry, ERODE_PX)[1:-1, 1:-1]
        if inner.any():
            out["sharpness_berry"] = float(lap[inner].var())
        px = lab[berry]
        out.update(berry_L=float(px[:, 0].mean()), berry_a=float(px[:, 1].mean()), berry_b=float(px[:, 2].mean()),
                   berry_saturation=float(sat[berry].mean()), hist=lab_histograms(px, bins))
    if background is not None and background.any():
        px = lab[background]
        out.update(background_L=float(px[:, 0].mean()), background_L_std=float(px[:, 0].std()),
                   background_a=float(px[:, 1].mean()), background_b=float(px[:, 2].mean()),
                   background_saturation=float(sat[background].mean()))
    return out


# ---- a set of crops, two sets compared ----------------------------------------------------------
SCALARS = ("sharpness", "sharpness_berry", "length_px", "aspect", "aspect_moments", "box_fill", "berry_L",
           "berry_a", "berry_b", "berry_saturation", "background_L", "background_L_std", "background_a",
           "background_b", "background_saturation")


def _quartiles(values) -> dict:
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    if not len(v):
        return {"n": 0, "median": None, "q25": None, "q75": None, "mean": None}
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"n": int(len(v)), "median": float(med), "q25": float(q25), "q75": float(q75), "mean": float(v.mean())}


def summarise(stats: list[dict]) -> dict:
    """A set's statistics from its crops' :func:`crop_stats`: the top-visible rate, the quartiles
    of each scalar, and the Lab histograms averaged over the crops that have a berry region."""
    present = [s for s in stats if s["top_present"]]
    hists = [s["hist"] for s in stats if s["hist"] is not None]
    out = {"n_crops": len(stats), "n_masked": sum(s["masked"] for s in stats),
           "regions": sorted({s["region"] for s in stats}),
           "top_visible_rate": (sum(s["top_visible"] for s in present) / len(present)) if present else None,
           "n_top_present": len(present),
           **{k: _quartiles([s[k] for s in stats]) for k in SCALARS},
           "lab_hist": ({c: np.mean([h[c] for h in hists], axis=0).tolist() for c in LAB_RANGES} if hists else None),
           "lab_hist_n": len(hists), "lab_ranges": {k: list(v) for k, v in LAB_RANGES.items()}}
    return out


def histogram_intersection(h1, h2) -> float:
    """sum(min(h1, h2)) of two normalised histograms: 1 identical, 0 disjoint."""
    return float(np.minimum(np.asarray(h1, float), np.asarray(h2, float)).sum())


def emd_1d(h1, h2, bin_width: float) -> float:
    """Earth mover's distance of two normalised 1-D histograms on the same bins (units of the bins)."""
    return float(np.abs(np.cumsum(np.asarray(h1, float)) - np.cumsum(np.asarray(h2, float))).sum() * bin_width)


def compare(a: dict, b: dict) -> dict:
    """Per Lab channel, the histogram intersection and the EMD between two :func:`summarise` results."""
    if not a.get("lab_hist") or not b.get("lab_hist"):
        return {}
    out = {}
    for c, (lo, hi) in LAB_RANGES.items():
        ha, hb = a["lab_hist"][c], b["lab_hist"][c]
        out[c] = {"intersection": histogram_intersection(ha, hb), "emd": emd_1d(ha, hb, (hi - lo) / len(ha))}
    return out


def evenly(items: list, n: int | None) -> list:
    """At most ``n`` of ``items``, evenly spaced (all when ``n`` is None or large enough)."""
    if n is None or len(items) <= n:
        return list(items)
    return [items[i] for i in np.unique(np.linspace(0, len(items) - 1, n).round().astype(int))]


def _samples(data_dir, berries=None):
    """The samples of a dataset (of ``berries``), in shard order, without the PyTorch loader."""
    from pathlib import Path

    from straw3d.dataset.manifest import load_manifest
    from straw3d.dataset.shards import iter_shard

    wanted = None if berries is None else set(berries)
    for sh in load_manifest(data_dir)["shards"]:
        if wanted is None or sh.get("berry_id") in wanted:
            for s in iter_shard(Path(data_dir) / sh["path"]):
                if wanted is None or s.meta.get("berry_id") in wanted:
                    yield s


def dataset_realism(data_dir, berries=None, region: str = "auto", max_crops: int | None = None) -> dict:
    """:func:`summarise` of a dataset's crops (of ``berries``; at most ``max_crops``, evenly spaced
    in key order); ``keys`` says which were measured."""
    keys = set(evenly(sorted(s.key for s in _samples(data_dir, berries)), max_crops)) if max_crops else None
    stats, used = [], []
    for s in _samples(data_dir, berries):
        if keys is None or s.key in keys:
            stats.append(crop_stats(s.rgb, s.mask, s.meta, region))
            used.append(s.key)
    return {**summarise(stats), "region_asked": region, "keys": sorted(used)}
