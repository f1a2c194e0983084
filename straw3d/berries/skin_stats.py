"""Skin statistics of a berry texture: the skin's CIELAB colour and the contrast of its achenes.

One measurement for real and procedural skins alike, so the "field" look of synth-berries
(straw3d.berries.synth_options.FIELD_LOOK) is set from a real scan and a procedural texture can be
checked against it (docs/berry_asset.md "Field-like berries").

* **Skin**: the red skin pixels (CIELAB a* > 25, L* > 10: not the black of an atlas's unused
  texels, not the green calyx, not white or green unripe flesh) or a given mask, eroded by half
  the background window so every window lies on skin. Mean and standard deviation of L*, a*, b*.
* **Local background**: the median of each channel over a window of ``background_mm`` (about one
  achene spacing and a half): the skin colour with the seeds and pits filtered out.
* **Seeds**: the local maxima of L* above that background (within ``peak_mm``) that stand at least
  1 L* unit above it: an achene catches the light (and is painted lighter) on a real and a
  procedural skin alike. ``seed_dE``: the median CIE76 colour difference of those maxima from the
  background; ``seed_dlab``: their median (L*, a*, b*) offset.
* **Pits**: the local minima of L* below the background: ``pit_dL``, their median L* offset.
"""

from __future__ import annotations

import numpy as np


def red_skin_mask(rgb: np.ndarray) -> np.ndarray:
    """Pixels of ripe red skin (see the module's docstring) of an RGB uint8 image."""
    from skimage.color import rgb2lab

    lab = rgb2lab(np.asarray(rgb)[..., :3].astype(np.float64) / 255.0)
    return (lab[..., 1] > 25.0) & (lab[..., 0] > 10.0)


def skin_contrast(rgb: np.ndarray, texel_mm: float, mask: np.ndarray | None = None,
                  background_mm: float = 3.5, peak_mm: float = 1.8, return_background: bool = False):
    """The skin colour and achene contrast of an RGB uint8 texture whose texels are ``texel_mm``
    across (an atlas's mean; a procedural texture's along the meridian). ``return_background``:
    also the background image (CIELAB) and the eroded skin mask."""
    from scipy import ndimage as ndi
    from skimage.color import rgb2lab

    rgb = np.asarray(rgb)[..., :3]
    lab = rgb2lab(rgb.astype(np.float64) / 255.0)
    mask = red_skin_mask(rgb) if mask is None else np.asarray(mask, bool)
    win = max(3, int(round(background_mm / texel_mm)) | 1)
    peak = max(3, int(round(peak_mm / texel_mm)) | 1)
    inner = ndi.binary_erosion(mask, iterations=win // 2 + 1)
    if not inner.any():
        raise ValueError("no skin left after eroding the mask by half the background window")
    bg = np.stack([ndi.median_filter(lab[..., k], size=win, mode="nearest") for k in range(3)], -1)
    hp = lab - bg
    d_e = np.linalg.norm(hp, axis=-1)
    lum = hp[..., 0]
    seeds = (lum == ndi.maximum_filter(lum, size=peak)) & inner & (lum > 1.0)
    pits = (lum == ndi.minimum_filter(lum, size=peak)) & inner & (lum < -1.0)
    skin = lab[inner]
    r = lambda x: [round(float(v), 2) for v in np.atleast_1d(x)]  # noqa: E731
    out = {
        "skin_pixels": int(inner.sum()),
        "lab_mean": r(skin.mean(0)), "lab_std": r(skin.std(0)),
        "background_lab_mean": r(bg[inner].mean(0)),
        "n_seeds": int(seeds.sum()),
        "seed_dE": round(float(np.median(d_e[seeds])), 2) if seeds.any() else 0.0,
        "seed_dlab": r(np.median(hp[seeds], 0)) if seeds.any() else [0.0, 0.0, 0.0],
        "pit_dL": round(float(np.median(lum[pits])), 2) if pits.any() else 0.0,
        "dE_p95": round(float(np.percentile(d_e[inner], 95)), 2),
    }
    if return_background:
        return out, bg, inner
    return out


def synth_texture_stats(asset, **kw) -> dict:
    """:func:`skin_contrast` of a procedural berry's body (the sepal strip and the calyx disk left
    out), texels measured along the meridian."""
    from PIL import Image

    from straw3d.berries.synth import CALYX_STRIP_V

    rgb = np.asarray(Image.open(asset.root / "texture.png").convert("RGB"))
    rows = int(round((1.0 - CALYX_STRIP_V) * rgb.shape[0]))
    body = rgb[:rows]
    mask = np.ones(body.shape[:2], bool)
    mask[: int(0.08 * rows)] = False  # the bare calyx disk and the stem cavity
    mask[int(0.97 * rows):] = False  # the tip pole
    meridian_mm = _meridian_mm(asset)
    return skin_contrast(body, meridian_mm / rows, mask=mask, **kw)


def _meridian_mm(asset) -> float:
    from straw3d.berries.synth import BerryShape, meridian_length

    p = dict(asset.extra["synth"]["params"])
    fields = {f for f in BerryShape.__dataclass_fields__}
    shape = BerryShape(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in p.items() if k in fields})
    return 1000.0 * meridian_length(shape)


