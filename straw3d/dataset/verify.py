"""``straw3d verify``: every check a dataset folder must pass, independent of the renderer.

:func:`verify_dataset` returns readable problems (empty = clean); it never stops at the first.
The per-sample checks (:func:`check_sample`) recompute what can be recomputed: key points from
the berry's 3D key points and the stored K, R, t; the direction from R and from the angles; R
from the angles; phi from the key points.
"""

from __future__ import annotations

import numbers
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from straw3d.berries.asset import load_berry
from straw3d.dataset.codec import MEMBERS, decode_members
from straw3d.dataset.manifest import BERRIES_DIR, SHARDS_DIR, is_keypoints_only_dataset, load_manifest
from straw3d.dataset.sample import (
    FORMAT_VERSION, KEYPOINT_STATUSES, KEYPOINTS_ONLY, OCCLUDER_KINDS, Sample, is_keypoints_only, parse_key,
)
from straw3d.dataset.shards import SHARD_SUFFIX, iter_records, sha256_file
from straw3d.errors import Straw3DError
from straw3d.geometry.camera import PinholeCamera
from straw3d.geometry.rotations import (
    direction_from_angles, direction_from_rotation, fold_theta_deg, phi_error_deg, phi_from_keypoints,
    rotation_from_angles, rotation_from_field_view,
)

REQUIRED_FIELDS = ("format_version", "berry_id", "view_index", "image_size", "K", "R_obj2cam", "t_obj2cam",
                   "keypoints", "angles_deg", "direction_cam", "seed", "lighting", "calyx_masked", "background")
# Stored key point vs. the 3D point projected with the stored camera: the annotation's own float64
# arithmetic, so only rounding separates them (measured <= 1e-12 px: every planned view of the YCB and
# two procedural berries at 64 to 4096 px, OpenBLAS Haswell, Zen, Sandybridge and Nehalem kernels).
# 1e-3 px also holds for key points stored as float32 (half an ulp: 7.6e-6 px at 256 px, 1.2e-4 px at
# 4096 px, the largest image_size) and fails a key point 0.01 px off.
KEYPOINT_TOL_PX = 1e-3
MATRIX_TOL = 1e-6            # orthonormality, R vs. angles, direction vs. R and angles
PHI_TOL_DEG = 0.1            # phi from exact key points vs. stored phi (exact up to float error)
PHI_MIN_SEPARATION_PX = 8.0  # below this the key-point phi is too ill-conditioned to compare
PHI_MAX_THETA_DEG = 89.0     # at theta -> 90 phi is undefined
# A crop of an annotated photo (docs/real_images.md): key points and the crop, no 3D pose.
KEYPOINTS_ONLY_FIELDS = ("format_version", "berry_id", "view_index", "image_size", "ground_truth", "keypoints",
                         "masked", "calyx_masked", "background", "box", "crop", "source")
POSE_FIELDS = ("K", "R_obj2cam", "t_obj2cam", "angles_deg", "direction_cam")
CROP_TOL_PX = 1e-3           # stored key point vs. the photo's key point moved by the stored crop affine
# Samples rendered with occluders (render.scene): these fields and the amodal.png member.
SCENE_FIELDS = ("keypoint_status", "occluded_by", "occluded_fraction", "scene")
KEYPOINT_MASK_TOL_PX = 1.0   # a visible key point may lie this far outside the visible mask (its edge)
# A render's camera post-process (render.sensor, straw3d.render.sensor.draw_sensor): what it records.
SENSOR_FIELDS = ("window_px", "defocus_sigma_px", "motion_length_px", "motion_angle_deg", "noise_std", "shot_noise",
                 "jpeg_quality", "white_balance", "exposure_gain", "gamma", "noise_seed")


def _px(err: float) -> str:
    """A key point error for a message: 2 decimals, or 2 digits below 0.01 px (KEYPOINT_TOL_PX is 1e-3)."""
    return f"{err:.2f}" if err >= 0.01 else f"{err:.1e}"


def _array(meta, name, shape):
    try:
        a = np.asarray(meta[name], dtype=float)
    except (TypeError, ValueError):
        return None
    return a if a.shape == shape and np.all(np.isfinite(a)) else None


