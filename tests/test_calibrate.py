"""learn.calibrate on known predictions: the curve, the std factor, the cross-fit, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from learn.calibrate import Calibration, CalibrationError, crossfit, fit
from learn.evaluate import by_predicted_range


def _biased(n=4000, seed=0):
    """Labels 0-90 g; a predictor 6 g light above 50 g true, whose std is 0.7x its real error."""
    rng = np.random.default_rng(seed)
    y = rng.uniform(0.0, 90.0, n)
    mean = y + rng.normal(0.0, 2.0, n) - np.where(y > 50.0, 6.0, 0.0)
    return y, mean, np.full(n, 1.4), rng.integers(0, 40, n)


def test_the_fitted_curve_removes_the_bias_given_the_prediction_and_scales_the_std():
    y, mean, std, _ = _biased()
    assert by_predicted_range(y, mean, std)[">60"]["bias_g"] < -5.0
    cal = fit(y, mean[None], std[None])
    m, s = cal.members(mean[None], std[None])
    fixed = by_predicted_range(y, m[0], s[0])
    assert all(abs(r["bias_g"]) < 1.0 for r in fixed.values() if r["n"])
    assert np.all(np.diff(cal.knots_pred_g) > 0) and np.all(np.diff(cal.knots_true_g) >= 0)
    assert 1.2 < cal.std_scale < 2.0  # the residual after the curve is ~2 g against a std of 1.4 g


def test_beyond_its_knots_the_curve_moves_by_the_end_offset_and_keeps_the_order():
    cal = Calibration((10.0, 50.0), (12.0, 60.0), 1.0)
    assert cal.mean(np.array([0.0, 30.0, 70.0, 90.0])).tolist() == pytest.approx([2.0, 36.0, 80.0, 100.0])


def test_the_cross_fit_scores_rows_the_curve_was_not_fitted_on():
    y, mean, std, piles = _biased()
    c = crossfit(y, mean[None], std[None], piles)
    assert c["rows"] == len(y) and c["piles"] == 40
    assert c["calibrated"]["mae_g"] < c["uncalibrated"]["mae_g"] and c["calibrated"]["nll"] < c["uncalibrated"]["nll"]
    # an unbiased predictor with the right std gains nothing from a curve fitted on other piles
    rng = np.random.default_rng(1)
    good = y + rng.normal(0.0, 2.0, len(y))
    c = crossfit(y, good[None], np.full(len(y), 2.0)[None], piles)
    assert c["calibrated"]["nll"] > c["uncalibrated"]["nll"] - 0.01


def test_an_ensemble_keeps_its_members_disagreement():
    y, mean, std, _ = _biased()
    members = np.stack([mean - 3.0, mean + 3.0])
    cal = fit(y, members, np.stack([std, std]))
    m, _ = cal.members(members, np.stack([std, std]))
    assert np.median(m[1] - m[0]) > 4.0  # the curve's slope is about 1: 6 g apart stays about 6 g


@pytest.mark.parametrize(
    "args, field",
    [
        (((1.0, 1.0), (0.0, 1.0), 1.0), "knots"),
        (((1.0, 2.0), (2.0, 1.0), 1.0), "knots"),
        (((1.0,), (1.0, 2.0), 1.0), "knots"),
        (((1.0, 2.0), (1.0, 2.0), 0.0), "std_scale"),
        (((1.0, 2.0), (1.0, float("nan")), 1.0), "knots"),
    ],
)
def test_a_bad_calibration_is_refused_naming_the_field(args, field):
    with pytest.raises(CalibrationError, match=field):
        Calibration(*args)


def test_too_few_rows_or_piles_are_refused():
    y, mean, std, piles = _biased(n=8)
    with pytest.raises(CalibrationError, match="rows"):
        fit(y, mean[None], std[None])
    y, mean, std, _ = _biased(n=100)
    with pytest.raises(CalibrationError, match="piles"):
        crossfit(y, mean[None], std[None], np.zeros(100, dtype=int))
