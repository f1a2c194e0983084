"""The scene around the berry (``render.scene``, issue 16): peduncle, leaves, neighbouring berries.

Pure numpy: meshes, textures and poses are made here and handed to the Blender worker, which
renders them in the same view as the berry (occluders are rendered, never pasted). Every random
choice comes from the dataset seed: the peduncle from ``(seed, "scene", berry_id, "peduncle")``
(one stem per berry, the same in all its views), the leaf textures from
``(seed, "scene", berry_id, "leaf_texture", k)``, and each view's occluders from its own view seed,
``(view_seed, "scene", try)`` for the ``try``-th draw. The crop is planned from the berry alone
(:mod:`straw3d.render.plan`), so occluders never move it.

All meshes are in the berry frame (the Blender world). The planned occluded fraction of a draw is
measured with the z-buffer of :mod:`straw3d.render.raster` (berry vs. occluders); the sample's
labelled fraction comes from the rendered masks instead (docs/render.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from straw3d import seeds
from straw3d.geometry.rotations import rot_x, rot_y, rot_z
from straw3d.render.config import RenderConfig
from straw3d.render.raster import depth_map

N_LEAF_TEXTURES = 3
TUBE_SIDES = 10
TUBE_SEGMENTS = 24


@dataclass
class SceneMesh:
    """One occluder mesh (in its own frame; an :class:`Occluder` places it) and its texture."""

    name: str
    kind: str
    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3)
    uv: np.ndarray  # (V, 2), OBJ convention
    texture: np.ndarray | str  # (H, W, 3) uint8 RGB, or the key of a shared texture (``leaf0``..)
    source: str = ""  # a neighbour's berry id; "" for procedural meshes


@dataclass
class Occluder:
    mesh: str  # SceneMesh.name
    kind: str
    matrix: np.ndarray  # 4x4, mesh frame -> berry frame

    def to_job(self) -> dict:
        return {"mesh": self.mesh, "kind": self.kind, "matrix": self.matrix.tolist()}


@dataclass
class ViewScene:
    """The occluders of one view and how the draw went."""

    occluders: list[Occluder]
    planned_fraction: float
    tries: int  # draws made
    within_target: bool
    chosen: int = 0  # the draw kept (0-based): the first inside the target, else the closest
    draws: list[dict] = field(default_factory=list)  # per occluder: kind and its parameters

    def to_meta(self, config: RenderConfig) -> dict:
        return {"occluders": self.draws, "target_fraction": [float(x) for x in config.scene.occluded_fraction],
                "planned_fraction": float(self.planned_fraction), "tries": int(self.tries), "chosen": int(self.chosen),
                "within_target": bool(self.within_target)}


@dataclass
class Peduncle:
    mesh: SceneMesh
    picking_point: np.ndarray  # berry frame, on the centre line
    picking_faces: np.ndarray  # the stem faces around the picking point (the point is inside them)
    params: dict


def placed(mesh: SceneMesh, occ: Occluder) -> tuple[np.ndarray, np.ndarray]:
    """(vertices in the berry frame, faces) of a placed occluder."""
    M = occ.matrix
    return mesh.vertices @ M[:3, :3].T + M[:3, 3], mesh.faces


# ---- the peduncle ---------------------------------------------------------------------------

def _uniform(rng, interval) -> float:
    lo, hi = float(interval[0]), float(interval[1])
    return float(rng.uniform(lo, hi)) if hi > lo else lo


def peduncle(seed: int, berry_id: str, top, config: RenderConfig) -> Peduncle:
    """The berry's stem: a tube from ``top`` along +y (the berry axis, away from the tip), its centre
    line a circular arc turning by a seeded angle towards a seeded side; radius tapers by 30 %.
    The tube's base ring is centred on the top key point and left open (it sits on the calyx)."""
    P = config.scene.peduncle
    rng = seeds.rng(seed, "scene", berry_id, "peduncle")
    length, radius = _uniform(rng, P.length_m), _uniform(rng, P.radius_m)
    bend, side = np.radians(_uniform(rng, P.bend_deg)), float(rng.uniform(0.0, 2 * np.pi))
    frac = _uniform(rng, P.picking_fraction)
    up = np.array([0.0, 1.0, 0.0])
    h = np.array([np.cos(side), 0.0, np.sin(side)])  # the side it bends towards
    s = np.linspace(0.0, length, TUBE_SEGMENTS + 1)

    def centre(si):
        a = bend * si / length
        if bend < 1e-9:
            return np.asarray(top, float) + si * up, up
        rb = length / bend
        return (np.asarray(top, float) + rb * (np.sin(a) * up + (1 - np.cos(a)) * h),
                np.cos(a) * up + np.sin(a) * h)

    b = np.cross(h, up)  # constant binormal of a planar arc
    verts, uvs = [], []
    for i, si in enumerate(s):
        c, tangent = centre(si)
        n = np.cross(b, tangent)
        r = radius * (1.0 - 0.3 * si / length)
        for k in range(TUBE_SIDES):
            ang = 2 * np.pi * k / TUBE_SIDES
            verts.append(c + r * (np.cos(ang) * n + np.sin(ang) * b))
            uvs.append([k / TUBE_SIDES, si / length])
    verts.append(centre(length)[0])  # cap centre at the far end
    uvs.append([0.5, 1.0])
    faces = []
    for i in range(TUBE_SEGMENTS):
        for k in range(TUBE_SIDES):
            a0, a1 = i * TUBE_SIDES + k, i * TUBE_SIDES + (k + 1) % TUBE_SIDES
            faces += [[a0, a1, a1 + TUBE_SIDES], [a0, a1 + TUBE_SIDES, a0 + TUBE_SIDES]]
    cap = len(verts) - 1
    last = TUBE_SEGMENTS * TUBE_SIDES
    faces += [[last + k, cap, last + (k + 1) % TUBE_SIDES] for k in range(TUBE_SIDES)]
    faces = np.asarray(faces, np.int64)
    seg = int(min(TUBE_SEGMENTS - 1, np.floor(frac * TUBE_SEGMENTS)))
    # The picking point is inside the tube: the walls of its own and the neighbouring segments
    # are what it is "on", not what hides it.
    lo, hi = max(0, seg - 1), min(TUBE_SEGMENTS, seg + 2)
    picking_faces = np.arange(lo * 2 * TUBE_SIDES, hi * 2 * TUBE_SIDES)
    tex = np.zeros((16, 64, 3), np.uint8)
    g = np.linspace(0, 1, 64)[None, :, None]
    tex[:] = np.round((1 - g) * [70, 110, 40] + g * [95, 140, 55]).astype(np.uint8)  # green, lighter on one side
    mesh = SceneMesh("peduncle", "peduncle", np.asarray(verts), faces, np.asarray(uvs), tex)
    pick = centre(frac * length)[0]
    params = {"length_m": length, "radius_m": radius, "bend_deg": float(np.degrees(bend)),
              "bend_side_deg": float(np.degrees(side)), "picking_fraction": frac,
              "picking_point_obj": [float(x) for x in pick]}
    return Peduncle(mesh, pick, picking_faces, params)


