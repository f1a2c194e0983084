"""Seeded, label-consistent augmentation of a training batch (on its device).

The paper does not say whether it augmented. Straw3D renders each berry in 84 fixed
orientations, so a model sees few in-plane angles per berry; these three transforms add
appearance and in-plane variety while keeping every label exact (docs/training.md):

* **mirror** (left-right, probability 1/2): u -> W - 1 - u (pixel centres at integers), the
  camera-frame direction V_x -> -V_x, so phi -> -phi; theta is unchanged.
* **in-plane rotation** by alpha in [-rotate_deg, rotate_deg] about the crop centre: key points
  rotate with the image, phi -> phi + alpha and V -> Rz(alpha) V. Rotating the crop about its
  centre is exactly a roll of the camera about the ray through that centre, which differs from
  the optical axis by the crop's offset (a few degrees): theta and V stay exact to that
  small angle, which is why a modest range (±20°, docs/training.md) is suggested.
* **gain**: one brightness factor per image and one per channel, multiplicative, so the black
  background stays exactly black (docs/dataset_format.md) and only the fruit's colour varies.

Heatmap targets are rebuilt from the moved key points (straw3d.train.heatmaps). Every draw comes
from the caller's CPU generator (seeded per epoch from the run seed), so a run is reproducible
on any device and a resumed run augments exactly as an uninterrupted one.
"""

from __future__ import annotations

import torch

from straw3d.geometry.rotations import wrap_deg
from straw3d.train.heatmaps import gaussian_heatmaps_torch

def enabled(cfg) -> bool:
    """Whether the model config ``cfg`` (presets.KeypointConfig / RegressorConfig) augments."""
    return cfg.aug_mirror or cfg.aug_rotate_deg > 0 or cfg.aug_gain > 0


def _uniform(gen, shape, lo, hi):
    return lo + (hi - lo) * torch.rand(shape, generator=gen, dtype=torch.float64)


def augment_batch(batch: dict, cfg, gen: torch.Generator, heatmap_size: int | None = None,
                  sigma: float = 1.0) -> dict:
    """A new batch dict with ``image``, ``keypoints``, ``angles``, ``direction`` (and ``heatmaps``
    when ``heatmap_size`` is given) transformed consistently; the input is not modified."""
    img = batch["image"]
    dev, B = img.device, img.shape[0]
    size = batch["image_size"].to(torch.float64).cpu()  # key points live in stored-image pixels
    kp = batch["keypoints"].to(torch.float64).cpu().clone()  # (B, 2, 2)
    V = batch["direction"].to(torch.float64).cpu().clone()
    angles = batch["angles"].to(torch.float64).cpu().clone()  # (phi, theta) deg

    mirror = (torch.rand(B, generator=gen) < 0.5) if cfg.aug_mirror else torch.zeros(B, dtype=torch.bool)
    max_rot = float(cfg.aug_rotate_deg)
    alpha = _uniform(gen, (B,), -max_rot, max_rot) if max_rot > 0 else torch.zeros(B, dtype=torch.float64)
    g = float(cfg.aug_gain)
    gain = (_uniform(gen, (B, 1, 1, 1), 1 - g, 1 + g) * _uniform(gen, (B, 3, 1, 1), 1 - g / 2, 1 + g / 2)
            if g > 0 else torch.ones(B, 3, 1, 1, dtype=torch.float64))

    # Labels. Mirror first, then rotate: p' = c + R(alpha) (mirror(p) - c), c = (W - 1) / 2.
    c = (size - 1.0) / 2.0
    m = mirror.to(torch.float64)
    kp[..., 0] = torch.where(mirror[:, None], (size - 1.0)[:, None] - kp[..., 0], kp[..., 0])
    V[:, 0] = torch.where(mirror, -V[:, 0], V[:, 0])
    angles[:, 0] = angles[:, 0] * (1 - 2 * m)
    ca, sa = torch.cos(torch.deg2rad(alpha)), torch.sin(torch.deg2rad(alpha))
    du, dv = kp[..., 0] - c[:, None], kp[..., 1] - c[:, None]
    kp[..., 0] = c[:, None] + ca[:, None] * du - sa[:, None] * dv
    kp[..., 1] = c[:, None] + sa[:, None] * du + ca[:, None] * dv
    vx, vy = V[:, 0].clone(), V[:, 1].clone()
    V[:, 0], V[:, 1] = ca * vx - sa * vy, sa * vx + ca * vy
    angles[:, 0] = torch.from_numpy(wrap_deg((angles[:, 0] + alpha).numpy()))

    # Image: the inverse map of the same transform, sampled bilinearly. With align_corners=False
    # normalised coordinates span pixel edges, so the centre is (W - 1) / 2 as above; the mirror
    # is exactly a sign flip of x.
    theta_aff = torch.zeros(B, 2, 3, dtype=torch.float64)
    # output pixel q -> source p = mirror^-1(R^-1 (q - c) + c); in normalised coordinates
    # (y axis down in both), R^-1 = R(-alpha), mirror = diag(-1, 1).
    sx = 1 - 2 * m
    theta_aff[:, 0, 0], theta_aff[:, 0, 1] = sx * ca, sx * sa
    theta_aff[:, 1, 0], theta_aff[:, 1, 1] = -sa, ca
    grid = torch.nn.functional.affine_grid(theta_aff.to(dev, img.dtype), list(img.shape), align_corners=False)
    out_img = torch.nn.functional.grid_sample(img, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    out_img = (out_img * gain.to(dev, img.dtype)).clamp_(0.0, 1.0)

    out = dict(batch)
    out["image"] = out_img
    out["keypoints"] = kp.to(dev, batch["keypoints"].dtype)
    out["direction"] = V.to(dev, batch["direction"].dtype)
    out["angles"] = angles.to(dev, batch["angles"].dtype)
    if heatmap_size is not None:
        out["heatmaps"] = gaussian_heatmaps_torch(kp, size, heatmap_size, sigma).to(dev, batch["heatmaps"].dtype)
    return out


def describe(cfg) -> str:
    if not enabled(cfg):
        return "none"
    parts = []
    if cfg.aug_mirror:
        parts.append("mirror")
    if cfg.aug_rotate_deg > 0:
        parts.append(f"rotate ±{cfg.aug_rotate_deg:g}°")
    if cfg.aug_gain > 0:
        parts.append(f"gain ±{cfg.aug_gain:g}")
    return ", ".join(parts)

