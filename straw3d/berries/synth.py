"""Procedural strawberries in the berry asset format, with exact key points (issue: pipeline).

The paper's 127 scans are not public; ``synth_berries`` makes a population like them: varied
length and width, shoulders, tip sharpness, lobes and bend, achenes painted in the texture, a
green calyx of separate sepal faces, half unripe (white/green) and half ripe (red).

Geometry. The fruit body is a closed surface of revolution (perturbed) around the top-tip line:
rings at equal arc length along the profile, a pole vertex at the top (the stem attachment: the
top key point) and one at the tip (the tip key point). Seam and pole vertices are duplicated for
the texture only, so the body is watertight once positions are merged. The sepals are open
strips lying just above the body's shoulders, radiating from a small disk around the top that
is left bare so the top stays visible; the disk's body faces and the sepals are the calyx
(``calyx_faces.npy``). The centre of mass is the body's; the frame then follows
docs/conventions.md exactly, as import-mesh would produce it.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from straw3d import atomic, seeds
from straw3d.berries import frame
from straw3d.berries.asset import BerryAsset, load_berry, validate_id, write_berry_yaml
from straw3d.berries.mesh_io import vertex_normals, write_obj
from straw3d.berries.synth_options import DEFAULT_FAMILIES, SynthOptions, as_options
from straw3d.berries.options import SyntheticConfig, check
from straw3d.config_file import default_of
from straw3d.errors import InputError

log = logging.getLogger(__name__)

# Texture atlas: the body uses v in [CALYX_STRIP_V, 1] (top of the image = the top of the fruit),
# the sepals share the strip v in [0, CALYX_STRIP_V].
CALYX_STRIP_V = 0.125
BODY_FACE_SHARE = 0.88
# the default generator (declared in berries/options.py); its output is kept as it was for existing seeds
SYNTH_VERSION = default_of(SyntheticConfig, "version")
# Version 2 (``synth-berries --version 2``): cultivar shape families, ripeness stages with the
# colour gradient of a ripening berry, achene pits as a normal map, subsurface scattering. FAMILIES
# are drawn uniformly unless options choose a mix (synth_options.SHAPE_FAMILIES adds "heart" and
# "wide", drawn only when chosen).
FAMILIES = DEFAULT_FAMILIES


@dataclass
class BerryShape:
    """Every random choice of one synthetic berry (lengths in metres, angles in radians)."""

    ripe: bool
    length: float
    width_ratio: float
    shoulder_t: float  # where along the axis (0 top .. 1 tip) the fruit is widest
    shoulder_exp: float  # < 0.5: broad flat shoulders; larger: rounder top
    tip_p: float  # taper of the lower part
    tip_q: float  # 1: conical, pointed tip; ~0.5: round tip
    dimple: float  # depth of the stem cavity
    lobe2: float
    lobe2_phase: float
    lobe3: float
    lobe3_phase: float
    bend: float  # tip offset across the axis, fraction of the length
    n_sepals: int
    sepal_length: float  # along the surface, from the bare disk
    sepal_width: float
    sepal_curl: float  # how far the sepal tips lift off the fruit
    sepal_phase: float
    disk_radius: float  # bare disk around the top
    achene_spacing: float
    body_rgb: tuple
    top_rgb: tuple  # body colour near the calyx (shoulder gradient)
    achene_rgb: tuple
    calyx_rgb: tuple
    # Version 2 only (None in version 1, and then left out of berry.yaml so v1 files do not change).
    family: str | None = None
    stage: str | None = None  # synth_skin.STAGES
    flatten: float | None = None  # cross-section depth / width (wedge-shaped berries are flat)
    transition_s: float | None = None  # where the shoulder colour turns into the tip colour
    transition_w: float | None = None
    pit_depth_m: float | None = None  # achene pit depth (normal map)
    subsurface_weight: float | None = None
    subsurface_scale_m: float | None = None
    # Set only by options (synth_options; None keeps v2's texture byte for byte).
    achene_contrast: float | None = None  # 1: v2's painted seeds and pits, 0: skin-coloured


def sample_shape(rng: np.random.Generator, ripe: bool) -> BerryShape:
    """Draw one berry's parameters. Ranges follow typical cultivated strawberries (2.5-5 cm)."""
    u = rng.uniform
    length = u(0.032, 0.052) if ripe else u(0.024, 0.042)
    if ripe:
        body = (u(0.62, 0.85), u(0.03, 0.12), u(0.08, 0.16))
        top = tuple(np.clip(np.array(body) + [u(0.0, 0.15), u(0.0, 0.25), u(0.0, 0.15)], 0, 1))
        achene = (u(0.75, 0.9), u(0.6, 0.75), u(0.2, 0.35))
    else:
        g = u(0.0, 1.0)  # 0: white, 1: green
        body = (0.9 - 0.25 * g + u(-0.03, 0.03), 0.9 - 0.1 * g, 0.78 - 0.35 * g)
        top = tuple(np.clip(np.array(body) - [u(0.05, 0.2), u(0.0, 0.08), u(0.1, 0.25)], 0, 1))
        achene = (u(0.65, 0.8), u(0.7, 0.8), u(0.3, 0.45))
    calyx = (u(0.15, 0.3), u(0.4, 0.58), u(0.1, 0.2))
    return BerryShape(
        ripe=ripe, length=length, width_ratio=u(0.72, 1.02), shoulder_t=u(0.18, 0.38),
        shoulder_exp=u(0.3, 0.6), tip_p=u(1.6, 2.6), tip_q=u(0.55, 0.95), dimple=u(0.0006, 0.0022),
        lobe2=u(0.0, 0.06), lobe2_phase=u(0, 2 * np.pi), lobe3=u(0.0, 0.04), lobe3_phase=u(0, 2 * np.pi),
        bend=u(-0.05, 0.05), n_sepals=int(rng.integers(5, 11)), sepal_length=length * u(0.3, 0.5),
        sepal_width=length * u(0.07, 0.12), sepal_curl=u(0.0005, 0.004), sepal_phase=u(0, 2 * np.pi),
        disk_radius=u(0.0015, 0.0025), achene_spacing=u(0.0030, 0.0042),
        body_rgb=tuple(map(float, body)), top_rgb=tuple(map(float, top)), achene_rgb=tuple(map(float, achene)),
        calyx_rgb=tuple(map(float, calyx)),
    )


