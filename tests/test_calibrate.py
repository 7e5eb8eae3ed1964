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
    # a predictor unbiased given its prediction (the label is the prediction plus noise) with the right
    # std gains nothing from a curve fitted on other piles
    rng = np.random.default_rng(1)
    good = rng.uniform(0.0, 90.0, len(y))
    c = crossfit(good + rng.normal(0.0, 2.0, len(y)), good[None], np.full(len(y), 2.0)[None], piles)
    assert c["calibrated"]["nll"] > c["uncalibrated"]["nll"] - 0.005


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


def _bench(root, seed, policy="robust", run="RUN", n_piles=12, bias_g=4.0):
    """A noodlesim bench directory as far as calibrate reads it: config.json and trials.csv of chosen
    grasps that lift ``bias_g`` more than predicted above 40 g."""
    import json

    import pandas as pd

    rng = np.random.default_rng(seed)
    root.mkdir(parents=True)
    (root / "config.json").write_text(json.dumps({"policy": policy, "run": str(run), "seed": seed}))
    rows = []
    for k in range(n_piles):
        for t in range(10, 90, 10):
            pred = t + rng.normal(0.0, 1.0)
            rows.append(
                {
                    "target_g": t,
                    "trial": k,
                    "predicted_mean_g": pred,
                    "predicted_std_g": 3.0,
                    "lifted_mass_g": pred + (bias_g if t > 40 else 0.0) + rng.normal(0.0, 3.0),
                    "flagged": False,
                }
            )
    rows[0]["flagged"], rows[0]["lifted_mass_g"] = True, float("nan")  # flagged trials are left out
    pd.DataFrame(rows).to_csv(root / "trials.csv", index=False)
    return root


def test_a_calibration_from_closed_loop_trials_corrects_where_the_policy_picks(tmp_path):
    from learn.calibrate import calibrate_from_trials, read

    run = tmp_path / "ens"
    run.mkdir()
    bench = _bench(tmp_path / "bench-robust", seed=1, run=run)
    rec = calibrate_from_trials([bench], tmp_path / "ens-cal")
    assert rec["fitted_on"]["bench_seeds"] == [1] and rec["fitted_on"]["rows"] == 12 * 8 - 1
    assert rec["fitted_on"]["piles"] == 12 and rec["helps_on_crossfit"]
    base, cal, _ = read(tmp_path / "ens-cal")
    assert base.resolve() == run.resolve()
    assert cal.mean(np.array([70.0]))[0] == pytest.approx(74.0, abs=1.5)
    assert cal.mean(np.array([20.0]))[0] == pytest.approx(20.0, abs=1.5)


def test_a_calibration_from_trials_moves_the_members_with_the_pool_it_was_fitted_on(tmp_path):
    """Trials record the pooled prediction only, so a trial calibration is fitted and cross-fitted on
    (pooled mean, pooled std): applied to an ensemble, its mixture is exactly (f(pooled), std_scale *
    pooled std), and the members keep their order and their spread (scaled)."""
    from learn.calibrate import calibrate_from_trials, read
    from learn.ensemble import mixture

    run = tmp_path / "ens"
    run.mkdir()
    calibrate_from_trials([_bench(tmp_path / "bench-robust", seed=1, run=run)], tmp_path / "ens-cal")
    _, cal, rec = read(tmp_path / "ens-cal")
    assert rec["level"] == cal.level == "mixture" and cal.std_scale != 1.0
    rng = np.random.default_rng(3)
    means = rng.uniform(20.0, 80.0, 50)[None] + np.array([[-4.0], [-1.0], [0.0], [2.0], [3.0]])
    stds = np.full((5, 50), 3.0)
    pooled_mean, pooled_std = mixture(means, stds)
    m, s = cal.members(means, stds)
    cal_mean, cal_std = mixture(m, s)
    np.testing.assert_allclose(cal_mean, cal.mean(pooled_mean))
    np.testing.assert_allclose(cal_std, cal.std_scale * pooled_std)
    assert np.all(np.diff(m, axis=0) > 0)
    # a calibration fitted on the members (validation piles) applies f to each member, as before
    members_cal = Calibration(cal.knots_pred_g, cal.knots_true_g, cal.std_scale)
    np.testing.assert_allclose(members_cal.members(means, stds)[0], cal.mean(means))
    with pytest.raises(CalibrationError, match="level"):
        Calibration((1.0, 2.0), (1.0, 2.0), 1.0, "pool")  # type: ignore[arg-type]


def test_a_bench_folder_moved_with_its_run_calibrates_the_run_at_its_new_path(tmp_path):
    """A bench config's run_from_run (relative to the bench folder) wins over its stored path where it exists."""
    import json

    from learn.calibrate import calibrate_from_trials, read

    run = tmp_path / "ens"
    run.mkdir()
    bench = _bench(tmp_path / "bench-robust", seed=1, run=tmp_path / "gone" / "ens")
    cfg = json.loads((bench / "config.json").read_text())
    (bench / "config.json").write_text(json.dumps({**cfg, "run_from_run": "../ens"}))
    calibrate_from_trials([bench], tmp_path / "ens-cal")
    base, _, _ = read(tmp_path / "ens-cal")
    assert base.resolve() == run.resolve()


def test_trials_of_another_policy_or_of_two_runs_are_refused(tmp_path):
    from learn.calibrate import calibrate_from_trials

    portion = _bench(tmp_path / "bench-portion", seed=1, policy="portion")
    with pytest.raises(CalibrationError, match="'portion' benchmark"):
        calibrate_from_trials([portion], tmp_path / "o1")
    a, b = _bench(tmp_path / "a", 1, run="RUN-A"), _bench(tmp_path / "b", 1, run="RUN-B")
    with pytest.raises(CalibrationError, match="different runs"):
        calibrate_from_trials([a, b], tmp_path / "o2")
    with pytest.raises(CalibrationError, match="not a finished noodlesim bench"):
        calibrate_from_trials([tmp_path / "nowhere"], tmp_path / "o3")


def test_the_benchmark_refuses_a_run_calibrated_on_its_own_piles(tmp_path):
    from noodlesim.bench import BenchConfig, BenchError, run_bench

    from learn.calibrate import calibrate_from_trials

    run = tmp_path / "ens"
    run.mkdir()
    calibrate_from_trials([_bench(tmp_path / "tuning", seed=1, run=run)], tmp_path / "ens-cal")
    cfg = BenchConfig(policy="robust", run=str(tmp_path / "ens-cal"), seed=1, trials=1, targets_g=(20,))
    with pytest.raises(BenchError, match="--seed 1: the run .* was calibrated on trials of these very piles"):
        run_bench(tmp_path / "out", cfg)
    assert not (tmp_path / "out").exists()  # refused before anything is written


@pytest.mark.parametrize(
    "argv", [["--out", "o"], ["--run", "r", "--out", "o"], ["--run", "r", "--data", "d", "--trials", "b", "--out", "o"]]
)
def test_the_command_line_takes_validation_piles_or_trials_not_both(argv, capsys):
    from learn.calibrate import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and "either --run and --data" in capsys.readouterr().err
