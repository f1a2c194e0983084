"""A finished training run, loaded back, and its predictions: what evaluation, transfer and users call.

``load_run`` reads ``run.json`` and the weights (``model.pt``, else the last checkpoint) into a
:class:`Run`; ``predict_keypoints`` / ``predict_theta_deg`` / ``predict_direction`` take image
tensors (B, 3, H, W) in [0, 1] at any size (resized to the run's input size here).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from straw3d.errors import InputError
from straw3d.train.presets import run_config
from straw3d.train.trainer import build_model, resolve_device


@dataclass
class Run:
    path: Path
    record: dict
    model: torch.nn.Module

    @property
    def kind(self) -> str:
        return self.record["kind"]

    @property
    def cfg(self):
        """The run's typed config (presets.KeypointConfig / RegressorConfig), as recorded."""
        return run_config(self.kind, self.record["config"], self.path / "run.json")


def load_run(run_dir, device: str = "cpu") -> Run:
    """A finished run's record and model (eval mode) from ``model.pt``, else its last checkpoint."""
    run_dir = Path(run_dir)
    rec_path = run_dir / "run.json"
    if not rec_path.exists():
        raise InputError(run_dir, "no run.json: not a Straw3D training run")
    rec = json.loads(rec_path.read_text())
    model = build_model(rec["kind"], run_config(rec["kind"], rec["config"], rec_path))
    if (run_dir / "model.pt").exists():
        state = torch.load(run_dir / "model.pt", map_location="cpu", weights_only=True)
    elif (run_dir / "checkpoint.pt").exists():
        state = torch.load(run_dir / "checkpoint.pt", map_location="cpu", weights_only=True)["model"]
    else:
        raise InputError(run_dir, "no model.pt or checkpoint.pt: the run has not finished an epoch")
    model.load_state_dict(state)
    model.to(resolve_device(device))
    model.eval()
    return Run(run_dir, rec, model)


def resize_images(images: torch.Tensor, size: int) -> torch.Tensor:
    if images.shape[-1] == size:
        return images
    return torch.nn.functional.interpolate(images, size=(size, size), mode="area")


@torch.no_grad()
def predict_keypoints(run: Run, images: torch.Tensor, image_size: float = 256.0) -> np.ndarray:
    """(B, 2, 2) (top, tip) key points in pixels of the ``image_size`` image, from the max over
    the stacks' heatmaps (straw3d.train.heatmaps)."""
    from straw3d.train.heatmaps import combine_stacks, decode_heatmaps

    hm = run.model.predict(resize_images(images.to(_model_device(run)), run.cfg.input_size))
    return decode_heatmaps(combine_stacks(hm), image_size)


@torch.no_grad()
def predict_theta_deg(run: Run, images: torch.Tensor, keypoints_px, image_size: float = 256.0) -> np.ndarray:
    dev = _model_device(run)
    kp = torch.as_tensor(np.asarray(keypoints_px, dtype=np.float32)).reshape(-1, 4).to(dev) / float(image_size)
    return np.rad2deg(run.model(resize_images(images.to(dev), run.cfg.input_size), kp).cpu().numpy())


@torch.no_grad()
def predict_direction(run: Run, images: torch.Tensor) -> np.ndarray:
    return run.model(resize_images(images.to(_model_device(run)), run.cfg.input_size)).cpu().numpy()


def _model_device(run: Run) -> torch.device:
    return next(run.model.parameters()).device
