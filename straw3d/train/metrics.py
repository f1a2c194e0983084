"""The paper's error measures and the numerical orientation method (paper Sec. III-C, IV).

* key point error: Euclidean distance in pixels of the 256 x 256 image (Table I: e_top, e_tip);
* phi error: |wrap(phi_pred - phi_gt)| with phi from the two key points
  (:func:`straw3d.geometry.rotations.phi_from_keypoints`, the paper's arctan as atan2);
* orientation error epsilon = acos(V_pred . V_gt) (:func:`~straw3d.geometry.rotations.angular_error_deg`),
  against the folded ground truth (:func:`orientation_errors`).

A view from the calyx side (theta < 0, ``render.views`` / a theta grid below 0; docs/conventions.md,
"Folded theta") is scored as the paper can score it: its key point and contour distances are (up to
the berry's own asymmetry and perspective) those of the view at |theta|, so the numerical formula and
the theta regressor predict theta in [0, 90];
theta is compared folded (|theta_gt|, :func:`paper_theta`) and epsilon against the folded ground
truth direction (V mirrored through the image plane onto the tip side, V_z <= 0), which the baseline
is trained to regress too (:mod:`straw3d.train.trainer`). On views with theta >= 0 the folds are the
identity, so the paper's datasets train and score exactly as before.

phi is undefined at theta = 90 deg (the berry points at the camera: top and tip project to the same
pixel), so e_phi is summarised over the views with theta < 90 deg (:func:`phi_defined`; the
all-views value is kept beside it).

The numerical method combines phi from the detected key points with theta from the paper's
contour formula (:mod:`straw3d.geometry.theta_formula`), in both variants, with the paper's
parameters and with parameters calibrated on the training folds' ground truth.

Beyond the paper (issue 16): the AUROC of a predicted visibility (:func:`auroc`) and the error of
the most confident x % of the key points (:func:`error_vs_confidence`).
"""

from __future__ import annotations

import numpy as np

from straw3d.geometry.contour import contour_distances
from straw3d.geometry.rotations import (angular_error_deg, direction_from_angles, fold_direction, fold_theta_deg,
                                       phi_error_deg, phi_from_keypoints)
from straw3d.geometry.theta_formula import VARIANTS, ThetaParams, calibrate_theta, theta_numerical

# The names of the paper's two learnt methods in the report (the numerical ones are named per variant).
SUPERVISED, BASELINE = "theta regressor", "baseline (Wagner et al.)"
# e_phi counts a view when its ground-truth theta is below 90 deg; 0.5 deg under it so that a
# stored 89.99999 (float round-off of 90) is excluded too. The grids render theta = 90 exactly and
# nothing else above ~82 deg.
PHI_THETA_CUTOFF_DEG = 89.5


def keypoint_errors(pred_px, gt_px) -> np.ndarray:
    """(N, 2) distances in px of (top, tip) from (N, 2, 2) predictions and ground truth.

    A ground-truth key point that is absent (a photo's point left unlabelled: NaN from the loader)
    has a NaN error: there is nothing to score it against. :func:`summary_present` leaves it out
    and counts it."""
    return np.linalg.norm(np.asarray(pred_px, float) - np.asarray(gt_px, float), axis=-1)


def phi_errors(pred_px, phi_gt_deg) -> np.ndarray:
    """e_phi per view; NaN where the ground-truth phi is NaN (it needs both key points)."""
    p = np.asarray(pred_px, float)
    return phi_error_deg(phi_from_keypoints(p[:, 0], p[:, 1]), phi_gt_deg)


def summary_present(values, absent) -> dict:
    """:func:`summary` of the values whose ground truth is there, plus ``n_absent``: how many were
    left out because the annotation has no such key point (``absent`` True). An absent point is not
    an error of 0 nor of any size -- counting it either way would move the median -- so it is
    left out and reported beside the median."""
    v = np.asarray([np.nan if x is None else x for x in values], float)
    a = np.asarray(absent, bool).reshape(v.shape)
    return {**summary(v[~a]), "n_absent": int(a.sum())}


def phi_defined(theta_gt_deg) -> np.ndarray:
    """True where phi is defined: ground-truth |theta| < 90 deg (below PHI_THETA_CUTOFF_DEG; at
    theta = -90 the tip points straight away from the camera, phi is undefined there too)."""
    return paper_theta(theta_gt_deg) < PHI_THETA_CUTOFF_DEG


def paper_theta(theta_gt_deg) -> np.ndarray:
    """The theta the paper's methods estimate and its metrics compare: |theta| in [0, 90]."""
    return fold_theta_deg(theta_gt_deg)


