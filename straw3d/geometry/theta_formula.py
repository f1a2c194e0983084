"""The paper's numerical out-of-plane angle theta from key points and contour (Sec. III-C).

Paper (Le Louedec & Cielniak), equation for theta:

    theta = alpha * sqrt(dhat_top)            if d_tt > T
    theta = omega * sqrt(dhat_tip) + sigma    otherwise

with T = 170 px (at 256 x 256), alpha = 54, omega = 50, sigma = 40 (degrees).

Read literally this *rises* with d-hat, while the paper's text says d-hat_top *falls* as theta
grows (a berry parallel to the image has its key points on the contour, d-hat = 1, theta = 0).
An arccos-like square-root model uses sqrt(1 - d-hat) instead. Both are implemented as named
variants with the same parameters, and :func:`calibrate_theta` fits (T, alpha, omega, sigma) to
ground truth. Measurement decided between them: on 8 synthetic berries, 2 berry-grouped folds,
96 views (run file benchmarks/results/runs/train-cpu-20261215T092049Z.json, BENCHMARKS.md) the
paper's parameters give a median orientation error of 28.2 deg with ``sqrt_complement`` and
37.7 deg with ``literal`` (detected key points of small models), and least squares puts
``sqrt_complement``'s alpha at 47.7 and 57.2 (the paper's 54) while ``literal`` fits alpha ~10
with a negative omega; the earlier 24-berry runs (benchmarks/results/train.md, no run file) said
the same. So ``sqrt_complement`` is the default (DEFAULT_VARIANT); ``literal`` stays for comparison.
Where we differ from the paper: T scales with the image size (T * size / 256), and theta is
clipped to [0, 90].
"""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np

VARIANTS = ("literal", "sqrt_complement")
DEFAULT_VARIANT = "sqrt_complement"
REFERENCE_SIZE_PX = 256


@dataclass(frozen=True)
class ThetaParams:
    T: float = 170.0  # px at REFERENCE_SIZE_PX
    alpha: float = 54.0
    omega: float = 50.0
    sigma: float = 40.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ThetaParams":
        unknown = set(d) - {"T", "alpha", "omega", "sigma"}
        if unknown:
            raise ValueError(f"unknown theta parameters {sorted(unknown)}")
        return cls(**{k: float(v) for k, v in d.items()})


PAPER_PARAMS = ThetaParams()


def _feature(dhat, variant: str) -> np.ndarray:
    dhat = np.clip(np.asarray(dhat, dtype=float), 0.0, 1.0)
    if variant == "literal":
        return np.sqrt(dhat)
    if variant == "sqrt_complement":
        return np.sqrt(1.0 - dhat)
    raise ValueError(f"unknown theta formula variant {variant!r}; expected one of {VARIANTS}")


def theta_numerical(dhat_top, dhat_tip, d_tt, params: ThetaParams = PAPER_PARAMS,
                    variant: str = DEFAULT_VARIANT, image_size: int = REFERENCE_SIZE_PX) -> np.ndarray:
    """theta in degrees from contour ratios (arrays broadcast). See the module docstring."""
    T = params.T * image_size / REFERENCE_SIZE_PX
    far = np.asarray(d_tt, dtype=float) > T
    theta = np.where(far, params.alpha * _feature(dhat_top, variant),
                     params.omega * _feature(dhat_tip, variant) + params.sigma)
    return np.clip(theta, 0.0, 90.0)


def calibrate_theta(dhat_top, dhat_tip, d_tt, theta_gt_deg, variant: str = DEFAULT_VARIANT,
                    image_size: int = REFERENCE_SIZE_PX, candidates_T=None) -> ThetaParams:
    """Least-squares fit of (T, alpha, omega, sigma) to ground-truth theta.

    For a fixed T both branches are linear in their parameters (alpha through the origin;
    omega, sigma an ordinary line), so they are solved in closed form and T is chosen from
    ``candidates_T`` (default: midpoints between the sorted d_tt values, in pixels at
    ``image_size``) by the total squared error. The returned T is at REFERENCE_SIZE_PX.
    """
    a = _feature(dhat_top, variant)
    b = _feature(dhat_tip, variant)
    dtt = np.asarray(d_tt, dtype=float)
    y = np.asarray(theta_gt_deg, dtype=float)
    if not (a.shape == b.shape == dtt.shape == y.shape) or y.size < 3:
        raise ValueError("calibrate_theta needs equally long arrays with at least 3 samples")
    if candidates_T is None:
        s = np.unique(dtt)
        candidates_T = np.concatenate([[s[0] - 1.0], (s[:-1] + s[1:]) / 2.0, [s[-1] + 1.0]])
    best = None
    for T in np.asarray(candidates_T, dtype=float):
        far = dtt > T
        sse, alpha, omega, sigma = 0.0, PAPER_PARAMS.alpha, PAPER_PARAMS.omega, PAPER_PARAMS.sigma
        if far.any():
            den = float(np.sum(a[far] ** 2))
            alpha = float(np.sum(a[far] * y[far]) / den) if den > 0 else 0.0
            sse += float(np.sum((alpha * a[far] - y[far]) ** 2))
        near = ~far
        if near.sum() >= 2 and np.ptp(b[near]) > 0:
            A = np.stack([b[near], np.ones(near.sum())], axis=1)
            (omega, sigma), *_ = np.linalg.lstsq(A, y[near], rcond=None)
            sse += float(np.sum((A @ np.array([omega, sigma]) - y[near]) ** 2))
        elif near.any():
            omega, sigma = 0.0, float(np.mean(y[near]))
            sse += float(np.sum((sigma - y[near]) ** 2))
        if best is None or sse < best[0]:
            best = (sse, T, alpha, float(omega), float(sigma))
    _, T, alpha, omega, sigma = best
    return ThetaParams(T=float(T * REFERENCE_SIZE_PX / image_size), alpha=alpha, omega=omega, sigma=sigma)
