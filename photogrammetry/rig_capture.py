"""``straw3d capture``: photograph a mesh with the virtual turntable rig, with exact ground truth.

Output (built in a temporary folder, renamed into place when complete)::

    PHOTOS_DIR/photo_000.jpg ...         JPEG, EXIF focal length (FocalLength, 35 mm equivalent,
                                         FocalPlaneXResolution), Make/Model
    PHOTOS_DIR/ground_truth/cameras.json K, R, t per photo (OpenCV, world = the mesh's frame, metres)
                                         and "distortion": the lens (below)
    PHOTOS_DIR/ground_truth/capture.json the plan, the seed, the turntable log, picks, lighting
    PHOTOS_DIR/ground_truth/mesh/...     the true mesh with its material and texture
    PHOTOS_DIR/ground_truth/board.png    with ``board=``: the printed ChArUco board (capture.json's
                                         "board" has its spec and world_from_board)

The scene: the berry on two thin wooden picks pushed into it from below, sunlight fixed relative
to the tripod (so it turns relative to the berry with the table), a sky for fill light, then a
plain background, sensor noise and JPEG compression applied here in numpy.

Backgrounds that are not a clean sheet (``background="table"`` or ``"clutter"``,
:func:`plan_scene`, seeded by the plan's seed): the picks stand on a turntable disc on a wooden
table; ``clutter`` adds textured boxes on the table outside the camera ring and a textured wall
around it. The scene is fixed in the berry's frame -- the photographer walks round a table -- so
the sun is fixed in it too. Only these captures also write ``ground_truth/silhouettes/<photo
name>.png`` (255 = berry, picks excluded: :func:`true_silhouette`), which the segmentation tests
compare masks against; sheet captures are unchanged.

A hand-held session (``plan.trajectory == "handheld"``, photogrammetry/rig.py) is planned by the
rig; the fruit stays put, so the sun is fixed relative to it. ``plan.motion_blur_px`` and
``plan.exposure_jitter`` blur and re-expose each photo (:func:`photo_effects`, their own seed)
before the sensor noise; ``plan.jpeg_quality`` is the JPEG's.

Optionally
(``board=``, off by default) a ChArUco calibration board lies on the turntable under the fruit and
turns with it; the picks then stand on it.

The lens (``distortion=``, off by default): OpenCV's radial/tangential distortion ``(k1, k2, p1,
p2)`` about the principal point (:mod:`photogrammetry.rig`, "lens distortion"; COLMAP's
SIMPLE_RADIAL ``k`` is ``k1``). Each view is rendered as a pinhole image a few pixels larger
(:func:`photogrammetry.rig.render_camera`: same pose and focal length) and resampled (cubic spline,
premultiplied alpha) so that photo pixel (u, v) shows the point whose *distorted* projection is (u,
v) (:func:`photogrammetry.rig.distortion_maps`, an exact inverse by Newton's method); sensor noise
and JPEG come after, as in a camera. ``cameras.json`` then holds the pinhole cameras (K, R, t) and
``"distortion": {"model": "OPENCV", "k1", "k2", "p1", "p2"}`` (zeros without a lens, the key absent
in captures made before it: :func:`load_true_distortion`); true silhouettes are rasterised through
it. A distorted capture's pixels are not those of its pinhole cameras: undistort the photos (or
project with :func:`photogrammetry.rig.project_distorted`) before comparing them with
``cameras.json``.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from photogrammetry import rig as rigmod
from photogrammetry.cameras import save_cameras_json
from photogrammetry.options import CAPTURE_BACKGROUNDS, SCENE_BACKGROUNDS, SHEET_BACKGROUNDS, CaptureOptions
from photogrammetry.photos import write_jpeg_with_exif
from straw3d import atomic
from straw3d.berries.asset import obj_side_files
from straw3d.berries.render_mesh import load_render_mesh
from straw3d.blender_jobs import CaptureJob, CaptureResult, CaptureView
from straw3d.errors import InputError
from straw3d.processes import run_blender_script

log = logging.getLogger(__name__)

# The sheet's grey level, per plain background (photogrammetry/options.py names them).
BACKGROUNDS = dict(zip(SHEET_BACKGROUNDS, (242.0, 14.0)))
SUN = {"strength": 3.5, "color": [1.0, 0.97, 0.92], "angle_deg": 0.53}
SKY = {"color": [0.85, 0.9, 1.0], "strength": 0.9}


def plan_picks(vertices: np.ndarray, radius: float = 0.001, length: float = 0.08, depth: float = 0.008,
               spread_deg: float = 18.0) -> list[dict]:
    """Two picks entering the berry's underside side by side, splayed apart as they go down."""
    v = np.asarray(vertices, float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    c = (lo + hi) / 2.0
    half_gap = 0.2 * (hi[0] - lo[0]) / 2.0
    picks = []
    for s in (-1.0, 1.0):
        start = np.array([c[0] + s * half_gap, c[1], lo[2] + depth])
        a = np.deg2rad(spread_deg)
        end = start + length * np.array([s * np.sin(a), 0.0, -np.cos(a)])
        picks.append({"start": start.tolist(), "end": end.tolist(), "radius": float(radius)})
    return picks


def plan_scene(kind: str, picks: list[dict], seed: int) -> dict:
    """The Blender scene around the berry for a ``table`` or ``clutter`` background (world = the
    mesh frame, metres, +z up): a turntable disc under the picks' feet, a wooden table under it,
    and for ``clutter`` 12 boxes at 0.40-0.75 m from the axis -- beyond the cameras' 0.30 m, so
    they are seen behind the berry, never in front of it -- and a mottled wall at 1.3 m (0.6 m high: the sky above it still lights the scene)."""
    if kind not in SCENE_BACKGROUNDS:
        raise InputError(None, f"scene background must be one of {SCENE_BACKGROUNDS}, got {kind!r}", field="background")
    rng = np.random.default_rng([int(seed), 12])
    feet = np.array([p["end"] for p in picks], float)
    axis = feet[:, :2].mean(axis=0)
    z_top = float(feet[:, 2].min())
    disc_h = 0.012
    table_z = z_top - disc_h
    spec = {
        "kind": kind,
        "table": {"centre": axis.tolist(), "z": table_z, "size": 4.0,
                  "material": {"pattern": "wood", "rgb_a": [0.30, 0.16, 0.07], "rgb_b": [0.62, 0.42, 0.22],
                               "scale": 25.0, "seed": float(rng.uniform(0, 100)), "roughness": 0.5}},
        "turntable": {"centre": axis.tolist(), "radius": 0.06, "height": disc_h, "z_top": z_top,
                      "material": {"pattern": "noise", "rgb_a": [0.10, 0.10, 0.11], "rgb_b": [0.26, 0.26, 0.28],
                                   "scale": 300.0, "seed": float(rng.uniform(0, 100)), "roughness": 0.4}},
        "boxes": [], "backdrop": None,
    }
    if kind == "clutter":
        for _ in range(12):
            r, a = rng.uniform(0.40, 0.75), rng.uniform(0, 2 * np.pi)
            size = rng.uniform([0.05, 0.05, 0.04], [0.22, 0.22, 0.30])
            spec["boxes"].append({
                "centre": [float(axis[0] + r * np.cos(a)), float(axis[1] + r * np.sin(a)), float(table_z + size[2] / 2)],
                "size": size.tolist(), "yaw_deg": float(rng.uniform(0, 180)),
                "material": {"pattern": (pattern := str(rng.choice(["noise", "checker"]))),
                             "rgb_a": rng.uniform(0.05, 0.9, 3).tolist(), "rgb_b": rng.uniform(0.05, 0.9, 3).tolist(),
                             # A fine checker aliases at a metre; printed boxes carry a few squares.
                             "scale": float(rng.uniform(8, 60) if pattern == "noise" else rng.uniform(2, 6)),
                             "seed": float(rng.uniform(0, 100))}})
        spec["backdrop"] = {"centre": axis.tolist(), "radius": 1.3, "height": 0.6, "z": table_z,
                            "material": {"pattern": "noise", "rgb_a": rng.uniform(0.3, 0.8, 3).tolist(),
                                         "rgb_b": rng.uniform(0.3, 0.8, 3).tolist(), "scale": 6.0,
                                         "seed": float(rng.uniform(0, 100))}}
    return spec


def true_silhouette(cam, vertices: np.ndarray, faces: np.ndarray, distortion=None) -> np.ndarray:
    """uint8 mask (255 = mesh) of the mesh seen by ``cam`` (through the lens ``distortion``, OpenCV
    k1, k2, p1, p2; its vertices distorted, its triangles kept straight: sub-pixel at the rig's
    triangle sizes): every triangle rasterised with pixel centres at integer coordinates (nothing
    occludes the berry in the rig's scenes but its own picks, which a berry mask excludes anyway)."""
    uv, z = rigmod.project_distorted(cam, np.asarray(vertices, float), distortion)
    out = np.zeros((cam.height, cam.width), np.uint8)
    front = (z[faces] > 0).all(axis=1)
    for tri in np.round(uv[faces[front]] * 16).astype(np.int32):
        cv2.fillConvexPoly(out, tri, 255, shift=4)
    return out


def load_true_silhouettes(photos_dir) -> dict:
    """Photo name -> the rig's true berry silhouette (bool): ``ground_truth/silhouettes/`` where the
    capture wrote it, else rasterised from ``ground_truth/cameras.json`` and the true mesh."""
    from photogrammetry.cameras import load_cameras_json

    gt = Path(photos_dir) / "ground_truth"
    cams = load_cameras_json(gt / "cameras.json")
    lens = load_true_distortion(photos_dir)
    out, mesh = {}, None
    for c in cams:
        f = gt / "silhouettes" / (c.name + ".png")
        if f.is_file():
            out[c.name] = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) > 127
            continue
        if mesh is None:
            import json

            mesh = load_render_mesh(gt / json.loads((gt / "capture.json").read_text())["mesh"])
        out[c.name] = true_silhouette(c, mesh.vertices, mesh.faces, lens) > 127
    return out


