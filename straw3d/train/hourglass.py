"""Stacked hourglass key point detector (Newell et al., ECCV 2016; paper Sec. III-B).

As in the paper: S stacks (default 8) of residual-module hourglasses with intermediate
supervision; each stack ends in a convolution and a sigmoid giving two heatmaps (top, tip).
The forward pass returns the *logits* of every stack: the sigmoid is folded into the loss
(``binary_cross_entropy_with_logits`` is the paper's BCE of sigmoid outputs, computed stably)
and applied explicitly at inference (:meth:`StackedHourglass.predict`).

Layout follows Newell et al.: a stem (7x7 stride-2 conv, residual, max-pool, residuals) reduces
the input by 4 (256 -> 64 heatmaps), then each stack is hourglass -> residual -> 1x1 conv -> 1x1
conv to 2 heatmaps, and the heatmaps and features are projected back and added to the next
stack's input. ``depth`` is the number of down-samplings per hourglass (4 at 64 x 64).

Not in the paper (issue 16, off unless ``visibility_head``): a visibility head, the last stack's
features average- and max-pooled over the map -> linear -> ReLU -> linear -> one logit per key
point (the probability that the key point is seen in the image). It is created after every other
module, so the rest of the network draws the same initial weights with or without it, and with
``detach_visibility`` it reads the features without sending gradients back into them: the
heatmaps, and so the key points, are then bit-identical to a model without the head.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

HEAD_BIAS_INIT = -4.6


class Residual(nn.Module):
    """Pre-activation bottleneck residual module (Newell et al., Fig. 4 left)."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        mid = max(cout // 2, 1)
        self.body = nn.Sequential(
            nn.BatchNorm2d(cin), nn.ReLU(inplace=True), nn.Conv2d(cin, mid, 1),
            nn.BatchNorm2d(mid), nn.ReLU(inplace=True), nn.Conv2d(mid, mid, 3, padding=1),
            nn.BatchNorm2d(mid), nn.ReLU(inplace=True), nn.Conv2d(mid, cout, 1),
        )
        self.skip = nn.Identity() if cin == cout else nn.Conv2d(cin, cout, 1)

    def forward(self, x):
        return self.body(x) + self.skip(x)


class Hourglass(nn.Module):
    """One hourglass of ``depth`` levels: skip branch + (pool, residual, recurse, residual, upsample)."""

    def __init__(self, depth: int, channels: int):
        super().__init__()
        self.up = Residual(channels, channels)
        self.low1 = Residual(channels, channels)
        self.low2 = Hourglass(depth - 1, channels) if depth > 1 else Residual(channels, channels)
        self.low3 = Residual(channels, channels)

    def forward(self, x):
        skip = self.up(x)
        low = self.low3(self.low2(self.low1(F.max_pool2d(x, 2))))
        return skip + F.interpolate(low, size=skip.shape[-2:], mode="nearest")