def _is_int(x) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def _check_image(sample: Sample, out: list[str], scene: bool = False) -> tuple[int, int]:
    """Key, size, mask and background checks shared by rendered and photo samples; (h, w).

    ``scene``: a sample rendered with occluders, whose rgb shows them outside the berry's mask and
    whose visible mask may be empty (the berry wholly hidden; its amodal mask is checked instead)."""
    m = sample.meta
    if m["format_version"] != FORMAT_VERSION:
        out.append(f"format_version is {m['format_version']!r}, expected {FORMAT_VERSION}")
    berry_id, view = parse_key(sample.key)
    if m["berry_id"] != berry_id or m["view_index"] != view:
        out.append(f"json names berry {m['berry_id']!r} view {m['view_index']!r}, the key says {berry_id!r} view {view}")
    h, w = sample.rgb.shape[:2]
    if list(m["image_size"]) != [w, h]:
        out.append(f"image_size {m['image_size']} but rgb is {w}x{h}")
    bg = m["background"]
    bg_ok = isinstance(bg, list) and len(bg) == 3 and all(_is_int(v) and 0 <= v <= 255 for v in bg)
    if not bg_ok:
        out.append(f"background {bg!r} is not [r, g, b] in 0..255")
    if not isinstance(m["calyx_masked"], bool):
        out.append(f"calyx_masked {m['calyx_masked']!r} is not true/false")
    if sample.mask is None:
        return h, w
    if sample.mask.shape != (h, w):
        out.append(f"mask is {sample.mask.shape[1]}x{sample.mask.shape[0]} but rgb is {w}x{h}")
    others = np.nonzero(np.bincount(sample.mask.ravel(), minlength=256)[1:255])[0] + 1
    if others.size:
        out.append(f"mask has values other than 0 and 255: {others[:8].tolist()}")
    fruit = sample.mask == 255
    if not fruit.any() and not scene:
        out.append("mask is empty")
    if bg_ok and sample.mask.shape == (h, w) and not scene and "sensor" not in m and "backdrop" not in m:
        # The renderer (and the importer) set every pixel outside the mask to the background colour
        # exactly; a render's camera post-process (render.sensor) blurs and noises the whole picture,
        # and a backdrop (render.backdrop) is a picture the render stage draws (its own tests compare
        # it outside the mask; this layer does not import the render stage).
        bad = int(np.any(sample.rgb[sample.mask == 0] != np.asarray(bg, np.uint8), axis=-1).sum())
        if bad:
            out.append(f"{bad} rgb pixels outside the mask are not the background colour {bg}")
    return h, w


BACKDROP_FIELDS = {"procedural": ("kind", "seed", "blur_px", "leaves", "stems", "berries"),
                   "photo": ("kind", "file", "scale", "position", "mirror", "blur_px")}


def check_backdrop(bd) -> list[str]:
    """A render's ``backdrop`` record (render.backdrop, straw3d.render.backdrop.draw_backdrop): well-formed."""
    kind = bd.get("kind") if isinstance(bd, dict) else None
    if kind not in BACKDROP_FIELDS or sorted(bd) != sorted(BACKDROP_FIELDS[kind]):
        return [f"backdrop {bd!r} is not an object with exactly the fields of one kind: "
                + "; ".join(f"{k}: {', '.join(v)}" for k, v in BACKDROP_FIELDS.items())]
    num = lambda x: isinstance(x, numbers.Real) and not isinstance(x, bool) and np.isfinite(x)  # noqa: E731
    if kind == "procedural":
        ok = (all(_is_int(bd[k]) and bd[k] >= 0 for k in ("seed", "leaves", "stems", "berries"))
              and num(bd["blur_px"]) and bd["blur_px"] >= 0)
    else:
        ok = (isinstance(bd["file"], str) and num(bd["scale"]) and 0 < bd["scale"] <= 1
              and isinstance(bd["position"], list) and len(bd["position"]) == 2
              and all(num(x) and 0 <= x <= 1 for x in bd["position"]) and isinstance(bd["mirror"], bool)
              and num(bd["blur_px"]) and bd["blur_px"] >= 0)
    return [] if ok else [f"backdrop {bd!r} has a value out of its kind"]


def _is_absent(kp) -> bool:
    """An imported key point the annotation left out: ``[null, null, 0]`` (docs/dataset_format.md)."""
    return isinstance(kp, list) and len(kp) == 3 and kp[0] is None and kp[1] is None and kp[2] == 0


