"""The render stage's settings: the ``render:`` section of ``configs/straw3d.yaml``.

Every value is checked once here, so a typo in a config fails before any Blender process starts,
with an :class:`~straw3d.errors.InputError` naming the file and the field (``render.samples``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from straw3d.camera_settings import RIG_CHECKS
from straw3d.config_file import choice, flag, interval, load, read_config_file, rng, section, text, vector
from straw3d.dataset.importers.options import crop_margin_setting, crop_size_setting
from straw3d.geometry.camera import Rig
from straw3d.processes import BLENDER_DEVICES

DENOISERS = ("OPENIMAGEDENOISE", "OPTIX")
DENOISE_PREFILTERS = ("NONE", "FAST", "ACCURATE")
DENOISE_QUALITIES = ("FAST", "BALANCED", "HIGH")
MATERIALS = ("principled", "diffuse")
VIEW_MODES = ("grid", "field")
BACKDROP_MODES = ("none", "procedural", "photos")


@dataclass
class ThetaGrid:
    """Out-of-plane angles theta = linspace(start, stop, num), degrees (0 = parallel to the image,
    90 = tip at the camera). A negative theta puts the camera on the calyx side (tip pointing away,
    top towards the camera; docs/conventions.md): the default [0, 90] is the paper's tip side."""

    start: float = rng(-90.0, 90.0, 0.0)
    stop: float = rng(-90.0, 90.0, 90.0, at_least="start")
    num: int = rng(1, 1000, 12, integer=True)


@dataclass
class ViewsConfig:
    """How each view's orientation is chosen (``render.views``, issue 22).

    ``grid`` (default): the theta x phi grid of ``render.theta`` and ``n_phi`` (docs/render.md).
    ``field``: the views a field camera has of a hanging berry (axis vertical, tip down, as it
    hangs from its peduncle): per view the camera's elevation above the horizontal plane through
    the berry's top-tip midpoint (+ = above the berry, looking down at its calyx: theta = -elevation),
    its azimuth around the berry's vertical axis (0 = on the berry frame's +z side, 90 = on +x) and
    the image's in-plane roll (clockwise on screen, the sense of phi: phi = 180 + roll), each uniform
    in its range, drawn from the view seed (``derive_seed(view_seed, "field")``) and recorded in the
    sample's ``view``. Conversion: :func:`straw3d.geometry.rotations.rotation_from_field_view`."""

    mode: str = choice(VIEW_MODES, "grid")
    count: int = rng(1, 100000, 84, integer=True)  # views per berry in field mode (grid: theta.num x n_phi)
    elevation_deg: list[float] = interval(-90.0, 90.0, [-30.0, 30.0])
    azimuth_deg: list[float] = interval(-180.0, 180.0, [-180.0, 180.0])
    roll_deg: list[float] = interval(-180.0, 180.0, [-10.0, 10.0])


@dataclass
class LightingConfig:
    """Ranges ([lo, hi]) the per-view outdoor lighting is drawn from, uniformly.

    The sun direction is drawn in the camera frame, so that the fruit is lit from the camera's
    side as in the paper's sunlit captures: elevation above the camera's horizontal plane
    (towards image-up) and azimuth about image-up, 0 = from behind the camera.
    """

    sun_elevation_deg: list[float] = interval(-90.0, 90.0, [20.0, 70.0])
    sun_azimuth_deg: list[float] = interval(-180.0, 180.0, [-70.0, 70.0])
    sun_strength: list[float] = interval(0.0, 1000.0, [2.5, 5.0])  # W/m^2, Blender sun units
    sun_temperature_k: list[float] = interval(1000.0, 40000.0, [4500.0, 6500.0])
    sun_angle_deg: list[float] = interval(0.0, 180.0, [0.5, 3.0])  # angular diameter: soft shadows
    sky_strength: list[float] = interval(0.0, 1000.0, [0.3, 0.9])
    # linear RGB, scaled by strength
    sky_color: list[float] = vector(3, 0.0, 1.0, [0.55, 0.7, 1.0], what="[r, g, b] (linear, 0..1)")
    # false: every view gets the middle of each range (one fixed light), to measure what the
    # randomisation buys for synthetic -> real transfer (docs/real_images.md).
    randomise: bool = flag(True)


