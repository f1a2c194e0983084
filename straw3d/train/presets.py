"""Training configurations: ``paper`` (the default: the paper's models and settings) and ``cpu-small``.

``paper`` follows the paper's text (as quoted in issue 11): the key point detector starts at lr
1e-4 and trains ~100 epochs on Straw2D and ~6 on Straw3D -- Straw3D data is what Straw3D trains
on, so 6 epochs; the theta regressor and the baseline train at lr 1e-5 "until convergence"
(~6 epochs). What the quotes leave open is ours and said so: the optimiser (RMSprop for the
hourglass, as Newell et al.; Adam for the regressors), a constant learning rate (the paper's
"starting" implies a schedule it does not give), batch sizes, and the theta regressor's head,
which the paper calls "larger" than the baseline's without sizes: here it keeps the baseline's
7 x 7 feature layout plus the 4 key point coordinates and has twice its hidden units (512 vs 256).
No other setting has been measured better at paper size (no GPU has been lent), so there is no
second paper-size preset.

``cpu-small`` keeps the same architectures at a size that trains in minutes on 2 CPU cores: 2
stacks of 32 channels at 128 px input (32x32 heatmaps, sigma 1 = the same 8 image pixels at 256
as the paper's sigma 2 at 64), VGG16 at 1/8 width at 64 px; Adam at larger learning rates. Its
theta regressor pools VGG16's last map globally (a head *smaller* than its baseline's 2 x 2 grid:
a deviation from the paper, measured by benchmarks/train_choices.py on a validation split). Every
preset trains a fixed number of epochs: a time limit (``max_train_s``) is off unless set, since
with one the result would depend on the machine's load.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from straw3d.config_file import choice, flag, load, overrides, rng, text
from straw3d.errors import InputError

KINDS = ("keypoints", "theta", "baseline")
DEVICES = ("auto", "cpu", "cuda")  # where torch runs: auto is the GPU when torch sees one
# Augmentation (straw3d.train.augment), off by default: on 20 training berries x 84 views it did
# not help at the cpu-small budget (benchmarks/results/train.md: a test fold, no run file; to be
# re-measured on a validation split, benchmarks/train_choices.py). Turn it on with --set, e.g.
# aug_mirror=true aug_rotate_deg=20 aug_gain=0.2 -- likely worth it with fewer berries or views.
_AUG = dict(aug_mirror=False, aug_rotate_deg=0.0, aug_gain=0.0)
# The visibility head (issue 16; not in the paper): BCE weight beside the heatmap loss, 0 = no head
# (the paper's model, as printed). ``visibility_detach``: the head reads the last stack's features
# without training them, so the heatmaps and key points are bit-identical to a run without it; the
# weight then only scales the head's own gradient. cpu-small has it on (its key points unchanged).
_VIS_OFF = dict(visibility_weight=0.0, visibility_detach=True)
_VIS_ON = dict(visibility_weight=1.0, visibility_detach=True)

OPTIMIZERS = ("adam", "rmsprop")


@dataclass
class KeypointConfig:
    """The stacked hourglass key point detector's settings (what ``--set`` and ``train:`` may change)."""

    n_stacks: int = rng(1, 32, integer=True)
    channels: int = rng(1, 4096, integer=True)
    depth: int = rng(1, 8, integer=True)
    input_size: int = rng(16, 4096, integer=True)
    heatmap_size: int = rng(4, 4096, integer=True)
    sigma: float = rng(0.0, 64.0, lo_open=True)  # heatmap pixels
    batch_size: int = rng(1, 65536, integer=True)
    epochs: int = rng(1, 100000, integer=True)
    optimizer: str = choice(OPTIMIZERS)
    lr: float = rng(0.0, 10.0, lo_open=True)
    weight_decay: float = rng(0.0, 1.0)
    in_memory: bool = flag()
    workers: int = rng(0, 1024, integer=True)
    shuffle_buffer: int = rng(0, 10**7, integer=True)
    max_train_s: float | None = rng(0.0, 1e9, lo_open=True, optional=True)
    aug_mirror: bool = flag()
    aug_rotate_deg: float = rng(0.0, 180.0)
    aug_gain: float = rng(0.0, 1.0)
    visibility_weight: float = rng(0.0, 1000.0)
    visibility_detach: bool = flag()


@dataclass
class RegressorConfig:
    """The VGG16 theta regressor's and the baseline's settings."""

    width: float = rng(0.0, 4.0, lo_open=True)  # of VGG16's channels
    hidden: int = rng(1, 65536, integer=True)
    input_size: int = rng(16, 4096, integer=True)
    batch_size: int = rng(1, 65536, integer=True)
    epochs: int = rng(1, 100000, integer=True)
    optimizer: str = choice(OPTIMIZERS)
    lr: float = rng(0.0, 10.0, lo_open=True)
    weight_decay: float = rng(0.0, 1.0)
    keypoint_jitter_px: float = rng(0.0, 1000.0)
    in_memory: bool = flag()
    workers: int = rng(0, 1024, integer=True)
    shuffle_buffer: int = rng(0, 10**7, integer=True)
    max_train_s: float | None = rng(0.0, 1e9, lo_open=True, optional=True)
    imagenet_weights: str | None = text(optional=True, what="a state dict file")
    grid: int = rng(1, 64, integer=True)  # the pooled feature map's side
    aug_mirror: bool = flag()
    aug_rotate_deg: float = rng(0.0, 180.0)
    aug_gain: float = rng(0.0, 1.0)


