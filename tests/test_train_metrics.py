"""The paper's error measures on hand-computed cases (straw3d/train/metrics.py).

Each test names, in its docstring, the wrong implementation (mutant) it was seen to reject.
"""

import math

import numpy as np
import pytest

from straw3d.train import metrics


def test_keypoint_error_is_the_euclidean_distance_in_pixels():
    """Mutants rejected: squared distance (25 instead of 5), L1 distance (7), top/tip swapped."""
    pred = [[[10.0, 10.0], [13.0, 14.0]], [[0.0, 0.0], [6.0, 8.0]]]
    gt = [[[10.0, 10.0], [10.0, 10.0]], [[5.0, 12.0], [0.0, 0.0]]]
    e = metrics.keypoint_errors(pred, gt)
    assert e.shape == (2, 2)
    # (0, 0) and a 3-4-5 triangle; a 5-12-13 triangle and a 6-8-10 one.
    assert e.tolist() == [[0.0, 5.0], [13.0, 10.0]]


def test_phi_error_wraps_around_at_180_degrees():
    """Tip straight below the top is phi = 180 (docs/conventions.md), so against a true -170 deg
    the error is 10 deg, not 350. Mutant rejected: |phi_pred - phi_gt| without the wrap."""
    top, tip_down = [100.0, 100.0], [100.0, 160.0]
    pred = np.array([[top, tip_down]] * 4)
    e = metrics.phi_errors(pred, [-170.0, 170.0, 0.0, 90.0])
    assert e == pytest.approx([10.0, 10.0, 180.0, 90.0], abs=1e-9)
    # The other side of the seam: tip a little left of straight down is phi = -(180 - 45) deg...
    pred = np.array([[[100.0, 100.0], [90.0, 110.0]]])  # d = (-10, +10): phi = atan2(-10, -10) = -135
    assert metrics.phi_errors(pred, [170.0]) == pytest.approx([55.0])  # -135 vs 170: 55 deg across +-180


def test_orientation_error_for_known_vector_pairs():
    """Mutants rejected: no normalisation (45 deg pair reads 0), radians instead of degrees,
    acos(|dot|) (opposite vectors read 0)."""
    pred = [[1, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 1], [1, math.sqrt(3), 0], [2, 0, 0]]
    gt = [[0, 1, 0], [1, 0, 0], [1, 0, 0], [0, 0, -1], [1, 0, 0], [0, 0, 3]]
    assert metrics.orientation_errors(pred, gt) == pytest.approx([90.0, 0.0, 45.0, 180.0, 60.0, 90.0], abs=1e-6)


def test_summary_is_median_mean_and_population_std_of_finite_values():
    """median 3, mean 22, std sqrt(7610 / 5) = 39.0128 (population, ddof 0). Mutants rejected:
    ddof 1 (43.62), mean reported as the median, NaN kept (median nan)."""
    s = metrics.summary([1, 2, 3, 4, 100, float("nan")])
    assert s["n"] == 5 and s["median"] == 3.0 and s["mean"] == 22.0
    assert s["std"] == pytest.approx(math.sqrt(7610 / 5))
    assert metrics.summary([]) == {"n": 0, "median": None, "mean": None, "std": None}


def test_phi_is_defined_below_90_degrees_only():
    """The theta = 90 views (stored as 90 or a hair under) are cut. Mutant rejected: a cut-off of
    theta <= 90 (keeps them)."""
    assert metrics.phi_defined([0.0, 81.8, 89.0, 89.99999, 90.0, 90.00001]).tolist() == [
        True, True, True, False, False, False]


def test_gain_sign():
    """Positive = the theta regressor's median is lower than the baseline's. Mutant rejected:
    100 * (supervised / baseline - 1) (the sign flipped)."""
    assert metrics.gain_pct(7.5, 10.0) == pytest.approx(25.0)
    assert metrics.gain_pct(12.0, 10.0) == pytest.approx(-20.0)
    assert metrics.gain_pct(None, 10.0) is None and metrics.gain_pct(5.0, None) is None


# ---- issue 16: visibility AUROC and error vs confidence ---------------------------------------
def test_auroc_counts_the_pairs_a_positive_wins():
    """Positives score {0.9, 0.8, 0.6}, negatives {0.7, 0.5, 0.4}: of the 9 (positive, negative)
    pairs the positive wins 3 + 3 + 2 = 8, so 8/9. Mutant rejected: the labels flipped (1/9)."""
    a = metrics.auroc([0.9, 0.8, 0.7, 0.6, 0.5, 0.4], [1, 1, 0, 1, 0, 0])
    assert a["auroc"] == pytest.approx(8 / 9) and (a["n_positive"], a["n_negative"]) == (3, 3)
    assert a["reason"] is None
    assert metrics.auroc([0.1, 0.2], [0, 1])["auroc"] == 1.0 and metrics.auroc([0.1, 0.2], [1, 0])["auroc"] == 0.0