@dataclass
class PeduncleConfig:
    """The stem (peduncle): a tube from the top key point along the berry axis (+y, away from the
    fruit), bent by a seeded angle towards a seeded side; one stem per berry, the same in all its
    views (it is the same physical berry). The picking point is a point on the stem's centre line
    at ``picking_fraction`` of its length: the optional key point ``picking_point``."""

    enabled: bool = flag(False)
    length_m: list[float] = interval(0.001, 0.5, [0.015, 0.035])
    radius_m: list[float] = interval(0.0001, 0.02, [0.0008, 0.0014])
    bend_deg: list[float] = interval(0.0, 120.0, [10.0, 50.0])  # total turn of the centre line
    picking_fraction: list[float] = interval(0.0, 1.0, [0.35, 0.65])


@dataclass
class LeafConfig:
    """Procedural leaflets (serrated, textured, seeded shape and pose) between camera and berry."""

    count: list[int] = interval(0, 64, [0, 2], integer=True)  # per view, [low, high] inclusive
    length_m: list[float] = interval(0.002, 1.0, [0.03, 0.07])
    width_ratio: list[float] = interval(0.05, 2.0, [0.45, 0.7])  # width / length
    teeth: list[int] = interval(1, 64, [9, 16], integer=True)  # serrations per side (a leaf needs one)
    # camera-side gap between the leaf and the berry's nearest point, metres
    gap_m: list[float] = interval(0.0, 0.2, [0.003, 0.04])


@dataclass
class NeighbourConfig:
    """Other berries around the target, drawn from a folder of berry assets (seeded choice)."""

    count: list[int] = interval(0, 64, [0, 1], integer=True)  # per view, [low, high] inclusive
    # folder of berry assets (berries/<id>/berry.yaml); null: the folder holding the rendered berry
    folder: str | None = text(None, optional=True, what="a folder path")
    scale: list[float] = interval(0.1, 10.0, [0.8, 1.2])


@dataclass
class SceneConfig:
    """The scene around the berry (issue 16): peduncle, leaves and neighbouring berries, rendered
    by Blender in the same view, with amodal/visible masks and per key point occlusion labels.
    Off by default, so Straw3D stays the paper's dataset and existing shards keep their bytes."""

    enabled: bool = flag(False)
    peduncle: PeduncleConfig = section(PeduncleConfig)
    leaves: LeafConfig = section(LeafConfig)
    neighbours: NeighbourConfig = section(NeighbourConfig)
    # Target occluded fraction (1 - |visible| / |amodal|) per view: occluder poses are redrawn
    # (seeded) until the planned fraction is inside, at most ``max_tries`` draws; the closest
    # draw is kept otherwise and the sample records what was achieved.
    occluded_fraction: list[float] = interval(0.0, 1.0, [0.1, 0.5])
    max_tries: int = rng(1, 1000, 12, integer=True)
    # false: occluders are seen by camera rays only (no shadows or bounce light on the berry), so
    # rendering with and without them changes exactly the occluded pixels (the per-pixel test).
    occluder_lighting: bool = flag(True)
    # Cycles samples of the two alpha-only mask passes: as many as the picture by default (the
    # default dataset's mask is the 4-sample picture's alpha); their cost grows with it (docs/render.md).
    mask_samples: int = rng(1, 4096, 4, integer=True)


@dataclass
class SensorConfig:
    """What a greenhouse camera does to the picture (``render.sensor``, issue 22): applied to each
    composited crop after the render, before the sample is stored (:mod:`straw3d.render.sensor`).

    Each value is drawn per view, uniformly in its range, from the view seed's own stream
    (``derive_seed(view_seed, "sensor")``) and recorded in the sample's ``sensor``. The mask and
    the key points are not touched: the mask stays the true berry mask (not blurred) and the key
    points stay exact (the crop's frame does not change). Blur lengths are in photo pixels of the
    window (``window_px``): what a real crop cut from a photo and upsampled to ``image_size`` has.
    Off by default, so existing datasets keep their bytes; the default ranges bring the median
    variance of the Laplacian of the YCB berry's crops from 303 to 9.9, against 11 for real
    greenhouse crops (docs/render.md, "Sensor and detector crops")."""

    enabled: bool = flag(False)
    # The photo window the crop is cut from: the crop is shrunk to N x N (area average) and grown
    # back to image_size as `straw3d import-annotations` grows a photo window (bilinear). N at or
    # above image_size: no resampling. Real greenhouse crops: 58..115 px, median 89.
    window_px: list[int] = interval(2, 65536, [58, 115], integer=True)
    defocus_sigma_px: list[float] = interval(0.0, 50.0, [0.0, 0.4])  # Gaussian defocus, photo px
    motion_length_px: list[float] = interval(0.0, 100.0, [0.0, 0.3])  # line kernel, photo px, any angle
    noise_std: list[float] = interval(0.0, 100.0, [1.0, 3.0])  # Gaussian read noise, 8-bit levels
    shot_noise: list[float] = interval(0.0, 100.0, [1.0, 4.0])  # Poisson-like: std at white, sqrt(signal)
    jpeg: bool = flag(True)
    jpeg_quality: list[int] = interval(1, 100, [70, 95], integer=True)  # at the window's resolution
    white_balance: list[float] = interval(0.1, 10.0, [0.92, 1.08])  # per-channel gain, each channel drawn
    exposure_gain: list[float] = interval(0.05, 20.0, [0.8, 1.25])
    gamma: list[float] = interval(0.1, 10.0, [0.85, 1.15])  # out = in ** gamma (0..1)
    sharpen: list[float] = interval(0.0, 10.0, [0.0, 0.0])  # in-camera unsharp mask amount (0: none)