def _check_keypoint_fields(m: dict, w: int, h: int, out: list[str], allow_absent: bool = False) -> dict:
    """``{name: (u, v)}`` of well-formed key points; problems added to ``out``. With
    ``allow_absent`` (photo crops) a ``[null, null, 0]`` key point is accepted and left out of the result."""
    kps = m["keypoints"]
    uv = {}
    for name in ("top", "tip"):
        kp = kps.get(name) if isinstance(kps, dict) else None
        if allow_absent and _is_absent(kp):
            continue
        if not (isinstance(kp, list) and len(kp) == 3 and all(isinstance(x, numbers.Real) for x in kp)
                and kp[2] in (0, 1) and np.all(np.isfinite(kp[:2]))):
            out.append(f"keypoints.{name} {kp!r} is not [u, v, visible 0/1]")
            continue
        uv[name] = np.asarray(kp[:2], dtype=float)
        if kp[2] and not (-0.5 <= kp[0] <= w - 0.5 and -0.5 <= kp[1] <= h - 0.5):
            out.append(f"keypoints.{name} is visible but outside the {w}x{h} image: ({kp[0]:.2f}, {kp[1]:.2f})")
    return uv


def check_keypoints_only_sample(sample: Sample) -> list[str]:
    """Problems with a crop of an annotated photo (``ground_truth: keypoints_only``).

    Recomputed: the key points from the photo's key points (``source.keypoints_px``) and the crop
    affine ``crop.A``; the mask member is present exactly when ``masked``. A photo has no 3D pose,
    so a sample that carries one (R, t, angles, direction, K) is refused rather than trusted.
    """
    m, out = sample.meta, []
    missing = [f for f in KEYPOINTS_ONLY_FIELDS if f not in m]
    if missing:
        return [f"json is missing field(s) {', '.join(missing)}"]
    faked = [f for f in POSE_FIELDS if f in m]
    if faked:
        out.append(f"a key-points-only sample carries pose field(s) {', '.join(faked)}: a photo has no 3D ground truth")
    if not isinstance(m["masked"], bool):
        out.append(f"masked {m['masked']!r} is not true/false")
    elif m["masked"] != (sample.mask is not None):
        out.append(f"masked is {m['masked']} but the sample {'has no' if m['masked'] else 'has a'} mask.png")
    h, w = _check_image(sample, out)
    uv = _check_keypoint_fields(m, w, h, out, allow_absent=True)
    kps = m["keypoints"] if isinstance(m["keypoints"], dict) else {}
    absent = [n for n in ("top", "tip") if _is_absent(kps.get(n))]
    if len(absent) == 2:
        out.append("keypoints: both top and tip are absent (a berry with no key point is not imported)")
    for name, p in uv.items():
        if not (-0.5 <= p[0] <= w - 0.5 and -0.5 <= p[1] <= h - 0.5):
            out.append(f"keypoints.{name} is outside the {w}x{h} crop: ({p[0]:.2f}, {p[1]:.2f})")
    box = _array(m, "box", (4,))
    if box is None or not (box[0] < box[2] and box[1] < box[3]):
        out.append(f"box {m['box']!r} is not [x0, y0, x1, y1] with x0 < x1, y0 < y1")
    crop = m["crop"] if isinstance(m["crop"], dict) else {}
    if bool(crop.get("padded")) != any(crop.get("pad_px") or []):
        out.append(f"crop.padded {crop.get('padded')!r} disagrees with crop.pad_px {crop.get('pad_px')!r}")
    A = _array(crop, "A", (3, 3)) if "A" in crop else None
    if A is None or not (A[0, 0] > 0 and A[0, 0] == A[1, 1] and A[0, 1] == 0 and A[1, 0] == 0
                         and np.array_equal(A[2], [0, 0, 1])):
        out.append(f"crop.A is not a scale-and-shift 3x3 matrix: {crop.get('A')!r}")
        return out
    src = (m["source"] or {}).get("keypoints_px") if isinstance(m["source"], dict) else None
    for name in absent:  # absent in the crop exactly when the photo has no such point
        if (src or {}).get(name, "missing") is not None:
            out.append(f"keypoints.{name} is absent but source.keypoints_px.{name} is {(src or {}).get(name)!r}, "
                       "not null")
    for name, p in uv.items():
        q = (src or {}).get(name)
        if not (isinstance(q, list) and len(q) == 2):
            out.append(f"source.keypoints_px.{name} {q!r} is not [u, v]")
            continue
        moved = A[:2, :2] @ np.asarray(q, float) + A[:2, 2]
        err = float(np.linalg.norm(moved - p))
        if err > CROP_TOL_PX:
            out.append(f"keypoints.{name} is {err:.3f} px from the photo's key point moved by crop.A")
    return out