def test_auroc_counts_a_tie_as_half_a_win():
    """Positives {0.5, 0.5}, negatives {0.5, 0.2}: each positive ties 0.5 (1/2) and beats 0.2 (1):
    (1.5 + 1.5) / 4 = 0.75; every score equal: 0.5. Mutants rejected: ties counted as losses (0.5)
    or as wins (1.0) -- e.g. ranks without averaging."""
    assert metrics.auroc([0.5, 0.5, 0.5, 0.2], [1, 0, 1, 0])["auroc"] == pytest.approx(0.75)
    assert metrics.auroc([0.3] * 5, [1, 0, 1, 0, 0])["auroc"] == pytest.approx(0.5)


def test_auroc_of_one_class_is_none_with_the_reason():
    """All seen (or all hidden): no pair to compare. NaN scores are left out before counting, so
    [nan, 0.4] against [0, 1] is one class too. Mutant rejected: a 0.5 (or a division by zero)."""
    a = metrics.auroc([0.2, 0.9, 0.4], [1, 1, 1])
    assert a["auroc"] is None and a["reason"] == "only one class (3 positive, 0 negative): the AUROC needs both"
    b = metrics.auroc([float("nan"), 0.4], [0, 1])
    assert b["auroc"] is None and (b["n_positive"], b["n_negative"]) == (1, 0)
    assert metrics.auroc([], [])["reason"] == "no scored predictions"


def test_error_of_the_most_confident_predictions():
    """Errors [5, 1, 3, 2, 4] with confidences [.1, .9, .5, .7, .3]: most confident first the
    errors are 1, 2, 3, 4, 5; x % keeps ceil(x % of 5): 10 and 20 % -> [1]; 30 and 40 % -> [1, 2]
    (median 1.5); 50 % -> 3 views (2); 70 % -> [1, 2, 3, 4] (2.5); 100 % -> all (3). Mutants rejected:
    the least confident first (10 % -> 5); floor instead of ceil (10 % -> no view)."""
    c = metrics.error_vs_confidence([5, 1, 3, 2, 4], [0.1, 0.9, 0.5, 0.7, 0.3])
    assert [p["percent"] for p in c] == list(range(10, 101, 10))
    assert [p["n"] for p in c] == [1, 1, 2, 2, 3, 3, 4, 4, 5, 5]
    assert [p["median"] for p in c] == [1.0, 1.0, 1.5, 1.5, 2.0, 2.0, 2.5, 2.5, 3.0, 3.0]
    assert c[-1]["mean"] == 3.0


def test_error_vs_confidence_breaks_ties_by_input_order():
    """Errors [1, 9, 5], confidences [.5, .5, .2]: the two tied at 0.5 keep their order, so 30 %
    (ceil 0.9 = 1 view) is [1]; 40 % (2 views) is [1, 9] -> 5. A NaN confidence is left out.
    Mutant rejected: descending order by reversing an ascending sort (30 % -> [9])."""
    c = metrics.error_vs_confidence([1, 9, 5, 7], [0.5, 0.5, 0.2, float("nan")], percents=(30, 40, 100))
    assert [(p["n"], p["median"]) for p in c] == [(1, 1.0), (2, 5.0), (3, 5.0)]


# ---- the calyx side (issue 22): what the paper's metrics compare for theta < 0 ----------------

