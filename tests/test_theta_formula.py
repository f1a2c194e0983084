"""The paper's numerical theta (both variants) and its least-squares calibration."""

import numpy as np
import pytest

from straw3d.geometry.theta_formula import (
    DEFAULT_VARIANT, PAPER_PARAMS, ThetaParams, calibrate_theta, theta_numerical,
)


def test_literal_variant_matches_the_paper_equation():
    # d_tt > T: theta = 54 sqrt(dhat_top); else theta = 50 sqrt(dhat_tip) + 40
    assert theta_numerical(0.25, 0.9, 200.0, variant="literal") == pytest.approx(54 * 0.5)
    assert theta_numerical(0.25, 0.16, 100.0, variant="literal") == pytest.approx(50 * 0.4 + 40)


def test_sqrt_complement_variant_falls_with_dhat():
    assert theta_numerical(1.0, 0.5, 200.0, variant="sqrt_complement") == pytest.approx(0.0)
    assert theta_numerical(0.75, 0.5, 200.0, variant="sqrt_complement") == pytest.approx(54 * 0.5)
    assert theta_numerical(0.9, 0.0, 50.0, variant="sqrt_complement") == pytest.approx(90.0)
    # The default, chosen by measurement (module docstring): parallel berry, d-hat = 1 -> theta = 0.
    assert DEFAULT_VARIANT == "sqrt_complement" and theta_numerical(1.0, 0.5, 200.0) == pytest.approx(0.0)


def test_threshold_scales_with_image_size_and_output_is_clipped():
    # at 128 px the threshold is 85 px: d_tt = 100 is "far"
    assert theta_numerical(0.25, 0.0, 100.0, variant="literal", image_size=128) == pytest.approx(27.0)
    assert theta_numerical(0.25, 0.0, 100.0, variant="literal", image_size=256) == pytest.approx(40.0)
    assert theta_numerical(0.0, 1.0, 10.0, params=ThetaParams(omega=80, sigma=40), variant="literal") == 90.0


def test_unknown_variant_is_rejected():
    with pytest.raises(ValueError, match="variant"):
        theta_numerical(0.5, 0.5, 100.0, variant="cosine")


@pytest.mark.parametrize("variant", ["literal", "sqrt_complement"])
def test_calibration_recovers_known_parameters(variant):
    rng = np.random.default_rng(3)
    true = ThetaParams(T=150.0, alpha=60.0, omega=45.0, sigma=35.0)
    n = 400
    dtt = rng.uniform(40, 240, n)
    dhat_top, dhat_tip = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    theta = theta_numerical(dhat_top, dhat_tip, dtt, true, variant) + rng.normal(0, 0.2, n)
    fit = calibrate_theta(dhat_top, dhat_tip, dtt, theta, variant)
    assert fit.alpha == pytest.approx(60.0, abs=0.3)
    assert fit.omega == pytest.approx(45.0, abs=0.5)
    assert fit.sigma == pytest.approx(35.0, abs=0.5)
    assert abs(fit.T - 150.0) < 2.0
    # and it fits better than the paper's parameters
    err_fit = np.abs(theta_numerical(dhat_top, dhat_tip, dtt, fit, variant) - theta)
    err_paper = np.abs(theta_numerical(dhat_top, dhat_tip, dtt, PAPER_PARAMS, variant) - theta)
    assert err_fit.mean() < err_paper.mean()


def test_params_dict_round_trip_and_validation():
    p = ThetaParams(T=100, alpha=1, omega=2, sigma=3)
    assert ThetaParams.from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match="unknown"):
        ThetaParams.from_dict({"beta": 1})
