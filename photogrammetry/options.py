"""The photogrammetry stage's settings, each declared once: type, default, range or choices, help.

``AddBerryOptions`` is what ``straw3d add-berry`` takes (its flags are built from these fields by
``straw3d.commands.options_cli``) and what a build's ``reconstruct:`` mapping sets; the stage's
functions read their limits from the constants here instead of writing them again. Light to
import: no cv2, trimesh, pycolmap or bpy.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass

from photogrammetry.sfm import SfmOptions
from straw3d.berries.asset import RIPENESS
from straw3d.camera_settings import RIG_CHECKS
from straw3d.config_file import choice, flag, keyed, rng, section, set_fields, text, validate, vector
from straw3d.errors import InputError
from straw3d.geometry.camera import Rig
from straw3d.seeds import SEED_RANGE

# What the virtual rig photographs the fruit in front of (photogrammetry/rig_capture.py): a plain
# sheet, or a scene (the picks on a wooden turntable table; with boxes and a textured wall).
SHEET_BACKGROUNDS = ("white", "black")
SCENE_BACKGROUNDS = ("table", "clutter")
CAPTURE_BACKGROUNDS = SHEET_BACKGROUNDS + SCENE_BACKGROUNDS
# How the camera goes round the fruit (photogrammetry/rig.py: plan_cameras).
TRAJECTORIES = ("turntable", "handheld")
# What add-berry takes: "scene" segments from the SfM sparse points (photogrammetry/scene_masks.py).
ADD_BERRY_BACKGROUNDS = ("auto", "white", "black", "scene")
INTRINSICS = ("auto", "fixed", "refine")
CALYX = ("auto", "none")
DENSE_METHODS = ("auto", "hull", "colmap")  # photogrammetry.dense_surface
# Visual hull voxels along the longest side: dense_surface carves a 512^3 grid at most (memory:
# a float per voxel per view), and under 16 the hull has no shape left.
RESOLUTION_RANGE = (16, 512)
TEXTURE_SIZE_RANGE = (64, 8192)  # texture_bake's atlas, px a side


@dataclass
class AddBerryOptions:
    """add_berry's options (the ``straw3d add-berry`` flags, a build's ``reconstruct:`` mapping),
    checked by straw3d.config_file.validate before a photo is opened."""

    background: str = choice(ADD_BERRY_BACKGROUNDS, "auto", help=(
        "white|black: a plain sheet (masks from a backdrop fitted to the border); scene: a table, a room or a "
        "turntable in view (structure from motion on the whole photos, then each mask seeded from the sparse points "
        "on the berry and cut by GrabCut); auto (default): a sheet when the photos' borders are plain, else scene; "
        "with --board always a sheet (the board reaches the border), pass scene for a board on a table"))
    scale: str | None = text(None, optional=True, help=(  # photogrammetry.scale.parse_scale
        "metric scale: camera_distance=M (default 0.30), berry_length=M (top-tip, callipers), or factor=F (metres "
        "per SfM unit)"))
    seed: int = rng(*SEED_RANGE, 0, integer=True, help="seed of SfM's random choices (recorded in berry.yaml)")
    resolution: int = rng(*RESOLUTION_RANGE, 128, integer=True, help="visual hull voxels along the longest side")
    refine: bool = flag(True, help="the photo-consistency refinement of the hull (--no-refine skips it)")
    dense_method: str = choice(DENSE_METHODS, "auto", help=(
        "dense surface method (auto: COLMAP patch-match when pycolmap has CUDA, else hull)"))
    target_faces: int = rng(100, 10**7, 20000, integer=True, help="faces after decimation")
    texture_size: int = rng(*TEXTURE_SIZE_RANGE, 1024, integer=True, help="texture atlas size, px a side")
    num_threads: int = rng(-1, 4096, -1, integer=True, help=(
        "CPU threads for SfM (-1: all; 1 gives the same model on every run)"))
    cultivar: str = text("unknown", help="cultivar, recorded in berry.yaml")
    ripeness: str = choice(RIPENESS, "unknown", help="ripeness, recorded in berry.yaml")
    licence: str = text("", help="licence of the photos and the asset, recorded in berry.yaml")
    attribution: str = text("", help="attribution, recorded in berry.yaml")
    overwrite: bool = flag(False, help="replace an asset of the same id")
    keep_work: str | None = text(None, optional=True, what="a folder path", help=(
        "work in DIR and keep it (masks, SfM model, recon/ mesh), also on failure; a rerun with the same DIR reuses "
        "every step whose inputs did not change"))
    # photogrammetry.keypoint_hints
    top: str | None = text(None, optional=True, help=(
        "the stem attachment, when the calyx cannot be found: a pixel of one photo (photo_012.jpg:812,455, x right, "
        "y down) or a point in the coordinates of the mesh a --keep-work folder keeps (DIR/recon/recon.obj)"))
    tip: str | None = text(None, optional=True, help=(
        "the fruit's tip, same forms as --top (default: the extreme point away from the top)"))
    calyx: str = choice(CALYX, "auto", help=(
        "auto: find the calyx (green leaves) in the texture; none: the object has none (needs --top)"))
    max_size_cm: float | None = rng(0.5, 500.0, None, lo_open=True, optional=True, help=(
        "accept objects up to this size (default: a berry's 12 cm), e.g. for a test object"))
    focal_px: float | None = rng(0.0, 1e6, None, lo_open=True, optional=True, help=(
        "starting focal length in pixels, instead of EXIF (without EXIF: 1.2 x the larger side); refined by bundle "
        "adjustment unless --intrinsics fixed"))
    intrinsics: str = choice(INTRINSICS, "auto", help=(
        "focal length and lens: auto (an EXIF focal length held fixed, the radial term k kept where held-out points "
        "support it; without EXIF both refined as the photos support), fixed (nothing refined), refine"))
    board: str | None = text(None, optional=True, help=(  # photogrammetry.board.parse_board
        "a ChArUco calibration board lies on the turntable under the fruit and turns with it: "
        "squares=COLSxROWS,square=MM,marker=MM,dict=NAME (e.g. squares=12x12,square=15,marker=11,dict=DICT_4X4_100) "
        "or a YAML file with those keys. Each photo's pose comes from the board and the metric scale from its square "
        "size (instead of --scale); photos SfM misses are placed from the board; the board is kept out of the masks"))
    sfm: SfmOptions = section(SfmOptions)  # photogrammetry.sfm.SfmOptions: each field declares its check


# The keys every capture's truth has recorded its plan by (CaptureOptions.to_dict), the camera's flat.
_RECORDED_FLAT = ("views", "width", "height", "elevations_deg", "distance_m", "focal_mm", "sensor_width_mm",
                  "azimuth_jitter", "axis_offset_m", "elevation_jitter_deg", "distance_jitter_m", "roll_jitter_deg",
                  "seed")


@dataclass(frozen=True)
class CaptureOptions:
    """A virtual capture session (``straw3d capture``; photogrammetry.rig.plan_cameras): the
    camera, a geometry ``Rig`` (its focal length, sensor and image size, its distance to the
    fruit: declared once, straw3d/camera_settings.py), and how the session goes: rings on a manual
    turntable (the jitters are what make it manual) or a hand-held walk. Angles in degrees,
    lengths in metres."""

    views: int = rng(3, 100000, 80, integer=True, help="photos in the session, split over the rings")
    # The paper's Olympus E-50 with its 45 mm lens at 30 cm, at a session's smaller image size.
    camera: Rig = section(Rig, fields=RIG_CHECKS, default=Rig(width_px=1024, height_px=768))
    elevations_deg: tuple[float, ...] = vector(0, -80.0, 80.0, (10.0, 30.0, 50.0), help=(
        "camera heights, degrees: one ring each (turntable), or the band the height wanders in (handheld)"))
    azimuth_jitter: float = rng(0.0, 1.0, 0.15, help="std of the turn error, as a fraction of the nominal step")
    axis_offset_m: float = rng(0.0, 0.05, 0.003, help="turntable: the berry's distance from the turntable axis, metres")
    elevation_jitter_deg: float = rng(0.0, 10.0, 1.0, help="std of each ring's height error, degrees")
    distance_jitter_m: float = rng(0.0, 0.05, 0.003, help="turntable: std of each ring's distance error, metres")
    roll_jitter_deg: float = rng(0.0, 10.0, 1.0, help="std of each ring's camera roll, degrees")
    trajectory: str = choice(TRAJECTORIES, "turntable", help=(
        "turntable: a ring of photos at each elevation about the turntable axis (the paper's rig); handheld: a "
        "photographer walking an arc round the fruit, the height wandering between the lowest and highest "
        "elevation, the distance about --distance, each photo aimed and rolled by hand"))
    arc_deg: float = rng(30.0, 360.0, 360.0, help="handheld: the arc walked round the fruit, degrees")
    handheld_distance_jitter: float = rng(0.0, 0.5, 0.15, help=(
        "handheld: how far the distance wanders, as a fraction of the camera distance"))
    aim_jitter_deg: float = rng(0.0, 10.0, 1.5, help="handheld: std of each photo's aim off the fruit, degrees")
    motion_blur_px: float = rng(0.0, 30.0, 0.0, help=(
        "longest motion blur of a photo, px: each photo draws a length up to this and a direction"))
    exposure_jitter: float = rng(0.0, 1.0, 0.0, help=(
        "auto-exposure: std of each photo's exposure change, in stops (0.2: a gain of about 0.87 to 1.15)"))
    jpeg_quality: int = rng(30, 100, 92, integer=True, help="JPEG quality of the photos")
    seed: int = rng(*SEED_RANGE, 0, integer=True, help="seed of the session's jitter (recorded)")

    def check(self) -> "CaptureOptions":
        """The declared ranges, then what no single field can say: a landscape image."""
        validate(self, None, "capture")
        if self.width < self.height:
            raise InputError(None, f"image size {self.width}x{self.height}: use landscape (width >= height)",
                             field="capture.camera")
        return self

    # The camera's numbers under the names the session's code and its truth file use.
    @property
    def width(self) -> int:
        return self.camera.width_px

    @property
    def height(self) -> int:
        return self.camera.height_px

    @property
    def distance_m(self) -> float:
        return self.camera.distance_m

    @property
    def focal_mm(self) -> float:
        return self.camera.focal_mm

    @property
    def sensor_width_mm(self) -> float:
        return self.camera.sensor_width_mm

    @property
    def focal_px(self) -> float:
        return float(self.camera.K()[0, 0])

    @property
    def focal_35mm(self) -> float:
        """35 mm-equivalent focal length (what EXIF FocalLengthIn35mmFilm holds): f * 36 / sensor width."""
        return self.focal_mm * 36.0 / self.sensor_width_mm

    def to_dict(self) -> dict:
        """The session as ground_truth/cameras.json records it ("plan"; flat, as every earlier capture)."""
        flat = {k: getattr(self, k) for k in _RECORDED_FLAT}
        return {**flat, "elevations_deg": list(self.elevations_deg),
                # settings added since, recorded where they are not at their defaults (the truth of a
                # capture made without them stays as it was)
                **{k: v for k, v in set_fields(self).items() if k not in _RECORDED_FLAT and k != "camera"}}


# A build reconstructs many photo sets with one ``build.reconstruct`` section: these fields are
# one berry's (where its top is, its work folder) and are given per berry only, under
# ``build.reconstruct.berries.<id>``; ``overwrite`` is the build's to decide.
PER_BERRY_ONLY = ("top", "tip", "keep_work")
# These are set for every berry and may be replaced for one (a berry of another cultivar, measured
# with callipers, photographed with another lens).
PER_BERRY_TOO = ("cultivar", "ripeness", "scale", "focal_px")
BUILD_DECIDES = ("overwrite",)


def _fields_of(cls, names) -> list:
    """``(name, type, field)`` of the dataclass ``cls``'s fields ``names``: the same declarations
    (default, check, help) in another dataclass, so that a setting is still declared once."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.name in names:
            kw = ({"default_factory": f.default_factory} if f.default_factory is not dataclasses.MISSING
                  else {"default": f.default})
            out.append((f.name, hints[f.name], dataclasses.field(metadata=f.metadata, **kw)))
    return out