# ---- leaves ---------------------------------------------------------------------------------

def leaf_texture(seed: int, berry_id: str, k: int) -> np.ndarray:
    """A procedural leaf texture (RGB, 128x256; u along the leaf, v across): a seeded green, a
    lighter midrib, lateral veins, mottling."""
    rng = seeds.rng(seed, "scene", berry_id, "leaf_texture", k)
    h, w = 128, 256
    base = np.array([rng.uniform(40, 75), rng.uniform(95, 140), rng.uniform(25, 55)])
    noise = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 3.0)
    img = base[None, None, :] * (1.0 + 0.12 * noise[..., None] / max(1e-6, float(noise.std())))
    vein = np.zeros((h, w), np.float32)
    cv2.line(vein, (0, h // 2), (w - 1, h // 2), 1.0, 3, cv2.LINE_AA)
    n = int(rng.integers(6, 10))
    for i in range(n):
        x0 = int((i + 0.5) * w / n)
        for sign in (-1, 1):
            cv2.line(vein, (x0, h // 2), (min(w - 1, x0 + w // (n - 1)), h // 2 + sign * (h // 2 - 6)), 0.6, 1,
                     cv2.LINE_AA)
    img = img * (1 - 0.35 * vein[..., None]) + np.array([170, 200, 120]) * 0.35 * vein[..., None]
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def leaf_mesh(rng, config: RenderConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """A serrated leaflet in its own frame: x along the midrib (centred), y across, z out of the
    blade; arched along its length and folded about the midrib. (vertices, faces, uv, params)."""
    Lc = config.scene.leaves
    length = _uniform(rng, Lc.length_m)
    width = length * _uniform(rng, Lc.width_ratio)
    teeth = int(rng.integers(int(Lc.teeth[0]), int(Lc.teeth[1]) + 1))
    arch, fold = float(rng.uniform(-0.25, 0.25)), float(rng.uniform(0.0, 0.35))
    n = teeth * 4 + 1
    s = np.linspace(0.0, 1.0, n)
    outline = np.sin(np.pi * s) ** 0.75 * (1.0 - 0.25 * s)  # widest before the middle, pointed tip
    saw = 1.0 - 0.14 * ((s * teeth) % 1.0)  # the serration: a sawtooth along the edge
    half = 0.5 * width * outline * saw
    verts, uvs = [], []
    for side in (0.0, 1.0, -1.0):  # midrib, then each edge
        y = side * half
        x = (s - 0.5) * length
        z = arch * length * (s - 0.5) ** 2 + fold * np.abs(y)
        verts.append(np.stack([x, y, z], axis=1))
        uvs.append(np.stack([s, 0.5 + y / max(width, 1e-9)], axis=1))
    verts, uvs = np.concatenate(verts), np.concatenate(uvs)
    faces = []
    for e in (1, 2):
        for i in range(n - 1):
            m0, m1, e0, e1 = i, i + 1, e * n + i, e * n + i + 1
            faces += [[m0, e0, e1], [m0, e1, m1]]
    params = {"length_m": length, "width_m": width, "teeth": teeth, "arch": arch, "fold": fold}
    return verts, np.asarray(faces, np.int64), uvs, params


# ---- placement ------------------------------------------------------------------------------

def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _cam_to_obj(R, t, R_local_cam, p_cam) -> np.ndarray:
    """4x4 placing a mesh whose frame is (R_local_cam, p_cam) in the camera, in the berry frame."""
    M = np.eye(4)
    M[:3, :3] = R.T @ R_local_cam
    M[:3, 3] = R.T @ (p_cam - t)
    return M


@dataclass
class Neighbour:
    """A berry asset that may stand beside the target: its mesh centred on its bounding box."""

    id: str
    mesh: SceneMesh
    radius: float  # of the bounding sphere about the box centre, metres


def neighbour(asset_id: str, rmesh, texture: np.ndarray) -> Neighbour:
    v = np.asarray(rmesh.vertices, float)
    c = (v.min(axis=0) + v.max(axis=0)) / 2
    v = v - c
    return Neighbour(asset_id, SceneMesh(f"neighbour_{asset_id}", "berry", v, np.asarray(rmesh.faces),
                                         np.asarray(rmesh.uv), texture, source=asset_id),
                     float(np.linalg.norm(v, axis=1).max()))


def draw_view_scene(view, berry_vertices, berry_faces, config: RenderConfig, neighbours: list[Neighbour],
                    ped: Peduncle | None, leaf_textures: int = N_LEAF_TEXTURES,
                    berry_depth: np.ndarray | None = None) -> tuple[ViewScene, list[SceneMesh]]:
    """Draw the view's leaves and neighbours until the planned occluded fraction is inside
    ``scene.occluded_fraction`` (at most ``scene.max_tries`` draws; else the closest draw).
    Returns the scene and the new meshes it uses (its leaves)."""
    S = config.scene
    R, t, K, size = view.camera.R, view.camera.t, view.camera.K, view.camera.width
    if berry_depth is None:
        berry_depth = depth_map(K, R, t, berry_vertices, berry_faces, size)
    fruit = berry_depth > 0
    vb = np.asarray(berry_vertices) @ R.T + t
    centre = (vb.min(axis=0) + vb.max(axis=0)) / 2
    radius = float(np.linalg.norm(vb - centre, axis=1).max())
    z_near = float(vb[:, 2].min())
    lo, hi = float(S.occluded_fraction[0]), float(S.occluded_fraction[1])
    fixed = []
    if ped is not None:
        fixed.append((ped.mesh.vertices, ped.mesh.faces))
    best, tries = None, 0
    for k in range(int(S.max_tries)):
        tries = k + 1
        rng = seeds.rng(view.seed, "scene", k)
        occ, meshes, draws, geo = [], [], [], list(fixed)
        for j in range(int(rng.integers(int(S.leaves.count[0]), int(S.leaves.count[1]) + 1))):
            name = f"leaf_{view.view_index:04d}_{k}_{j}"
            v, f, uv, params = leaf_mesh(rng, config)
            tex = int(rng.integers(leaf_textures))
            gap = _uniform(rng, S.leaves.gap_m)
            z = max(z_near - gap, 0.02)
            # Aim at a random point of the berry's disc (out to one leaf half-length beyond it).
            r_off = (radius + 0.5 * params["length_m"]) * np.sqrt(rng.uniform()) * 0.9
            a = rng.uniform(0, 2 * np.pi)
            aim = centre + r_off * np.array([np.cos(a), np.sin(a), 0.0])
            p = aim * (z / aim[2])  # on the camera ray through the aim point, at depth z
            # Blade roughly facing the camera: in-plane turn, then a tilt of up to 55 degrees.
            Rl = rot_z(rng.uniform(-np.pi, np.pi)) @ rot_x(rng.uniform(-0.96, 0.96)) @ rot_y(rng.uniform(-0.5, 0.5))
            # A tilted blade reaches back by up to half its length: slide it towards the camera along
            # its ray until all of it is ``gap`` in front of the berry's nearest point (never inside).
            over = float((v @ Rl.T)[:, 2].max() + p[2] - z)
            if over > 0 and p[2] - over > 0.02:
                p = p * ((p[2] - over) / p[2])
            M = _cam_to_obj(R, t, Rl, p)
            meshes.append(SceneMesh(name, "leaf", v, f, uv, f"leaf{tex}"))
            occ.append(Occluder(name, "leaf", M))
            draws.append({"kind": "leaf", "mesh": name, "texture": tex, "gap_m": gap, **params})
            geo.append((v @ M[:3, :3].T + M[:3, 3], f))
        n_nb = int(rng.integers(int(S.neighbours.count[0]), int(S.neighbours.count[1]) + 1)) if neighbours else 0
        for j in range(n_nb):
            nb = neighbours[int(rng.integers(len(neighbours)))]
            scale = _uniform(rng, S.neighbours.scale)
            rn = nb.radius * scale
            reach = (radius + rn) * 1.05  # bounding spheres apart: the berries never interpenetrate
            lat = reach * rng.uniform(0.45, 1.3)
            a = rng.uniform(0, 2 * np.pi)
            dz = rng.uniform(-reach, 0.3 * radius)
            if lat ** 2 + dz ** 2 < reach ** 2:
                dz = -np.sqrt(reach ** 2 - lat ** 2)  # in front of the berry, i.e. towards the camera
            p = centre + np.array([lat * np.cos(a), lat * np.sin(a), dz])
            Rn = _random_rotation(rng) * scale
            M = _cam_to_obj(R, t, Rn, p)
            occ.append(Occluder(nb.mesh.name, "berry", M))
            draws.append({"kind": "berry", "berry_id": nb.id, "scale": scale,
                          "centre_cam": [float(x) for x in p]})
            geo.append((nb.mesh.vertices @ M[:3, :3].T + M[:3, 3], nb.mesh.faces))
        frac = _planned_fraction(K, R, t, size, berry_depth, fruit, geo)
        miss = max(lo - frac, frac - hi, 0.0)
        if best is None or miss < best[0]:
            best = (miss, k, occ, meshes, draws, frac)
        if miss == 0.0:
            break
    miss, k, occ, meshes, draws, frac = best
    if ped is not None:
        occ = [Occluder(ped.mesh.name, "peduncle", np.eye(4))] + occ
        draws = [{"kind": "peduncle", "mesh": ped.mesh.name}] + draws
    return ViewScene(occ, frac, tries, miss == 0.0, chosen=k, draws=draws), meshes


def _planned_fraction(K, R, t, size, berry_depth, fruit, geo) -> float:
    if not fruit.any() or not geo:
        return 0.0
    offs = np.cumsum([0] + [len(v) for v, _ in geo])
    v = np.concatenate([g[0] for g in geo])
    f = np.concatenate([g[1] + o for g, o in zip(geo, offs)])
    occ = depth_map(K, R, t, v, f, size)
    return float(((occ > 0) & (occ < berry_depth) & fruit).sum() / fruit.sum())


# ---- labels ---------------------------------------------------------------------------------

def keypoint_status(points_obj, R, t, berry_vertices, berry_faces, tolerance_m: float, scene_geo,
                    exclude: dict | None = None) -> list[tuple[str, str | None]]:
    """Per point ``(status, occluded_by)`` from ray casts: ``self_occluded`` when the berry's own
    fruit hides it (whatever else is in front), else ``occluded`` by the nearest occluder that
    hides it (its kind), else ``visible``. Fruit hits within ``tolerance_m`` of the point do not
    count (the surface it is on: the top sits in the stem cavity); occluders get no tolerance (an
    occluder crossing the ray before the point hides it: the stem's wall 1-1.5 mm above the top
    seen from the calyx side, docs/render.md). ``scene_geo``: ``[(kind, vertices, faces)]`` in the
    berry frame; ``exclude``: ``{point index: {scene_geo index: face indices to ignore}}`` (faces the
    point lies inside: the picking point's own stem segment)."""
    from straw3d.render.visibility import first_hits, keypoint_visibility

    pts = np.atleast_2d(np.asarray(points_obj, float))
    self_vis = keypoint_visibility(pts, R, t, berry_vertices, berry_faces, tolerance_m)
    c = -np.asarray(R).T @ np.asarray(t)
    out = []
    for i, p in enumerate(pts):
        if not self_vis[i]:
            out.append(("self_occluded", None))
            continue
        d = p - c
        dist = float(np.linalg.norm(d))
        best = (np.inf, None)
        for j, (kind, v, f) in enumerate(scene_geo):
            skip = (exclude or {}).get(i, {}).get(j)
            if skip is not None and len(skip):
                keep = np.ones(len(f), bool)
                keep[skip] = False
                f = f[keep]
            hit = float(first_hits(c, d / dist, v, f)[0])
            if hit < dist and hit < best[0]:
                best = (hit, kind)
        out.append(("visible", None) if best[1] is None else ("occluded", best[1]))
    return out


# ---- the whole berry's scene ------------------------------------------------------------------

@dataclass
class ScenePlan:
    """Everything the worker needs for a berry's scene, and what the annotation needs back."""

    meshes: dict  # name -> SceneMesh
    textures: dict  # key -> (H, W, 3) uint8, shared by several meshes (leaf textures)
    views: list  # ViewScene per planned view, same order
    peduncle: Peduncle | None
    neighbour_ids: list


def neighbour_candidates(asset, config: RenderConfig) -> list[Neighbour]:
    """The berry assets of ``scene.neighbours.folder`` (default: the folder holding the berry),
    sorted by id, the target left out unless it is the only one."""
    from straw3d.berries.asset import find_berries, load_berry
    from straw3d.errors import InputError
    from straw3d.berries.render_mesh import load_render_mesh

    S = config.scene
    if int(S.neighbours.count[1]) == 0:
        return []
    folder = Path(S.neighbours.folder) if S.neighbours.folder else Path(asset.root).parent
    if not folder.is_dir():
        raise InputError(folder, f"berry {asset.id}: render.scene.neighbours.folder does not exist here (a Ray "
                                 "node without a shared file system sees only its own berry: set build.shared_fs "
                                 "true, or render.scene.neighbours.count [0, 0])", field="render.scene.neighbours.folder")
    found = []
    for d in find_berries(folder):
        try:
            found.append(load_berry(d))
        except InputError:  # a broken neighbour is that berry's problem, reported when it renders
            continue
    found.sort(key=lambda a: a.id)
    others = [a for a in found if a.id != asset.id] or [asset]
    out = []
    for a in others:
        rm = load_render_mesh(a.mesh_path)
        out.append(neighbour(a.id, rm, rm.texture_reduced(min(512, config.texture_max_px or 512))))
    return out


def plan_scene(asset, rmesh, views, config: RenderConfig, seed: int) -> ScenePlan:
    """The peduncle (per berry), leaf textures and every view's occluders (docs/render.md)."""
    ped = peduncle(seed, asset.id, asset.top, config) if config.scene.peduncle.enabled else None
    nbs = neighbour_candidates(asset, config)
    meshes = {nb.mesh.name: nb.mesh for nb in nbs}
    if ped is not None:
        meshes[ped.mesh.name] = ped.mesh
    textures = {f"leaf{k}": leaf_texture(seed, asset.id, k) for k in range(N_LEAF_TEXTURES)}
    per_view = []
    for v in views:
        vs, new = draw_view_scene(v, rmesh.vertices, rmesh.faces, config, nbs, ped)
        meshes.update({m.name: m for m in new})
        per_view.append(vs)
    return ScenePlan(meshes, textures, per_view, ped, [nb.id for nb in nbs])


def scene_geometry(plan: ScenePlan, view_scene: ViewScene) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``[(kind, vertices, faces)]`` of a view's placed occluders, berry frame."""
    out = []
    for occ in view_scene.occluders:
        v, f = placed(plan.meshes[occ.mesh], occ)
        out.append((occ.kind, v, f))
    return out


def annotate_scene(sample, asset, rmesh, view, view_scene: ViewScene, plan: ScenePlan, config: RenderConfig,
                   length_m: float):
    """Add the occlusion labels to a scene view's sample (docs/dataset_format.md, "Occlusion labels"):
    ``keypoint_status``, ``occluded_by``, ``occluded_fraction`` (from the stored masks), the
    ``picking_point`` key point when there is a peduncle, and ``scene`` (what was drawn)."""
    meta = sample.meta
    names = ["top", "tip"] + (["picking_point"] if plan.peduncle is not None else [])
    pts = [asset.keypoints_3d["top"], asset.keypoints_3d["tip"]]
    exclude = {}
    geo = scene_geometry(plan, view_scene)
    if plan.peduncle is not None:
        pts.append(plan.peduncle.picking_point)
        j = next(i for i, o in enumerate(view_scene.occluders) if o.kind == "peduncle")
        exclude = {2: {j: plan.peduncle.picking_faces}}
    tol = config.visibility_tolerance * length_m
    status = keypoint_status(np.stack(pts), view.camera.R, view.camera.t, rmesh.vertices, rmesh.faces, tol, geo,
                             exclude)
    uv, _ = view.camera.project(np.stack(pts))
    size = view.camera.width
    kps = {}
    for i, name in enumerate(names):
        inside = bool((uv[i] >= -0.5).all() and (uv[i] <= size - 0.5).all())
        kps[name] = [float(uv[i, 0]), float(uv[i, 1]), int(status[i][0] == "visible" and inside)]
    meta["keypoints"] = kps
    meta["keypoint_status"] = {n: status[i][0] for i, n in enumerate(names)}
    meta["occluded_by"] = {n: status[i][1] for i, n in enumerate(names)}
    n_amodal = int((sample.amodal > 0).sum())
    meta["occluded_fraction"] = occluded_fraction(sample.mask, sample.amodal)
    sc = view_scene.to_meta(config)
    sc["amodal_px"], sc["visible_px"] = n_amodal, int((sample.mask > 0).sum())
    if plan.peduncle is not None:
        sc["peduncle"] = plan.peduncle.params
    meta["scene"] = sc
    return sample


def occluded_fraction(visible: np.ndarray, amodal: np.ndarray) -> float:
    """1 - |visible| / |amodal| (0 for an empty amodal mask): the one definition."""
    n = int((amodal > 0).sum())
    return 0.0 if n == 0 else float(1.0 - int((visible > 0).sum()) / n)