@dataclass
class CropJitterConfig:
    """Crops cut as a detector gives them (``render.crop_jitter``): each view's crop box is scaled
    and its centre moved, drawn from the view seed's own stream (``derive_seed(view_seed,
    "crop_jitter")``), the way a detector's box differs from the true one. The camera is cropped to
    the jittered box (``PinholeCamera.crop``), so the key points stay exact projections; a berry
    may then be cut by the crop's edge. Recorded in the sample's ``crop_jitter``. Off by default."""

    enabled: bool = flag(False)
    scale: list[float] = interval(0.25, 4.0, [0.9, 1.15])  # jittered side / true side
    shift: float = rng(0.0, 1.0, 0.06)  # centre offset on each axis, uniform in +-shift x the true side


@dataclass
class BackdropConfig:
    """What lies behind the berry (``render.backdrop``, issue 22): instead of the flat
    ``background`` colour, each view is composited over a picture drawn per view from the view
    seed's own stream (``derive_seed(view_seed, "backdrop")``, :mod:`straw3d.render.backdrop`):

    * ``procedural``: an out-of-focus greenhouse drawn in numpy -- a low-frequency base of greens,
      greys and browns, ``leaves`` leaf shapes, ``stems`` stems and ``berries`` red neighbouring
      berries placed at the crop's edge (touching the berry, as in real crops), blurred by
      ``blur_px`` (depth of field);
    * ``photos``: a random square window (``photo_scale`` of the photo's shorter side, mirrored or
      not) of a photo from ``folder`` (jpg/png, the user's own greenhouse background shots; never
      the photos a model is tested on), blurred by ``blur_px``.

    Composited after the render and before ``render.sensor``; the mask and key points are not
    touched. The sample records the draw in ``backdrop``. ``none`` (the default) keeps the flat
    colour and existing datasets' bytes."""

    mode: str = choice(BACKDROP_MODES, "none")
    folder: str | None = text(None, optional=True, what="a folder path")
    blur_px: list[float] = interval(0.0, 50.0, [1.5, 6.0])  # Gaussian sigma at the crop's size
    leaves: list[int] = interval(0, 64, [3, 10], integer=True)
    stems: list[int] = interval(0, 16, [0, 3], integer=True)
    berries: list[int] = interval(0, 16, [0, 2], integer=True)
    photo_scale: list[float] = interval(0.02, 1.0, [0.3, 1.0])