def check_sample(sample: Sample, keypoints_3d: dict | None = None) -> list[str]:
    """Problems with one decoded sample; ``keypoints_3d`` (berry frame) enables the projection check."""
    m, out = sample.meta, []
    if is_keypoints_only(m):
        return check_keypoints_only_sample(sample)
    if "ground_truth" in m:
        return [f"ground_truth {m['ground_truth']!r} is not {KEYPOINTS_ONLY!r} (rendered samples have no such field)"]
    missing = [f for f in REQUIRED_FIELDS if f not in m]
    if missing:
        return [f"json is missing field(s) {', '.join(missing)}"]
    if sample.mask is None:
        return ["a rendered sample must have a mask.png (masked: false is for photo crops)"]
    scene = is_scene_sample(sample)
    h, w = _check_image(sample, out, scene=scene)
    if not isinstance(m["lighting"], dict):
        out.append("lighting is not an object")
    if not _is_int(m["seed"]) or m["seed"] < 0:
        out.append(f"seed {m['seed']!r} is not a non-negative integer")

    K, R, t = _array(m, "K", (3, 3)), _array(m, "R_obj2cam", (3, 3)), _array(m, "t_obj2cam", (3,))
    if K is None:
        out.append("K is not a finite 3x3 matrix")
    elif not (K[0, 0] > 0 and abs(K[0, 0] - K[1, 1]) <= 1e-9 * K[0, 0] and K[0, 1] == 0 and K[1, 0] == 0
              and np.array_equal(K[2], [0, 0, 1])):
        out.append(f"K is not a square-pixel, zero-skew pinhole: {K.tolist()}")
    if R is None:
        out.append("R_obj2cam is not a finite 3x3 matrix")
    elif np.abs(R.T @ R - np.eye(3)).max() > MATRIX_TOL or np.linalg.det(R) < 0:
        out.append(f"R_obj2cam is not a rotation (orthonormal, det +1): {R.tolist()}")
        R = None
    if t is None:
        out.append("t_obj2cam is not 3 finite numbers")
    elif t[2] <= 0:
        out.append(f"t_obj2cam puts the berry behind the camera (z = {t[2]})")

    a = m["angles_deg"]
    angles = None
    if not (isinstance(a, dict) and all(isinstance(a.get(k), numbers.Real) for k in ("phi", "theta", "yaw"))):
        out.append(f"angles_deg {a!r} lacks numeric phi, theta, yaw")
    else:
        angles = (float(a["phi"]), float(a["theta"]), float(a["yaw"]))
        theta_lo = -90 if "view" in m else 0  # the calyx side only in a plan that records its views
        for name, v, lo, hi, closed in (("phi", angles[0], -180, 180, False), ("theta", angles[1], theta_lo, 90, True),
                                        ("yaw", angles[2], -180, 180, False)):
            if not (lo <= v <= hi if closed else lo <= v < hi):
                out.append(f"angle {name} = {v} is outside [{lo}, {hi}{']' if closed else ')'}")
        if R is not None and np.abs(rotation_from_angles(*angles) - R).max() > MATRIX_TOL:
            out.append(f"R_obj2cam is not Rz(phi) Rx(theta) Ry(yaw) of angles_deg {a}")
    if "view" in m:
        out += check_view_record(m["view"], angles, R)

    d = _array(m, "direction_cam", (3,))
    if d is None:
        out.append("direction_cam is not 3 finite numbers")
    else:
        if abs(np.linalg.norm(d) - 1) > MATRIX_TOL:
            out.append(f"direction_cam {d.tolist()} is not a unit vector")
        if R is not None and np.abs(d - direction_from_rotation(R)).max() > MATRIX_TOL:
            out.append(f"direction_cam {d.tolist()} != R_obj2cam @ [0, -1, 0] = {direction_from_rotation(R).tolist()}")
        if angles is not None and np.abs(d - direction_from_angles(angles[0], angles[1])).max() > MATRIX_TOL:
            out.append(f"direction_cam {d.tolist()} != direction_from_angles(phi, theta)")

    # The sample's camera, once K, R and t passed their checks (its image: the rgb's size).
    camera = PinholeCamera(K, R, t, w, h) if K is not None and R is not None and t is not None else None
    uv = _check_keypoint_fields(m, w, h, out)
    if keypoints_3d is not None and camera is not None:
        for name, p in uv.items():
            proj = camera.project(keypoints_3d[name])[0][0]
            err = float(np.linalg.norm(proj - p))
            if err > KEYPOINT_TOL_PX:
                out.append(f"keypoints.{name} is {_px(err)} px from the berry's 3D {name} projected with K, R, t")
    if angles is not None and len(uv) == 2 and abs(angles[1]) < PHI_MAX_THETA_DEG \
            and np.linalg.norm(uv["tip"] - uv["top"]) > PHI_MIN_SEPARATION_PX:
        err = float(phi_error_deg(phi_from_keypoints(uv["top"], uv["tip"]), angles[0]))
        if err > PHI_TOL_DEG:
            out.append(f"phi from the key points differs from angles_deg.phi by {err:.2f} deg")

    out += check_post_records(m)
    if "backdrop" in m:
        out += check_backdrop(m["backdrop"])
    if scene:
        out += check_occlusion_labels(sample, camera)
    elif "picking_point" in (m["keypoints"] if isinstance(m["keypoints"], dict) else {}):
        out.append("keypoints.picking_point is only for samples rendered with a peduncle (render.scene)")

    if sample.depth is not None:
        z = sample.depth
        if z.dtype != np.float32 or z.shape != (h, w):
            out.append(f"depth is {z.dtype} {z.shape}, expected float32 ({h}, {w})")
        elif not np.all(np.isfinite(z)) or np.any(z < 0):
            out.append("depth has negative or non-finite values")
    return out


