"""``straw3d add-berry``: a folder of turntable photos -> a berry asset ``BERRIES_DIR/<id>/``.

Reads top to bottom as four calls, each checking what it can before the next, dearer one runs:

1. :func:`reconstruct`: photos (readable, one size, enough), masks (a berry in each), structure
   from motion (registration rate; without EXIF the focal length is refined,
   :mod:`photogrammetry.intrinsics`), and the pixels given by ``--top`` / ``--tip``;
2. :func:`scale`: the metric factor (``--scale``) and, from a coarse visual hull, the object's
   size against a berry's (``--max-size-cm`` for other objects) -- seconds after SfM, not minutes;
3. :func:`surface`: dense surface, cleaning, texture -- the mesh, in the metric frame of step 2;
4. :func:`assemble`: key points and berry frame (``straw3d.berries.import_mesh``, which applies a
   ``berry_length`` scale before it checks the size), QA, and the asset, assembled in a hidden
   temporary folder inside BERRIES_DIR and renamed onto ``<id>`` only when complete.

Every error names the berry, the step, what was measured and the option to pass. Intermediate
files live in a work folder: a private temporary one, or ``--keep-work DIR``, which is kept on
success and on failure (its path is printed) with whatever mesh exists (``recon/``). A rerun with
the same ``--keep-work DIR`` reuses each stage whose inputs did not change (masks, SfM, surface),
so fixing a late failure (say, adding ``--top``) costs only the steps after it.

With ``--board`` (a ChArUco board on the turntable, :mod:`photogrammetry.board`) step 1 also finds
the board in every photo, keeps it out of the masks and gives SfM its features; step 2's factor
is then the board's (no scale guess), and photos SfM missed are placed from their board pose.

When the photos come from the virtual rig (``PHOTOS_DIR/ground_truth/``), the QA also reports
the reconstruction's accuracy against the truth: camera centres and rotations after a
similarity alignment, and the surface's Chamfer distance and volume.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import re
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from photogrammetry import scale as scalemod
from photogrammetry.align import compare_cameras
from photogrammetry.cameras import Camera, load_cameras_json, save_cameras_json
from photogrammetry.intrinsics import WEAK_FOCAL_RISE_PCT
from photogrammetry.keypoint_hints import KeypointHint, check_pixel_hint, parse_hint, point_from_pixel
from photogrammetry.masks import classify_background, compute_masks, manual_mask_path
# The options are declared in photogrammetry/options.py; imported here for add_berry's callers.
from photogrammetry.options import AddBerryOptions  # noqa: F401
from photogrammetry.photos import PhotoSet, check_photos
from photogrammetry.scene_masks import compute_scene_masks, whole_frame_masks
from photogrammetry.sfm import SfmResult, run_sfm, undistort
from photogrammetry.texture_bake import atlas_cell_px, atlas_fits
from straw3d import atomic
from straw3d.berries.asset import load_berry, validate_id, write_berry_yaml
from straw3d.berries.frame import BERRY_SIZE_RANGE_M
from straw3d.config_file import validate
from straw3d.errors import BerryError, InputError, Straw3DError

log = logging.getLogger(__name__)

WORK_FORMAT = 1  # bump when a stage's files change: older kept work folders are then recomputed
WORK_MARKER = "straw3d-work.json"
SIZE_HULL_RESOLUTION = 48  # voxels along the longest side of the coarse hull the size check measures


# ---- the run: options checked, work folder, steps ------------------------------------------------

@dataclass
class _Run:
    berry_id: str
    photos_dir: Path
    out: Path
    opt: AddBerryOptions
    spec: scalemod.ScaleSpec
    hints: dict  # "top"/"tip" -> KeypointHint | None
    size_range_m: tuple[float, float]
    board: object = None  # photogrammetry.board.BoardSpec, with --board
    work: Path | None = None
    keep: bool = False
    timings: dict = field(default_factory=dict)
    reused: list = field(default_factory=list)

    @contextlib.contextmanager
    def step(self, name: str):
        """Time a step; name the berry and the step in any error raised inside it."""
        t = time.perf_counter()
        try:
            yield
        except Straw3DError as e:
            _prefix(e, self.berry_id, name)
            raise
        self.timings[name] = round(time.perf_counter() - t, 3)
        log.info("berry %s: %s done in %.1f s", self.berry_id, name, self.timings[name])

    # Stage cache: a stage's outputs are reused when its key (a hash of everything it depends on)
    # matches the one recorded when it completed.
    def _stages(self) -> dict:
        f = self.work / WORK_MARKER
        return json.loads(f.read_text()).get("stages", {}) if f.is_file() else {}

    def cached(self, stage: str, key: str) -> bool:
        if self._stages().get(stage) == key:
            self.reused.append(stage)
            log.info("berry %s: %s reused from the work folder %s (same inputs)", self.berry_id, stage, self.work)
            return True
        return False

    def completed(self, stage: str, key: str) -> None:
        stages = self._stages()
        stages[stage] = key
        atomic.write_json(self.work / WORK_MARKER, {"format": WORK_FORMAT, "berry_id": self.berry_id, "stages": stages})


def _prefix(e: Straw3DError, berry_id: str, step: str) -> None:
    """Rewrite the message as "berry 'id', step: ..." (once)."""
    msg = str(e)
    head = f"berry '{berry_id}'"
    if msg.startswith(f"{head}, "):
        return
    msg = msg[len(head) + 2:] if msg.startswith(f"{head}: ") else msg
    if msg.startswith("<input>: "):  # about an option, not a file: say which option, once
        msg = msg[len("<input>: "):]
        field_head = re.match(r"field '[\w.\[\]]+': ", msg)
        if field_head and "--" in msg:
            msg = msg[field_head.end():]
    e.args = (f"{head}, {step}: {msg}",)


def _bare(e: InputError) -> str:
    """An InputError's message without its "path: field 'x': " head."""
    head = (e.path or "<input>") + (f": field '{e.field}'" if e.field else "") + ": "
    return str(e)[len(head):] if str(e).startswith(head) else str(e)