@dataclass
class RenderConfig:
    """How a berry's views are rendered. Defaults reproduce the paper's 84 views at 256x256.

    Choices that matter for synthetic -> real transfer, each a switch (docs/real_images.md):
    ``lighting.randomise``, ``background`` / ``background_random``, ``texture_max_px``,
    ``mask_calyx``, ``crop_jitter`` and ``sensor`` (docs/render.md, "Sensor and detector crops");
    the defaults are the paper's setting and keep existing datasets byte-identical.

    Speed-relevant choices (measured in benchmarks/render_bench.py, benchmarks/results/render.md):
    the views are rendered straight at the 256x256 crop (no resampling, no wasted pixels), in one
    Blender process per berry with persistent data, few light bounces, adaptive sampling, and the
    texture reduced to ``texture_max_px`` (the crop never resolves a 4096^2 atlas).
    """

    image_size: int = crop_size_setting()  # declared with import-annotations' (dataset/importers/options.py)
    theta: ThetaGrid = section(ThetaGrid)
    n_phi: int = rng(1, 360, 7, integer=True)
    views: ViewsConfig = section(ViewsConfig)  # grid (default) or field views (docs/render.md)
    # The physical rig the crops are cut from: the paper's (Olympus E-50, 45 mm, ~30 cm) by default.
    camera: Rig = section(Rig, fields=RIG_CHECKS)
    crop_margin: float = crop_margin_setting()  # fraction of the berry's projected extent left free on each side
    samples: int = rng(1, 65536, 4, integer=True)
    max_bounces: int = rng(0, 1024, 3, integer=True)
    diffuse_bounces: int = rng(0, 1024, 2, integer=True)
    glossy_bounces: int = rng(0, 1024, 1, integer=True)
    denoise: bool = flag(True)
    denoiser: str = choice(DENOISERS, "OPENIMAGEDENOISE")
    # OIDN's albedo/normal prefilter runs the network twice more per view; at 256 px the fast
    # network without prefilter keeps PSNR >= 35 dB at a fraction of the cost (render.md).
    denoise_prefilter: str = choice(DENOISE_PREFILTERS, "NONE")
    denoise_quality: str = choice(DENOISE_QUALITIES, "FAST")
    adaptive: bool = flag(True)
    adaptive_threshold: float = rng(0.0, 1.0, 0.02)
    material: str = choice(MATERIALS, "principled")
    roughness: float = rng(0.0, 1.0, 0.35)
    texture_max_px: int = rng(0, 16384, 1024, integer=True)
    background: list[int] = vector(3, 0, 255, [0, 0, 0], integer=True, what="[r, g, b] integers in 0..255")
    # true: each view's background is a uniformly random colour drawn from its own seed (recorded
    # in the sample's ``background``) instead of ``background``: a model cannot learn "black means
    # not fruit". Off by default, so existing datasets re-render to the same bytes.
    background_random: bool = flag(False)
    mask_calyx: bool = flag(True)
    write_depth: bool = flag(False)
    # A key point counts as visible when no surface lies in front of it by more than this fraction
    # of the top-tip length (the top sits in the stem cavity, not exactly on the surface).
    visibility_tolerance: float = rng(0.0, 0.5, 0.03)
    lighting: LightingConfig = section(LightingConfig)
    scene: SceneConfig = section(SceneConfig)
    # Detector-like crop boxes and the camera after the render (issue 22): both off by default.
    crop_jitter: CropJitterConfig = section(CropJitterConfig)
    sensor: SensorConfig = section(SensorConfig)
    backdrop: BackdropConfig = section(BackdropConfig)  # what is behind the berry (default: the flat colour)
    device: str = choice(BLENDER_DEVICES, "auto", help="Cycles device (auto: a GPU when Blender finds one)")
    threads: int = rng(0, 1024, 0, integer=True)  # 0: Blender picks (all cores)
    worker_timeout_s: float = rng(1.0, 1e6, 1800.0)

    # ---- construction -------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict | None, source=None) -> RenderConfig:
        """Build and validate from a mapping (the ``render:`` section); unknown keys are errors."""
        return load(cls, d or {}, source, "render")

    @classmethod
    def from_yaml(cls, path) -> RenderConfig:
        """Read the ``render:`` section of a Straw3D config file (missing section: defaults)."""
        path = Path(path)
        doc = read_config_file(path, "a mapping with a 'render:' section", empty_ok=True)
        return cls.from_dict(doc.get("render") or {}, source=path)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        # The default (no scene) leaves the dict as it was before the section existed: manifests
        # and the build's render fingerprints of existing datasets stay the same.
        if d["scene"] == dataclasses.asdict(SceneConfig()):
            del d["scene"]
        # Likewise the default views (the theta grid): existing datasets keep their config dict.
        if d["views"] == dataclasses.asdict(ViewsConfig()):
            del d["views"]
        # And the default crop jitter, sensor and backdrop (all off).
        for name, cls in (("crop_jitter", CropJitterConfig), ("sensor", SensorConfig), ("backdrop", BackdropConfig)):
            if d[name] == dataclasses.asdict(cls()):
                del d[name]
        return d

    @property
    def n_views(self) -> int:
        if self.views.mode == "field":
            return int(self.views.count)
        return int(self.theta.num) * int(self.n_phi)

    @property
    def records_view(self) -> bool:
        """Whether each sample records its ``view`` (the theta sign, the folded theta and, in field
        mode, the drawn elevation, azimuth and roll): only where a view can be on the calyx side
        (field mode, or a theta grid reaching below 0), so default samples keep their bytes."""
        return self.views.mode == "field" or float(self.theta.start) < 0.0