def check_post_records(m: dict) -> list[str]:
    """The optional ``sensor`` and ``crop_jitter`` records of a render (docs/dataset_format.md):
    well-formed. (The jittered crop is in K itself, so the key point check covers it.)"""
    out = []
    if "sensor" in m:
        sn = m["sensor"]
        # ``sharpen`` came later: a record without it is one written before (no sharpening).
        if not isinstance(sn, dict) or sorted(set(sn) - {"sharpen"}) != sorted(SENSOR_FIELDS):
            out.append(f"sensor {sn!r} is not an object with exactly {', '.join(SENSOR_FIELDS)} (and sharpen)")
        else:
            wb = sn["white_balance"]
            q = sn["jpeg_quality"]
            scalars = [sn[k] for k in SENSOR_FIELDS if k not in ("window_px", "jpeg_quality", "white_balance",
                                                                 "noise_seed")] + [sn.get("sharpen", 0.0)]
            if not (_is_int(sn["window_px"]) and sn["window_px"] >= 2 and _is_int(sn["noise_seed"])
                    and (q is None or (_is_int(q) and 1 <= q <= 100))
                    and isinstance(wb, list) and len(wb) == 3
                    and all(isinstance(x, numbers.Real) and not isinstance(x, bool) and np.isfinite(x) and x >= 0
                            for x in scalars + list(wb))):
                out.append(f"sensor {sn!r} has a value out of its kind (window_px >= 2 integer, jpeg_quality "
                           "1..100 or null, white_balance 3 numbers, the rest non-negative numbers)")
    if "crop_jitter" in m:
        cj = m["crop_jitter"]
        ok = (isinstance(cj, dict) and sorted(cj) == ["scale", "shift"]
              and isinstance(cj["scale"], numbers.Real) and not isinstance(cj["scale"], bool) and cj["scale"] > 0
              and isinstance(cj["shift"], list) and len(cj["shift"]) == 2
              and all(isinstance(x, numbers.Real) and not isinstance(x, bool) and np.isfinite(x) for x in cj["shift"]))
        if not ok:
            out.append(f"crop_jitter {cj!r} is not {{scale: > 0, shift: [du, dv]}}")
    return out


def is_scene_sample(sample: Sample) -> bool:
    """Rendered with a scene (render.scene): any occlusion field or the amodal member says so."""
    return sample.amodal is not None or any(f in sample.meta for f in SCENE_FIELDS)