def orientation_errors(v_pred, v_gt) -> np.ndarray:
    """epsilon [deg] = acos(V_pred . fold(V_gt)) per row of (N, 3) directions (normalised first):
    the ground truth mirrored onto the tip side (V_z <= 0,
    :func:`~straw3d.geometry.rotations.fold_direction`), so a calyx-side view at theta = -30 is
    scored against the theta = +30 direction the paper's methods predict. The identity on every
    view with theta >= 0 (the prediction is never folded: a direct regressor is scored as it is)."""
    return angular_error_deg(v_pred, fold_direction(v_gt))


def contour_features(masks, keypoints_px) -> np.ndarray:
    """(N, 3) = (dhat_top, dhat_tip, d_tt) per sample, from the fruit mask and key points."""
    out = np.empty((len(masks), 3))
    for i, (m, kp) in enumerate(zip(masks, keypoints_px)):
        d = contour_distances(m, kp[0], kp[1])
        out[i] = (d.dhat_top, d.dhat_tip, d.d_tt)
    return out


def calibrate_variants(features, theta_gt_deg, image_size: int = 256) -> dict[str, ThetaParams]:
    """Least-squares (T, alpha, omega, sigma) per variant, on ground-truth key points (train folds)."""
    f = np.asarray(features)
    return {v: calibrate_theta(f[:, 0], f[:, 1], f[:, 2], theta_gt_deg, variant=v, image_size=image_size)
            for v in VARIANTS}


def numerical_theta(features, params: ThetaParams, variant: str, image_size: int = 256) -> np.ndarray:
    f = np.asarray(features)
    return theta_numerical(f[:, 0], f[:, 1], f[:, 2], params, variant, image_size)


def direction_from_keypoints_theta(pred_px, theta_deg) -> np.ndarray:
    """V from phi of the key points and a theta estimate (how the paper's methods combine them)."""
    p = np.asarray(pred_px, float)
    return direction_from_angles(phi_from_keypoints(p[:, 0], p[:, 1]), np.asarray(theta_deg, float))


def summary(values) -> dict:
    """n, median, mean and (population) std of the finite values; None for each when empty."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0, "median": None, "mean": None, "std": None}
    return {"n": int(v.size), "median": float(np.median(v)), "mean": float(v.mean()), "std": float(v.std())}


def gain_pct(supervised, baseline):
    """How much lower (%) the supervised median epsilon is than the baseline's: positive when
    lower, negative when higher; None if either is unknown."""
    if supervised is None or not baseline:
        return None
    return 100.0 * (1.0 - supervised / baseline)


# The error-vs-confidence curve keeps the most confident 10 %, 20 %, ..., 100 % of the predictions.
CONFIDENCE_PERCENTS = tuple(range(10, 101, 10))


def auroc(scores, labels) -> dict:
    """Area under the ROC curve of ``scores`` for the 0/1 ``labels`` (1 = positive): the
    probability that a random positive scores above a random negative, ties counted one half
    (Mann-Whitney U / (n_pos n_neg), from average ranks). Non-finite scores are left out.
    Returns ``auroc`` (None with a ``reason`` when there are no positives or no negatives),
    ``n_positive`` and ``n_negative``."""
    s = np.asarray(scores, float).ravel()
    y = np.asarray(labels).ravel().astype(bool)
    keep = np.isfinite(s)
    s, y = s[keep], y[keep]
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    out = {"auroc": None, "n_positive": n_pos, "n_negative": n_neg, "reason": None}
    if n_pos == 0 or n_neg == 0:
        out["reason"] = (f"only one class ({n_pos} positive, {n_neg} negative): the AUROC needs both"
                         if n_pos + n_neg else "no scored predictions")
        return out
    _, inverse, counts = np.unique(s, return_inverse=True, return_counts=True)
    ends = np.cumsum(counts)
    ranks = ((ends - counts + 1 + ends) / 2.0)[inverse]  # 1-based ranks, ties get their average
    out["auroc"] = float((ranks[y].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))
    return out


def error_vs_confidence(errors, confidence, percents=CONFIDENCE_PERCENTS) -> list[dict]:
    """For each x in ``percents``: the ``n`` = ceil(x % of N) predictions of highest confidence
    and the median and mean of their errors. Ties in confidence keep the input order (a stable
    sort), so the curve is deterministic. Pairs with a non-finite error or confidence are left out."""
    e = np.asarray(errors, float).ravel()
    c = np.asarray(confidence, float).ravel()
    keep = np.isfinite(e) & np.isfinite(c)
    e, c = e[keep], c[keep]
    order = np.argsort(-c, kind="stable")
    out = []
    for x in percents:
        n = -(-int(x) * len(e) // 100)  # ceil in integers
        s = summary(e[order[:n]])
        out.append({"percent": int(x), "n": n, "median": s["median"], "mean": s["mean"]})
    return out
