"""Step 5 of add-berry: a texture atlas for the reconstructed mesh, coloured from the photos.

Every face gets its own chart in a square atlas (:func:`uv_atlas`). Each texel is a point
on the surface; its colour is the weighted mean of the photos that see it best: unoccluded (a ray
from the camera reaches it first), inside that photo's fruit mask (so background never bleeds in
at the silhouette), weighted by cos(view angle)^4 so that frontal views dominate and grazing ones,
blurred and foreshortened, barely count. Blending the best few rather than taking the single best
hides the seams between photos lit differently as the turntable turned.
"""

from __future__ import annotations

import cv2
import numpy as np
import trimesh
from PIL import Image

from photogrammetry.options import TEXTURE_SIZE_RANGE
from straw3d.errors import InputError
from straw3d.geometry.image_sampling import pixels_to_uv, sample_bilinear, uv_to_pixels

VIEW_WEIGHT_POWER = 4.0
ATLAS_GAP_PX = 1.5


def atlas_cell_px(n_faces: int, size: int) -> float:
    """Side of one cell (two faces) of :func:`uv_atlas`'s grid, in texels."""
    return size / int(np.ceil(np.sqrt((n_faces + 1) // 2)))


def atlas_fits(n_faces: int, size: int, gap_px: float = ATLAS_GAP_PX) -> bool:
    """Whether ``n_faces`` per-face charts fit a ``size`` texture with ``gap_px`` gaps."""
    return atlas_cell_px(n_faces, size) >= 4.0 + 2.0 * gap_px


def uv_atlas(mesh: trimesh.Trimesh, size: int, gap_px: float = ATLAS_GAP_PX) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertex map into ``mesh.vertices``, faces, uv (OBJ convention, v up)): every face its own
    chart, two faces per square cell of a regular grid (lower-left and upper-right halves).

    Per-face charts cost no optimisation (xatlas needed 12-24 s and produced hundreds of tiny
    charts on a bumpy reconstruction here) and give every face the same texel budget, which suits
    a decimated mesh of near-uniform triangles; colours agree across chart seams because every
    texel is coloured from the photos, not copied from a neighbour. ``gap_px`` separates the two
    faces of a cell and each face from the cell's edge, so bilinear lookups stay inside a chart.
    """
    F = np.asarray(mesh.faces)
    n = int(np.ceil(np.sqrt((len(F) + 1) // 2)))
    cell = atlas_cell_px(len(F), size)
    if not atlas_fits(len(F), size, gap_px):
        raise InputError(None, f"a {size}px texture is too small for {len(F)} faces (cells of {cell:.1f}px): "
                               "use a larger size or fewer faces", field="size")
    i = np.arange(len(F))
    c = i // 2
    upper = (i % 2).astype(bool)
    x0 = (c % n) * cell
    y0 = (c // n) * cell
    g = gap_px
    lo, hi = g, cell - g
    # Pixel-space corners (x right, y down) of each face's right triangle inside its cell.
    corners = np.where(upper[:, None, None],
                       np.stack([np.stack([np.full(len(F), hi), np.full(len(F), hi - 0.0)], 1),
                                 np.stack([np.full(len(F), lo + g), np.full(len(F), hi)], 1),
                                 np.stack([np.full(len(F), hi), np.full(len(F), lo + g)], 1)], 1),
                       np.stack([np.stack([np.full(len(F), lo), np.full(len(F), lo)], 1),
                                 np.stack([np.full(len(F), hi - g), np.full(len(F), lo)], 1),
                                 np.stack([np.full(len(F), lo), np.full(len(F), hi - g)], 1)], 1))
    corners = corners + np.stack([x0, y0], 1)[:, None, :]
    px = corners.reshape(-1, 2) - 0.5  # continuous image coordinates -> pixel-centre convention
    uv = pixels_to_uv(px, size, size)
    vmap = F.reshape(-1)
    faces = np.arange(3 * len(F)).reshape(-1, 3)
    return vmap.astype(np.int64), faces, uv


def rasterise_uv(faces: np.ndarray, uv: np.ndarray, size: int, grow_px: float = 1.0) -> np.ndarray:
    """Face index per texel (size, size) int32, -1 outside every chart. Each chart is grown by
    ``grow_px`` about its centroid, so the texels around it (read by bilinear lookups at its edge)
    belong to it and get colours of their own from the photos."""
    px = uv_to_pixels(uv, size, size)[faces]
    centroid = px.mean(axis=1, keepdims=True)
    d = px - centroid
    r = np.linalg.norm(d, axis=2, keepdims=True)
    px = centroid + d * (1.0 + grow_px / np.maximum(r, 1e-9))
    ids = np.full((size, size), -1, np.int32)
    shift = 4  # sub-pixel vertex positions for cv2's integer rasteriser
    tri = np.round(px * (1 << shift)).astype(np.int32)
    for i, t in enumerate(tri):
        cv2.fillConvexPoly(ids, t, int(i), lineType=cv2.LINE_8, shift=shift)
    return ids


def _barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    v0, v1, v2 = b - a, c - a, p - a
    d00 = (v0 * v0).sum(1)
    d01 = (v0 * v1).sum(1)
    d11 = (v1 * v1).sum(1)
    d20 = (v2 * v0).sum(1)
    d21 = (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    den = np.where(np.abs(den) < 1e-18, 1e-18, den)
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    bary = np.stack([1.0 - w1 - w2, w1, w2], axis=1)
    # Texels rasterised on a chart's edge lie slightly outside their triangle: pull them onto it.
    bary = np.clip(bary, 0.0, 1.0)
    return bary / bary.sum(1, keepdims=True)


def _fill_gutters(img: np.ndarray, valid: np.ndarray, iterations: int = 8) -> np.ndarray:
    """Grow chart colours into the empty texels around them (bilinear lookups and mip-maps read
    across chart edges), then give the rest the mean colour."""
    img = img.astype(np.float32).copy()
    valid = valid.copy()
    kernel = np.ones((3, 3), np.float32)
    for _ in range(iterations):
        if valid.all():
            break
        w = cv2.filter2D(valid.astype(np.float32), -1, kernel, borderType=cv2.BORDER_CONSTANT)
        s = cv2.filter2D(img * valid[..., None], -1, kernel, borderType=cv2.BORDER_CONSTANT)
        grow = (~valid) & (w > 0)
        img[grow] = s[grow] / w[grow, None]
        valid = valid | grow
    if (~valid).any():
        img[~valid] = img[valid].mean(axis=0) if valid.any() else 128.0
    return img


def bake_texture(mesh: trimesh.Trimesh, images, masks, cameras, size: int = 1024, views_per_texel: int = 3,
                 candidates: int = 4, mask_erosion_px: int = 2) -> trimesh.Trimesh:
    """A copy of ``mesh`` with a ``size`` x ``size`` texture atlas coloured from ``images``.

    ``images`` are RGB uint8 (H, W, 3); ``masks`` bool (H, W), True on the fruit; ``cameras``
    :class:`photogrammetry.cameras.Camera`. Per texel, the ``candidates`` most frontal views are
    tested for visibility and mask, and the best ``views_per_texel`` of those that pass are
    blended. ``result.metadata["texture"]`` reports the fraction of surface texels that some
    photo saw. Export with ``result.export("mesh.obj")`` (writes the MTL and PNG beside it).
    """
    from photogrammetry.mesh_raycast import Raycaster, camera_centre  # open3d: only when baking

    if not (len(images) == len(masks) == len(cameras)):
        raise InputError(None, f"{len(images)} images, {len(masks)} masks, {len(cameras)} cameras: need one of each")
    lo, hi = TEXTURE_SIZE_RANGE  # declared once (photogrammetry/options.py); add-berry checks it up front
    if not lo <= size <= hi:
        raise InputError(None, f"texture size {size} must be in [{lo}, {hi}]", field="size")
    for i, (im, c) in enumerate(zip(images, cameras)):
        if np.asarray(im).shape[:2] != (c.height, c.width) or np.asarray(im).ndim != 3:
            raise InputError(getattr(c, "name", f"view {i}"), f"expected an RGB image {c.height}x{c.width}, got {np.asarray(im).shape}")
    vmap, faces, uv = uv_atlas(mesh, size)
    verts = np.asarray(mesh.vertices)[vmap]
    normals = np.asarray(mesh.vertex_normals)[vmap]
    ids = rasterise_uv(faces, uv, size)
    ty, tx = np.nonzero(ids >= 0)
    f = ids[ty, tx]
    tex_px = np.stack([tx, ty], axis=1).astype(float)
    tri_px = uv_to_pixels(uv, size, size)[faces[f]]
    bary = _barycentric(tex_px, tri_px[:, 0], tri_px[:, 1], tri_px[:, 2])
    P = np.einsum("nk,nkj->nj", bary, verts[faces[f]])
    Nn = np.einsum("nk,nkj->nj", bary, normals[faces[f]])
    Nn /= np.maximum(np.linalg.norm(Nn, axis=1, keepdims=True), 1e-12)

    centres = np.array([camera_centre(c) for c in cameras])
    kernel = np.ones((2 * mask_erosion_px + 1,) * 2, np.uint8)
    eroded = [cv2.erode(np.asarray(m).astype(np.uint8), kernel) if mask_erosion_px > 0 else np.asarray(m).astype(np.uint8)
              for m in masks]
    rc = Raycaster(mesh)
    tol = 0.002 * float(mesh.scale)
    colour = np.zeros((len(P), 3))
    wsum = np.zeros(len(P))
    chunk = 100000
    k = min(candidates, len(cameras))
    for s in range(0, len(P), chunk):
        sl = slice(s, min(s + chunk, len(P)))
        p, n = P[sl], Nn[sl]
        d = centres[None, :, :] - p[:, None, :]
        cos = np.einsum("ncj,nj->nc", d, n) / np.linalg.norm(d, axis=2)
        order = np.argsort(-cos, axis=1)[:, :k]
        ok = np.zeros(order.shape, bool)
        col = np.zeros(order.shape + (3,))
        for ci in np.unique(order):
            rows, slots = np.nonzero(order == ci)
            rows = rows[cos[rows, ci] > 0.1]
            if len(rows) == 0:
                continue
            slots = np.nonzero(order[rows] == ci)[1]
            cam = cameras[ci]
            vis = rc.visible(p[rows] + n[rows] * tol * 0.5, cam, tol)
            uvp, _ = cam.project(p[rows])
            inside = vis & (sample_bilinear(eroded[ci], uvp) > 0.5)
            r2, s2 = rows[inside], slots[inside]
            ok[r2, s2] = True
            col[r2, s2] = sample_bilinear(np.asarray(images[ci]), uvp[inside])
        cos_sel = np.take_along_axis(cos, order, axis=1)
        # Keep the best `views_per_texel` passing views (order is already by angle).
        rank = np.cumsum(ok, axis=1)
        use = ok & (rank <= views_per_texel)
        w = np.where(use, np.clip(cos_sel, 0, 1) ** VIEW_WEIGHT_POWER, 0.0)
        colour[sl] = (w[..., None] * col).sum(1)
        wsum[sl] = w.sum(1)
    seen = wsum > 0
    tex = np.zeros((size, size, 3), np.float32)
    valid = np.zeros((size, size), bool)
    tex[ty[seen], tx[seen]] = colour[seen] / wsum[seen, None]
    valid[ty[seen], tx[seen]] = True
    tex = _fill_gutters(tex, valid)
    image = Image.fromarray(np.clip(tex + 0.5, 0, 255).astype(np.uint8), "RGB")
    material = trimesh.visual.material.SimpleMaterial(image=image, diffuse=[255, 255, 255, 255])
    out = trimesh.Trimesh(verts, faces, visual=trimesh.visual.TextureVisuals(uv=uv, image=image, material=material),
                          process=False)
    out.metadata["texture"] = {"size": int(size), "texels": int(len(P)), "seen_fraction": float(seen.mean()),
                               "atlas_utilisation": float(len(P)) / float(size * size)}
    return out