def distortion_record(coeffs) -> dict:
    """How ``cameras.json`` and ``capture.json`` record the lens: OpenCV's distCoeffs by name."""
    c = rigmod.check_distortion(coeffs)
    return {"model": "OPENCV", **dict(zip(rigmod.DISTORTION_KEYS, c))}


def load_true_distortion(photos_dir) -> tuple[float, float, float, float]:
    """The rig's lens, ``(k1, k2, p1, p2)`` (OpenCV), from ``ground_truth/cameras.json``; captures
    written before the rig had a lens have no ``distortion`` key: zeros."""
    import json

    doc = json.loads((Path(photos_dir) / "ground_truth" / "cameras.json").read_text())
    d = doc.get("distortion")
    if d is None:
        return rigmod.NO_DISTORTION
    if d.get("model") != "OPENCV":
        raise InputError(Path(photos_dir) / "ground_truth" / "cameras.json",
                         f"distortion model {d.get('model')!r}: expected 'OPENCV'", field="distortion")
    return rigmod.check_distortion([d[k] for k in rigmod.DISTORTION_KEYS])


def distort_render(rgba: np.ndarray, cam, render_cam, coeffs, maps=None) -> np.ndarray:
    """A pinhole render of ``render_cam`` (RGBA uint8, straight alpha) -> ``cam``'s photo through
    the lens ``coeffs`` (``maps``: :func:`photogrammetry.rig.distortion_maps`, computed if not
    given). Cubic spline interpolation at the maps' exact positions (``scipy.ndimage``): a dot lands
    within ~0.002 px of its distorted projection, where ``cv2.remap``, which rounds positions to
    1/32 px, is off by up to 0.06 px (bicubic) or 0.014 px (Lanczos); on premultiplied colour, so the
    transparent film's colour does not bleed into the berry's outline."""
    from scipy import ndimage

    mx, my = maps if maps is not None else rigmod.distortion_maps(cam, render_cam, coeffs)
    a = rgba[..., 3:4].astype(np.float64) / 255.0
    pre = np.concatenate([rgba[..., :3].astype(np.float64) * a, a * 255.0], axis=2)
    coords = np.stack([my, mx])
    out = np.stack([ndimage.map_coordinates(pre[..., i], coords, order=3, mode="nearest") for i in range(4)],
                   axis=2)
    out = np.clip(out, 0.0, 255.0)
    alpha = out[..., 3:4] / 255.0
    rgb = np.where(alpha > 1e-4, out[..., :3] / np.maximum(alpha, 1e-4), 0.0)
    return np.clip(np.rint(np.concatenate([rgb, out[..., 3:4]], axis=2)), 0, 255).astype(np.uint8)