def test_a_calyx_side_view_is_scored_against_its_folded_theta_and_direction():
    """Worked example (docs/conventions.md, "Folded theta"): a berry at phi 20, theta -30 (tip
    away from the camera). Its key point and contour distances are those of theta +30, which is
    what the numerical formula and the theta regressor predict (theta in [0, 90]); scored folded,
    a perfect theta_hat = 30 gives epsilon 0 and theta_hat = 25 gives 5, not the 60 and 55 of
    the unfolded ground truth. On theta >= 0 nothing changes. Mutants rejected: epsilon against
    the signed V_gt (60 instead of 0); |theta| not taken (phi_defined(-90) True)."""
    from straw3d.geometry.rotations import angular_error_deg, direction_from_angles

    v_gt = direction_from_angles(20.0, -30.0)
    assert v_gt[2] == pytest.approx(0.5)  # V_z = -sin(theta) > 0: the tip points away
    top, tip = np.array([100.0, 100.0]), np.array([100.0, 100.0]) + 40 * np.array([np.sin(np.radians(20)),
                                                                                   -np.cos(np.radians(20))])
    pred = metrics.direction_from_keypoints_theta(np.array([[top, tip]] * 2), [30.0, 25.0])
    assert angular_error_deg(pred, v_gt) == pytest.approx([60.0, 55.0], abs=1e-9)  # unfolded
    assert metrics.orientation_errors(pred, [v_gt, v_gt]) == pytest.approx([0.0, 5.0], abs=1e-9)
    assert metrics.paper_theta([-30.0, 0.0, 45.0, -90.0]).tolist() == [30.0, 0.0, 45.0, 90.0]
    tip_side = direction_from_angles(20.0, 30.0)
    assert metrics.orientation_errors(pred, [tip_side, tip_side]) == pytest.approx([0.0, 5.0], abs=1e-9)
    assert metrics.phi_defined([-89.0, -90.0, -89.99999]).tolist() == [True, False, False]


def _pose_sample(key, phi, theta):
    from straw3d.dataset.sample import Sample
    from straw3d.geometry.rotations import direction_from_angles

    mask = np.zeros((32, 32), np.uint8)
    mask[8:24, 10:22] = 255
    meta = {"berry_id": key.split("__")[0], "view_index": int(key.split("__")[1]),
            "keypoints": {"top": [16.0, 9.0, 1], "tip": [16.0, 23.0, 1]},
            "angles_deg": {"phi": phi, "theta": theta, "yaw": 0.0},
            "direction_cam": direction_from_angles(phi, theta).tolist()}
    return Sample(key, np.zeros((32, 32, 3), np.uint8), mask, meta)


def test_evaluation_and_training_targets_use_the_folded_theta(monkeypatch):
    """The evaluation's ground truth (its per-view ``theta_gt``, the calibration's theta) and the
    training targets of the theta regressor and the baseline are the folded ones; ``V_gt`` keeps
    its sign. Mutants rejected: the signed theta in ``_load_test`` (theta_gt -30), the theta
    regressor taught the signed theta (loss (60 deg)^2 for a perfect folded prediction), the
    baseline taught the signed direction."""
    import torch

    from straw3d.train import evaluate, trainer
    from straw3d.train.presets import model_config

    samples = [_pose_sample("b__000", 180.0, -30.0), _pose_sample("b__001", 180.0, 30.0)]
    monkeypatch.setattr(evaluate, "iter_samples", lambda *a, **k: iter(samples))
    test = evaluate._load_test("unused", ["b"])
    assert test["theta"].tolist() == [30.0, 30.0] and test["V"][0, 2] > 0
    assert evaluate._calibration_features("unused", ["b"])[1].tolist() == [30.0, 30.0]
    folded = metrics.direction_from_keypoints_theta(test["kp"], [30.0, 30.0])
    rows = evaluate._rows(test, 0, test["kp"], np.zeros((2, 2)), {"m": np.array([30.0, 30.0])}, {"m": folded})
    assert [r["theta_gt"] for r in rows] == [30.0, 30.0] and rows[0]["V_gt"][2] > 0
    # V_gt comes back from the sample as float32: 4.5e-7 deg from the float64 folded direction here, under
    # every OpenBLAS kernel (float32 rounding of a unit vector: up to 2.8e-6 deg), far under the 60 deg mutant.
    assert [r["epsilon"]["m"] for r in rows] == pytest.approx([0.0, 0.0], abs=1e-3)

    batch = {"angles": torch.tensor([[180.0, -30.0], [180.0, 30.0]]), "image": torch.zeros(2, 3, 8, 8),
             "direction": torch.from_numpy(test["V"]).float(), "keypoints": torch.zeros(2, 2, 2),
             "image_size": torch.full((2,), 8.0)}
    theta_model = lambda image, kp: torch.full((2,), np.radians(30.0))  # noqa: E731
    assert trainer.step_loss("theta", theta_model, batch, model_config("theta", "paper", {"keypoint_jitter_px": 0.0}), None).item() < 1e-12
    baseline = lambda image: torch.from_numpy(folded).float()  # noqa: E731
    assert trainer.step_loss("baseline", baseline, batch, model_config("baseline"), None).item() < 1e-12
