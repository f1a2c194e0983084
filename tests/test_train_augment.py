"""Augmentation keeps every label consistent with the transformed image (straw3d.train.augment)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from straw3d.geometry.rotations import direction_from_angles, phi_from_keypoints
from straw3d.train.augment import augment_batch, enabled
from straw3d.train.heatmaps import decode_heatmaps, gaussian_heatmaps

SIZE = 256
ON = {"aug_mirror": True, "aug_rotate_deg": 40.0, "aug_gain": 0.3}


def _cfg(aug: dict):
    """A model config (what training passes) with the augmentation settings ``aug``."""
    from straw3d.train.presets import model_config

    return model_config("keypoints", "cpu-small", aug)


def _blob_batch(n=8, seed=0, input_size=SIZE):
    """Images holding two bright blobs exactly at the (top, tip) key points, and labels drawn
    from random angles through the project's own convention."""
    rng = np.random.default_rng(seed)
    kp = rng.uniform(70, 186, size=(n, 2, 2))
    phi = phi_from_keypoints(kp[:, 0], kp[:, 1])
    theta = rng.uniform(0, 90, size=n)
    V = np.stack([direction_from_angles(p, t) for p, t in zip(phi, theta)])
    g = np.arange(input_size)
    scale = input_size / SIZE
    img = np.zeros((n, 3, input_size, input_size))
    for b in range(n):
        for k in range(2):
            u, v = (kp[b, k] + 0.5) * scale - 0.5
            blob = np.exp(-((g[None, :] - u) ** 2 + (g[:, None] - v) ** 2) / (2 * (3.0 * scale) ** 2))
            img[b, k] += blob  # top in red, tip in green: the two are told apart
    return {
        "image": torch.tensor(img, dtype=torch.float32),
        "keypoints": torch.tensor(kp, dtype=torch.float32),
        "angles": torch.tensor(np.stack([phi, theta], 1), dtype=torch.float32),
        "direction": torch.tensor(V, dtype=torch.float32),
        "image_size": torch.full((n,), float(SIZE)),
        "heatmaps": torch.tensor(np.stack([gaussian_heatmaps(k, SIZE, 64, 2.0) for k in kp])),
    }


def _centroids(img, input_size):
    g = np.arange(input_size)
    out = []
    for ch in (0, 1):
        w = img[:, ch]
        s = w.sum(axis=(1, 2))
        u = (w.sum(axis=1) * g).sum(-1) / s
        v = (w.sum(axis=2) * g).sum(-1) / s
        out.append(np.stack([u, v], -1))
    scale = input_size / SIZE
    return (np.stack(out, 1) + 0.5) / scale - 0.5


@pytest.mark.parametrize("input_size", [256, 64])
def test_keypoints_follow_the_image(input_size):
    batch = _blob_batch(input_size=input_size)
    out = augment_batch(batch, _cfg({**ON, "aug_gain": 0.0}), torch.Generator().manual_seed(1))
    found = _centroids(out["image"].numpy(), input_size)
    # Blob centroids move exactly with the labels (sub-pixel, allowing for bilinear resampling).
    assert np.abs(found - out["keypoints"].numpy()).max() < 0.3 * SIZE / input_size
    moved = np.linalg.norm(out["keypoints"].numpy() - batch["keypoints"].numpy(), axis=-1)
    assert moved.max() > 10  # the transform did something


def test_angles_direction_and_heatmaps_stay_consistent():
    batch = _blob_batch(n=32, seed=3)
    out = augment_batch(batch, _cfg(ON), torch.Generator().manual_seed(7), heatmap_size=64, sigma=2.0)
    kp, ang, V = out["keypoints"].numpy(), out["angles"].numpy().astype(float), out["direction"].numpy()
    # phi from the moved key points is the augmented phi (the docs' phi = atan2(du, -dv)) ...
    dphi = (phi_from_keypoints(kp[:, 0], kp[:, 1]) - ang[:, 0] + 180) % 360 - 180
    # float32 key points: measured 3.9e-5 deg here (shortest top-tip 9.2 px), at most 1e-4 deg over 200
    # seeds for top-tip > 10 px (8e-4 at 0.5 px), the same under every OpenBLAS kernel and torch CPU path.
    assert np.abs(dphi).max() < 1e-2
    # ... theta is unchanged, and V is the direction of the augmented (phi, theta).
    assert np.allclose(ang[:, 1], batch["angles"].numpy()[:, 1])
    expect = np.stack([direction_from_angles(p, t) for p, t in ang])
    # V is float32: measured 1.5e-7 here, at most 2.6e-7 over 200 seeds (a few float32 ulps).
    assert np.abs(V - expect).max() < 1e-4
    # Heatmap targets were rebuilt at the moved key points.
    assert np.abs(decode_heatmaps(out["heatmaps"], SIZE) - kp).max() < 0.1
    # Both mirrored and unmirrored samples occurred (phi sign flips show as large changes).
    mirrored = np.abs(((ang[:, 0] + batch["angles"].numpy()[:, 0]) + 180) % 360 - 180) <= 40.0 + 1e-3
    assert 0 < mirrored.sum() < len(mirrored)


def test_background_stays_black_and_gain_changes_the_fruit():
    batch = _blob_batch(n=4)
    out = augment_batch(batch, _cfg({"aug_mirror": False, "aug_rotate_deg": 0.0, "aug_gain": 0.3}),
                        torch.Generator().manual_seed(2))
    before, after = batch["image"].numpy(), out["image"].numpy()
    assert np.all(after[before == 0] == 0)
    ratio = after[before > 0.5] / before[before > 0.5]
    assert ratio.std() > 0.01 and ratio.min() >= 0.7 * 0.85 - 1e-6


def test_seeded_and_leaves_the_input_alone():
    batch = _blob_batch()
    copy = {k: v.clone() for k, v in batch.items()}
    a = augment_batch(batch, _cfg(ON), torch.Generator().manual_seed(5), heatmap_size=64, sigma=2.0)
    b = augment_batch(batch, _cfg(ON), torch.Generator().manual_seed(5), heatmap_size=64, sigma=2.0)
    c = augment_batch(batch, _cfg(ON), torch.Generator().manual_seed(6), heatmap_size=64, sigma=2.0)
    for k in copy:
        assert torch.equal(batch[k], copy[k])
        assert torch.equal(a[k], b[k])
    assert not torch.equal(a["image"], c["image"])
    assert not enabled(_cfg({"aug_mirror": False, "aug_rotate_deg": 0.0, "aug_gain": 0.0}))
    assert enabled(_cfg(ON))