BerryInputs = dataclasses.make_dataclass("BerryInputs", _fields_of(AddBerryOptions, PER_BERRY_ONLY + PER_BERRY_TOO))
BerryInputs.__module__ = __name__
BerryInputs.__doc__ = ("One berry's inputs in a build (``build.reconstruct.berries.<id>``): "
                       "AddBerryOptions' fields of that name, declared there.")

_SHARED = [f.name for f in dataclasses.fields(AddBerryOptions) if f.name not in PER_BERRY_ONLY + BUILD_DECIDES]
ReconstructConfig = dataclasses.make_dataclass("ReconstructConfig", _fields_of(AddBerryOptions, _SHARED) + [
    ("berries", dict, keyed(BerryInputs, what="a mapping of berry ids (photo folder names) to their inputs"))])
ReconstructConfig.__module__ = __name__
ReconstructConfig.__doc__ = ("A build's ``reconstruct:`` section: AddBerryOptions' settings for every photo set, and "
                             "``berries``, one berry's inputs by its id.")


def berry_options(cfg, berry_id: str) -> dict:
    """The AddBerryOptions fields a build's reconstruct section ``cfg`` (a ReconstructConfig) gives
    the photo set ``berry_id``, as plain data: the shared settings that differ from their
    defaults, replaced by the berry's own. Plain data, because it travels to the job's node and
    keys the reconstruction (pipeline/fingerprint.py: a setting at its default does not count)."""
    shared = {k: v for k, v in set_fields(cfg).items() if k != "berries"}
    own = cfg.berries.get(berry_id)
    return {**shared, **(set_fields(own) if own is not None else {})}