def _near_mask(mask: np.ndarray, u: float, v: float, tol_px: float) -> bool:
    """Whether (u, v) lies inside a mask pixel (its square, pixel centres on the integer grid) or
    at most ``tol_px`` from one."""
    h, w = mask.shape
    r = int(np.ceil(tol_px)) + 1
    i0, i1 = max(0, int(np.floor(u)) - r), min(w - 1, int(np.ceil(u)) + r)
    j0, j1 = max(0, int(np.floor(v)) - r), min(h - 1, int(np.ceil(v)) + r)
    if i0 > i1 or j0 > j1:
        return False
    jj, ii = np.mgrid[j0:j1 + 1, i0:i1 + 1]
    sel = mask[j0:j1 + 1, i0:i1 + 1] > 0
    dx = np.maximum(np.abs(u - ii) - 0.5, 0.0)
    dy = np.maximum(np.abs(v - jj) - 0.5, 0.0)
    return bool(np.any(sel & (np.hypot(dx, dy) <= tol_px)))


def check_occlusion_labels(sample: Sample, camera: PinholeCamera | None = None) -> list[str]:
    """The labels of a sample rendered with occluders (docs/dataset_format.md, "Occlusion labels"):
    amodal ⊇ visible mask; occluded_fraction = 1 - |visible| / |amodal| within one pixel's share;
    statuses and occluders well-formed and consistent with the visible flags; a key point called
    visible lies on the visible mask or within KEYPOINT_MASK_TOL_PX of it (the top is exempt when
    the calyx is masked: it sits in the held-out calyx); the picking point projects from the
    stored 3D point with ``camera`` (the sample's, when its K, R, t are valid)."""
    m, out = sample.meta, []
    missing = [f for f in SCENE_FIELDS if f not in m]
    if missing:
        out.append(f"a sample rendered with occluders lacks field(s) {', '.join(missing)}")
    mask = sample.mask
    amodal = sample.amodal
    if amodal is None:
        out.append(f"a sample rendered with occluders lacks its amodal mask ({'amodal.png'})")
    elif amodal.shape != mask.shape:
        out.append(f"amodal mask is {amodal.shape[1]}x{amodal.shape[0]} but the mask is {mask.shape[1]}x{mask.shape[0]}")
        amodal = None
    else:
        others = np.nonzero(np.bincount(amodal.ravel(), minlength=256)[1:255])[0] + 1
        if others.size:
            out.append(f"amodal mask has values other than 0 and 255: {others[:8].tolist()}")
        n_amodal = int((amodal > 0).sum())
        if n_amodal == 0:
            out.append("amodal mask is empty")
        outside = int(((mask > 0) & (amodal == 0)).sum())
        if outside:
            out.append(f"{outside} visible-mask pixels lie outside the amodal mask (amodal must contain visible)")
        f = m.get("occluded_fraction")
        if not (isinstance(f, numbers.Real) and not isinstance(f, bool) and 0.0 <= f <= 1.0):
            out.append(f"occluded_fraction {f!r} is not a number in [0, 1]")
        elif n_amodal:
            expected = 1.0 - int((mask > 0).sum()) / n_amodal
            if abs(f - expected) > 1.0 / n_amodal:  # one pixel's share of the amodal mask
                out.append(f"occluded_fraction {f:.4f} != 1 - |visible| / |amodal| = {expected:.4f}")
    kps = m["keypoints"] if isinstance(m.get("keypoints"), dict) else {}
    status = m.get("keypoint_status") if isinstance(m.get("keypoint_status"), dict) else None
    by = m.get("occluded_by") if isinstance(m.get("occluded_by"), dict) else None
    if status is None or by is None:
        if "keypoint_status" in m or "occluded_by" in m:
            out.append("keypoint_status and occluded_by must be objects {name: ...}")
        return out
    if set(status) != set(kps) or set(by) != set(kps):
        out.append(f"keypoint_status {sorted(status)} / occluded_by {sorted(by)} do not name the key points {sorted(kps)}")
    h, w = mask.shape
    for name, kp in kps.items():
        st, ob = status.get(name), by.get(name)
        if st not in KEYPOINT_STATUSES:
            out.append(f"keypoint_status.{name} {st!r} is not one of {KEYPOINT_STATUSES}")
            continue
        if st == "occluded" and ob not in OCCLUDER_KINDS:
            out.append(f"occluded_by.{name} {ob!r} is not one of {OCCLUDER_KINDS} for an occluded key point")
        if st != "occluded" and ob is not None:
            out.append(f"occluded_by.{name} is {ob!r} but the key point is {st}, not occluded")
        if not (isinstance(kp, list) and len(kp) == 3 and kp[2] in (0, 1)):
            out.append(f"keypoints.{name} {kp!r} is not [u, v, visible 0/1]")
            continue
        inside = -0.5 <= kp[0] <= w - 0.5 and -0.5 <= kp[1] <= h - 0.5
        if kp[2] == 1 and st != "visible":
            out.append(f"keypoints.{name} is flagged visible but its status is {st}")
        if kp[2] == 0 and st == "visible" and inside:
            out.append(f"keypoints.{name} has status visible inside the image but is flagged hidden")
        on_fruit = name in ("top", "tip") and not (name == "top" and m.get("calyx_masked"))
        if kp[2] == 1 and on_fruit and not _near_mask(mask, float(kp[0]), float(kp[1]), KEYPOINT_MASK_TOL_PX):
            out.append(f"keypoints.{name} is visible but more than {KEYPOINT_MASK_TOL_PX:g} px from the visible mask "
                       f"at ({kp[0]:.2f}, {kp[1]:.2f})")
    if "picking_point" in kps:
        p3 = ((m.get("scene") or {}).get("peduncle") or {}).get("picking_point_obj") if isinstance(m.get("scene"), dict) else None
        kp = kps["picking_point"]
        if not (isinstance(p3, list) and len(p3) == 3):
            out.append("keypoints.picking_point without scene.peduncle.picking_point_obj (its 3D point)")
        elif camera is not None and isinstance(kp, list) and len(kp) == 3:
            err = float(np.linalg.norm(camera.project(np.asarray(p3, float))[0][0] - np.asarray(kp[:2], float)))
            if err > KEYPOINT_TOL_PX:
                out.append(f"keypoints.picking_point is {_px(err)} px from scene.peduncle.picking_point_obj projected")
    return out