def _suffix(e: Exception, text: str) -> None:
    e.args = (f"{e.args[0] if e.args else ''}{text}",) + tuple(e.args[1:])


def _key(*parts) -> str:
    return hashlib.sha256(json.dumps([WORK_FORMAT, *parts], sort_keys=True, default=str).encode()).hexdigest()[:20]


# The add-berry flags whose names are not their option's (the rest: --max-size-cm for max_size_cm).
_FLAGS = {"dense_method": "--dense", "target_faces": "--faces", "num_threads": "--threads", "refine": "--no-refine"}


def _check_options(photos_dir, berry_id: str, berries_dir, opt: AddBerryOptions) -> _Run:
    """Everything that can be refused before a photo is opened."""
    try:
        validate(opt)  # each option's range or choices, as declared above
    except InputError as e:  # in the command's words: the flag, not the field
        # SfmOptions has no flags: it is set in a config's build.reconstruct.sfm (or in Python).
        where = (f"build.reconstruct.{e.field}" if e.field.startswith("sfm.")
                 else _FLAGS.get(e.field, "--" + e.field.replace("_", "-")))
        raise InputError(None, f"{where}: {_bare(e)}", field=e.field) from None
    photos_dir = Path(photos_dir)
    validate_id(berry_id, photos_dir)
    out = Path(berries_dir) / berry_id
    if out.exists() and not opt.overwrite:
        raise InputError(out, "berry asset folder exists: pass --overwrite to replace it, or choose another --id")
    from photogrammetry.board import parse_board

    board = parse_board(opt.board)
    if board is not None and opt.scale is not None:
        raise InputError(None, f"--board gives the metric scale, and --scale {opt.scale} gives another: pass one of "
                         f"them", field="board")
    spec = scalemod.ScaleSpec("board", 0.0) if board is not None else scalemod.parse_scale(opt.scale)
    lo, hi = BERRY_SIZE_RANGE_M
    if opt.max_size_cm is not None:
        hi = opt.max_size_cm / 100.0
    if spec.method == "berry_length" and not lo <= spec.value <= hi:
        raise InputError(None, f"--scale berry_length={spec.value:g} is {spec.value * 100:.3g} cm, outside a "
                         f"berry's {lo * 100:g}-{hi * 100:g} cm (the length is in metres: 0.045 for 4.5 cm); for a "
                         f"larger object pass --max-size-cm", field="scale")
    if not atlas_fits(opt.target_faces, opt.texture_size):  # else found only after the dense surface
        size = next(s for s in (512, 1024, 2048, 4096, 8192) if atlas_fits(opt.target_faces, s))
        raise InputError(None, f"--texture-size {opt.texture_size} is too small for --faces {opt.target_faces} "
                         f"(one texture cell per two faces, {atlas_cell_px(opt.target_faces, opt.texture_size):.1f} px "
                         f"each, need 7): pass --texture-size {size} or fewer --faces", field="texture_size")
    if opt.keep_work:
        work = Path(opt.keep_work)
        if work.exists() and (not work.is_dir() or any(work.iterdir())) and not (work / WORK_MARKER).is_file():
            raise InputError(work, "--keep-work: this folder exists and is not an add-berry work folder; give "
                             "a new or empty folder", field="keep_work")
    hints = {"top": parse_hint(opt.top, "top"), "tip": parse_hint(opt.tip, "tip")}
    if opt.calyx == "none" and hints["top"] is None:
        raise InputError(None, "--calyx none leaves nothing to find the top from: give it with --top PHOTO:U,V "
                         "(a pixel of the stem attachment in one photo) or --top X,Y,Z", field="top")
    return _Run(berry_id=berry_id, photos_dir=photos_dir, out=out, opt=opt, spec=spec, hints=hints,
                size_range_m=(lo, hi), board=board)


@contextlib.contextmanager
def _work_folder(run: _Run):
    """The work folder: ``--keep-work DIR`` (kept, its path printed on failure) or a temporary one."""
    if run.opt.keep_work:
        run.work, run.keep = Path(run.opt.keep_work), True  # checked by _check_options
        run.work.mkdir(parents=True, exist_ok=True)
    else:
        run.work = Path(tempfile.mkdtemp(prefix=f"straw3d-add-{run.berry_id}-"))
    try:
        yield run.work
    except Exception as e:
        if run.keep:
            mesh = next((p for p in (run.work / "recon" / n for n in ("recon.obj", "clean.ply", "dense.ply"))
                         if p.is_file()), None)
            _suffix(e, f" [work folder kept in {run.work}" + (f"; mesh: {mesh}" if mesh else "; no mesh yet")
                    + "; rerun with the same --keep-work to reuse what is done]")
        elif isinstance(e, Straw3DError) and "masks" in run.timings:  # something worth keeping was done
            _suffix(e, " [pass --keep-work DIR to keep the masks, SfM model and mesh; a rerun with it reuses them]")
        raise
    finally:
        if not run.keep:
            shutil.rmtree(run.work, ignore_errors=True)
    if run.keep:  # a temporary work folder is gone by now
        log.info("berry %s: work folder kept in %s", run.berry_id, run.work)


