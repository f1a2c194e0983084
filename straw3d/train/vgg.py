"""VGG16 feature extractor with torchvision's layer names, and the two regressors built on it.

torchvision is not installed (its PyPI wheel does not import beside this torch), so VGG16's
convolutional part is defined here with the *same module indices* (``features.0.weight`` ...
``features.28.bias``), so the state dict of torchvision's ``vgg16`` (ImageNet weights, e.g.
``vgg16-397923af.pth``) loads from a local file. Only ``features.*`` is used.

* :class:`ThetaRegressor` -- the paper's supervised method (Sec. III-C): VGG16 features of the
  image combined with the detected key point coordinates, fully connected layers, and a sigmoid
  scaled to [0, pi/2]; trained with MSE on theta (radians). Where we differ: the paper does not
  give its FC sizes nor how features and coordinates are combined; Straw3D global-average-pools
  the 512 feature maps and concatenates the 4 coordinates (divided by the image size).
* :class:`DirectionRegressor` -- the baseline of Wagner et al. (ICRA 2021): VGG16 features
  regressing the orientation direction vector V directly (normalised; MSE against unit V).
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from torch import nn

from straw3d.errors import InputError

VGG16_CFG = [64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M"]
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def vgg16_features(width: float = 1.0) -> nn.Sequential:
    """torchvision's ``vgg16().features`` (conv 3x3 + ReLU, max-pools), channels scaled by ``width``."""
    layers: list[nn.Module] = []
    cin = 3
    for v in VGG16_CFG:
        if v == "M":
            layers.append(nn.MaxPool2d(2, 2))
        else:
            cout = max(int(round(v * width)), 4)
            conv = nn.Conv2d(cin, cout, 3, padding=1)
            # torchvision's VGG initialisation: PyTorch's default conv init shrinks the signal
            # through 13 un-normalised layers and a randomly initialised VGG16 then barely trains.
            nn.init.kaiming_normal_(conv.weight, mode="fan_out", nonlinearity="relu")
            nn.init.zeros_(conv.bias)
            layers += [conv, nn.ReLU(inplace=True)]
            cin = cout
    return nn.Sequential(*layers)


def load_imagenet_features(features: nn.Sequential, path) -> str:
    """Load ``features.*`` from a torchvision VGG16 state dict file (never unpickles objects).

    Returns the file's sha256 prefix for the run record. Raises InputError when the file is not
    a VGG16 state dict or does not match (e.g. a ``width`` other than 1).
    """
    import hashlib

    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise InputError(path, "ImageNet weight file not found") from None
    except Exception as e:  # torch raises several types for a non-checkpoint file
        raise InputError(path, f"cannot load as a state dict: {e}") from None
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    feats = {k[len("features."):]: v for k, v in state.items() if k.startswith("features.")}
    if not feats:
        raise InputError(path, "no 'features.*' tensors: expected torchvision's vgg16 state dict")
    own = features.state_dict()
    if set(feats) != set(own) or any(feats[k].shape != own[k].shape for k in own):
        raise InputError(path, "features.* do not match VGG16 at width 1 (use the paper preset)")
    features.load_state_dict(feats)
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


class _VGGBackbone(nn.Module):
    """VGG16 features pooled to a ``grid`` x ``grid`` map and flattened (torchvision pools to
    7 x 7 before its classifier); ``grid`` 1 is global average pooling, which discards where
    things are in the image -- the direction regressor needs that layout (BENCHMARKS.md)."""

    def __init__(self, width: float, grid: int = 1):
        super().__init__()
        self.features = vgg16_features(width)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))
        self.pool = nn.AdaptiveAvgPool2d(int(grid))
        self.out_channels = self.features[-3].out_channels * int(grid) ** 2

    def embed(self, image):
        return torch.flatten(self.pool(self.features((image - self.mean) / self.std)), 1)


class ThetaRegressor(_VGGBackbone):
    def __init__(self, width: float = 1.0, hidden: int = 256, grid: int = 1):
        super().__init__(width, grid)
        self.head = nn.Sequential(
            nn.Linear(self.out_channels + 4, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 1)
        )

    def forward(self, image, keypoints_norm):
        """image (B, 3, H, W) in [0, 1], keypoints_norm (B, 4) = (u_top, v_top, u_tip, v_tip) / size
        -> theta (B,) radians in [0, pi/2]."""
        z = torch.cat([self.embed(image), keypoints_norm], dim=1)
        return torch.sigmoid(self.head(z)).squeeze(1) * (math.pi / 2)


class DirectionRegressor(_VGGBackbone):
    def __init__(self, width: float = 1.0, hidden: int = 256, grid: int = 1):
        super().__init__(width, grid)
        self.head = nn.Sequential(nn.Linear(self.out_channels, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 3))

    def forward(self, image):
        """image (B, 3, H, W) -> unit direction V (B, 3) in the camera frame."""
        return nn.functional.normalize(self.head(self.embed(image)), dim=1)