def _berry_keypoints(dataset_dir: Path, manifest: dict, problems: list[str]) -> dict:
    """berry id -> keypoints_3d of the berry copies in the dataset (their hashes checked)."""
    out = {}
    for b in manifest["berries"]:
        bid = b.get("id")
        if b.get("kind") == "photo":  # an imported photo has no berry asset and no 3D key points
            continue
        try:
            asset = load_berry(dataset_dir / BERRIES_DIR / str(bid))
        except Straw3DError as e:
            problems.append(f"berry {bid}: {e}")
            continue
        if asset.id != bid:
            problems.append(f"berries/{bid}/berry.yaml has id {asset.id!r}")
        if b.get("content_hash") != asset.content_hash:
            problems.append(f"berry {bid}: manifest content_hash {b.get('content_hash')} != berry.yaml's {asset.content_hash}")
        out[bid] = asset.keypoints_3d
    return out


def verify_dataset(dataset_dir, progress: bool = False) -> list[str]:
    """Every problem of the dataset folder, as readable lines; an empty list means clean."""
    dataset_dir = Path(dataset_dir)
    try:
        manifest = load_manifest(dataset_dir)
    except Straw3DError as e:
        return [str(e)]
    problems: list[str] = []
    shards_dir = dataset_dir / SHARDS_DIR
    listed = {s["name"]: s for s in manifest["shards"]}
    if len(listed) != len(manifest["shards"]):
        dups = [n for n, c in Counter(s["name"] for s in manifest["shards"]).items() if c > 1]
        problems.append(f"manifest lists shard(s) twice: {', '.join(dups)}")
    on_disk = {p.name for p in shards_dir.glob(f"*{SHARD_SUFFIX}")} if shards_dir.is_dir() else set()
    for name in sorted(set(listed) - on_disk):
        problems.append(f"shards/{name}: listed in the manifest but missing")
    for name in sorted(on_disk - set(listed)):
        problems.append(f"shards/{name}: in the folder but not in the manifest")
    if shards_dir.is_dir():
        for p in sorted(shards_dir.glob(".*.tmp")):
            problems.append(f"shards/{p.name}: a temporary file left by an interrupted write")

    expected: dict[str, set] = {name: set() for name in listed}
    for key, shard in manifest["samples"].items():
        if shard not in listed:
            problems.append(f"manifest maps sample {key} to unknown shard {shard}")
        else:
            expected[shard].add(key)
    if manifest.get("n_samples", len(manifest["samples"])) != len(manifest["samples"]):
        problems.append(f"manifest n_samples {manifest.get('n_samples')} != {len(manifest['samples'])} samples listed")
    berry_ids = {b.get("id") for b in manifest["berries"]}
    kp3d = _berry_keypoints(dataset_dir, manifest, problems)
    photo_set = is_keypoints_only_dataset(manifest)

    seen: dict[str, str] = {}
    bar = tqdm(total=len(manifest["samples"]), unit="sample", desc="verify", disable=not progress)
    for name in sorted(set(listed) & on_disk):
        entry, path = listed[name], shards_dir / name
        digest = sha256_file(path)
        if digest != entry.get("sha256"):
            problems.append(f"shards/{name}: sha256 {digest} does not match the manifest's {entry.get('sha256')}")
        keys = []
        try:
            for key, members in iter_records(path):
                bar.update(1)
                keys.append(key)
                where = f"shards/{name}: {key}"
                if key in seen:
                    problems.append(f"{where}: also in shards/{seen[key]}")
                seen.setdefault(key, name)
                unknown = sorted(set(members) - set(MEMBERS))
                if unknown:
                    problems.append(f"{where}: unknown member(s) {', '.join(unknown)}")
                try:
                    sample = decode_members(key, members)
                except Straw3DError as e:
                    problems.append(f"shards/{name}: {e}")
                    continue
                bid = sample.meta.get("berry_id")
                if bid not in berry_ids:
                    problems.append(f"{where}: berry {bid!r} is not in the manifest's berries")
                if is_keypoints_only(sample.meta) != photo_set:
                    problems.append(f"{where}: the manifest says the dataset is "
                                    f"{'key points only' if photo_set else 'rendered (full pose)'}, the sample does not")
                problems += [f"{where}: {p}" for p in check_sample(sample, kp3d.get(bid))]
        except Straw3DError as e:
            problems.append(f"shards/{name}: {e}")
        if len(keys) != entry.get("n_samples"):
            problems.append(f"shards/{name}: holds {len(keys)} samples, the manifest says {entry.get('n_samples')}")
        for key in sorted(expected.get(name, set()) - set(keys)):
            problems.append(f"shards/{name}: sample {key} is in the manifest but not in the shard")
        for key in sorted(set(keys) - expected.get(name, set())):
            problems.append(f"shards/{name}: sample {key} is in the shard but the manifest does not map it here")
    bar.close()
    return problems