def scan_skin(asset, px: int = 1024, bands=((0.15, 0.35), (0.4, 0.7), (0.75, 1.0))) -> dict:
    """:func:`skin_contrast` of a scanned berry's texture shrunk to ``px`` (texel size from the
    mesh's area over its UV area), and the skin's background colour along the fruit: per band of
    s (0 top .. 1 tip, along the top-tip line), the area-weighted CIELAB of the background
    sampled at the centres of the band's skin faces (calyx faces left out)."""
    import trimesh
    from PIL import Image

    from straw3d.geometry.image_sampling import sample_texture

    mesh = trimesh.load(asset.mesh_path, process=False)
    V, F, uv = np.asarray(mesh.vertices), np.asarray(mesh.faces), np.asarray(mesh.visual.uv)
    tex_path = asset.root / _texture_name(asset)
    full = Image.open(tex_path).convert("RGB")
    rgb = np.asarray(full.resize((px, px), Image.BOX))
    t = uv[F]
    uv_area = 0.5 * np.abs(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])).sum()
    texel_mm = 1000.0 * float(np.sqrt(mesh.area_faces.sum() / (uv_area * px * px)))
    stats, bg, inner = skin_contrast(rgb, texel_mm, return_background=True)
    calyx = np.zeros(len(F), bool)
    calyx[asset.calyx_face_indices()] = True
    centre_uv = t.mean(1)
    lab = sample_texture(bg, centre_uv, border="wrap", dtype=np.float64)
    on_skin = sample_texture(inner.astype(np.float64)[..., None], centre_uv, border="wrap", dtype=np.float64)[:, 0]
    axis = asset.tip - asset.top
    s = (V[F].mean(1) - asset.top) @ axis / float(axis @ axis)
    area = mesh.area_faces
    profile = []
    for lo, hi in bands:
        k = (~calyx) & (on_skin > 0.99) & (s >= lo) & (s < hi)
        w = area[k] / area[k].sum()
        profile.append({"s": [lo, hi], "faces": int(k.sum()), "lab": [round(float(x), 2) for x in w @ lab[k]]})
    return {"texel_mm": round(texel_mm, 4), **stats, "background_along_fruit": profile}


def _texture_name(asset) -> str:
    from straw3d.berries.asset import obj_side_files

    return next(p.name for p in obj_side_files(asset.mesh_path) if p.suffix.lower() in (".jpg", ".jpeg", ".png"))


if __name__ == "__main__":  # python -m straw3d.berries.skin_stats BERRY_DIR: a scan's skin, as in the docs
    import json
    import sys

    from straw3d.berries.asset import load_berry

    print(json.dumps(scan_skin(load_berry(sys.argv[1])), indent=1))