MODEL_CONFIGS = {"keypoints": KeypointConfig, "theta": RegressorConfig, "baseline": RegressorConfig}

_KEYPOINTS = {
    "paper": dict(n_stacks=8, channels=256, depth=4, input_size=256, heatmap_size=64, sigma=2.0,
                  batch_size=8, epochs=6, optimizer="rmsprop", lr=1e-4, weight_decay=0.0,
                  in_memory=False, workers=4, shuffle_buffer=512, max_train_s=None, **_AUG, **_VIS_OFF),
    "cpu-small": dict(n_stacks=2, channels=32, depth=3, input_size=128, heatmap_size=32, sigma=1.0,
                      batch_size=8, epochs=20, optimizer="adam", lr=2e-3, weight_decay=0.0,
                      in_memory=True, workers=0, shuffle_buffer=0, max_train_s=None, **_AUG, **_VIS_ON),
}
_REGRESSOR = {
    "paper": dict(width=1.0, hidden=512, input_size=256, batch_size=16, epochs=6, optimizer="adam",
                  lr=1e-5, weight_decay=0.0, keypoint_jitter_px=3.0, in_memory=False, workers=4,
                  shuffle_buffer=512, max_train_s=None, imagenet_weights=None, grid=7, **_AUG),
    "cpu-small": dict(width=0.125, hidden=64, input_size=64, batch_size=16, epochs=35, optimizer="adam",
                      lr=1e-3, weight_decay=0.0, keypoint_jitter_px=3.0, in_memory=True, workers=0,
                      shuffle_buffer=0, max_train_s=None, imagenet_weights=None, grid=1, **_AUG),
}
# The baseline regresses the in-plane direction too, so it keeps the feature map's layout (a
# grid x grid pooled map: torchvision's 7 x 7 at full size, 2 x 2 of the 64 px cpu-small input).
# At paper size its head (25088 -> 256 -> 3) is smaller than the theta regressor's (25092 -> 512 -> 1),
# as the paper has it; at cpu-small size the theta regressor pools globally (64 + 4 -> 64 -> 1),
# which was the better choice on a test fold before choices moved to a validation split
# (benchmarks/train_choices.py re-measures it there).
_BASELINE = {name: dict(cfg, grid=7 if name == "paper" else 2, hidden=256 if name == "paper" else cfg["hidden"])
             for name, cfg in _REGRESSOR.items()}
# The presets, each read and checked as a config is (a preset out of its own ranges fails on import).
PRESETS = {kind: {name: load(MODEL_CONFIGS[kind], cfg, None, f"preset {name}.{kind}") for name, cfg in table.items()}
           for kind, table in (("keypoints", _KEYPOINTS), ("theta", _REGRESSOR), ("baseline", _BASELINE))}
PRESET_NAMES = tuple(PRESETS["keypoints"])


@dataclass
class TrainConfig:
    """The ``train:`` section of a Straw3D config: a preset and, per model kind, settings that
    replace the preset's (``train: {preset: cpu-small, keypoints: {epochs: 5}}``), checked as
    ``straw3d train --set`` checks them."""

    preset: str = choice(PRESET_NAMES, "paper")
    keypoints: dict = overrides(KeypointConfig)
    theta: dict = overrides(RegressorConfig)
    baseline: dict = overrides(RegressorConfig)


def model_config(kind: str, preset: str = "paper", overrides: dict | None = None, source=None,
                 prefix: str = "--set"):
    """The validated KeypointConfig / RegressorConfig of ``kind`` under ``preset`` with ``overrides``."""
    if kind not in PRESETS:
        raise InputError(None, f"unknown model kind {kind!r}; expected one of {KINDS}", field="kind")
    if preset not in PRESETS[kind]:
        raise InputError(None, f"unknown preset {preset!r}; expected one of {sorted(PRESETS[kind])}",
                         field="--preset")
    return load(MODEL_CONFIGS[kind], {**dataclasses.asdict(PRESETS[kind][preset]), **(overrides or {})}, source,
                prefix)


# Settings added after runs were recorded, with the value that reproduces those runs: a run.json
# whose config lacks one is read with it (run_config), and resumes when it is set to it (e.g.
# --set visibility_weight=0). One place, instead of a default at every place that reads it.
_AUG_OFF = dict(aug_mirror=False, aug_rotate_deg=0.0, aug_gain=0.0)
ADDED_LATER = {"keypoints": dict(visibility_weight=0.0, visibility_detach=True, sigma=1.0, **_AUG_OFF),
               "theta": dict(grid=1, imagenet_weights=None, **_AUG_OFF),
               "baseline": dict(grid=1, imagenet_weights=None, **_AUG_OFF)}


def run_config(kind: str, recorded: dict, source=None):
    """The typed config of a recorded run (``run.json: config``), settings added since it was
    recorded read as :data:`ADDED_LATER` gives them; checked as a config is."""
    if kind not in MODEL_CONFIGS:
        raise InputError(source, f"unknown model kind {kind!r}; expected one of {KINDS}", field="kind")
    return load(MODEL_CONFIGS[kind], {**ADDED_LATER[kind], **(recorded or {})}, source, "config")