# Per family: (width_ratio, shoulder_t, shoulder_exp, tip_p, tip_q, flatten) ranges. Conic: the
# common cultivar shape, a cone with rounded shoulders; wedge: broad flat shoulders, flattened
# cross-section; globose: nearly round, blunt tip; elongated: long and narrow. Drawn only when
# options choose them: heart, high rounded shoulders round a deep stem cavity (the dimple drawn
# below, times HEART_DIMPLE) over straight sides to a pointed tip; wide, wider than long (width
# ratio above 1.12, so width / length > 1 whatever the lobes do), shoulders low, tip blunt.
_FAMILY_RANGES = {
    "conic": ((0.74, 0.92), (0.2, 0.32), (0.35, 0.55), (1.6, 2.2), (0.75, 0.95), (0.92, 1.0)),
    "wedge": ((0.92, 1.12), (0.12, 0.22), (0.22, 0.38), (1.3, 1.8), (0.82, 1.0), (0.72, 0.86)),
    "globose": ((0.95, 1.12), (0.36, 0.5), (0.45, 0.7), (2.0, 2.8), (0.45, 0.62), (0.94, 1.0)),
    "elongated": ((0.52, 0.7), (0.18, 0.3), (0.35, 0.55), (1.4, 2.0), (0.6, 0.85), (0.9, 1.0)),
    "heart": ((0.95, 1.1), (0.2, 0.3), (0.6, 0.85), (1.1, 1.45), (0.9, 1.0), (0.86, 0.96)),
    "wide": ((1.12, 1.32), (0.28, 0.42), (0.4, 0.65), (1.8, 2.6), (0.5, 0.75), (0.86, 0.98)),
}
# A low-contrast achene's pit shade (synth_options achene_contrast): the share of v2's pit colour
# at the rim for contrast 1 (v2 paints 0.5 over the whole pit); set with FIELD_LOOK's contrast so
# the shade matches the YCB scan's (docs/berry_asset.md "Field-like berries").
DIMPLE_SHADE = 0.3
HEART_DIMPLE = 1.8  # a heart's stem cavity, times the drawn dimple
WIDE_LENGTH = 0.88  # wide berries are short, times the drawn length


def _pick(rng: np.random.Generator, weights: dict) -> str:
    """One name of ``weights`` (name -> weight, sum 1) drawn with those probabilities."""
    names = list(weights)
    cum = np.cumsum([weights[n] for n in names])
    return names[min(int(np.searchsorted(cum, rng.uniform() * cum[-1], side="right")), len(names) - 1)]


