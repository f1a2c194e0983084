"""Structure from motion with pycolmap on the CPU: SIFT in the fruit masks, matching, incremental
mapping; the largest model becomes a list of :class:`photogrammetry.cameras.Camera`.

Two conventions meet here. COLMAP puts pixel centres at +0.5 (the top-left pixel's corner is
(0, 0)); Straw3D puts them at integer coordinates, so principal points differ by 0.5 px each way
and are converted in :func:`_colmap_cx` / :func:`cameras_from_reconstruction`. COLMAP's
SIMPLE_RADIAL distortion ``(1 + k r^2)`` is OpenCV's ``k1``: photos are undistorted with it when
it is large enough to matter, so everything downstream sees pinhole cameras.

Seeds: ``pycolmap.set_random_seed`` and the mapper's ``random_seed`` (RANSAC sampling), so the
same photos give the same model on the same machine and thread count.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from photogrammetry.cameras import Camera
from photogrammetry.photos import PhotoSet
from straw3d.config_file import choice, flag, rng, vector
from straw3d.errors import BerryError, InputError
from straw3d.seeds import SEED_RANGE

log = logging.getLogger(__name__)

MIN_REGISTERED_FRACTION = 0.70
TURNTABLE_MODES = ("auto", "on", "off")
# The models whose parameters are f, cx, cy (and k): what _import_photos writes and _cameras reads.
CAMERA_MODELS = ("SIMPLE_RADIAL", "SIMPLE_PINHOLE")
EXHAUSTIVE_MAX_PHOTOS = 100
# Below this |k| the radial term moves a pixel at the image corner by less than ~0.1 px.
UNDISTORT_MIN_SHIFT_PX = 0.1
# SIFT features per 1000 mask pixels (at the extraction size, SfmOptions' defaults) under which a
# photo's fruit is called weakly textured. Measured on the rig's photos (30 views at 640x480, white
# sheet, masks as add-berry makes them): the YCB orange scan median 10.4 (6.2-12.7), the YCB
# strawberry scan median 16.8 (15.0-19.8); the Middlebury temple (real, 16 photos) 20.1 (14.7-21.9).
FEW_FEATURES_PER_KPX = 13.0


@dataclass
class SfmOptions:
    seed: int = rng(*SEED_RANGE, 0, integer=True)
    num_threads: int = rng(-1, 4096, -1, integer=True)  # -1: all cores
    # Exhaustive CPU matching costs features^2 per pair: 4096 took minutes for 80 photos.
    max_num_features: int = rng(64, 65536, 2048, integer=True)
    # SIFT runs on photos downscaled to this (keypoints are rescaled)
    max_image_size: int = rng(64, 16384, 1024, integer=True)
    # A berry fills a fraction of the frame and its achenes are low-contrast: COLMAP's default
    # peak threshold (0.0067) leaves a few hundred features on it, too few across 15-25 deg turns.
    peak_threshold: float = rng(0.0, 1.0, 0.002, lo_open=True)
    camera_model: str = choice(CAMERA_MODELS, "SIMPLE_RADIAL")
    min_registered_fraction: float = rng(0.0, 1.0, MIN_REGISTERED_FRACTION, lo_open=True)
    # Rendered and real berries give few matches per pair once masked; COLMAP's defaults (100
    # inliers to start, 15 matches per pair) were tuned for buildings.
    init_min_num_inliers: int = rng(1, 10**6, 50, integer=True)
    min_num_matches: int = rng(1, 10**6, 15, integer=True)
    # Guided matching doubled the matching time for no gain (40 views at 640x480: 0.84 % -> 0.67 %
    # centre error without it).
    guided_matching: bool = flag(False)
    # Lowe's ratio test: COLMAP's 0.8 first; when photos stay unregistered, the photos are matched
    # again with ``retry_match_max_ratio`` and the model registering more is kept. A smooth peel's
    # pores all look alike, so a true match's second-best candidate is close: at 0.8 one photo of
    # the YCB orange had no match at all with neighbours 32 and 37 deg away (18/20 registered),
    # at 0.9 20/20 (geometric verification removes the extra outliers). 0.9 everywhere cost the
    # Middlebury temple accuracy (centre error 0.11 % -> 0.44 % of the ring radius), hence a retry.
    match_max_ratio: float = rng(0.0, 1.0, 0.8, lo_open=True)
    retry_match_max_ratio: float = rng(0.0, 1.0, 0.9, lo_open=True)
    abs_pose_min_num_inliers: int = rng(1, 10**6, 15, integer=True)
    init_min_tri_angle: float = rng(0.0, 90.0, 16.0, lo_open=True)
    init_image_ids: tuple[int, int] | None = vector(2, 1, 2**31 - 1, None, integer=True, optional=True,
                                                    what="two COLMAP image ids")
    # DSP-SIFT and affine shapes match better across the large viewpoint changes of a turntable.
    domain_size_pooling: bool = flag(False)
    estimate_affine_shape: bool = flag(False)
    # A 45 mm lens sees the berry through a ~22 deg field of view: estimating the focal length
    # per image during mapping is ill-conditioned there, and with it free no third photo
    # registered (measured: 2/28). Map with the starting intrinsics fixed; without EXIF,
    # ``refine_focal`` then refines the focal length once on the mapped model.
    refine_intrinsics_during_mapping: bool = flag(False)
    mapping_attempts: int = rng(1, 100, 4, integer=True)
    # Tripod cameras are level to about a degree; a depth-reversed model is tens of degrees off.
    max_level_residual_deg: float = rng(0.0, 180.0, 5.0, lo_open=True)
    # After mapping: photogrammetry.intrinsics.refine_focal (the focal length, and k where held-out
    # points support it). Off for EXIF intrinsics.
    refine_focal: bool = flag(False)
    # The focal length known (EXIF) and held: photogrammetry.intrinsics.refine_k keeps the radial
    # term k only where held-out points support it (a phone's EXIF says nothing of its lens's k).
    refine_k: bool = flag(False)
    # "auto": refine the model under the turntable prior (photogrammetry/turntable.py) when the
    # photos are a turntable session, else keep free cameras; "on": require it; "off": never.
    turntable: str = choice(TURNTABLE_MODES, "auto")
    # photogrammetry/baseline.py: plain pycolmap (its defaults, unmasked photos) beside the model,
    # compared on held-out points; recorded in qa.json ("baseline"), the model kept is ours.
    plain_baseline: bool = flag(True)


@dataclass
class SfmResult:
    cameras: list[Camera]  # registered photos only, in photo order; world = the SfM frame (no scale)
    registered: list[str]
    unregistered: list[str]
    points: np.ndarray  # (N, 3) sparse points, SfM frame
    point_colors: np.ndarray  # (N, 3) uint8
    mean_reproj_error_px: float
    num_models: int
    distortion_k: float
    timings: dict = field(default_factory=dict)
    model_dir: Path | None = None
    level_residual_deg: float = float("nan")
    intrinsics: dict = field(default_factory=dict)  # photogrammetry.intrinsics.refine_focal's report, if run
    turntable: dict | None = None  # photogrammetry.turntable.TurntableOutcome.summary()
    # With a calibration board (photogrammetry.board): the SfM -> board alignment's summary, with
    # "metres_per_sfm_unit" (the metric scale) and "added" (photos registered from the board alone).
    board: dict | None = None
    # SIFT features inside each photo's mask: {"per_photo": {name: [count, per 1000 mask px]},
    # "median_per_kpx": ...} (feature_density)
    features: dict | None = None
    # photogrammetry.baseline.compare_with_plain's record (SfmOptions.plain_baseline), or None
    baseline: dict | None = None

    def summary(self) -> dict:
        return {"registered": len(self.registered), "photos": len(self.registered) + len(self.unregistered),
                "unregistered": self.unregistered, "points": int(len(self.points)),
                "mean_reprojection_error_px": float(self.mean_reproj_error_px), "models": self.num_models,
                "distortion_k": float(self.distortion_k), "level_residual_deg": self.level_residual_deg,
                "intrinsics": self.intrinsics, "turntable": self.turntable, "board": self.board,
                "features": self.features, "baseline": self.baseline, "timings_s": self.timings}


def feature_density(db, mask_dir, names: list[str], width: int, height: int, max_image_size: int,
                    max_num_features: int) -> dict:
    """SIFT features inside each photo's mask, from the feature database ``db`` (extracted with
    those masks): ``{"per_photo": {name: [count, per 1000 mask pixels, mask fraction of the frame]},
    "median_per_kpx", "max_num_features"}``, the mask area counted at the size features were
    extracted at (COLMAP downscales to ``max_image_size``)."""
    import cv2
    import pycolmap

    scale2 = min(1.0, max_image_size / max(width, height)) ** 2
    database = pycolmap.Database.open(str(db))
    try:
        per = {}
        for im in database.read_all_images():
            if im.name not in names:
                continue
            n = int(database.num_keypoints_for_image(im.image_id))
            mask = cv2.imread(str(Path(mask_dir) / (im.name + ".png")), cv2.IMREAD_GRAYSCALE)
            inside = float((mask > 127).sum()) if mask is not None else 0.0
            area = inside * scale2
            frac = inside / float(mask.size) if mask is not None and mask.size else 0.0
            per[im.name] = [n, 1000.0 * n / area if area > 0 else 0.0, frac]
    finally:
        database.close()
    dens = [v[1] for v in per.values()]
    return {"per_photo": per, "median_per_kpx": float(np.median(dens)) if dens else 0.0,
            "max_num_features": int(max_num_features)}


# A density says something about the skin only where the mask is the fruit and the extractor was
# not stopped by its cap: a scene capture's mask is most of the frame (table, board, room), and a
# photo that reached max_num_features has a density set by the cap, not by the texture.
DENSITY_MAX_MASK_FRACTION = 0.5
DENSITY_CAP_SHARE = 0.95


def registration_failure_cause(num_models: int, unregistered: list[str], features: dict | None) -> str:
    """Why photos stayed unregistered, as far as the features can tell: a nearly textureless skin
    (the unregistered photos' median density under :data:`FEW_FEATURES_PER_KPX`, counting only
    photos whose mask is the fruit and whose features did not reach the cap) with the remedies that
    exist for it, else separate models (too little overlap), else too few matches."""
    feats = features or {}
    per = feats.get("per_photo", {})
    cap = feats.get("max_num_features")

    def telling(v) -> bool:
        if len(v) > 2 and v[2] > DENSITY_MAX_MASK_FRACTION:
            return False
        return not (cap and v[0] >= DENSITY_CAP_SHARE * cap)

    rows = [per[n] for n in unregistered if n in per and telling(per[n])]
    dens = [v[1] for v in rows]
    if dens and float(np.median(dens)) < FEW_FEATURES_PER_KPX:
        counts = [v[0] for v in rows]
        return (f"few features on the fruit: the unregistered photos have a median of {np.median(counts):.0f} SIFT "
                f"features inside their masks, {np.median(dens):.1f} per 1000 mask pixels (under "
                f"{FEW_FEATURES_PER_KPX:.0f}: a nearly textureless skin; a strawberry on the rig gives about 17, a "
                f"smooth orange 10). Put the ChArUco board under the fruit so that every photo is placed from it "
                f"(--board), photograph it on a textured turntable or background with that in the masks "
                f"(--background scene), or take more photos per turn (a turn of at most ~10 degrees)")
    if num_models > 1:
        return "the photos fell into several separate models (too little overlap between some neighbouring views)"
    return "too few matches on the unregistered photos (blur, glare, masks missing the berry, or large turns between photos)"


def _colmap_cx(c_straw3d: float) -> float:
    return c_straw3d + 0.5


def cameras_from_reconstruction(rec) -> tuple[list[Camera], float]:
    """Pinhole cameras (Straw3D convention) of every registered image, sorted by name, and the
    shared radial coefficient k (0 for pinhole models)."""
    out, ks = [], []
    for image_id in rec.reg_image_ids():
        im = rec.image(image_id)
        cam = rec.camera(im.camera_id)
        pose = im.cam_from_world()
        K = np.array(cam.calibration_matrix(), dtype=float)
        K[0, 2] -= 0.5
        K[1, 2] -= 0.5
        if cam.model_name in ("SIMPLE_RADIAL", "RADIAL"):
            ks.append(float(cam.params[3]))
        out.append(Camera(K=K, R=np.array(pose.rotation.matrix()), t=np.array(pose.translation),
                          width=cam.width, height=cam.height, name=im.name))
    out.sort(key=lambda c: c.name)
    return out, (float(np.mean(ks)) if ks else 0.0)


def level_residual_deg(cams: list[Camera]) -> float:
    """How far the cameras are from all being level about one common axis, degrees (max).

    A turntable (or any tripod session) keeps each camera's x axis perpendicular to the
    vertical: the x axes then span a plane, whose normal is the smallest singular vector of
    their stack; the residual is the largest angle between an x axis and that plane.
    """
    X = np.array([c.R[0] for c in cams])
    if len(X) < 3:
        return 0.0
    axis = np.linalg.svd(X, full_matrices=False)[2][-1]
    return float(np.degrees(np.arcsin(np.clip(np.abs(X @ axis).max(), 0.0, 1.0))))


def _undistort_pixels(uv: np.ndarray, K: np.ndarray, k: float, iterations: int = 10) -> np.ndarray:
    """Pixels of SIMPLE_RADIAL ``(1 + k r^2)`` moved to where a pinhole would put them."""
    if k == 0.0:
        return uv
    f = np.array([K[0, 0], K[1, 1]])
    d = (uv - K[:2, 2]) / f
    x = d.copy()
    for _ in range(iterations):  # fixed point of x (1 + k |x|^2) = d
        x = d / (1.0 + k * (x ** 2).sum(axis=1, keepdims=True))
    return x * f + K[:2, 2]


def model_observations(rec, cams: list[Camera], k: float = 0.0):
    """Points (P, 3), point ids (P,) and observations (photo index, point index, pixel in
    Straw3D pixel centres, undistorted) of a reconstruction, in the order of ``cams``."""
    index = {c.name: i for i, c in enumerate(cams)}
    pids = np.array(sorted(rec.points3D.keys()), dtype=np.int64)
    where = {int(q): n for n, q in enumerate(pids)}
    X = np.array([rec.points3D[int(q)].xyz for q in pids], dtype=float).reshape(-1, 3)
    oc, op, uv = [], [], []
    for image_id in sorted(rec.reg_image_ids()):
        im = rec.image(image_id)
        ci = index[im.name]
        for p2 in im.points2D:
            if p2.has_point3D():
                oc.append(ci)
                op.append(where[int(p2.point3D_id)])
                uv.append(np.asarray(p2.xy, float) - 0.5)  # COLMAP pixel centres are at +0.5
    uv = np.array(uv, float).reshape(-1, 2)
    if len(cams):
        uv = _undistort_pixels(uv, cams[0].K, k)
    return X, pids, np.array(oc, int), np.array(op, int), uv


def apply_turntable_prior(rec, mode: str, berry_id: str) -> dict | None:
    """Refine ``rec`` in place under the turntable prior (photogrammetry/turntable.py).

    ``mode`` "auto" keeps free cameras when the photos are not a turntable session (the reason is
    in the returned summary); "on" raises :class:`BerryError` then; "off" does nothing.
    """
    import pycolmap

    from photogrammetry import turntable

    if mode not in TURNTABLE_MODES:
        raise InputError(None, f"turntable must be one of {', '.join(TURNTABLE_MODES)}, got {mode!r}", field="turntable")
    if mode == "off":
        return None
    cams, k = cameras_from_reconstruction(rec)
    X, pids, oc, op, uv = model_observations(rec, cams, k)
    outcome = turntable.refine_with_turntable(cams, X, oc, op, uv)
    log.info("berry %s: turntable prior %s: %s", berry_id, "applied" if outcome.accepted else "not applied",
             outcome.reason)
    if not outcome.accepted:
        if mode == "on":
            raise BerryError(berry_id, f"--turntable on, but {outcome.reason}; pass --turntable auto (or off) for "
                                       f"photos that are not a turntable session")
        return outcome.summary()
    res = outcome.result
    by_name = {c.name: c for c in res.cameras}
    for image_id in rec.reg_image_ids():
        im = rec.image(image_id)
        c = by_name[im.name]
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(c.R), c.t)
        rec.frame(im.frame_id).set_cam_from_world(im.camera_id, pose)
    for q, x in zip(pids, res.points):
        rec.point3D(int(q)).xyz = x
    rec.update_point_3d_errors()
    return outcome.summary()


def _match(db: Path, n: int, opt: SfmOptions, max_ratio: float, timings: dict) -> None:
    import pycolmap

    match = pycolmap.FeatureMatchingOptions()
    match.num_threads = opt.num_threads
    match.guided_matching = opt.guided_matching
    match.sift.max_ratio = max_ratio
    if n <= EXHAUSTIVE_MAX_PHOTOS:
        pycolmap.match_exhaustive(db, matching_options=match, device=pycolmap.Device.cpu)
        timings["matcher"] = "exhaustive"
    else:
        # Turntable photos are taken in order around the berry: neighbours in name order overlap.
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = 20
        pairing.quadratic_overlap = True
        pycolmap.match_sequential(db, matching_options=match, pairing_options=pairing, device=pycolmap.Device.cpu)
        timings["matcher"] = "sequential"


def _map(db: Path, photos: PhotoSet, work: Path, pipe, opt: SfmOptions, berry_id: str, tag: str):
    """Incremental mapping, retried with other seeds: (models, best id, level residual, attempts)."""
    import pycolmap

    n = len(photos.names)
    # Through a 45 mm lens at 30 cm the cameras are nearly affine, and a depth-reversed
    # ("Necker") model can fit the photos almost as well as the true one (measured: all 28
    # photos registered at 0.83 px with rotations 77 deg off). A turntable gives a test that
    # needs no ground truth -- every camera's x axis is level, i.e. perpendicular to one common
    # axis -- so mapping is retried with other seeds (features and matches are kept) until a
    # model passes it, and the most level model is kept.
    attempts = []
    for attempt in range(max(1, opt.mapping_attempts)):
        pycolmap.set_random_seed(int(opt.seed) + attempt)
        pipe.random_seed = pipe.mapper.random_seed = int(opt.seed) + attempt
        sparse = work / f"sparse_{tag}{attempt}"
        sparse.mkdir(exist_ok=True)
        models = pycolmap.incremental_mapping(db, photos.root, sparse, options=pipe)
        if not models:
            attempts.append((models, None, np.inf))
            continue
        best = max(models, key=lambda k: models[k].num_reg_images())
        tilt = level_residual_deg(cameras_from_reconstruction(models[best])[0])
        attempts.append((models, best, tilt))
        log.info("berry %s: mapping attempt %d: %d/%d registered, cameras level to %.1f deg", berry_id, attempt,
                 models[best].num_reg_images(), n, tilt)
        if models[best].num_reg_images() >= opt.min_registered_fraction * n and tilt <= opt.max_level_residual_deg:
            break
    # Most photos first, then the most level model.
    models, best_id, tilt = min(attempts, key=lambda a: (-(a[0][a[1]].num_reg_images() if a[0] else 0), a[2]))
    return models, best_id, tilt, len(attempts)


def run_sfm(photos: PhotoSet, mask_dir, work_dir, berry_id: str, options: SfmOptions | None = None,
            board_poses: dict | None = None) -> SfmResult:
    """Reconstruct the cameras of a berry's photos. Raises :class:`BerryError` when fewer than
    ``min_registered_fraction`` of the photos register.

    ``mask_dir``: where features are extracted (``<photo name>.png``, non-zero = use). With
    ``board_poses`` (photo name -> :class:`photogrammetry.board.BoardPose`, from
    ``photogrammetry.board.detect_boards``) the model is aligned to the board's metric frame
    (``SfmResult.board``) and the photos SfM did not register but the board did are added with
    the board's pose.
    """
    import pycolmap

    opt = options or SfmOptions()
    missing = [n for n in photos.names if not (Path(mask_dir) / (n + ".png")).is_file()]
    if missing:  # COLMAP would only log it and extract nothing from those photos
        raise InputError(Path(mask_dir) / (missing[0] + ".png"), f"mask missing for {len(missing)} photo(s): "
                         "compute masks (photogrammetry.masks.compute_masks) before SfM")
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    db = work / "database.db"
    if db.exists():
        db.unlink()
    pycolmap.set_random_seed(int(opt.seed))
    timings = {}
    t = time.perf_counter()

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = opt.camera_model
    reader.mask_path = str(mask_dir)
    f = photos.focal_px
    cx, cy = _colmap_cx((photos.width - 1) / 2.0), _colmap_cx((photos.height - 1) / 2.0)
    reader.camera_params = f"{f},{cx},{cy}" + (",0" if opt.camera_model == "SIMPLE_RADIAL" else "")
    extract = pycolmap.FeatureExtractionOptions()
    extract.num_threads = opt.num_threads
    extract.max_image_size = opt.max_image_size
    extract.sift.max_num_features = opt.max_num_features
    extract.sift.peak_threshold = opt.peak_threshold
    extract.sift.domain_size_pooling = opt.domain_size_pooling
    extract.sift.estimate_affine_shape = opt.estimate_affine_shape
    pycolmap.extract_features(db, photos.root, image_names=photos.names, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extract, device=pycolmap.Device.cpu)
    timings["features"] = time.perf_counter() - t
    features = feature_density(db, mask_dir, photos.names, photos.width, photos.height, opt.max_image_size,
                               opt.max_num_features)

    t = time.perf_counter()
    _match(db, len(photos.names), opt, opt.match_max_ratio, timings)
    timings["matching"] = time.perf_counter() - t

    t = time.perf_counter()
    pipe = pycolmap.IncrementalPipelineOptions()
    pipe.num_threads = opt.num_threads
    pipe.random_seed = int(opt.seed)
    pipe.min_num_matches = opt.min_num_matches
    pipe.mapper.init_min_num_inliers = opt.init_min_num_inliers
    pipe.mapper.random_seed = int(opt.seed)
    pipe.mapper.abs_pose_min_num_inliers = opt.abs_pose_min_num_inliers
    pipe.mapper.init_min_tri_angle = opt.init_min_tri_angle
    if opt.init_image_ids:
        pipe.init_image_id1, pipe.init_image_id2 = (int(i) for i in opt.init_image_ids)
    free = opt.refine_intrinsics_during_mapping
    pipe.mapper.abs_pose_refine_focal_length = free
    pipe.mapper.abs_pose_refine_extra_params = free
    pipe.ba_refine_focal_length = free
    pipe.ba_refine_extra_params = free
    n = len(photos.names)
    models, best_id, tilt, tries = _map(db, photos, work, pipe, opt, berry_id, "")
    registered_first = models[best_id].num_reg_images() if models else 0
    if registered_first < n and opt.retry_match_max_ratio > opt.match_max_ratio:
        log.info("berry %s: %d/%d registered; matching again with ratio %.2f", berry_id, registered_first, n,
                 opt.retry_match_max_ratio)
        t2 = time.perf_counter()
        database = pycolmap.Database.open(str(db))
        database.clear_two_view_geometries()
        database.clear_matches()
        database.close()
        _match(db, n, opt, opt.retry_match_max_ratio, timings)
        retry = _map(db, photos, work, pipe, opt, berry_id, "r")
        registered_retry = retry[0][retry[1]].num_reg_images() if retry[0] else 0
        timings["retry"] = {"registered_before": registered_first, "registered_after": registered_retry,
                            "kept": "retry" if registered_retry > registered_first else "first",
                            "seconds": time.perf_counter() - t2}
        tries += retry[3]
        if registered_retry > registered_first:
            models, best_id, tilt = retry[:3]
    timings["mapping"] = time.perf_counter() - t
    timings["mapping_attempts"] = tries

    if not models:
        weak = registration_failure_cause(0, photos.names, features)
        raise BerryError(berry_id, f"0 of {n} photos registered: structure from motion found no model. Likely "
                         f"cause: " + (weak if weak.startswith("few features") else
                                       "too few features matched on the fruit (blurred or weakly textured photos, "
                                       "masks that miss the berry, or too little overlap between neighbouring "
                                       "photos: use ~80 photos, a turn of at most ~15 degrees between them)"))
    rec = models[best_id]
    intrinsics = {}
    if opt.refine_focal and not opt.refine_intrinsics_during_mapping:
        from photogrammetry.intrinsics import refine_focal

        t = time.perf_counter()
        rec, intrinsics = refine_focal(rec, num_threads=opt.num_threads)
        tilt = level_residual_deg(cameras_from_reconstruction(rec)[0])  # judged with the refined focal length
        timings["refine_focal"] = time.perf_counter() - t
    elif opt.refine_k and not opt.refine_intrinsics_during_mapping:
        from photogrammetry.intrinsics import refine_k

        t = time.perf_counter()
        rec, intrinsics = refine_k(rec, num_threads=opt.num_threads)
        if intrinsics["k_kept"]:
            tilt = level_residual_deg(cameras_from_reconstruction(rec)[0])
        timings["refine_k"] = time.perf_counter() - t
    baseline = None
    if opt.plain_baseline:
        from photogrammetry.baseline import run_baseline

        # Scored on the model as mapped (and refined): the turntable prior below is a further constraint.
        baseline = run_baseline(photos, work / "plain", rec, opt.seed, opt.num_threads, EXHAUSTIVE_MAX_PHOTOS,
                                opt.max_num_features, berry_id)
        timings["plain_baseline"] = baseline["seconds"]
    t = time.perf_counter()
    tt_summary = apply_turntable_prior(rec, opt.turntable, berry_id)
    timings["turntable"] = time.perf_counter() - t
    cams, k = cameras_from_reconstruction(rec)
    if tt_summary and tt_summary["accepted"]:
        tilt = level_residual_deg(cams)  # of the model actually returned
    board_summary = None
    if board_poses is not None:
        cams, board_summary = _add_board_cameras(cams, board_poses, berry_id)
    registered = [c.name for c in cams]
    unregistered = [nm for nm in photos.names if nm not in set(registered)]
    if len(registered) < opt.min_registered_fraction * n:
        cause = registration_failure_cause(len(models), unregistered, features)
        raise BerryError(berry_id, f"only {len(registered)} of {n} photos registered "
                         f"({100 * len(registered) / n:.0f}% < {100 * opt.min_registered_fraction:.0f}%), "
                         f"in the largest of {len(models)} model(s); likely cause: {cause}. "
                         f"Unregistered: {', '.join(unregistered[:8])}{' ...' if len(unregistered) > 8 else ''}")
    pts = np.array([p.xyz for p in rec.points3D.values()], dtype=float).reshape(-1, 3)
    cols = np.array([p.color for p in rec.points3D.values()], dtype=np.uint8).reshape(-1, 3)
    model_dir = work / "model"
    model_dir.mkdir(exist_ok=True)
    rec.write(model_dir)
    res = SfmResult(cameras=cams, registered=registered, unregistered=unregistered, points=pts, point_colors=cols,
                    mean_reproj_error_px=float(rec.compute_mean_reprojection_error()), num_models=len(models),
                    distortion_k=k, timings=timings, model_dir=model_dir,
                    level_residual_deg=float(tilt), turntable=tt_summary, intrinsics=intrinsics,
                    board=board_summary, features=features, baseline=baseline)
    if tilt > opt.max_level_residual_deg:
        log.warning("berry %s: no mapping attempt gave level cameras (best %.1f deg > %.1f): the model may be "
                    "depth-reversed; check qa/sheet.png", berry_id, tilt, opt.max_level_residual_deg)
    log.info("berry %s: %d/%d photos registered, %d points, %.2f px mean reprojection error",
             berry_id, len(registered), n, len(pts), res.mean_reproj_error_px)
    return res


def _add_board_cameras(cams: list[Camera], poses: dict, berry_id: str) -> tuple[list[Camera], dict]:
    """The SfM cameras aligned to the board; photos only the board placed are added to them."""
    from photogrammetry.board import MIN_BOARD_PHOTOS, align_to_board

    al = align_to_board(cams, poses)
    if al is None:
        common = sum(1 for c in cams if c.name in poses)
        raise BerryError(berry_id, f"the board was found in {len(poses)} photos, but only {common} of them "
                         f"registered in structure from motion (need {MIN_BOARD_PHOTOS} to tie the model to the "
                         f"board): check --board, or leave it out and pass --scale")
    have = {c.name for c in cams}
    like = cams[0]
    added = [al.camera_in_sfm(poses[n], Camera(K=like.K, R=like.R, t=like.t, width=like.width,
                                                height=like.height, name=n))
             for n in sorted(poses) if n not in have and n not in al.dropped]
    out = sorted(cams + added, key=lambda c: c.name)
    summary = {**al.summary(), "photos_with_board": len(poses), "added": [c.name for c in added]}
    log.info("berry %s: board in %d photos; SfM -> board %.5g m per unit (centre rms %.2f mm, rotation rms %.2f "
             "deg); %d photo(s) added from the board", berry_id, len(poses), al.metres_per_unit,
             1000 * al.centre_rms_m, al.rotation_rms_deg, len(added))
    return out, summary


def distortion_shift_px(k: float, cam: Camera) -> float:
    """How far SIMPLE_RADIAL's k moves the image corner, in pixels."""
    f = cam.K[0, 0]
    r2 = ((cam.width / 2.0) ** 2 + (cam.height / 2.0) ** 2) / f**2
    return abs(k) * r2 * np.sqrt(r2) * f


def undistort(images: list[np.ndarray], masks: list[np.ndarray], cams: list[Camera], k: float):
    """Remove SIMPLE_RADIAL distortion (OpenCV k1 = k) so the cameras are exact pinholes."""
    import cv2

    if not cams or distortion_shift_px(k, cams[0]) < UNDISTORT_MIN_SHIFT_PX:
        return images, masks
    out_i, out_m = [], []
    dist = np.array([k, 0.0, 0.0, 0.0])
    for img, m, c in zip(images, masks, cams):
        out_i.append(cv2.undistort(img, c.K, dist))
        mu = cv2.undistort(m, c.K, dist)
        out_m.append(np.where(mu > 127, 255, 0).astype(np.uint8))
    return out_i, out_m