def add_berry(photos_dir, berry_id: str, berries_dir, options: AddBerryOptions | None = None) -> dict:
    """Reconstruct ``berries_dir/<berry_id>/`` from ``photos_dir``; returns the QA summary
    (:class:`QASummary` as the dict ``qa/qa.json`` holds).

    Raises :class:`InputError` (bad photos, options) or :class:`BerryError` (reconstruction
    failed) with the berry, step and option named; nothing is left in ``berries_dir`` on failure.
    """
    try:
        run = _check_options(photos_dir, berry_id, berries_dir, options or AddBerryOptions())
    except Straw3DError as e:
        _prefix(e, berry_id, "options")
        raise
    t_all = time.perf_counter()
    with _work_folder(run):
        recon = reconstruct(run)
        scaled = scale(run, recon)
        surf = surface(run, recon, scaled)
        qa = assemble(run, recon, scaled, surf, t_all)
    log.info("berry %s: asset written to %s in %.1f s", berry_id, run.out, qa.timings_s["total"])
    return qa.to_dict()


# ---- 1. reconstruct ------------------------------------------------------------------------------

@dataclass
class Reconstruction:
    photos: PhotoSet
    mask_dir: Path
    mask_stats: dict
    sfm: SfmResult
    intrinsics: dict
    sfm_key: str  # the SfM stage's cache key: the surface's depends on it
    example_photo: str  # a registered photo, for the hints in error messages


def _photo_fingerprint(photos: PhotoSet) -> list:
    out = []
    for p in photos.paths:
        manual = manual_mask_path(p)
        out.append([p.name, hashlib.sha256(p.read_bytes()).hexdigest(),
                    hashlib.sha256(manual.read_bytes()).hexdigest() if manual else None])
    return out


