"""The calyx (the green leaves at the stem) found from a scan's texture.

The paper's images mask out the calyx, so the renderer needs to know which faces are calyx. On a
real scan the leaves are the only green part of a ripe berry: sample the texture at each face's
texture coordinates, call a face calyx when its colour is green (hue between yellow-green and
cyan, saturated), and keep the largest connected green patch, which drops the odd greenish achene.
"""

from __future__ import annotations

import numpy as np

from straw3d.geometry import image_sampling

# Hue window of leaf green, degrees. Ripe flesh is ~340-20 deg and achenes are yellow (~40-55 deg),
# so the lower bound sits above yellow; white/grey texels have no reliable hue, hence the
# saturation floor.
GREEN_HUE_DEG = (62.0, 200.0)
MIN_SATURATION = 0.18
MIN_VALUE = 0.08
# A non-green island is absorbed into the calyx when smaller than this fraction of the calyx area.
HOLE_FRACTION = 0.1


def sample_texture(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Colours (N, 3) in [0, 1] of ``image`` (H, W, 3+) at texture coordinates ``uv`` (N, 2).

    OBJ/glTF texture coordinates have v = 0 at the bottom row of the image; values outside
    [0, 1] wrap (textures repeat). Bilinear interpolation between texel centres.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[:, :, None].repeat(3, axis=2)
    img = img[:, :, :3].astype(np.float64)
    if img.max(initial=0) > 1.0:
        img = img / 255.0
    return image_sampling.sample_texture(img, uv, border="wrap", dtype=np.float64)


def rgb_to_hsv(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) RGB in [0, 1] -> (N, 3) hue in degrees [0, 360), saturation, value."""
    rgb = np.asarray(rgb, dtype=np.float64)
    mx = rgb.max(axis=1)
    mn = rgb.min(axis=1)
    delta = mx - mn
    r, g, b = rgb.T
    safe = np.where(delta > 0, delta, 1.0)
    hue = np.where(mx == r, ((g - b) / safe) % 6.0,
                   np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0)) * 60.0
    hue = np.where(delta > 0, hue, 0.0)
    sat = np.where(mx > 0, delta / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([hue % 360.0, sat, mx], axis=1)


def is_calyx_colour(rgb: np.ndarray) -> np.ndarray:
    """Boolean (N,): leaf green, as opposed to red/white flesh and yellow achenes."""
    hsv = rgb_to_hsv(rgb)
    return ((hsv[:, 0] >= GREEN_HUE_DEG[0]) & (hsv[:, 0] <= GREEN_HUE_DEG[1])
            & (hsv[:, 1] >= MIN_SATURATION) & (hsv[:, 2] >= MIN_VALUE))


def face_colours(faces_uv: np.ndarray, uv: np.ndarray, image: np.ndarray) -> np.ndarray:
    """(F, 4, 3): texture colour at each face's three corners and its UV centroid."""
    corners = uv[faces_uv]  # (F, 3, 2)
    pts = np.concatenate([corners, corners.mean(axis=1, keepdims=True)], axis=1)
    return sample_texture(image, pts.reshape(-1, 2)).reshape(len(faces_uv), 4, 3)


def face_components(faces: np.ndarray, selected: np.ndarray) -> np.ndarray:
    """Connected-component label per selected face (edge-adjacent), -1 for unselected faces.

    ``faces`` must index position-merged vertices, or texture seams would split a patch.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    idx = np.flatnonzero(selected)
    labels = np.full(len(faces), -1, dtype=np.int64)
    if len(idx) == 0:
        return labels
    sub = np.sort(faces[idx], axis=1)
    edges = np.concatenate([sub[:, [0, 1]], sub[:, [1, 2]], sub[:, [0, 2]]])
    owner = np.tile(np.arange(len(idx)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    e, o = edges[order], owner[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    a, b = o[:-1][same], o[1:][same]
    n = len(idx)
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    labels[idx] = comp
    return labels


def calyx_faces_from_texture(faces_pos: np.ndarray, faces_uv: np.ndarray, uv: np.ndarray,
                             image: np.ndarray, areas: np.ndarray | None = None) -> np.ndarray:
    """Sorted indices of the calyx faces: green faces, largest connected patch (by area).

    ``faces_pos`` index position-merged vertices (for adjacency), ``faces_uv`` index ``uv``.
    A face is green when at least 3 of its 4 samples (corners and centre) are green, so faces
    straddling the leaf edge go with the fruit. Returns an empty array when nothing is green.
    """
    green = is_calyx_colour(face_colours(faces_uv, uv, image).reshape(-1, 3)).reshape(-1, 4)
    selected = green.sum(axis=1) >= 3
    labels = face_components(faces_pos, selected)
    if not selected.any():
        return np.zeros(0, dtype=np.int64)
    weights = np.ones(len(faces_pos)) if areas is None else np.asarray(areas, dtype=float)
    comp_area = np.bincount(labels[selected], weights=weights[selected])
    calyx = labels == int(np.argmax(comp_area))
    # Absorb small non-green islands inside the patch (the brown stem scar, a dark achene on a
    # leaf): each is a component of the complement much smaller than the calyx itself.
    rest = face_components(faces_pos, ~calyx)
    rest_area = np.bincount(rest[~calyx], weights=weights[~calyx])
    small = np.flatnonzero(rest_area < HOLE_FRACTION * weights[calyx].sum())
    calyx |= np.isin(rest, small) & ~calyx
    return np.flatnonzero(calyx).astype(np.int64)
