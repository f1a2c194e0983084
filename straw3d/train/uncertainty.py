"""How far to trust a detected key point (issue 16; not in the paper, whose conclusion names
"uncertainty measures for hidden key points" as future work).

Per key point and view, the key point detector gives:

* ``confidence``: the peak value of the heatmap the key point is decoded from (the pixel-wise
  maximum over the stacks, a sigmoid output in [0, 1]): near 1 where the model is sure of a single
  location, low where it hedges;
* ``spread_px``: the radius, in pixels of the image, of a disc with the area of the heatmap's
  half-maximum region (every heatmap pixel >= peak / 2): a sharp Gaussian of sigma heatmap px
  gives ~1.18 sigma x scale, a second mode (top and tip confused) makes it larger;
* ``p_visible``: the visibility head's probability that the key point is seen in the image
  (:mod:`straw3d.train.hourglass`; None for a model trained without the head).
"""

from __future__ import annotations

import numpy as np
import torch

from straw3d.train.heatmaps import combine_stacks, decode_heatmaps


def heatmap_confidence(heatmaps, image_size: float) -> tuple[np.ndarray, np.ndarray]:
    """(B, K) peak values and (B, K) half-maximum radii [px of the ``image_size`` image] of
    (B, K, h, w) heatmaps."""
    hm = torch.as_tensor(heatmaps).detach().float().cpu().numpy()
    peak = hm.reshape(*hm.shape[:2], -1).max(axis=-1)
    area = (hm >= 0.5 * peak[..., None, None]).sum(axis=(-2, -1)).astype(float)
    scale = float(image_size) / hm.shape[-1]
    return peak.astype(float), np.sqrt(area / np.pi) * scale


@torch.no_grad()
def predict_keypoints_uncertainty(run, images: torch.Tensor, image_size: float = 256.0, bs: int = 16) -> dict:
    """``keypoints`` (B, 2, 2) px as :func:`straw3d.train.predict.predict_keypoints` decodes them
    (same heatmaps, same decoding), ``confidence`` and ``spread_px`` (B, 2), ``p_visible`` (B, 2)
    or None, from one forward pass per batch of ``bs``."""
    from straw3d.train.predict import resize_images

    dev = next(run.model.parameters()).device
    kp, conf, spread, pvis = [], [], [], []
    for i in range(0, len(images), bs):
        x = resize_images(images[i:i + bs].to(dev), run.cfg.input_size)
        stacks, vis = run.model.forward_with_visibility(x)
        hm = combine_stacks(torch.sigmoid(torch.stack(stacks)))
        kp.append(decode_heatmaps(hm, image_size))
        c, s = heatmap_confidence(hm, image_size)
        conf.append(c)
        spread.append(s)
        pvis.append(None if vis is None else torch.sigmoid(vis).cpu().numpy().astype(float))
    return {"keypoints": np.concatenate(kp), "confidence": np.concatenate(conf), "spread_px": np.concatenate(spread),
            "p_visible": None if pvis[0] is None else np.concatenate(pvis)}