def plan_board(vertices: np.ndarray, spec, drop_m: float = 0.010) -> dict:
    """Where the board lies: face up, centred under the fruit, ``drop_m`` below its lowest point.

    ``world_from_board`` (4x4) maps board coordinates (photogrammetry.board: z into the table) to
    the mesh's frame (+z up); ``paper`` is the sheet's corners in the world, a white margin of half
    a square around the squares, which the rig renders with ``texture_uv``.
    """
    v = np.asarray(vertices, float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    c = (lo + hi) / 2.0
    w, h = spec.size_m
    z = lo[2] - drop_m
    R = np.diag([1.0, -1.0, -1.0])  # board x = world x, board y = -world y, board z = -world z (down)
    o = np.array([c[0] - w / 2.0, c[1] + h / 2.0, z])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, o
    m = spec.square_m / 2.0
    paper_b = np.array([[-m, -m, 0], [w + m, -m, 0], [w + m, h + m, 0], [-m, h + m, 0]])
    paper = paper_b @ R.T + o
    # Image row 0 is the board's y = -m edge; Blender's v = 0 is the image's bottom row.
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)
    return {"spec": spec.to_dict(), "describe": spec.describe(), "world_from_board": M.tolist(),
            "paper": paper.tolist(), "texture_uv": uv.tolist(), "plane_z": float(z), "drop_m": float(drop_m)}


