"""Gaussian heatmap targets and their decoding (paper Sec. III-B; Newell et al. 2016).

Coordinates follow docs/conventions.md: pixel centres at integers. A heatmap of ``h`` pixels
covers an image of ``W`` pixels with scale ``s = W / h``; heatmap pixel ``j`` has its centre at
image coordinate ``(j + 0.5) * s - 0.5``. So an image point ``u`` sits at heatmap coordinate
``(u + 0.5) / s - 0.5``.

The paper trains against Gaussians of sigma = 2 without saying at which resolution; Straw3D puts
sigma = 2 *heatmap* pixels at 64 x 64 for a 256 x 256 input (Newell et al.'s setting), i.e.
8 image pixels at 256.

Decoding: the paper takes "the location of the maximum" of the heatmaps. On a 64 x 64 map that
alone quantises the key point to 4 image pixels, so Straw3D refines the argmax by a parabola fit
to the log heatmap over its 3 x 3 neighbourhood (exact for a Gaussian peak, in the spirit of DARK,
Zhang et al. 2020) -- a difference from the paper. Over the S stacks, the heatmaps are combined
by their pixel-wise maximum before the argmax ("the maximum over the S predicted heatmaps").
"""

from __future__ import annotations

import numpy as np
import torch


def to_heatmap_coords(uv, image_size: float, heatmap_size: int):
    s = float(image_size) / heatmap_size
    return (np.asarray(uv, dtype=np.float64) + 0.5) / s - 0.5


def to_image_coords(xy, image_size: float, heatmap_size: int):
    s = float(image_size) / heatmap_size
    return (np.asarray(xy, dtype=np.float64) + 0.5) * s - 0.5


def gaussian_heatmaps(keypoints_uv, image_size: int, heatmap_size: int, sigma: float) -> np.ndarray:
    """(K, h, h) float32 unnormalised Gaussians (peak 1) at each key point (K, 2) in image px.

    Key points are drawn whether or not they are visible: the top is often self-occluded, and
    the paper still regresses its projected location.
    """
    kp = torch.as_tensor(np.asarray(keypoints_uv, dtype=np.float64))[None]
    return gaussian_heatmaps_torch(kp, torch.tensor([float(image_size)]), heatmap_size, sigma)[0].numpy()


class HeatmapTargets:
    """The key point detector's training targets as a dataset transform: adds ``heatmaps``
    (K, h, h) to an item of :mod:`straw3d.dataset.torch_data` from its ``keypoints`` and
    ``image_size`` (Gaussian std ``sigma`` heatmap pixels; the paper: sigma = 2 at 64 x 64 for a
    256 input). A class rather than a closure so that DataLoader workers can pickle it."""

    def __init__(self, heatmap_size: int, sigma: float):
        self.heatmap_size, self.sigma = int(heatmap_size), float(sigma)

    def __call__(self, item: dict) -> dict:
        hm = gaussian_heatmaps(item["keypoints"].numpy(), float(item["image_size"]), self.heatmap_size, self.sigma)
        item["heatmaps"] = torch.from_numpy(hm)
        return item


def gaussian_heatmaps_torch(keypoints_uv: torch.Tensor, image_size: torch.Tensor, heatmap_size: int,
                            sigma: float) -> torch.Tensor:
    """(B, K, h, h) float32 targets from (B, K, 2) key points in pixels of (B,) image sizes: the
    batched form of :func:`gaussian_heatmaps`, for targets rebuilt after augmentation.

    A NaN key point (a photo's point left unlabelled, docs/dataset_format.md) gets an all-zero map
    rather than NaNs; the loss leaves that channel out (``present``, :func:`~straw3d.train.hourglass.heatmap_loss`)."""
    kp = keypoints_uv.to(torch.float64)
    known = torch.isfinite(kp).all(dim=-1)  # (B, K)
    kp = torch.where(known[..., None], kp, torch.zeros_like(kp))
    s = image_size.to(torch.float64).view(-1, 1, 1) / heatmap_size
    xy = (kp + 0.5) / s - 0.5
    g = torch.arange(heatmap_size, dtype=torch.float64, device=kp.device)
    gx = torch.exp(-((g - xy[..., 0:1]) ** 2) / (2.0 * sigma**2))  # (B, K, h) along u
    gy = torch.exp(-((g - xy[..., 1:2]) ** 2) / (2.0 * sigma**2))  # (B, K, h) along v
    hm = gy[..., :, None] * gx[..., None, :]
    return (hm * known[..., None, None]).to(torch.float32)


def combine_stacks(stack_heatmaps) -> torch.Tensor:
    """(B, K, h, h) pixel-wise maximum over the S stacks' heatmaps (list or (S, B, K, h, h))."""
    if isinstance(stack_heatmaps, (list, tuple)):
        stack_heatmaps = torch.stack(list(stack_heatmaps))
    return stack_heatmaps.max(dim=0).values


def decode_heatmaps(heatmaps, image_size: float) -> np.ndarray:
    """(B, K, 2) key points in image pixels from (B, K, h, h) heatmaps: argmax + log-parabola.

    The log-parabola offset along each axis is ``(l[+1] - l[-1]) / (2 (2 l[0] - l[-1] - l[+1]))``
    with ``l`` the log heatmap; it is clipped to half a heatmap pixel and skipped at the border.
    """
    hm = torch.as_tensor(heatmaps).detach().float().cpu().numpy()
    B, K, h, w = hm.shape
    flat = hm.reshape(B, K, -1)
    idx = flat.argmax(axis=-1)
    y, x = np.divmod(idx, w)
    logs = np.log(np.clip(hm, 1e-10, None))
    out = np.empty((B, K, 2), dtype=np.float64)
    for b in range(B):
        for k in range(K):
            xi, yi = int(x[b, k]), int(y[b, k])
            dx = dy = 0.0
            L = logs[b, k]
            if 0 < xi < w - 1:
                den = 2.0 * L[yi, xi] - L[yi, xi - 1] - L[yi, xi + 1]
                if den > 1e-12:
                    dx = float(np.clip((L[yi, xi + 1] - L[yi, xi - 1]) / (2.0 * den), -0.5, 0.5))
            if 0 < yi < h - 1:
                den = 2.0 * L[yi, xi] - L[yi - 1, xi] - L[yi + 1, xi]
                if den > 1e-12:
                    dy = float(np.clip((L[yi + 1, xi] - L[yi - 1, xi]) / (2.0 * den), -0.5, 0.5))
            out[b, k] = (xi + dx, yi + dy)
    return to_image_coords(out, image_size, w)