class StackedHourglass(nn.Module):
    def __init__(self, n_stacks: int = 8, channels: int = 256, depth: int = 4, n_keypoints: int = 2,
                 visibility_head: bool = False, detach_visibility: bool = True):
        super().__init__()
        c = channels
        self.n_stacks = n_stacks
        self.stem = nn.Sequential(
            nn.Conv2d(3, c // 4, 7, stride=2, padding=3), nn.BatchNorm2d(c // 4), nn.ReLU(inplace=True),
            Residual(c // 4, c // 2), nn.MaxPool2d(2), Residual(c // 2, c // 2), Residual(c // 2, c),
        )
        self.hourglasses = nn.ModuleList(Hourglass(depth, c) for _ in range(n_stacks))
        self.features = nn.ModuleList(
            nn.Sequential(Residual(c, c), nn.Conv2d(c, c, 1), nn.BatchNorm2d(c), nn.ReLU(inplace=True))
            for _ in range(n_stacks)
        )
        self.heads = nn.ModuleList(nn.Conv2d(c, n_keypoints, 1) for _ in range(n_stacks))
        for head in self.heads:
            # Start every heatmap near the background value (sigmoid(-4.6) = 0.01) instead of 0.5:
            # a Gaussian covers ~1 % of the map, so otherwise the first epochs only learn "zero
            # everywhere" (the prior-probability bias of Lin et al., focal loss, 2017; not in the paper).
            nn.init.constant_(head.bias, HEAD_BIAS_INIT)
        self.merge_features = nn.ModuleList(nn.Conv2d(c, c, 1) for _ in range(n_stacks - 1))
        self.merge_heatmaps = nn.ModuleList(nn.Conv2d(n_keypoints, c, 1) for _ in range(n_stacks - 1))
        # Last, so the modules above draw the same initial weights with or without it.
        self.detach_visibility = detach_visibility
        self.visibility = (nn.Sequential(nn.Linear(2 * c, c), nn.ReLU(inplace=True), nn.Linear(c, n_keypoints))
                           if visibility_head else None)

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        """(B, 3, H, W) in [0, 1] -> list of S heatmap logits (B, 2, H/4, W/4)."""
        return self.forward_with_visibility(image)[0]

    def forward_with_visibility(self, image: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """The S heatmap logits and (B, 2) visibility logits (None without the head)."""
        x = self.stem(image - 0.5)
        outs = []
        for i in range(self.n_stacks):
            f = self.features[i](self.hourglasses[i](x))
            logits = self.heads[i](f)
            outs.append(logits)
            if i < self.n_stacks - 1:
                x = x + self.merge_features[i](f) + self.merge_heatmaps[i](torch.sigmoid(logits))
        if self.visibility is None:
            return outs, None
        g = f.detach() if self.detach_visibility else f
        pooled = torch.cat([g.mean(dim=(2, 3)), g.amax(dim=(2, 3))], dim=1)
        return outs, self.visibility(pooled)

    @torch.no_grad()
    def predict(self, image: torch.Tensor) -> torch.Tensor:
        """(S, B, 2, h, w) sigmoid heatmaps of every stack."""
        return torch.sigmoid(torch.stack(self.forward(image)))

    @torch.no_grad()
    def predict_visibility(self, image: torch.Tensor) -> torch.Tensor | None:
        """(B, 2) probability that each key point is seen (None without the head)."""
        logits = self.forward_with_visibility(image)[1]
        return None if logits is None else torch.sigmoid(logits)


def _all_present(present) -> bool:
    return present is None or bool(present.all())


def heatmap_loss(stack_logits: list[torch.Tensor], target: torch.Tensor,
                 present: torch.Tensor | None = None) -> torch.Tensor:
    """Intermediate supervision: mean over stacks of the mean BCE against Gaussian targets.

    ``present`` (B, K), 0 for a key point the annotation left out (a photo's unlabelled tip): that
    channel is left out of the mean, since its target says nothing about where the point is. When
    every point is present the loss is computed exactly as before (rendered datasets)."""
    if _all_present(present):
        return torch.stack([F.binary_cross_entropy_with_logits(l, target) for l in stack_logits]).mean()
    w = present.to(target.dtype)[..., None, None].expand_as(target)
    n = w.sum().clamp_min(1.0)
    return torch.stack([(F.binary_cross_entropy_with_logits(l, target, reduction="none") * w).sum() / n
                        for l in stack_logits]).mean()


def visibility_loss(logits: torch.Tensor, visible: torch.Tensor, present: torch.Tensor | None = None) -> torch.Tensor:
    """Mean BCE of the (B, 2) visibility logits against the 0/1 labels (1: seen in the image); an
    absent key point (``present`` 0: not labelled) is not a "hidden" label and is left out."""
    if _all_present(present):
        return F.binary_cross_entropy_with_logits(logits, visible.to(logits.dtype))
    w = present.to(logits.dtype)
    bce = F.binary_cross_entropy_with_logits(logits, visible.to(logits.dtype), reduction="none")
    return (bce * w).sum() / w.sum().clamp_min(1.0)