def reconstruct(run: _Run) -> Reconstruction:
    opt, work = run.opt, run.work
    with run.step("check_photos"):
        photos = check_photos(run.photos_dir, focal_px=opt.focal_px)
    poses = None
    if run.board is not None:
        with run.step("board"):
            poses = _detect_board(run, photos)
    with run.step("masks"):
        mask_dir = work / "masks"
        background, spreads = opt.background, None
        # auto: a plain sheet (white/black), else a scene -- judged by the photos' borders, which a
        # board on the turntable reaches (border spread 17-65 grey levels, measured on the rig's
        # orange): with --board, auto is a sheet; a board on a table takes --background scene.
        if background == "auto" and run.board is None:
            background, spreads = classify_background(photos.paths)
            log.info("berry %s: --background auto -> %s (border spread %s grey levels)", run.berry_id, background,
                     ", ".join(f"{x:.1f}" for x in spreads))
        mask_key = _key("masks", _photo_fingerprint(photos), opt.background,
                        run.board.describe() if run.board else None)
        if background == "scene":
            # SfM sees the whole frame: the table and the room register the photos; the berry's
            # masks come from the sparse model afterwards (step scene_masks).
            sfm_mask_dir = work / "sfm_masks"
            shutil.rmtree(sfm_mask_dir, ignore_errors=True)
            whole_frame_masks(photos.paths, sfm_mask_dir)
        elif run.cached("masks", mask_key):
            sfm_mask_dir = mask_dir
            mask_stats = json.loads((work / "masks.json").read_text())
        else:
            sfm_mask_dir = mask_dir
            shutil.rmtree(mask_dir, ignore_errors=True)
            # auto on a sheet: white or black is still decided per photo, as before scenes existed.
            not_fruit = _board_pixels(run, photos, poses) if poses else None
            mask_stats = compute_masks(photos.paths, mask_dir, opt.background, run.berry_id, not_fruit=not_fruit)
            atomic.write_json(work / "masks.json", mask_stats)
            run.completed("masks", mask_key)
        # A scene is registered on whole frames (the board, if any, is in them); on a sheet the
        # board is added to the fruit mask for feature extraction.
        feature_dir = sfm_mask_dir if background == "scene" or not poses else _feature_masks(run, photos, mask_dir, poses)
    with run.step("sfm"):
        refine = opt.intrinsics == "refine" or (opt.intrinsics == "auto" and not photos.focal_source.startswith("exif"))
        # auto with EXIF: the focal length held, k kept where held-out points support it
        sfm_opt = dataclasses.replace(opt.sfm, seed=opt.seed, num_threads=opt.num_threads, refine_focal=refine,
                                      refine_k=opt.intrinsics == "auto" and not refine)
        sfm_key = _key("sfm", mask_key, dataclasses.asdict(sfm_opt), photos.focal_px,
                           run.board.describe() if run.board else None)
        sfm = _load_sfm(work / "sfm") if run.cached("sfm", sfm_key) else None
        if sfm is None:
            run.reused = [r for r in run.reused if r != "sfm"]
            shutil.rmtree(work / "sfm", ignore_errors=True)
            sfm = run_sfm(photos, feature_dir, work / "sfm", run.berry_id, sfm_opt, board_poses=poses)
            _save_sfm(work / "sfm", sfm)
            run.completed("sfm", sfm_key)
        intrinsics = _intrinsics_report(photos, sfm, refine)
    if background == "scene":
        with run.step("scene_masks"):
            shutil.rmtree(mask_dir, ignore_errors=True)
            mask_stats = compute_scene_masks(photos.paths, sfm.cameras, sfm.model_dir, mask_dir, run.berry_id)
            # From here on the berry is its own points: the scale step centres on them.
            sfm = dataclasses.replace(sfm, points=mask_stats.pop("object_points"),
                                      point_colors=mask_stats.pop("object_colors"))
            mask_stats["border_spread"] = spreads
            atomic.write_json(work / "masks.json", mask_stats)
    with run.step("check_keypoint_pixels"):
        pixel_hints = [h for h in run.hints.values() if h is not None and h.photo is not None]
        if pixel_hints:
            cams = {c.name: c for c in sfm.cameras}
            masks = {}
            for h in pixel_hints:
                if h.photo in cams and h.photo not in masks:
                    masks[h.photo] = cv2.imread(str(mask_dir / (h.photo + ".png")), cv2.IMREAD_GRAYSCALE) > 127
            for h in pixel_hints:
                check_pixel_hint(h, photos.names, cams, masks)
    return Reconstruction(photos=photos, mask_dir=mask_dir, mask_stats=mask_stats, sfm=sfm, intrinsics=intrinsics,
                          sfm_key=sfm_key, example_photo=sfm.registered[len(sfm.registered) // 2])


def _pinhole_k(photos: PhotoSet) -> np.ndarray:
    return np.array([[photos.focal_px, 0, (photos.width - 1) / 2.0], [0, photos.focal_px, (photos.height - 1) / 2.0],
                     [0, 0, 1]], float)


def _detect_board(run: _Run, photos: PhotoSet) -> dict:
    """Board poses by photo (photogrammetry.board), with the photos' starting focal length."""
    from photogrammetry import board as boardmod

    poses = boardmod.detect_boards(photos.paths, run.board, _pinhole_k(photos))
    n = len(photos.names)
    if len(poses) < boardmod.MIN_BOARD_PHOTOS:
        raise InputError(None, f"--board {run.board.describe()}: the board was found in {len(poses)} of {n} photos "
                         f"(need at least {boardmod.MIN_BOARD_PHOTOS}, each with {boardmod.MIN_BOARD_CORNERS} "
                         f"ChArUco corners); check the squares, their size and the dictionary against the printed "
                         f"board and that it is in view, or leave out --board and pass --scale", field="board")
    atomic.write_json(run.work / "board.json", {
        "board": run.board.to_dict(), "found": len(poses), "photos": n,
        "poses": {k: {"R": p.R.tolist(), "t": p.t.tolist(), "corners": p.corners, "reproj_px": p.reproj_px}
                  for k, p in sorted(poses.items())}})
    log.info("berry %s: board found in %d of %d photos", run.berry_id, len(poses), n)
    return poses


def _board_pixels(run: _Run, photos: PhotoSet, poses: dict):
    from photogrammetry.board import board_pixels

    K = _pinhole_k(photos)
    return lambda name, rgb: board_pixels(rgb, poses[name], run.board, K) if name in poses else None


def _feature_masks(run: _Run, photos: PhotoSet, mask_dir: Path, poses: dict) -> Path:
    """Where SfM extracts features with a board: the fruit and the board, which turns with it (its
    squares and markers give the matches a smooth fruit does not)."""
    from photogrammetry.board import board_mask

    out = run.work / "feature_masks"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    K = _pinhole_k(photos)
    for name in photos.names:
        m = cv2.imread(str(mask_dir / (name + ".png")), cv2.IMREAD_GRAYSCALE)
        if name in poses:
            m = np.maximum(m, board_mask(poses[name], run.board, K, m.shape))
        cv2.imwrite(str(out / (name + ".png")), m)
    return out


def _intrinsics_report(photos: PhotoSet, sfm: SfmResult, refined: bool) -> dict:
    focal = float(sfm.cameras[0].K[0, 0])
    if refined and sfm.intrinsics:
        chosen = {"focal": "focal length only; k held at 0: the held-out points did not support it",
                  "focal_then_k": "focal length, then k alone", "focal_k": "focal length and k jointly"}
        how = (f"refined by bundle adjustment after mapping ({chosen.get(sfm.intrinsics.get('chosen'), 'focal length')}"
               f", chosen on {sfm.intrinsics.get('held_out_points', 0)} held-out points) "
               f"from {photos.focal_source} {photos.focal_px:.0f} px")
    elif sfm.intrinsics.get("focal_held"):
        how = (f"{photos.focal_source}, held fixed; k "
               + (f"refined to {sfm.distortion_k:.4f}" if sfm.intrinsics.get("k_kept") else "held at 0")
               + f" (chosen on {sfm.intrinsics.get('held_out_points', 0)} held-out points)")
    else:
        how = f"{photos.focal_source}, held fixed"
    out = {"focal_px": focal, "start_focal_px": photos.focal_px, "start_source": photos.focal_source,
           # refined: anything adjusted after mapping (the focal length, or k alone beside an EXIF one)
           "refined": bool(refined or (sfm.intrinsics or {}).get("k_kept")), "source": how,
           "distortion_k": sfm.distortion_k,
           "refinement": sfm.intrinsics or None}
    det = (sfm.intrinsics or {}).get("determination") or {}
    if refined and det.get("rise_pct") is not None and det["rise_pct"] < WEAK_FOCAL_RISE_PCT:
        out["warning"] = (
            f"{photos.root}: the photos fix the focal length only weakly: moving it by {det['step_pct']:.0f} % "
            f"(cameras and points re-adjusted) raises the mean squared reprojection error by {det['rise_pct']:.2f} % "
            f"(under {WEAK_FOCAL_RISE_PCT:.0f} %; one sigma at least +-{det['sigma_pct']:.2f} %), so focal length and "
            f"camera distance trade off (one ring at one elevation, or a long lens) and {focal:.0f} px may be off by "
            f"several per cent. Photograph a second ring at another elevation, put the ChArUco board under the "
            f"fruit (--board), or give the lens's focal length: --focal-px F --intrinsics fixed")
        log.warning(out["warning"])
    return out


def _save_sfm(d: Path, r: SfmResult) -> None:
    save_cameras_json(d / "cameras.json", r.cameras, extra={"world": "SfM frame (no scale)"})
    np.savez(d / "points.npz", points=r.points, colors=r.point_colors)
    atomic.write_json(d / "result.json", {
        "registered": r.registered, "unregistered": r.unregistered, "mean_reproj_error_px": r.mean_reproj_error_px,
        "num_models": r.num_models, "distortion_k": r.distortion_k, "timings": r.timings,
        "level_residual_deg": r.level_residual_deg, "intrinsics": r.intrinsics, "board": r.board,
        "features": r.features, "baseline": r.baseline})


def _load_sfm(d: Path) -> SfmResult | None:
    try:
        doc = json.loads((d / "result.json").read_text())
        pts = np.load(d / "points.npz")
        cams = load_cameras_json(d / "cameras.json")
    except (OSError, ValueError, KeyError, InputError):
        return None
    return SfmResult(cameras=cams, registered=doc["registered"], unregistered=doc["unregistered"],
                     points=pts["points"], point_colors=pts["colors"], mean_reproj_error_px=doc["mean_reproj_error_px"],
                     num_models=doc["num_models"], distortion_k=doc["distortion_k"], timings=doc["timings"],
                     model_dir=d / "model", level_residual_deg=doc["level_residual_deg"], intrinsics=doc["intrinsics"],
                     board=doc.get("board"), features=doc.get("features"),
                     baseline=doc.get("baseline"))


# ---- 2. scale ------------------------------------------------------------------------------------

@dataclass
class Scaled:
    factor: float  # metres per SfM unit (before a berry_length rescale)
    centre: np.ndarray  # the SfM-frame point that became the origin (scale_cameras' origin)
    cameras: list[Camera]  # metric, about the berry's centre: the kept mesh's frame
    images: list[np.ndarray]  # undistorted RGB, one per camera
    masks: list[np.ndarray]  # undistorted bool
    size_m: float  # the coarse hull's largest extent
    spec: scalemod.ScaleSpec  # the scale as applied (a board's: its measured factor)


def scale(run: _Run, recon: Reconstruction) -> Scaled:
    spec, sfm = run.spec, recon.sfm
    with run.step("scale_and_load"):
        centre = scalemod.object_centre(sfm.points)
        if spec.method == "factor":
            factor = spec.value
        elif spec.method == "board":
            factor = float(sfm.board["metres_per_sfm_unit"])
            spec = scalemod.ScaleSpec("board", factor)
            log.info("berry %s: scale from the board: %.5g m per SfM unit (%d photos)", run.berry_id, factor,
                     sfm.board["photos_fitted"])
        else:  # berry_length is applied once the key points exist; start from the rig's distance
            d = spec.value if spec.method == "camera_distance" else scalemod.DEFAULT_CAMERA_DISTANCE_M
            factor = scalemod.factor_from_camera_distance(sfm.cameras, centre, d)
        cams = scalemod.scale_cameras(sfm.cameras, factor, centre)
        images, masks = _load_views(recon.photos, recon.mask_dir, cams, sfm.distortion_k)
    with run.step("size_check"):
        size = _hull_size(masks, cams)
        lo, hi = run.size_range_m
        if spec.method != "berry_length" and not lo <= size <= hi:
            raise BerryError(run.berry_id, _size_message(run, spec, size))
    return Scaled(factor=factor, centre=centre, cameras=cams, images=images, masks=masks, size_m=size, spec=spec)


def _hull_size(masks, cams) -> float:
    """Largest extent (axis-aligned, the frame of the kept mesh) of a coarse visual hull: the
    quantity import-mesh's size check measures on the final mesh, which the hull bounds."""
    from photogrammetry.visual_hull import visual_hull

    hull = visual_hull(masks, cams, resolution=SIZE_HULL_RESOLUTION, coarse_resolution=24)
    return float(np.ptp(hull.vertices, axis=0).max())


def _size_message(run: _Run, spec: scalemod.ScaleSpec, size: float) -> str:
    lo, hi = run.size_range_m
    given = f"--scale {spec.method}={spec.value:g}" + (" (the default)" if run.opt.scale is None else "")
    if spec.method == "board":
        given = f"the scale from --board {run.board.describe()}"
        fix = "check the board's square and marker sizes (millimetres, as printed) in --board"
    elif spec.method == "factor":
        fix = "check --scale factor=F (metres per SfM unit), or pass --scale berry_length=<top-tip in metres>"
    elif size > hi:
        fix = ("if the camera was closer than that, pass --scale camera_distance=<metres> (the size is "
               "proportional to it), or better --scale berry_length=<top-tip in metres, from callipers>")
    else:
        fix = ("if the camera was farther than that, pass --scale camera_distance=<metres>, or better --scale "
               "berry_length=<top-tip in metres, from callipers>")
    if size > hi:
        fix += f"; for an object larger than a berry pass --max-size-cm {np.ceil(size * 110):.0f}"
    return (f"the object measures {size * 100:.3g} cm across under {given}, outside a berry's "
            f"{lo * 100:g}-{hi * 100:g} cm (a coarse visual hull, measured right after structure from motion); {fix}")


def _load_views(photos: PhotoSet, mask_dir: Path, cams: list[Camera], k: float):
    images, masks = [], []
    for c in cams:
        img = cv2.imread(str(photos.root / c.name), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(photos.root / c.name, "cannot read this photo")
        images.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        masks.append(cv2.imread(str(mask_dir / (c.name + ".png")), cv2.IMREAD_GRAYSCALE))
    images, masks = undistort(images, masks, cams, k)
    return images, [m > 127 for m in masks]


# ---- 3. surface ----------------------------------------------------------------------------------

@dataclass
class Surface:
    mesh: object  # trimesh.Trimesh: cleaned, watertight (recon/clean.ply)
    textured: object  # the same with its texture (recon/recon.obj)
    dense_meta: dict


def surface(run: _Run, recon: Reconstruction, scaled: Scaled) -> Surface:
    """Dense surface, cleaning and texture, each written to ``recon/`` as soon as it exists."""
    import trimesh

    opt, recon_dir = run.opt, run.work / "recon"
    key = _key("surface", recon.sfm_key, repr(scaled.factor), opt.resolution, opt.refine, opt.dense_method,
               opt.target_faces, opt.texture_size)
    if run.cached("surface", key):
        meta = json.loads((recon_dir / "surface.json").read_text())
        mesh = trimesh.load(recon_dir / "clean.ply", process=False)
        mesh.metadata["clean"] = meta["clean"]
        textured = trimesh.load(recon_dir / "recon.obj", process=False, maintain_order=True)
        textured.metadata["texture"] = meta["texture"]
        return Surface(mesh=mesh, textured=textured, dense_meta=meta["dense"])
    # Heavy imports (open3d, pymeshlab) only once the cheap checks have passed.
    from photogrammetry.clean_mesh import clean_mesh
    from photogrammetry.dense_surface import dense_surface
    from photogrammetry.texture_bake import bake_texture

    shutil.rmtree(recon_dir, ignore_errors=True)
    recon_dir.mkdir(parents=True)
    with run.step("dense_surface"):
        raw = dense_surface(scaled.images, scaled.masks, scaled.cameras, resolution=opt.resolution,
                            refine=opt.refine, method=opt.dense_method, colmap_sparse=recon.sfm.model_dir,
                            colmap_images=recon.photos.root, colmap_to_world=(scaled.factor, scaled.centre))
        raw.export(recon_dir / "dense.ply")
    with run.step("clean_mesh"):
        mesh = clean_mesh(raw, target_faces=opt.target_faces, name=f"berry '{run.berry_id}'")
        mesh.export(recon_dir / "clean.ply")
    with run.step("texture"):
        textured = bake_texture(mesh, scaled.images, scaled.masks, scaled.cameras, size=opt.texture_size)
        textured.export(recon_dir / "recon.obj")
    dense_meta = raw.metadata.get("dense")
    atomic.write_json(recon_dir / "surface.json", json.loads(json.dumps(
        {"dense": dense_meta, "clean": mesh.metadata.get("clean"), "texture": textured.metadata.get("texture"),
         "frame": "metres under --scale (before a berry_length rescale), centred on the berry: the coordinates "
                  "--top X,Y,Z and --tip X,Y,Z are given in"}, default=_jsonable)))
    run.completed("surface", key)
    return Surface(mesh=mesh, textured=textured, dense_meta=dense_meta)


def _jsonable(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


# ---- 4. assemble ---------------------------------------------------------------------------------

def _keypoint(hint: KeypointHint | None, scaled: Scaled, k: float, mesh):
    """A user's key point in the kept mesh's frame (a pixel ray-cast onto ``mesh``), or None."""
    if hint is None or hint.point is not None:
        return None if hint is None else list(hint.point)
    cam = next(c for c in scaled.cameras if c.name == hint.photo)
    return point_from_pixel(hint, cam, mesh, k).tolist()


def _keypoint_error(run: _Run, recon: Reconstruction, scaled: Scaled, e: InputError, mesh) -> Straw3DError:
    """import_mesh's errors, in add-berry's words and options."""
    kept = run.work / "recon" / "recon.obj"
    where = (f"the kept mesh {kept}" if run.keep else "the mesh a --keep-work DIR keeps (DIR/recon/recon.obj)")
    if e.field == "top" and "cannot find the top" in str(e):
        why = str(e).split("cannot find the top: ", 1)[1].split("; give", 1)[0]
        return BerryError(run.berry_id, f"cannot find the top (stem attachment): {why}. Give it as a pixel of one "
                          f"photo, --top PHOTO:U,V (e.g. --top {recon.example_photo}:812,455), or as X,Y,Z in the "
                          f"coordinates of {where}; if the object has no calyx also pass --calyx none")
    if e.field in ("top", "tip"):
        given = run.hints[e.field]
        return BerryError(run.berry_id, f"{_bare(e)} (--{e.field} {given.describe() if given else 'not given'}): give "
                          f"--top and --tip as PHOTO:U,V pixels or X,Y,Z points in the coordinates of {where}")
    if e.field == "units":  # the mesh is out of range though the coarse hull was not (close to a bound)
        size = float(np.ptp(mesh.vertices, axis=0).max())
        return BerryError(run.berry_id, _size_message(run, scaled.spec, size).replace(
            "a coarse visual hull, measured right after structure from motion", "the reconstructed mesh"))
    if e.field == "length":
        return BerryError(run.berry_id, f"{_bare(e)}: check --scale berry_length=<top-tip in metres> and the key "
                          f"points (--top, --tip); for a larger object pass --max-size-cm")
    return e


@dataclass
class QASummary:
    """What ``qa/qa.json`` records (``to_dict``, in this order) and :func:`add_berry` returns."""

    berry_id: str
    photos: int
    registered: int
    unregistered: list
    mean_reprojection_error_px: float
    sparse_points: int
    focal_px: float
    focal_source: str
    intrinsics: dict
    distortion_k: float
    masks: dict  # background, manual: how many photos came with a user's mask
    mesh: dict  # faces, vertices, watertight, dense, clean, texture
    scale: dict  # the scale as applied, its factor and a sentence saying how
    board: dict | None
    size_check: dict
    keypoints: dict  # "top"/"tip" -> the hint as given, or None
    reused_from_work_folder: list
    warnings: list
    ground_truth: dict | None  # accuracy against the virtual rig's truth, when the photos have it
    timings_s: dict
    sheet: dict | None = None  # the QA sheet's files
    # SIFT features inside each photo's mask (photogrammetry.sfm.feature_density)
    features: dict | None = None
    baseline: dict | None = None  # plain pycolmap beside the model (photogrammetry.baseline)

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for optional in ("sheet", "features", "baseline"):
            if d[optional] is None:
                del d[optional]
        return d


def assemble(run: _Run, recon: Reconstruction, scaled: Scaled, surf: Surface, t_all: float) -> QASummary:
    from straw3d.berries.import_mesh import import_mesh

    opt, sfm, photos, spec = run.opt, recon.sfm, recon.photos, scaled.spec
    with run.step("berry_frame"):
        top = _keypoint(run.hints["top"], scaled, sfm.distortion_k, surf.mesh)
        tip = _keypoint(run.hints["tip"], scaled, sfm.distortion_k, surf.mesh)
        source = f"photogrammetry: {len(sfm.registered)} photos in {photos.root.resolve()}"
        try:
            asset = import_mesh(run.work / "recon" / "recon.obj", run.berry_id, run.work / "assets", top=top, tip=tip,
                                units="m", overwrite=True, cultivar=opt.cultivar, ripeness=opt.ripeness,
                                source=source, licence=opt.licence, attribution=opt.attribution, calyx=opt.calyx,
                                length_m=spec.value if spec.method == "berry_length" else None,
                                max_size_m=run.size_range_m[1])
        except InputError as e:
            raise _keypoint_error(run, recon, scaled, e, surf.mesh) from None
        # A berry_length scale is applied inside import_mesh: carry it to the cameras and mesh.
        extra = float(asset.extra["import"]["scale_to_metres"])
        factor = scaled.factor * extra
        cams = scalemod.scale_cameras(scaled.cameras, extra)
        mesh, textured = surf.mesh.copy(), surf.textured.copy()
        mesh.apply_scale(extra)
        textured.apply_scale(extra)

    t = time.perf_counter()
    truth = _ground_truth_report(run.photos_dir, sfm.cameras, cams, mesh)
    if truth:
        run.timings["ground_truth_metrics"] = round(time.perf_counter() - t, 3)

    t = time.perf_counter()
    timings = run.timings
    with atomic.atomic_dir(run.out, overwrite=opt.overwrite) as tmp:
        for f in asset.root.iterdir():
            shutil.copy2(f, tmp / f.name)
        qa_dir = tmp / "qa"
        qa_dir.mkdir()
        # The photo cameras in the berry frame: the QA sheet renders the asset from them.
        to_berry = np.array(asset.extra["import"]["source_to_berry"])
        to_berry[:3, :3] /= extra  # source_to_berry maps the kept mesh's frame; cams are rescaled already
        berry_cams = [_transform_camera(c, to_berry) for c in cams]
        save_cameras_json(qa_dir / "cameras.json", berry_cams, extra={"world": "berry frame of berry.yaml"})
        qa = QASummary(
            berry_id=run.berry_id, photos=len(photos.names), registered=len(sfm.registered),
            unregistered=sfm.unregistered, mean_reprojection_error_px=sfm.mean_reproj_error_px,
            sparse_points=int(len(sfm.points)), focal_px=recon.intrinsics["focal_px"],
            focal_source=recon.intrinsics["source"], intrinsics=recon.intrinsics, distortion_k=sfm.distortion_k,
            masks={"background": recon.mask_stats["background"],
                   "manual": sum(1 for s in recon.mask_stats["photos"].values() if s["source"] == "manual"),
                   **({"consensus": recon.mask_stats["consensus"]} if recon.mask_stats.get("consensus") else {})},
            mesh={"faces": int(len(mesh.faces)), "vertices": int(len(mesh.vertices)),
                  "watertight": bool(mesh.is_watertight), "dense": surf.dense_meta,
                  "clean": mesh.metadata.get("clean"), "texture": textured.metadata.get("texture")},
            scale={**spec.to_dict(), "factor_m_per_sfm_unit": factor, "how": _scale_sentence(spec)},
            board=sfm.board,
            size_check={"coarse_hull_m": scaled.size_m * extra, "range_m": list(run.size_range_m)},
            keypoints={k: (h.describe() if h else None) for k, h in run.hints.items()},
            reused_from_work_folder=run.reused, features=sfm.features, baseline=sfm.baseline,
            warnings=photos.warnings + [w for w in (recon.intrinsics.get("warning"), (sfm.baseline or {}).get("warning"))
                                        if w], ground_truth=truth, timings_s=timings)
        loaded = load_berry(tmp, verify_hash=False)
        loaded.extra["photogrammetry"] = {
            "photos": len(photos.names), "registered": len(sfm.registered),
            "mean_reprojection_error_px": round(sfm.mean_reproj_error_px, 4),
            "scale": {**spec.to_dict(), "factor_m_per_sfm_unit": factor, "how": _scale_sentence(spec)},
            "focal_px": round(recon.intrinsics["focal_px"], 2), "focal_source": recon.intrinsics["source"],
            "seed": opt.seed, "dense_method": (surf.dense_meta or {}).get("method"), "qa": "qa/qa.json",
        }
        qa = dataclasses.replace(qa, sheet=_qa_sheet(tmp, textured, cams, scaled.images, scaled.masks, qa))
        timings["qa"] = round(time.perf_counter() - t, 3)
        timings["total"] = round(time.perf_counter() - t_all, 3)
        atomic.write_json(qa_dir / "qa.json", qa.to_dict())
        write_berry_yaml(loaded)
        tmp.chmod(0o755)
    return qa


def _scale_sentence(spec: scalemod.ScaleSpec) -> str:
    if spec.method == "camera_distance":
        return f"median camera-to-berry distance set to {spec.value} m (the rig's tripod distance)"
    if spec.method == "berry_length":
        return f"top-tip length set to {spec.value} m (measured by the user)"
    if spec.method == "board":
        return "from the board: the SfM cameras aligned to the ChArUco board's poses (printed square size)"
    return f"{spec.value} m per SfM unit (given by the user)"


def _transform_camera(cam: Camera, M: np.ndarray) -> Camera:
    """Camera of a world moved by the similarity ``M`` (4x4, x' = s R x + t)."""
    sR, t = M[:3, :3], M[:3, 3]
    s = float(np.cbrt(np.linalg.det(sR)))
    R = sR / s
    R_new = cam.R @ R.T
    C_new = sR @ cam.centre + t
    return Camera(K=cam.K, R=R_new, t=-R_new @ C_new, width=cam.width, height=cam.height, name=cam.name)


def _ground_truth_report(photos_dir: Path, sfm_cams: list[Camera], recon_cams: list[Camera], mesh) -> dict | None:
    """Accuracy against the virtual rig's truth, when the photos have it."""
    gt_file = photos_dir / "ground_truth" / "cameras.json"
    if not gt_file.is_file():
        return None
    import trimesh

    from photogrammetry.mesh_metrics import berry_length, chamfer_distance, volume_ratio

    truth = load_cameras_json(gt_file)
    cam_report = compare_cameras(sfm_cams, truth)
    sim = cam_report.pop("_similarity")
    cam_report.pop("per_camera")
    out = {"cameras": cam_report}
    # The surface: bring the true mesh into the reconstruction's (scaled) frame through the
    # similarity that aligns the metric cameras to the true ones.
    cap = json.loads((photos_dir / "ground_truth" / "capture.json").read_text())
    true_mesh = trimesh.load(photos_dir / "ground_truth" / cap["mesh"], force="mesh", process=False)
    metric = compare_cameras(recon_cams, truth)["_similarity"]
    Rinv = metric.R.T
    verts = (np.asarray(true_mesh.vertices) - metric.t) @ Rinv.T / metric.s
    true_in_recon = trimesh.Trimesh(verts, true_mesh.faces, process=False)
    length = berry_length(true_in_recon)
    cd = chamfer_distance(mesh, true_in_recon)
    out["surface"] = {"chamfer_m": cd, "chamfer_rel_length": cd / length, "true_length_m": length,
                      "scale_error_rel": float(1.0 / metric.s - 1.0)}
    try:
        out["surface"]["volume_ratio"] = volume_ratio(mesh, true_in_recon)
    except InputError as e:  # the YCB scan is not closed: its volume is undefined
        out["surface"]["volume_ratio"] = None
        out["surface"]["volume_note"] = str(e)
    out["similarity_sfm_to_truth"] = sim.to_dict()
    out["similarity_recon_to_truth"] = metric.to_dict()
    return out


def _qa_sheet(asset_dir: Path, mesh, cams: list[Camera], images, masks, qa: QASummary) -> dict:
    """The QA sheet (photos beside renders of the reconstruction from the same cameras) and
    report of :func:`photogrammetry.qa.qa_report`, in the reconstruction's own frame."""
    from photogrammetry.qa import qa_report

    stats = {"berry_id": qa.berry_id, "registered": qa.registered, "photos": qa.photos,
             "reprojection_error_px": qa.mean_reprojection_error_px, "points": qa.sparse_points}
    qa_report(asset_dir, mesh, cams, images, stats, masks=masks)
    return {"png": "qa/sheet.png", "report": "qa/report.json"}