def board_texture(spec, px_per_square: int = 64) -> np.ndarray:
    """The sheet as printed: the board with a white margin of half a square (RGB uint8)."""
    from photogrammetry.board import board_image

    img = board_image(spec, px_per_square)
    m = px_per_square // 2
    img = cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
    return np.repeat(img[..., None], 3, axis=2)


def background_image(width: int, height: int, level: float, rng: np.random.Generator) -> np.ndarray:
    """A plain backdrop lit unevenly: a smooth brightness gradient of a few grey levels."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    gx, gy = rng.uniform(-1, 1, 2)
    ramp = (gx * (xx / width - 0.5) + gy * (yy / height - 0.5)) * 10.0
    r2 = ((xx - width / 2) / width) ** 2 + ((yy - height / 2) / height) ** 2
    vignette = -12.0 * r2 if level > 128 else 4.0 * r2
    img = np.clip(level + ramp + vignette, 0, 255)
    tint = np.array([1.0, 1.0, 0.985] if level > 128 else [1.0, 1.0, 1.0], np.float32)
    return img[..., None] * tint


def motion_kernel(length_px: float, angle_deg: float) -> np.ndarray | None:
    """The blur of a camera moving ``length_px`` pixels along ``angle_deg`` during the exposure:
    a straight segment, sampled densely and splatted bilinearly, normalised (None under a pixel:
    no blur)."""
    if length_px < 1.0:
        return None
    half = int(np.ceil(length_px / 2.0)) + 1
    k = np.zeros((2 * half + 1, 2 * half + 1), np.float64)
    a = np.deg2rad(angle_deg)
    t = (np.arange(int(np.ceil(8 * length_px)) + 1) / np.ceil(8 * length_px) - 0.5) * length_px
    x, y = half + t * np.cos(a), half + t * np.sin(a)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(k, (y0 + dy, x0 + dx), w)
    return (k / k.sum()).astype(np.float32)


def photo_effects(plan: CaptureOptions, names: list[str]) -> list[dict]:
    """Per photo, what the hand and the camera did (``motion_blur_px``, ``exposure_jitter``):
    blur length and direction, exposure gain. From their own stream of the plan's seed (not
    ``seed + k``, which another capture's seed would share), so that a capture without them draws
    the same noise as before they existed."""
    rng = np.random.default_rng([int(plan.seed), 0x6566])  # "ef": the photo effects' stream
    out = []
    for name in names:
        length = float(rng.uniform(0.0, plan.motion_blur_px))
        angle = float(rng.uniform(0.0, 180.0))
        gain = float(2.0 ** rng.normal(0.0, plan.exposure_jitter))
        out.append({"name": name, "motion_blur_px": length, "motion_angle_deg": angle, "exposure_gain": gain})
    return out


def composite_photo(rgba: np.ndarray, background: str, rng: np.random.Generator, noise_sigma: float = 1.5,
                    effects: dict | None = None) -> np.ndarray:
    """Rendered RGBA (uint8) over the backdrop, then the hand's motion blur and the auto-exposure's
    gain (``effects``, :func:`photo_effects`), then sensor noise: the photo as the camera saw it."""
    h, w = rgba.shape[:2]
    bg = background_image(w, h, BACKGROUNDS[background], rng)
    a = rgba[..., 3:4].astype(np.float32) / 255.0
    img = rgba[..., :3].astype(np.float32) * a + bg * (1.0 - a)
    if effects:
        kernel = motion_kernel(effects["motion_blur_px"], effects["motion_angle_deg"])
        if kernel is not None:
            img = cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT)
        img = img * np.float32(effects["exposure_gain"])
    img += rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def copy_mesh(mesh_path: Path, dest: Path) -> str:
    dest.mkdir(parents=True, exist_ok=True)
    files = [mesh_path] + (obj_side_files(mesh_path) if mesh_path.suffix.lower() == ".obj" else [])
    for f in files:
        shutil.copy2(f, dest / f.name)
    return mesh_path.name


def capture(mesh_path, out_dir, plan: CaptureOptions | None = None, background: str = "white",
            samples: int = 24, threads: int | None = None, overwrite: bool = False, device: str = "cpu",
            timeout_s: float | None = None, photos: list[str] | None = None, board=None,
            distortion=None) -> dict:
    """Render a capture session of ``mesh_path`` into ``out_dir``; returns a summary dict.

    ``photos`` (names of the plan's photos) renders only those: how a stored capture is checked
    against the code without rendering it all (their sensor noise is drawn afresh).
    ``board``: a :class:`photogrammetry.board.BoardSpec` to lay under the fruit (None: no board,
    the scene of every earlier capture). ``distortion``: the lens, OpenCV's ``(k1[, k2[, p1,
    p2]])`` (None: a pinhole, as every earlier capture)."""
    mesh_path = Path(mesh_path)
    plan = (plan or rigmod.default_plan()).check()
    lens = rigmod.check_distortion(distortion)
    if background not in CAPTURE_BACKGROUNDS:
        raise InputError(None, f"background must be one of {list(CAPTURE_BACKGROUNDS)}, got "
                         f"{background!r}", field="background")
    in_scene = background in SCENE_BACKGROUNDS
    out_dir = Path(out_dir)
    if out_dir.exists() and not overwrite:
        raise InputError(out_dir, "already exists: choose another --out or pass --overwrite")
    mesh = load_render_mesh(mesh_path)
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    if not 0.005 < extent < 0.2:
        raise InputError(mesh_path, f"mesh is {extent:.4g} units across; a berry in metres is 0.005-0.2 "
                         f"(convert millimetres to metres first)")
    centre = (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0)) / 2.0
    cams, turn_log = rigmod.plan_cameras(plan, centre)
    first = cams[0]  # a scene's sun is the plan's, whichever photos are rendered
    # Drawn over the whole plan, so that a photo's blur and exposure do not depend on ``photos``.
    effects = {e["name"]: e for e in photo_effects(plan, [c.name for c in cams])}
    with_effects = plan.motion_blur_px > 0 or plan.exposure_jitter > 0
    # The sun stays put in the room; it turns relative to the fruit only on a turntable with a sheet.
    sun_fixed = in_scene or plan.trajectory == "handheld"
    if photos is not None:
        unknown = sorted(set(photos) - {c.name for c in cams})
        if unknown:
            raise InputError(None, f"photos {unknown} are not in the plan of {len(cams)} photos", field="photos")
        cams = [c for c in cams if c.name in set(photos)]
    board_plan = plan_board(mesh.vertices, board) if board is not None else None
    if board_plan is None:
        picks = plan_picks(mesh.vertices)
    else:  # the picks stand on the board
        lo_z = float(mesh.vertices[:, 2].min())
        depth, spread = 0.008, np.deg2rad(18.0)
        picks = plan_picks(mesh.vertices, depth=depth,
                           length=(lo_z + depth - board_plan["plane_z"]) / np.cos(spread))
    rng = np.random.default_rng(plan.seed + 1)
    t0 = time.perf_counter()
    with atomic.atomic_dir(out_dir, overwrite=overwrite) as tmp, \
            tempfile.TemporaryDirectory(prefix="straw3d-capture-") as work:
        work = Path(work)
        arrays = {}
        for key in ("vertices", "faces", "uv"):
            arrays[key] = str(work / f"{key}.npy")
            np.save(arrays[key], getattr(mesh, key))
        arrays["texture"] = str(work / "texture.png")
        cv2.imwrite(arrays["texture"], cv2.cvtColor(mesh.texture, cv2.COLOR_RGB2BGR))
        # In a scene the photographer walks round the table: the sun stays where it is.
        try:  # a pinhole render per photo, larger than the photo where the lens needs it
            renders = [rigmod.render_camera(c, lens)[0] for c in cams]
        except ValueError as e:
            raise InputError(None, f"distortion {lens}: {e}", field="distortion") from None
        views = [CaptureView(camera=r, sun_direction=rigmod.sun_direction(first if sun_fixed else c).tolist())
                 for c, r in zip(cams, renders)]
        scene_spec = plan_scene(background, picks, plan.seed) if in_scene else None
        props = []
        if board_plan is not None:
            tex = work / "board.png"
            cv2.imwrite(str(tex), board_texture(board))
            props = [{"name": "board", "vertices": board_plan["paper"], "faces": [[0, 2, 1], [0, 3, 2]],
                      "uv": board_plan["texture_uv"], "texture": str(tex), "roughness": 0.8}]
        job = CaptureJob(mesh=arrays, picks=picks, views=views, out_dir=str(work / "renders"), samples=int(samples),
                         sensor_width_mm=plan.sensor_width_mm, sun=SUN, sky=SKY, device=device, scene=scene_spec,
                         props=props)
        result = CaptureResult.from_dict(run_blender_script("blender_scripts.capture", job.to_dict(),
                                                            timeout_s=timeout_s, threads=threads,
                                                            log_path=work / "blender.log"), "the capture worker's result")
        t_render = time.perf_counter() - t0
        maps = None  # every photo shares K and so the resampling maps
        for c, r, png in zip(cams, renders, result.files):
            rgba = cv2.imread(png, cv2.IMREAD_UNCHANGED)
            if rgba is None or rgba.shape[2] != 4:
                raise InputError(png, "Blender did not write an RGBA render")
            rgba = cv2.cvtColor(rgba, cv2.COLOR_BGRA2RGBA)
            if any(lens):
                if maps is None or maps[0] != (c.K.tobytes(), r.K.tobytes(), r.width, r.height):
                    maps = ((c.K.tobytes(), r.K.tobytes(), r.width, r.height), rigmod.distortion_maps(c, r, lens))
                rgba = distort_render(rgba, c, r, lens, maps=maps[1])
            # A scene is rendered opaque: only the sensor noise is added here.
            photo = composite_photo(rgba, background if not in_scene else "black", rng,
                                    effects=effects[c.name] if with_effects else None)
            write_jpeg_with_exif(tmp / c.name, photo, focal_mm=plan.focal_mm, focal_35mm=plan.focal_35mm,
                                 sensor_width_mm=plan.sensor_width_mm, quality=plan.jpeg_quality)
        gt = tmp / "ground_truth"
        gt.mkdir()
        save_cameras_json(gt / "cameras.json", cams, extra={"world": "mesh frame of ground_truth/mesh, +z up "
                                                                     "(turntable axis)",
                                                            "distortion": distortion_record(lens)})
        mesh_name = copy_mesh(mesh_path, gt / "mesh")
        extra = {}
        if in_scene:
            (gt / "silhouettes").mkdir()
            for c in cams:
                cv2.imwrite(str(gt / "silhouettes" / (c.name + ".png")),
                            true_silhouette(c, mesh.vertices, mesh.faces, lens))
            extra = {"scene": scene_spec}
        if sun_fixed:
            extra["sun_fixed_in_scene"] = True
        if board_plan is not None:
            shutil.copy2(work / "board.png", gt / "board.png")
            extra["board"] = board_plan
        atomic.write_json(gt / "capture.json", {
            "plan": plan.to_dict(), "seed": plan.seed, "background": background, "samples": int(samples),
            "mesh": f"mesh/{mesh_name}", "source_mesh": str(mesh_path), "centre": centre.tolist(),
            "picks": picks, "sun": SUN, "sky": SKY, "turntable": turn_log,
            "ring_radius_m": rigmod.ring_radius(cams), "blender": result.blender_version,
            "render_seconds": result.seconds, "distortion": distortion_record(lens), **extra,
            **({"photo_effects": [effects[c.name] for c in cams]} if with_effects else {}),
        })
    summary = {"out_dir": str(out_dir), "photos": len(cams), "render_s": t_render,
               "total_s": time.perf_counter() - t0}
    log.info("captured %d photos of %s into %s in %.1f s", len(cams), mesh_path.name, out_dir, summary["total_s"])
    return summary