def sample_shape_v2(rng: np.random.Generator, options: SynthOptions | None = None) -> BerryShape:
    """Version 2: a shape family and a ripeness stage, then every parameter, all from ``rng``.

    ``options`` (synth_options) choose the family and stage mix, the skin and the achene
    contrast; without them (or with none set) the draw is version 2's own, number for number.
    """
    from straw3d.berries.synth_skin import STAGES, stage_colours

    opts = options or SynthOptions()
    u = rng.uniform
    family = FAMILIES[int(rng.integers(len(FAMILIES)))] if opts.shapes is None else _pick(rng, opts.shapes)
    stage = list(STAGES)[int(rng.integers(len(STAGES)))] if opts.ripeness is None else _pick(rng, opts.ripeness)
    ripe = STAGES[stage][4]
    wr, st, se, tp, tq, fl = (u(*r) for r in _FAMILY_RANGES[family])
    length = u(0.03, 0.052) if ripe else u(0.022, 0.045)
    if family == "elongated":
        length *= 1.12
    elif family == "wide":
        length *= WIDE_LENGTH
    colours = stage_colours(stage, rng, skin=opts.skin)
    calyx = (u(0.15, 0.3), u(0.4, 0.58), u(0.1, 0.2))
    shape = BerryShape(
        ripe=ripe, length=length, width_ratio=wr, shoulder_t=st, shoulder_exp=se, tip_p=tp, tip_q=tq,
        dimple=u(0.0006, 0.0022), lobe2=u(0.0, 0.05), lobe2_phase=u(0, 2 * np.pi), lobe3=u(0.0, 0.035),
        lobe3_phase=u(0, 2 * np.pi), bend=u(-0.04, 0.04), n_sepals=int(rng.integers(5, 11)),
        sepal_length=length * u(0.3, 0.5), sepal_width=length * u(0.07, 0.12), sepal_curl=u(0.0005, 0.004),
        sepal_phase=u(0, 2 * np.pi), disk_radius=u(0.0015, 0.0025), achene_spacing=u(0.0028, 0.0040),
        body_rgb=colours["body_rgb"], top_rgb=colours["top_rgb"], achene_rgb=colours["achene_rgb"],
        calyx_rgb=tuple(map(float, calyx)), family=family, stage=stage, flatten=fl,
        transition_s=colours["transition_s"], transition_w=colours["transition_w"],
        pit_depth_m=u(0.0002, 0.00045), subsurface_weight=u(0.12, 0.3) if ripe else u(0.05, 0.15),
        subsurface_scale_m=u(0.0015, 0.004), achene_contrast=opts.achene_contrast,
    )
    if family == "heart":
        shape.dimple *= HEART_DIMPLE
    return shape