VIEW_MODES = ("grid", "field")
FIELD_DRAWS = (("elevation_deg", -90.0, 90.0), ("azimuth_deg", -180.0, 180.0), ("roll_deg", -180.0, 180.0))


def check_view_record(view, angles, R) -> list[str]:
    """A sample's ``view`` (plans that may reach the calyx side, docs/dataset_format.md): its mode,
    ``theta_sign`` = the sign of angles_deg.theta (+1 at 0), ``theta_folded_deg`` = |theta|, and in
    field mode the drawn elevation, azimuth and roll, which must give R_obj2cam
    (:func:`~straw3d.geometry.rotations.rotation_from_field_view`, MATRIX_TOL)."""
    if not isinstance(view, dict) or view.get("mode") not in VIEW_MODES:
        return [f"view {view!r} is not an object with mode one of {VIEW_MODES}"]
    out = []
    if angles is not None:
        sign = -1 if angles[1] < 0 else 1
        if view.get("theta_sign") != sign:
            out.append(f"view.theta_sign {view.get('theta_sign')!r} is not the sign of theta {angles[1]} ({sign})")
        folded = view.get("theta_folded_deg")
        if not (isinstance(folded, numbers.Real) and abs(folded - float(fold_theta_deg(angles[1]))) <= MATRIX_TOL):
            out.append(f"view.theta_folded_deg {folded!r} is not |theta| = {abs(angles[1])}")
    draws = [view.get(k) for k, _, _ in FIELD_DRAWS]
    if view["mode"] == "grid":
        if any(d is not None for d in draws):
            out.append("view: a grid view has no elevation_deg, azimuth_deg or roll_deg")
        return out
    bad = [k for (k, lo, hi), d in zip(FIELD_DRAWS, draws)
           if not (isinstance(d, numbers.Real) and not isinstance(d, bool) and lo <= d <= hi)]
    if bad:
        return out + [f"view.{k} {view.get(k)!r} is not a number in its range" for k in bad]
    if R is not None and np.abs(rotation_from_field_view(*draws) - R).max() > MATRIX_TOL:
        out.append(f"R_obj2cam is not the field camera of view elevation {draws[0]}, azimuth {draws[1]}, "
                   f"roll {draws[2]}")
    return out
