"""Training configurations: ``paper`` (the default: the paper's models) and ``cpu-small``.

The paper does not state optimiser, learning rate, batch size or epochs; the ``paper`` preset
uses Newell et al.'s hourglass settings (RMSprop, lr 2.5e-4, 256 input, 64x64 heatmaps, sigma 2)
and full-width VGG16 for the regressors. ``cpu-small`` keeps the same architectures at a size
that trains in minutes on 2 CPU cores: 2 stacks of 32 channels at 128 px input (32x32 heatmaps,
sigma 1 = the same 8 image pixels at 256 as the paper's sigma 2 at 64), VGG16 at 1/8 width.
"""

from __future__ import annotations

import copy

from straw3d.errors import InputError

KINDS = ("keypoints", "theta", "baseline")
# Augmentation (straw3d.train.augment), off by default: on 20 training berries x 84 views it did
# not help at the cpu-small budget (benchmarks/results/train.md). Turn it on with --set, e.g.
# aug_mirror=true aug_rotate_deg=20 aug_gain=0.2 -- likely worth it with fewer berries or views.
_AUG = dict(aug_mirror=False, aug_rotate_deg=0.0, aug_gain=0.0)

_KEYPOINTS = {
    "paper": dict(n_stacks=8, channels=256, depth=4, input_size=256, heatmap_size=64, sigma=2.0,
                  batch_size=8, epochs=100, optimizer="rmsprop", lr=2.5e-4, weight_decay=0.0,
                  in_memory=False, workers=4, shuffle_buffer=512, max_train_s=None, **_AUG),
    "cpu-small": dict(n_stacks=2, channels=32, depth=3, input_size=128, heatmap_size=32, sigma=1.0,
                      batch_size=8, epochs=40, optimizer="adam", lr=2e-3, weight_decay=0.0,
                      in_memory=True, workers=0, shuffle_buffer=0, max_train_s=240, **_AUG),
}
_REGRESSOR = {
    "paper": dict(width=1.0, hidden=256, input_size=256, batch_size=16, epochs=50, optimizer="adam",
                  lr=1e-4, weight_decay=0.0, keypoint_jitter_px=3.0, in_memory=False, workers=4,
                  shuffle_buffer=512, max_train_s=None, imagenet_weights=None, grid=1, **_AUG),
    "cpu-small": dict(width=0.125, hidden=64, input_size=64, batch_size=16, epochs=30, optimizer="adam",
                      lr=1e-3, weight_decay=0.0, keypoint_jitter_px=3.0, in_memory=True, workers=0,
                      shuffle_buffer=0, max_train_s=120, imagenet_weights=None, grid=1, **_AUG),
}
# The baseline regresses the in-plane direction too, so it keeps the feature map's layout (a
# grid x grid pooled map, torchvision's 7 x 7 at full size; 2 x 2 of the 64 px cpu-small input) where
# the theta regressor, which gets phi from the key points, pools globally; each setting was the
# better one for its model on fold 0 of a 24-berry set (benchmarks/results/train.md).
_BASELINE = {name: dict(cfg, grid=7 if name == "paper" else 2) for name, cfg in _REGRESSOR.items()}
PRESETS = {"keypoints": _KEYPOINTS, "theta": _REGRESSOR, "baseline": _BASELINE}


def preset_config(kind: str, preset: str = "paper", overrides: dict | None = None) -> dict:
    """The config dict of ``kind`` under ``preset`` with ``overrides`` applied (keys checked)."""
    if kind not in PRESETS:
        raise InputError(None, f"unknown model kind {kind!r}; expected one of {KINDS}", field="kind")
    if preset not in PRESETS[kind]:
        raise InputError(None, f"unknown preset {preset!r}; expected one of {sorted(PRESETS[kind])}",
                         field="preset")
    cfg = copy.deepcopy(PRESETS[kind][preset])
    for k, v in (overrides or {}).items():
        if k not in cfg:
            raise InputError(None, f"unknown setting {k!r} for {kind}; known: {sorted(cfg)}", field=k)
        cfg[k] = v
    return cfg