def _profile(shape: BerryShape, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised radius (0..1) and height (metres, top pole at -dimple) along t in [0, 1]."""
    ts = shape.shoulder_t
    w = np.clip(t / ts, 0.0, 1.0)
    upper = (1.0 - (1.0 - w) ** 2) ** shape.shoulder_exp
    uu = np.clip((t - ts) / (1.0 - ts), 0.0, 1.0)
    lower = np.clip(1.0 - uu**shape.tip_p, 0.0, 1.0) ** shape.tip_q
    r = np.where(t < ts, upper, lower)
    y = -t * shape.length - shape.dimple * (1.0 - w) ** 4  # the stem cavity: pole sunk below shoulders
    return r, y


def _surface(shape: BerryShape, t: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Body points (..., 3) in the construction frame (axis +y up, top pole near the origin)."""
    r, y = _profile(shape, t)
    lobes = 1.0 + np.sqrt(np.sin(np.pi * t)) * (shape.lobe2 * np.cos(2 * (phi - shape.lobe2_phase))
                                                + shape.lobe3 * np.cos(3 * (phi - shape.lobe3_phase)))
    rad = 0.5 * shape.length * shape.width_ratio * r * lobes
    bend = shape.bend * shape.length * t**2
    z = -rad * np.sin(phi)
    if shape.flatten is not None:  # version 2 only: v1 surfaces stay bit-identical
        z = z * shape.flatten
    return np.stack([rad * np.cos(phi) + bend, y, z], axis=-1)


def _arc_length_rings(shape: BerryShape, n_rings: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t of n_rings-1 interior rings at equal arc length along the mean profile; (t, s) samples."""
    t = np.linspace(0.0, 1.0, 4001)
    r, y = _profile(shape, t)
    rad = 0.5 * shape.length * shape.width_ratio * r
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(rad), np.diff(y)))])
    s /= s[-1]
    rings = np.interp(np.arange(1, n_rings) / n_rings, s, t)
    return rings, t, s


def _grid_sizes(faces: int) -> tuple[int, int, int]:
    body = BODY_FACE_SHARE * faces
    n_seg = max(12, int(round(np.sqrt(body / 2 * 1.3))))
    n_rings = max(8, int(round(body / (2 * n_seg))))
    return n_seg, n_rings, max(4, int(round((1 - BODY_FACE_SHARE) * faces / 40)))


def build_mesh(shape: BerryShape, faces: int = 4000):
    """(vertices, faces, uv, calyx face indices, top, tip, info) in the construction frame."""
    n_seg, n_rings, n_leaf = _grid_sizes(faces)
    rings, t_dense, s_dense = _arc_length_rings(shape, n_rings)
    phi = np.linspace(0.0, 2 * np.pi, n_seg + 1)  # last column duplicates the first (texture seam)
    tt, pp = np.meshgrid(rings, phi, indexing="ij")
    grid = _surface(shape, tt, pp)
    grid[:, -1] = grid[:, 0]  # bit-identical seam, so merging positions closes it (sin(2 pi) != 0)
    grid = grid.reshape(-1, 3)
    s_rings = np.interp(rings, t_dense, s_dense)
    v_of = lambda s: 1.0 - s * (1.0 - CALYX_STRIP_V)  # noqa: E731  body texture rows, top at v = 1
    uv_grid = np.stack([pp / (2 * np.pi), v_of(np.broadcast_to(s_rings[:, None], pp.shape))], -1).reshape(-1, 2)
    top = _surface(shape, np.array(0.0), np.array(0.0))
    tip = _surface(shape, np.array(1.0), np.array(0.0))
    cols = n_seg + 1
    # Poles: one copy per segment so each fan triangle gets its own u (positions identical).
    n_grid = len(grid)
    top_idx = n_grid + np.arange(n_seg)
    tip_idx = n_grid + n_seg + np.arange(n_seg)
    pole_u = (np.arange(n_seg) + 0.5) / n_seg
    V = [grid, np.repeat(top[None], n_seg, 0), np.repeat(tip[None], n_seg, 0)]
    UV = [uv_grid, np.stack([pole_u, np.ones(n_seg)], 1), np.stack([pole_u, np.full(n_seg, CALYX_STRIP_V)], 1)]
    k = np.arange(n_seg)
    F = [np.stack([top_idx, k + 1, k], 1)]  # fan around the top pole
    for i in range(len(rings) - 1):
        a = i * cols + k
        b = (i + 1) * cols + k
        F += [np.stack([a, a + 1, b], 1), np.stack([a + 1, b + 1, b], 1)]
    last = (len(rings) - 1) * cols + k
    F.append(np.stack([tip_idx, last, last + 1], 1))
    body_V = np.concatenate(V)
    body_F = np.concatenate(F)
    if not frame.outward_winding(body_V, body_F):
        body_F = body_F[:, ::-1].copy()
    # The bare disk round the top belongs to the calyx: the top ring fan and rings inside the disk.
    radius_rings = 0.5 * shape.length * shape.width_ratio * _profile(shape, rings)[0]
    disk_rings = max(1, int(np.searchsorted(radius_rings, shape.disk_radius)))
    disk_faces = np.arange(n_seg * (1 + 2 * (disk_rings - 1)))

    leaf_V, leaf_F, leaf_UV = _sepals(shape, n_leaf, offset=len(body_V), t_dense=t_dense, s_dense=s_dense,
                                      disk_t=rings[disk_rings - 1])
    vertices = np.concatenate([body_V, leaf_V])
    uv = np.concatenate([np.concatenate(UV), leaf_UV])
    all_F = np.concatenate([body_F, leaf_F])
    calyx = np.concatenate([disk_faces, len(body_F) + np.arange(len(leaf_F))]).astype(np.int64)
    info = {"n_seg": n_seg, "n_rings": n_rings, "body_faces": int(len(body_F)), "disk_rings": disk_rings,
            "s_rings": s_rings, "radius_rings": radius_rings}
    return vertices, all_F, uv, calyx, top, tip, info


def _surface_normal(shape: BerryShape, t: np.ndarray, phi: np.ndarray) -> np.ndarray:
    eps = 1e-5
    dt = _surface(shape, t + eps, phi) - _surface(shape, t - eps, phi)
    dp = _surface(shape, t, phi + eps) - _surface(shape, t, phi - eps)
    n = np.cross(dt, dp)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    # Outward: away from the axis point at the same height.
    p = _surface(shape, t, phi)
    out = p - np.stack([shape.bend * shape.length * t**2, p[..., 1], np.zeros_like(t)], -1)
    sign = np.sign(np.einsum("...i,...i->...", n, out))
    return n * np.where(sign == 0, 1.0, sign)[..., None]


def _sepals(shape: BerryShape, n_along: int, offset: int, t_dense, s_dense, disk_t: float):
    """Sepal strips: rows of (left, centre, right) points along each sepal, closing at a tip point."""
    _, y = _profile(shape, t_dense)
    r, _ = _profile(shape, t_dense)
    rad = 0.5 * shape.length * shape.width_ratio * r
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(rad), np.diff(y)))])  # metres
    s0 = np.interp(disk_t, t_dense, arc)
    a = np.linspace(0.0, 1.0, n_along + 1)[:-1]  # rows; the tip point closes the strip
    t_rows = np.interp(s0 + a * shape.sepal_length, arc, t_dense)
    t_tip = np.interp(s0 + shape.sepal_length, arc, t_dense)
    half_w = 0.5 * shape.sepal_width * (0.25 + np.sin(np.pi * np.clip(a, 0, 1)) ** 0.8) / 1.25
    verts, faces_, uvs = [], [], []
    for k in range(shape.n_sepals):
        phi_k = shape.sepal_phase + 2 * np.pi * k / shape.n_sepals
        # Stagger the sepals' height slightly so overlapping bases do not z-fight.
        lift = 0.00025 + 0.00004 * k + shape.sepal_curl * a**2
        rr = np.maximum(np.linalg.norm(_surface(shape, t_rows, np.full_like(t_rows, phi_k))[:, [0, 2]]
                                       - np.stack([shape.bend * shape.length * t_rows**2, 0 * t_rows], 1), axis=1),
                        1e-4)
        dphi = half_w / rr
        rows = []
        for side in (-1.0, 0.0, 1.0):
            ph = phi_k + side * dphi
            p = _surface(shape, t_rows, ph) + _surface_normal(shape, t_rows, ph) * lift[:, None]
            rows.append(p)
        tipp = (_surface(shape, np.array(t_tip), np.array(phi_k))
                + _surface_normal(shape, np.array(t_tip), np.array(phi_k)) * (0.00025 + 0.00004 * k + shape.sepal_curl))
        base = offset + sum(len(v) for v in verts)
        block = np.concatenate([np.stack(rows, 1).reshape(-1, 3), tipp[None]])
        verts.append(block)
        n = len(t_rows)
        idx = base + np.arange(3 * n).reshape(n, 3)
        tip_i = base + 3 * n
        for i in range(n - 1):
            l0, c0, r0 = idx[i]
            l1, c1, r1 = idx[i + 1]
            faces_ += [[l0, c0, l1], [c0, c1, l1], [c0, r0, c1], [r0, r1, c1]]
        l0, c0, r0 = idx[n - 1]
        faces_ += [[l0, c0, tip_i], [c0, r0, tip_i]]
        # All sepals share one patch of the calyx strip: u along the sepal, v across it.
        ua = 0.02 + 0.96 * np.concatenate([np.repeat(a, 3), [1.0]])
        va = CALYX_STRIP_V * (0.5 + 0.4 * np.concatenate([np.tile([-1.0, 0.0, 1.0], n), [0.0]]))
        uvs.append(np.stack([ua, va], 1))
    f = np.asarray(faces_, dtype=np.int64)
    # Sepal faces face away from the fruit; a strawberry is star-shaped about a point inside it on
    # the axis, so "away" is away from that point.
    V = np.concatenate(verts)
    tri = V[f - offset]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inside = np.array([0.0, -0.4 * shape.length, 0.0])
    flip = np.einsum("ij,ij->i", nrm, tri.mean(1) - inside) < 0
    f[flip] = f[flip][:, ::-1]
    return V, f, np.concatenate(uvs)


def paint_texture(shape: BerryShape, info: dict, px: int, rng: np.random.Generator,
                  height: np.ndarray | None = None) -> np.ndarray:
    """RGB uint8 (px, px): body colour with a shoulder gradient and mottling, achenes as pits
    with a bright seed, the bare disk and the sepal strip in the calyx's green.

    Version 2 (``shape.stage`` set): the ripeness stage's shoulder-to-tip gradient, and, when
    ``height`` (body rows x px, metres) is given, each achene's pit added to it for the normal map.
    """
    H = W = px
    body_rows = int(round((1.0 - CALYX_STRIP_V) * H))
    s = (np.arange(body_rows) + 0.5) / body_rows  # 0 at the top of the fruit
    u = (np.arange(W) + 0.5) / W
    ss, uu = np.meshgrid(s, u, indexing="ij")
    if shape.stage is not None:
        from straw3d.berries.synth_skin import body_colour

        body = body_colour(shape, ss)
    else:
        grad = np.clip(1.0 - ss / 0.35, 0.0, 1.0) ** 1.5
        body = np.array(shape.body_rgb) * (1 - grad[..., None]) + np.array(shape.top_rgb) * grad[..., None]
    mottle = np.zeros_like(ss)
    for _ in range(6):  # low-frequency variation; integer frequency in u keeps the seam continuous
        fu, fs = int(rng.integers(1, 6)), rng.uniform(1, 8)
        mottle += rng.uniform(0.01, 0.03) * np.sin(2 * np.pi * (fu * uu + fs * ss) + rng.uniform(0, 2 * np.pi))
    img = np.clip(body * (1 + mottle[..., None]), 0, 1)
    # Achenes on a golden-angle spiral, uniform in surface area.
    s_r, rad_r = info["s_rings"], info["radius_rings"]
    meridian = meridian_length(shape)
    area_density = np.concatenate([[0.0], np.cumsum(np.diff(s_r) * 0.5 * (rad_r[1:] + rad_r[:-1]))])
    area_density /= area_density[-1]
    total_area = 2 * np.pi * float(np.sum(np.diff(s_r) * meridian * 0.5 * (rad_r[1:] + rad_r[:-1])))
    n_ach = int(total_area / shape.achene_spacing**2)
    golden = np.pi * (3 - np.sqrt(5))
    q = (np.arange(n_ach) + 0.5) / n_ach
    s_a = np.interp(q, area_density, s_r) + rng.normal(0, 0.004, n_ach)
    u_a = (np.arange(n_ach) * golden / (2 * np.pi) + rng.normal(0, 0.01, n_ach)) % 1.0
    r_a = np.interp(s_a, s_r, rad_r)
    seed_r = shape.achene_spacing * rng.uniform(0.08, 0.11)
    pit = np.array(shape.body_rgb) * 0.55
    for sa, ua, ra in zip(s_a, u_a, r_a):
        if ra < shape.disk_radius * 1.5 or not 0.0 < sa < 0.985:
            continue
        a_v = 2.0 * seed_r / meridian * body_rows  # pit half-height in texels
        a_u = 2.0 * seed_r / (2 * np.pi * ra) * W
        cy, cx = sa * body_rows, ua * W
        ys = np.arange(int(cy - a_v) - 1, int(cy + a_v) + 2)
        xs = np.arange(int(cx - a_u) - 1, int(cx + a_u) + 2)
        ys = ys[(ys >= 0) & (ys < body_rows)]
        dy = ((ys + 0.5 - cy) / a_v)[:, None]
        dx = ((xs + 0.5 - cx) / a_u)[None, :]
        d2 = dy**2 + dx**2
        xw = xs % W
        patch = img[np.ix_(ys, xw)]
        if shape.achene_contrast is None:  # v2's (and v1's) painted pit and seed, as they were
            patch = np.where((d2 <= 1.0)[..., None], 0.5 * patch + 0.5 * pit, patch)
            patch = np.where((d2 <= 0.3)[..., None], np.array(shape.achene_rgb), patch)
        else:
            patch = _achene_dimple(patch, d2, pit, np.array(shape.achene_rgb), shape.achene_contrast)
        img[np.ix_(ys, xw)] = patch
        if height is not None:
            from straw3d.berries.synth_skin import pit_height

            pit_height(height, ys, xw, dy, dx, shape.pit_depth_m)
    # The bare disk round the top, and the sepal strip.
    disk_s = s_r[info["disk_rings"] - 1] if info["disk_rings"] > 0 else 0.0
    calyx = np.array(shape.calyx_rgb)
    disk_rows = int(np.ceil(disk_s * body_rows)) + 1
    img[:disk_rows] = calyx * 0.85
    strip = np.broadcast_to(calyx, (H - body_rows, W, 3)).copy()
    vv = (np.arange(H - body_rows) + 0.5) / (H - body_rows)
    vein = np.exp(-(((vv - 0.5) / 0.06) ** 2))[:, None, None]  # the midrib along each sepal
    strip = strip * (1 - 0.3 * vein) + 0.3 * vein * np.clip(calyx + 0.15, 0, 1)
    full = np.concatenate([img, strip], axis=0)
    return (np.clip(full, 0, 1) * 255 + 0.5).astype(np.uint8)


def _achene_dimple(patch: np.ndarray, d2: np.ndarray, pit: np.ndarray, achene: np.ndarray, c: float) -> np.ndarray:
    """A low-contrast achene: a soft seed blended into the skin with weight ``c`` at its centre
    (1: the seed's own colour, as v2 paints it) in a shaded ring (the pit's rim, DIMPLE_SHADE x
    ``c`` of v2's pit colour), so with a low ``c`` the achene reads as a dimple (the normal map's
    pit) holding a seed close to the skin's colour."""
    seed = np.sqrt(np.clip(1.0 - d2 / 0.3, 0.0, 1.0))[..., None]
    ring = DIMPLE_SHADE * c * np.sqrt(np.clip(1.0 - d2, 0.0, 1.0))[..., None] * (1.0 - seed)
    patch = patch * (1.0 - ring) + ring * pit
    return patch * (1.0 - c * seed) + c * seed * achene


def meridian_length(shape: BerryShape) -> float:
    """The body's profile length from the top pole to the tip pole (metres)."""
    t = np.linspace(0, 1, 4001)
    r, y = _profile(shape, t)
    rad = 0.5 * shape.length * shape.width_ratio * r
    return float(np.hypot(np.diff(rad), np.diff(y)).sum())


def _normal_map(shape: BerryShape, info: dict, px: int, height: np.ndarray) -> np.ndarray:
    body_rows = height.shape[0]
    s = (np.arange(body_rows) + 0.5) / body_rows
    rad = np.maximum(np.interp(s, info["s_rings"], info["radius_rings"]), 1e-4)
    from straw3d.berries.synth_skin import normal_map

    return normal_map(height, 2 * np.pi * rad / px, meridian_length(shape) / body_rows, px)


def _check_version(version, opts: SynthOptions, where) -> None:
    check("version", version, where)
    if version == 1 and not opts.is_default():
        raise InputError(where, f"options {sorted(opts.record())} need version 2 (synth-berries --version 2); "
                                f"version 1 has none", field="version")


def draw_shape(seed: int, ripe: bool, version: int = SYNTH_VERSION,
               options=None) -> tuple[BerryShape, np.random.Generator]:
    """The parameters of the berry ``seed`` draws (no mesh, no texture), and the generator left
    where the texture's draws start: exactly what :func:`synth_berry` draws first."""
    opts = as_options(options)
    _check_version(version, opts, None)
    rng = np.random.default_rng(seed)
    return (sample_shape(rng, ripe) if version == 1 else sample_shape_v2(rng, opts)), rng


def population_shapes(n: int, seed: int, version: int = SYNTH_VERSION, options=None) -> list[BerryShape]:
    """The parameters of berries 0..n-1 of ``synth_berries(n, ..., seed, version, options)``,
    drawn without meshing or painting them (as cheap as the draw itself)."""
    return [draw_shape(seeds.derive_seed(seed, "synth", i), ripe=(i % 2 == 1), version=version, options=options)[0]
            for i in range(n)]


def synth_berry(berry_id: str, out_dir, seed: int, ripe: bool, faces: int = 4000, texture_px: int = 512,
                overwrite: bool = False, population: dict | None = None, version: int = SYNTH_VERSION,
                options=None) -> BerryAsset:
    """One procedural berry ``out_dir/<berry_id>/`` drawn from ``seed``.

    Version 1 draws its colours from ``ripe``; version 2 draws its shape family and ripeness stage
    (``ripe`` is ignored) and adds a normal map of the achene pits and subsurface scattering.
    ``options`` (version 2 only; synth_options): the ripeness and shape mix, the skin, the
    achenes' contrast and the skin's gloss; none set draws exactly what version 2 draws.
    """
    from PIL import Image

    validate_id(berry_id, out_dir)
    opts = as_options(options)
    _check_version(version, opts, out_dir)
    shape, rng = draw_shape(seed, ripe, version, opts)
    V, F, UV, calyx, top, tip, info = build_mesh(shape, faces)
    body = F[: info["body_faces"]]
    com, method, volume = frame.centre_of_mass(V, body)
    if method != "volume":
        raise AssertionError(f"synthetic body of {berry_id} is not watertight ({method})")
    # Yaw: the construction x axis (the bend and the lobes' phases are random, so nothing is lost).
    R = frame.berry_rotation(top, tip, np.array([1.0, 0.0, 0.0]))
    Vb = (V - com) @ R.T
    top_b, tip_b = R @ (top - com), R @ (tip - com)
    height = np.zeros((int(round((1.0 - CALYX_STRIP_V) * texture_px)), texture_px)) if version == 2 else None
    texture = paint_texture(shape, info, texture_px, rng, height=height)
    material = None
    if version == 2:
        material = {"normal_map": "normal.png", "normal_strength": 1.0,
                    "subsurface_weight": round(float(shape.subsurface_weight), 4),
                    "subsurface_radius": [1.0, 0.35, 0.22],  # red light travels furthest in the flesh
                    "subsurface_scale_m": round(float(shape.subsurface_scale_m), 6)}
        if opts.roughness is not None:  # the skin's gloss, only when chosen (else render.roughness)
            material["roughness"] = opts.roughness
        if opts.specular is not None:
            material["specular"] = opts.specular
    out = Path(out_dir) / berry_id
    with atomic.atomic_dir(out, overwrite=overwrite) as tmp:
        Image.fromarray(texture).save(tmp / "texture.png", optimize=False)
        if height is not None:
            Image.fromarray(_normal_map(shape, info, texture_px, height)).save(tmp / "normal.png", optimize=False)
        write_obj(tmp, Vb, F, UV, "texture.png", normals=_normals(Vb, F, info["body_faces"]))
        np.save(tmp / "calyx_faces.npy", calyx)
        params = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(shape).items() if v is not None}
        asset = BerryAsset(
            root=tmp, id=berry_id, mesh="mesh.obj", keypoints_3d={"top": top_b, "tip": tip_b}, units="m",
            calyx_faces="calyx_faces.npy", cultivar="synthetic", ripeness="ripe" if shape.ripe else "unripe",
            source="synthetic", licence="CC0-1.0 (generated by Straw3D)", attribution="Straw3D synth-berries",
            material=material,
            extra={
                "synth": {"version": int(version), "seed": int(seed), **(population or {}),
                          **({"options": opts.record()} if opts.record() else {}),
                          "params": _rounded(params)},
                "stats": {"vertices": int(len(Vb)), "faces": int(len(F)), "body_faces": info["body_faces"],
                          "length_m": round(float(np.linalg.norm(top_b - tip_b)), 6),
                          "width_m": round(float(np.ptp(Vb[:, [0, 2]], axis=0).max()), 6),
                          "volume_m3": float(f"{volume:.6g}")},
            },
        )
        write_berry_yaml(asset)
        tmp.chmod(0o755)
        for f in tmp.iterdir():
            f.chmod(0o644)
    return load_berry(out)


def _normals(V: np.ndarray, F: np.ndarray, n_body: int) -> np.ndarray:
    """Smooth normals for the body and, separately, the sepals (which must not bend the body's)."""
    n = np.zeros_like(V)
    body_v = np.unique(F[:n_body])
    leaf_v = np.unique(F[n_body:])
    n[body_v] = vertex_normals(V, F[:n_body])[body_v]
    if len(leaf_v):
        n[leaf_v] = vertex_normals(V, F[n_body:])[leaf_v]
    return n


def _rounded(d):
    if isinstance(d, dict):
        return {k: _rounded(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_rounded(v) for v in d]
    if isinstance(d, float):
        return float(f"{d:.6g}")
    return d


def synth_berries(n: int, out_dir, seed: int, faces: int = 4000, texture_px: int = 512,
                  overwrite: bool = False, version: int = SYNTH_VERSION, options=None) -> list[BerryAsset]:
    """``n`` procedural berries ``out_dir/synth_s<seed>_<i>/``, alternately unripe and ripe
    (version 2: ``synth2_s<seed>_<i>/``, shape family and ripeness stage drawn per berry;
    ``options``: :class:`~straw3d.berries.synth_options.SynthOptions` or a mapping of
    :func:`~straw3d.berries.synth_options.synth_options` keywords, version 2 only, recorded in
    each berry.yaml as ``synth.options``).

    Berry i draws everything from ``derive_seed(seed, "synth", i)`` (recorded in its
    berry.yaml), so berry i is the same whatever ``n`` is. A berry folder that already holds the
    same berry (same seed, settings and generator version, hash intact) is kept as it is, so an
    interrupted run can simply be repeated; any other existing folder is refused before anything
    is written, unless ``overwrite``.
    """
    for name, value in (("n", n), ("seed", seed), ("faces", faces), ("texture_px", texture_px)):
        check(name, int(value) if isinstance(value, np.integer) else value, out_dir)
    opts = as_options(options, source=out_dir)
    _check_version(version, opts, out_dir)
    out_dir = Path(out_dir)
    plan = []
    prefix = "synth" if version == 1 else f"synth{version}"
    for i in range(n):
        berry_id = f"{prefix}_s{int(seed)}_{i:03d}"
        population = {"population_seed": int(seed), "index": i, "faces_requested": int(faces),
                      "texture_px": int(texture_px)}
        s = seeds.derive_seed(seed, "synth", i)
        # A berry made without options has no synth.options (None), as before they existed.
        want = dict(population, seed=s, version=version, options=opts.record())
        done = None if overwrite else _existing(out_dir / berry_id, want)
        plan.append((berry_id, s, population, done))
    assets = []
    for i, (berry_id, s, population, done) in enumerate(plan):
        if done is None:
            done = synth_berry(berry_id, out_dir, s, ripe=(i % 2 == 1), faces=faces, texture_px=texture_px,
                               overwrite=overwrite, population=population, version=version, options=opts)
            log.info("synthetic berry %s (%s)", berry_id, done.ripeness)
        assets.append(done)
    return assets


def _existing(folder: Path, want: dict) -> BerryAsset | None:
    """The asset in ``folder`` when it is exactly the berry ``want`` describes; None when there is
    no folder; InputError when the folder holds something else."""
    if not folder.exists():
        return None
    try:
        asset = load_berry(folder)
        have = asset.extra.get("synth", {})
        same = all(have.get(k) == v for k, v in want.items())
    except InputError:
        same = False
    if not same:
        raise InputError(folder, "berry folder exists and is not this berry (other seed, settings or version, "
                         "or damaged): pass overwrite (--overwrite) to replace it")
    return asset
