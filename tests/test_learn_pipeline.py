"""learn.checkpoint, learn.train, learn.evaluate, learn.runs end to end on tiny synthetic datasets, and one
training step on a real `noodlesim generate` output."""

import csv
import json
import math
import pickle
import shutil

import numpy as np
import pytest
import torch

torch.set_num_threads(1)

from learn import checkpoint
from learn.config import EstimatorConfig
from learn.data import load_samples
from learn.evaluate import main as evaluate_main
from learn.models import Estimator
from learn.runs import WeightModel, load_estimator
from learn.synthetic import write_synthetic_dataset
from learn.train import main as train_main


def test_checkpoint_round_trip_bit_exact(tmp_path):
    torch.manual_seed(0)
    est = Estimator(EstimatorConfig(d_model=32, n_heads=2, ff_dim=64, n_layers=1))
    opt = torch.optim.AdamW(est.parameters(), lr=1e-3)
    m, s = est(torch.randn(4, 1024), torch.tensor([[50.0, 0.01]] * 4))
    (m.sum() + s.sum()).backward()
    opt.step()
    path = checkpoint.save(tmp_path / "c.safetensors", est, opt, {"epoch": 3, "step": 7}, {"kind": "x"})
    assert (tmp_path / "c.json").is_file() and json.loads((tmp_path / "c.json").read_text()) == {"kind": "x"}
    est2 = Estimator(EstimatorConfig(d_model=32, n_heads=2, ff_dim=64, n_layers=1))
    opt2 = torch.optim.AdamW(est2.parameters(), lr=0.5)
    info = checkpoint.load(path, est2, opt2)
    assert info["meta"] == {"epoch": 3, "step": 7} and info["config"] == {"kind": "x"}
    for (k, a), (_, b) in zip(est.state_dict().items(), est2.state_dict().items()):
        assert a.dtype == b.dtype and torch.equal(a, b), k
    s1, s2 = opt.state_dict(), opt2.state_dict()
    assert s1["param_groups"] == s2["param_groups"]
    for pid in s1["state"]:
        for key in s1["state"][pid]:
            assert torch.equal(torch.as_tensor(s1["state"][pid][key]), torch.as_tensor(s2["state"][pid][key]))


def test_checkpoint_load_refuses_pickle(tmp_path):
    bad = tmp_path / "evil.safetensors"
    bad.write_bytes(pickle.dumps({"x": 1}))
    from safetensors import SafetensorError

    with pytest.raises(SafetensorError):  # safetensors only: a pickle is not even parsed
        checkpoint.load(bad, None)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("learn")
    data = write_synthetic_dataset(root / "ds", piles=5, per_pile=16, seed=2, samples_per_shard=32)
    ae, est = root / "ae", root / "est"
    assert (
        train_main(
            [
                "autoencoder",
                "--data",
                str(data),
                "--out",
                str(ae),
                "--epochs",
                "1",
                "--batch-size",
                "16",
                "--val-fraction",
                "0.4",
            ]
        )
        == 0
    )
    assert (
        train_main(
            [
                "estimator",
                "--data",
                str(data),
                "--autoencoder",
                str(ae),
                "--out",
                str(est),
                "--epochs",
                "2",
                "--batch-size",
                "16",
            ]
        )
        == 0
    )
    return data, ae, est


def test_train_writes_run_and_resumes(runs, capsys):
    data, ae, est = runs
    for run in (ae, est):
        for name in (
            "config.json",
            "split.json",
            "last.safetensors",
            "last.json",
            "best.safetensors",
            "log.csv",
            "steps.csv",
            "curve.png",
        ):
            assert (run / name).is_file(), (run, name)
    assert (ae / "recon.png").is_file() and (est / "codes.safetensors").is_file()
    ae_split = json.loads((ae / "split.json").read_text())
    est_split = json.loads((est / "split.json").read_text())
    assert set(est_split["train_piles"]).isdisjoint(est_split["val_piles"])
    assert est_split == ae_split  # the estimator takes the autoencoder's split by default
    # refuses to overwrite, resumes to more epochs
    assert train_main(["estimator", "--data", str(data), "--autoencoder", str(ae), "--out", str(est)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert train_main(["estimator", "--data", str(data), "--out", str(est), "--resume", "--epochs", "3"]) == 0
    rows = list(csv.DictReader((est / "log.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    assert int(rows[-1]["step"]) > int(rows[1]["step"])
    cfg = json.loads((est / "config.json").read_text())
    assert cfg["train"]["epochs"] == 3 and cfg["kind"] == "estimator" and not cfg["end_to_end"]


def test_a_cache_of_codes_cut_short_is_made_again(runs, tmp_path, capsys):
    from safetensors.torch import load_file

    data, _, est = runs
    copy = tmp_path / "est"
    shutil.copytree(est, copy)
    cache = copy / "codes.safetensors"
    good = {k: v.clone() for k, v in load_file(str(cache)).items()}  # not the file's pages: it is cut next
    cache.write_bytes(cache.read_bytes()[:1000])  # a kill in the middle of writing it
    epochs = len(list(csv.DictReader((copy / "log.csv").open())))
    assert (
        train_main(["estimator", "--data", str(data), "--out", str(copy), "--resume", "--epochs", str(epochs + 1)]) == 0
    )
    assert "cannot be read" in capsys.readouterr().out
    again = load_file(str(cache))
    assert torch.equal(again["codes"], good["codes"]) and torch.equal(again["sample_index"], good["sample_index"])
    assert not list(copy.glob("*.tmp*"))  # written atomically, nothing left beside it


def test_a_cached_evaluation_is_reused_only_for_the_same_models(runs, tmp_path, monkeypatch):
    import learn.evaluate as ev

    data, _, est = runs
    copy = tmp_path / "est"
    shutil.copytree(est, copy)
    shutil.rmtree(copy / "eval-val", ignore_errors=True)
    calls: list = []
    real = ev.evaluate

    def counted(*a, **k):
        calls.append(a[0])
        return real(*a, **k)

    monkeypatch.setattr(ev, "evaluate", counted)
    first = ev.evaluate_cached(copy, data, "val")
    assert ev.evaluate_cached(copy, data, "val") == first and len(calls) == 1  # reused
    assert first["models_sha256"] == ev.models_fingerprint(ev.learned_run(copy))
    # other weights at the best checkpoint (as a run trained on would have): evaluated again
    from safetensors import safe_open
    from safetensors.torch import save_file

    best = copy / "best.safetensors"
    with safe_open(str(best), "pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k).clone() for k in f.keys()}
    name = next(k for k, v in tensors.items() if v.is_floating_point())
    tensors[name] += 1e-3
    save_file(tensors, str(best), metadata=meta)
    assert ev.models_fingerprint(ev.learned_run(copy)) != first["models_sha256"]
    ev.evaluate_cached(copy, data, "val")
    assert len(calls) == 2
    (copy / "eval-val" / "metrics.json").write_text('{"data": ')  # cut short (before it was atomic)
    ev.evaluate_cached(copy, data, "val")
    assert len(calls) == 3 and json.loads((copy / "eval-val" / "metrics.json").read_text())["split"] == "val"


def test_autoencoder_resumes_to_more_epochs(runs, tmp_path):
    data, ae, _ = runs
    copy = tmp_path / "ae"
    shutil.copytree(ae, copy)
    assert train_main(["autoencoder", "--data", str(data), "--out", str(copy), "--resume", "--epochs", "2"]) == 0
    rows = list(csv.DictReader((copy / "log.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    cfg = json.loads((copy / "config.json").read_text())
    assert cfg["split_piles"]["val"] == json.loads((copy / "split.json").read_text())["val_piles"]
    # a run of a config without split piles (written before they were stored) resumes from split.json
    del cfg["split_piles"]
    (copy / "config.json").write_text(json.dumps(cfg))
    assert train_main(["autoencoder", "--data", str(data), "--out", str(copy), "--resume", "--epochs", "3"]) == 0
    assert [int(r["epoch"]) for r in csv.DictReader((copy / "log.csv").open())] == [1, 2, 3]


def test_resume_refuses_a_dataset_with_another_split(runs, tmp_path, capsys):
    data, ae, est = runs
    # one pile: the runs validate on two, so neither the seeded split (autoencoder) nor the saved
    # validation piles (estimator, which lets piles added since go to training) can be kept
    other = write_synthetic_dataset(tmp_path / "other", piles=1, per_pile=8, seed=5, samples_per_shard=8)
    for kind, run in (("autoencoder", ae), ("estimator", est)):
        copy = tmp_path / kind
        shutil.copytree(run, copy)
        assert train_main([kind, "--data", str(other), "--out", str(copy), "--resume", "--epochs", "9"]) == 2
        assert "split by pile differs" in capsys.readouterr().err
        assert len(list(csv.DictReader((copy / "log.csv").open()))) == len(
            list(csv.DictReader((run / "log.csv").open()))
        )


def test_bad_arguments_exit_2(runs, tmp_path, capsys):
    data, ae, _ = runs
    assert train_main(["autoencoder", "--data", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert train_main(["autoencoder", "--data", str(data), "--out", str(tmp_path / "r2"), "--lr", "-1"]) == 2
    assert "train.lr" in capsys.readouterr().err
    assert train_main(["estimator", "--data", str(data), "--out", str(tmp_path / "r3")]) == 2


def test_an_estimator_trains_on_the_beta_nll_and_the_autoencoder_refuses_it(runs, tmp_path, capsys):
    data, ae, _ = runs
    run = tmp_path / "beta"
    base = ["estimator", "--data", str(data), "--autoencoder", str(ae), "--batch-size", "16", "--epochs", "1"]
    assert train_main([*base, "--out", str(run), "--nll-beta", "0.5"]) == 0
    assert json.loads((run / "config.json").read_text())["train"]["nll_beta"] == 0.5
    steps = list(csv.DictReader((run / "steps.csv").open()))
    # the loss it descends is the weighted one; the plain NLL of each batch is logged beside it
    assert steps and all(float(r["nll"]) != float(r["loss"]) for r in steps)
    log = list(csv.DictReader((run / "log.csv").open()))
    assert math.isfinite(float(log[-1]["val_loss"]))  # validation (the checkpoint choice) is the plain NLL
    assert train_main([*base, "--out", str(tmp_path / "wide"), "--nll-beta", "2"]) == 2
    assert "train.nll_beta" in capsys.readouterr().err
    assert train_main(["autoencoder", "--data", str(data), "--out", str(tmp_path / "ae"), "--nll-beta", "0.5"]) == 2
    err = capsys.readouterr().err
    assert "train.nll_beta" in err and "only the estimator" in err
    assert not (tmp_path / "ae" / "last.safetensors").exists()


def test_a_cosine_schedule_decays_the_learning_rate_to_zero_at_the_last_step(runs, tmp_path):
    from noodlesim.config import ConfigError

    from learn.config import TrainConfig

    cos = TrainConfig(lr=1e-3, lr_schedule="cosine")
    assert [cos.lr_at(s, 10) for s in (0, 5, 10, 12)] == pytest.approx([1e-3, 5e-4, 0.0, 0.0])
    assert TrainConfig(lr=1e-3).lr_at(7, 10) == 1e-3  # constant: the default, and every older run's
    older = {k: v for k, v in cos.to_dict().items() if k != "lr_schedule"}  # a run saved before the field
    assert TrainConfig.from_dict(older).lr_schedule == "constant"
    with pytest.raises(ConfigError, match="train.lr_schedule"):
        TrainConfig(lr_schedule="step")  # type: ignore[arg-type]  # deliberately outside the Literal
    data, ae, _ = runs
    run = tmp_path / "cos"
    base = ["estimator", "--data", str(data), "--autoencoder", str(ae), "--batch-size", "16", "--epochs", "3"]
    assert train_main([*base, "--out", str(run), "--lr-schedule", "cosine", "--lr", "1e-3"]) == 0
    log = list(csv.DictReader((run / "log.csv").open()))
    steps = [int(r["step"]) for r in log]
    total = steps[-1]
    # each epoch's row holds the rate of its last step; the last step of the run trains at ~0
    assert [float(r["lr"]) for r in log] == pytest.approx([cos.lr_at(s - 1, total) for s in steps])
    assert float(log[0]["lr"]) > float(log[1]["lr"]) > float(log[2]["lr"]) >= 0
    assert json.loads((run / "config.json").read_text())["train"]["lr_schedule"] == "cosine"


def test_evaluate_and_weight_model(runs, tmp_path):
    data, ae, est = runs
    out = tmp_path / "eval"
    assert evaluate_main(["--run", str(est), "--data", str(data), "--out", str(out)]) == 0
    res = json.loads((out / "metrics.json").read_text())
    assert set(res["metrics"]) == {"learned", "constant", "linear", "gbm"}
    for m in res["metrics"].values():
        assert np.isfinite([m["nll"], m["mae_g"], m["rmse_g"], m["bias_g"]]).all()
        assert 0 <= m["coverage_68"] <= m["coverage_95"] <= 1
    assert res["verdict"]
    for ranges in res["by_label_range"].values():  # every held-out row in exactly one label range
        assert sum(r["n"] for r in ranges.values()) == res["n_test"]
    learned = res["by_label_range"]["learned"]
    n_err = sum(r["n"] * r["mae_g"] for r in learned.values() if r["n"])
    assert n_err / res["n_test"] == pytest.approx(res["metrics"]["learned"]["mae_g"], rel=1e-6)
    for name, rs in res["by_predicted_range"].items():  # every row in one predicted range too
        assert sum(r["n"] for r in rs.values()) == res["n_test"]
        cov = list(res["coverage_curve"][name].values())
        assert cov == sorted(cov) and 0 <= cov[0] and cov[-1] <= 1
        assert cov[-1] == pytest.approx(res["metrics"][name]["coverage_95"])
    assert (out / "scatter.png").is_file() and (out / "predictions.csv").is_file()
    assert (out / "calibration.png").stat().st_size > 10_000
    split = json.loads((est / "split.json").read_text())
    with (out / "predictions.csv").open() as f:
        assert {int(r["pile_index"]) for r in csv.DictReader(f)} == set(split["val_piles"])

    wm = WeightModel.from_run(est)
    s = load_samples(data, verbose=False)
    acts = np.array([[30.0, 0.0025], [55.0, 0.01], [80.0, 0.02]])
    mean, std = wm.predict(s.rgb[0], s.depth_m[0], acts)
    assert mean.shape == std.shape == (3,) and np.all(std > 0)
    e, a = load_estimator(est)
    with torch.no_grad():
        code = wm.encode(s.rgb[0], s.depth_m[0])
        m2, _ = e(code.expand(3, -1), torch.tensor(acts, dtype=torch.float32))
    np.testing.assert_allclose(mean, m2.numpy(), rtol=1e-5, atol=1e-5)


def test_bias_by_predicted_mean_and_the_coverage_curve_on_known_predictions():
    from learn.evaluate import by_label_range, by_predicted_range, coverage_curve

    rng = np.random.default_rng(0)
    true = rng.uniform(0.0, 90.0, 20_000)
    std = np.full_like(true, 3.0)
    # Regression to the mean: heavy grasps are predicted light. Given the label, the heaviest range is
    # biased low; given the prediction, a calibrated-in-the-mean predictor is unbiased everywhere.
    mean = 0.8 * true + 6.0 + rng.normal(0.0, 3.0, true.shape)
    heavy = by_label_range(true, mean, std)[">60"]
    assert heavy["bias_g"] < -5.0
    # A predictor whose mean is 5 g too high above 60 g predicted: its picks there would lift 5 g less.
    shifted = true + rng.normal(0.0, 3.0, true.shape)
    shifted = np.where(shifted > 60.0, shifted + 5.0, shifted)
    rows = by_predicted_range(true, shifted, std)
    assert sum(r["n"] for r in rows.values()) == len(true)
    assert rows[">60"]["bias_g"] == pytest.approx(rows[">60"]["mean_pred_g"] - rows[">60"]["mean_true_g"])
    assert rows[">60"]["bias_g"] > 4.0 and abs(rows["10-30"]["bias_g"]) < 0.3
    # The coverage curve of a Gaussian with the right std is the diagonal; twice the std covers more.
    noisy = true + rng.normal(0.0, 3.0, true.shape)
    cov = coverage_curve(true, noisy, std)
    assert [cov[k] for k in ("0.5", "0.9")] == pytest.approx([0.5, 0.9], abs=0.02)
    assert all(coverage_curve(true, noisy, 2 * std)[k] > v for k, v in cov.items())


def test_out_of_fold_baselines_never_see_their_own_pile_and_need_two_piles():
    from learn.evaluate import baseline_regressor, out_of_fold

    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(6), 40)
    x = (groups + rng.uniform(-0.2, 0.2, groups.shape))[:, None]
    # Neighbouring piles alternate between 0 and 50 g: fitted on every pile, boosting learns each one;
    # out of fold, a pile is predicted from its neighbours, which say the opposite.
    y = 50.0 * (groups % 2)
    oof = out_of_fold("gbm", x, y, groups)
    fitted = baseline_regressor("gbm").fit(x, y).predict(x)
    assert oof is not None and oof.shape == y.shape
    assert np.abs(fitted - y).mean() < 2.0 and np.abs(oof - y).mean() > 20.0
    assert out_of_fold("linear", x, y, np.zeros(len(y), dtype=int)) is None
    with pytest.raises(ValueError, match="'linear', 'gbm'"):
        baseline_regressor("forest")


def test_the_gbm_baseline_boosts_its_200_rounds_on_every_row_however_many():
    """scikit-learn stops boosting early above 10,000 rows by default (a tenth held out): the 20k
    dataset's baseline would be weaker than the smaller datasets'. It runs its 200 rounds on every row."""
    from learn.evaluate import baseline_regressor

    rng = np.random.default_rng(0)
    x = rng.uniform(size=(10_500, 2))
    y = 40.0 * x[:, 0] + rng.normal(0.0, 5.0, len(x))  # noise: a held-out tenth would stop it early
    model = baseline_regressor("gbm").fit(x, y)
    assert model.n_iter_ == 200


def test_a_calibrated_run_is_fitted_on_validation_piles_and_loads_and_evaluates_like_a_run(runs, tmp_path, capsys):
    from learn.calibrate import CalibratedModel, read
    from learn.calibrate import main as calibrate_main
    from learn.runs import load_weight_model

    data, _, est = runs
    cal_dir = tmp_path / "est-cal"
    assert calibrate_main(["--run", str(est), "--data", str(data), "--out", str(cal_dir)]) == 0
    base, cal, rec = read(cal_dir)
    split = json.loads((est / "split.json").read_text())
    assert base.resolve() == est.resolve() and rec["fitted_on"]["piles"] == sorted(split["val_piles"])
    assert set(rec["crossfit"]) >= {"uncalibrated", "calibrated"} and "cross-fit" in capsys.readouterr().out

    model = load_weight_model(cal_dir)
    assert isinstance(model, CalibratedModel)
    s = load_samples(data, verbose=False)
    acts = np.array([[30.0, 0.0025], [55.0, 0.01], [80.0, 0.02]], dtype=np.float32)
    code = model.encode(s.rgb[0], s.depth_m[0])
    raw_mean, raw_std = WeightModel.from_run(est).score(code, acts)
    mean, std = model.score(code, acts)
    np.testing.assert_allclose(mean, cal.mean(raw_mean), rtol=1e-6)
    np.testing.assert_allclose(std, cal.std_scale * raw_std, rtol=1e-6)

    out = tmp_path / "eval-cal"
    assert evaluate_main(["--run", str(cal_dir), "--data", str(data), "--out", str(out)]) == 0
    res = json.loads((out / "metrics.json").read_text())
    assert res["calibration"]["scored_on_its_fit_rows"] is True  # --split val: the rows it was fitted on
    assert "in-sample" in capsys.readouterr().out

    assert calibrate_main(["--run", str(cal_dir), "--data", str(data), "--out", str(tmp_path / "x")]) == 2
    assert "already calibrated" in capsys.readouterr().err
    other = write_synthetic_dataset(tmp_path / "other", piles=2, per_pile=8, seed=5, samples_per_shard=8)
    assert calibrate_main(["--run", str(est), "--data", str(other), "--out", str(tmp_path / "y")]) == 2
    assert "not the run's dataset" in capsys.readouterr().err
    (cal_dir / "calibration.json").write_text("{not json")
    assert evaluate_main(["--run", str(cal_dir), "--data", str(data), "--out", str(out)]) == 2
    assert "calibration.json is not readable" in capsys.readouterr().err


def test_noodlesim_loads_an_estimator_run_through_the_default_loader(runs):
    from noodlesim.estimator import load_weight_estimator

    data, _, est = runs
    wm = load_weight_estimator(est)
    assert isinstance(wm, WeightModel)
    s = load_samples(data, verbose=False)
    acts = np.array([[30.0, 0.0025], [80.0, 0.02]])
    np.testing.assert_array_equal(
        wm.predict(s.rgb[0], s.depth_m[0], acts), WeightModel.from_run(est).predict(s.rgb[0], s.depth_m[0], acts)
    )


def test_end_to_end_estimator_trains(runs, tmp_path):
    data, ae, _ = runs
    run = tmp_path / "e2e"
    assert (
        train_main(
            [
                "estimator",
                "--data",
                str(data),
                "--autoencoder",
                str(ae),
                "--out",
                str(run),
                "--end-to-end",
                "--epochs",
                "1",
                "--batch-size",
                "16",
                "--max-steps",
                "2",
            ]
        )
        == 0
    )
    assert json.loads((run / "config.json").read_text())["end_to_end"]
    wm = WeightModel.from_run(run)
    mean, std = wm.predict(np.zeros((50, 50, 3), np.uint8), np.full((50, 50), 0.45, np.float32), [[50.0, 0.01]])
    assert std[0] > 0 and np.isfinite(mean[0])


def test_resume_continues_exactly(runs, tmp_path):
    """1 epoch + resume for 1 more gives the same weights as 2 epochs straight (seeded order, AdamW
    state and dropout RNG restored)."""
    from safetensors.torch import load_file

    data, ae, _ = runs
    base = ["estimator", "--data", str(data), "--autoencoder", str(ae), "--batch-size", "16"]
    assert train_main([*base, "--out", str(tmp_path / "a"), "--epochs", "2"]) == 0
    assert train_main([*base, "--out", str(tmp_path / "b"), "--epochs", "1"]) == 0
    assert (
        train_main(["estimator", "--data", str(data), "--out", str(tmp_path / "b"), "--resume", "--epochs", "2"]) == 0
    )
    a = load_file(str(tmp_path / "a" / "last.safetensors"))
    b = load_file(str(tmp_path / "b" / "last.safetensors"))
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_estimator_keeps_the_autoencoder_split_when_the_dataset_grew(tmp_path):
    """Generation still running: piles that appeared after the autoencoder ran go to the estimator's
    training piles; its validation piles stay the autoencoder's."""
    full = write_synthetic_dataset(tmp_path / "full", piles=7, per_pile=8, seed=3, samples_per_shard=8)
    early = tmp_path / "early"
    shutil.copytree(full, early)
    shards = sorted((early / "data").glob("*.parquet"))
    for shard in shards[4:]:  # one shard per pile: the early copy has piles 0-3
        shard.unlink()
    ae, est = tmp_path / "ae", tmp_path / "est"
    assert (
        train_main(
            [
                "autoencoder",
                "--data",
                str(early),
                "--out",
                str(ae),
                "--epochs",
                "1",
                "--batch-size",
                "8",
                "--max-steps",
                "1",
                "--val-fraction",
                "0.5",
            ]
        )
        == 0
    )
    assert (
        train_main(
            [
                "estimator",
                "--data",
                str(full),
                "--autoencoder",
                str(ae),
                "--out",
                str(est),
                "--epochs",
                "1",
                "--batch-size",
                "8",
                "--max-steps",
                "1",
            ]
        )
        == 0
    )
    ae_split = json.loads((ae / "split.json").read_text())
    est_split = json.loads((est / "split.json").read_text())
    assert est_split["val_piles"] == ae_split["val_piles"]
    assert set(est_split["train_piles"]) == set(ae_split["train_piles"]) | {4, 5, 6}
    # resuming on the same (or a still larger) dataset keeps that split
    assert (
        train_main(
            [
                "estimator",
                "--data",
                str(full),
                "--autoencoder",
                str(ae),
                "--out",
                str(est),
                "--epochs",
                "2",
                "--batch-size",
                "8",
                "--max-steps",
                "2",
                "--resume",
            ]
        )
        == 0
    )


def test_the_train_command_line_is_made_from_the_jobs():
    import dataclasses

    from noodlesim.config import ConfigError

    from learn.config import AUTOENCODER_TRAIN, ESTIMATOR_TRAIN, AutoencoderJob, EstimatorJob, TrainConfig
    from learn.train import build_parser, job_from_args

    ap, flags = build_parser()
    job = job_from_args(vars(ap.parse_args(["estimator", "--data", "d", "--out", "o", "--seed", "4", "--use-xy"])))
    assert job == EstimatorJob(
        data="d",
        out="o",
        use_xy=True,
        train=dataclasses.replace(ESTIMATOR_TRAIN, seed=4),
        train_set=frozenset({"seed"}),
    )
    assert job_from_args(vars(ap.parse_args(["autoencoder", "--data", "d", "--out", "o"]))) == AutoencoderJob("d", "o")
    assert AutoencoderJob("d", "o").train == AUTOENCODER_TRAIN
    for f in dataclasses.fields(TrainConfig):
        assert flags[f"train.{f.name}"] == "--" + f.name.replace("_", "-")
    with pytest.raises(ConfigError, match="preset"):
        EstimatorJob(data="d", out="o", preset="huge")  # type: ignore[arg-type]  # deliberately outside the Literal
    with pytest.raises(ConfigError, match="train_set"):
        AutoencoderJob("d", "o", train_set=frozenset({"colour"}))


def test_learn_trains_one_step_on_a_real_generate_output(tmp_path):
    """The contract end to end: `noodlesim generate` (4 samples on one pile of 12 strips) writes SampleRows,
    learn reads them (crops decoded by noodlesim.sample, action ranges from the dataset's info.json) and
    trains one step of the end-to-end estimator (encoder and estimator)."""
    from noodlesim.cli import main as noodlesim_main
    from noodlesim.dataset.generate import config_from_info, read_info

    from click.testing import CliRunner

    data = tmp_path / "ds"
    args = ["generate", "--samples", "4", "--strips", "12", "--samples-per-pile", "4", "--samples-per-shard", "2"]
    res = CliRunner().invoke(
        noodlesim_main, [*args, "--seed", "7", "--workers", "1", "--no-progress", "--out", str(data)]
    )
    assert res.exit_code == 0, res.output
    s = load_samples(data, verbose=False)
    assert s.report["rows"] == 4 and s.report["shards"] == 2 and len(s) >= 1
    assert s.rgb.shape == (len(s), 50, 50, 3) and 0.3 < float(np.median(s.depth_m)) <= 0.5
    run = tmp_path / "e2e"
    one_step = ["--end-to-end", "--epochs", "1", "--batch-size", "2", "--max-steps", "1", "--val-fraction", "0"]
    assert train_main(["estimator", "--data", str(data), "--out", str(run), *one_step]) == 0
    steps = list(csv.DictReader((run / "steps.csv").open()))
    assert len(steps) == 1 and np.isfinite(float(steps[0]["loss"])), steps
    space = config_from_info(read_info(data)).episode.action_space
    model = json.loads((run / "config.json").read_text())["model"]
    assert (model["width_min_mm"], model["depth_max_m"]) == (space.width_min_mm, space.depth_max_m)


def _lower_pile(depth_m: np.ndarray, shift_m: float = 0.05) -> np.ndarray:
    """The same crop 5 cm further from the camera: same normalised depth, other depth statistics."""
    return (depth_m.astype(np.float64) + shift_m).astype(np.float32)


@pytest.mark.parametrize("mode", ["frozen", "end-to-end"])
def test_estimator_with_depth_token_trains_resumes_and_predicts(runs, tmp_path, mode):
    from learn.models import depth_stats_tensor, estimator_input
    from learn.normalize import N_DEPTH_STATS, normalize_depth, rgb_to_float

    data, ae, est = runs
    run = tmp_path / "est"
    extra = ["--end-to-end", "--augment", "flips"] if mode == "end-to-end" else []
    base = ["estimator", "--data", str(data), "--out", str(run), "--batch-size", "16"]
    assert (
        train_main([*base, "--autoencoder", str(ae), "--depth-token", "--epochs", "1", "--max-steps", "2", *extra]) == 0
    )
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["model"]["depth_token"] is True and cfg["end_to_end"] == (mode == "end-to-end")
    assert train_main([*base, "--epochs", "2", "--max-steps", "3", "--resume"]) == 0  # keeps the saved model
    assert int(list(csv.DictReader((run / "log.csv").open()))[-1]["step"]) == 3

    e, a = load_estimator(run)
    s = load_samples(data, verbose=False)
    tr = np.isin(s.pile_index, json.loads((run / "split.json").read_text())["train_piles"])
    stats = depth_stats_tensor(s.depth_m[tr])
    torch.testing.assert_close(e.stats_mean, stats.mean(0))  # the training samples' statistics, then fixed
    torch.testing.assert_close(e.stats_std, stats.std(0) + 1e-6)
    wm = WeightModel.from_run(run)
    acts = np.array([[30.0, 0.0025], [55.0, 0.01], [80.0, 0.02]])
    code = wm.encode(s.rgb[0], s.depth_m[0])
    assert code.shape == (1, 1024 + N_DEPTH_STATS)
    mean, std = wm.predict(s.rgb[0], s.depth_m[0], acts)
    assert mean.shape == std.shape == (3,) and np.all(std > 0) and np.isfinite(mean).all()
    with torch.no_grad():
        r = torch.from_numpy(rgb_to_float(s.rgb[:1]))
        d = torch.from_numpy(normalize_depth(s.depth_m[:1]))
        x = estimator_input(a, r, d, depth_stats_tensor(s.depth_m[:1]))
        m2, _ = e(x.expand(3, -1), torch.tensor(acts, dtype=torch.float32))
    np.testing.assert_allclose(mean, m2.numpy(), rtol=1e-5, atol=1e-5)
    # the absolute pile height reaches the prediction through the token (the normalised crop drops it)
    np.testing.assert_allclose(normalize_depth(_lower_pile(s.depth_m[0])), normalize_depth(s.depth_m[0]), atol=1e-5)
    lower, _ = wm.predict(s.rgb[0], _lower_pile(s.depth_m[0]), acts)
    assert np.abs(lower - mean).min() > 1e-4
    out = tmp_path / "eval"
    assert evaluate_main(["--run", str(run), "--data", str(data), "--out", str(out)]) == 0
    assert np.isfinite(json.loads((out / "metrics.json").read_text())["metrics"]["learned"]["mae_g"])


def test_an_estimator_without_the_depth_token_ignores_the_pile_height(runs):
    data, _, est = runs
    assert json.loads((est / "config.json").read_text())["model"]["depth_token"] is False
    wm = WeightModel.from_run(est)
    s = load_samples(data, verbose=False)
    assert wm.encode(s.rgb[0], s.depth_m[0]).shape == (1, 1024)
    acts = np.array([[30.0, 0.0025], [80.0, 0.02]])
    mean, _ = wm.predict(s.rgb[0], s.depth_m[0], acts)
    lower, _ = wm.predict(s.rgb[0], _lower_pile(s.depth_m[0]), acts)
    np.testing.assert_allclose(lower, mean, rtol=1e-4, atol=1e-4)


def test_an_ensemble_passes_the_depth_token_to_its_members(runs, tmp_path):
    from learn.ensemble import EnsembleModel, train_ensemble

    data, ae, _ = runs
    ens = tmp_path / "ens"
    args = ["--data", str(data), "--autoencoder", str(ae), "--epochs", "1", "--batch-size", "16", "--max-steps", "1"]
    assert train_ensemble(["--out", str(ens), "--members", "2", *args, "--depth-token"]) == 0
    for k in range(2):
        assert json.loads((ens / f"member-{k}" / "config.json").read_text())["model"]["depth_token"] is True
    model = EnsembleModel.from_dir(ens)
    s = load_samples(data, verbose=False)
    codes = model.encode(s.rgb[:2], s.depth_m[:2])
    assert all(c.shape == (2, 1031) for c in codes.codes)
    means, stds = model.score_members(codes[0:1], np.array([[40.0, 0.01], [70.0, 0.015]]))
    assert means.shape == stds.shape == (2, 2) and np.isfinite(means).all() and (stds > 0).all()


def test_test_piles_are_held_out_of_training_and_validation_and_evaluated_apart(tmp_path, capsys):
    """--test-fraction: its piles are in neither the autoencoder's nor the estimator's training or
    validation piles (the estimator inherits the autoencoder's share); learn.evaluate --split test
    reports on exactly them; --split test of a run without test piles is refused by name."""
    data = write_synthetic_dataset(tmp_path / "ds", piles=12, per_pile=6, seed=4, samples_per_shard=24)
    ae, est = tmp_path / "ae", tmp_path / "est"
    common = ["--data", str(data), "--epochs", "1", "--batch-size", "16", "--max-steps", "1"]
    assert (
        train_main(["autoencoder", *common, "--out", str(ae), "--test-fraction", "0.3", "--val-fraction", "0.2"]) == 0
    )
    assert train_main(["estimator", *common, "--autoencoder", str(ae), "--out", str(est)]) == 0
    from learn.data import test_pile_mask

    s = load_samples(data, verbose=False)
    expected = sorted(int(p) for p in np.unique(s.pile_index[test_pile_mask(s.pile_index, 0.3)]))
    assert expected  # the synthetic dataset has test piles at this share
    for run in (ae, est):
        split = json.loads((run / "split.json").read_text())
        assert split["test_piles"] == expected and split["test_fraction"] == 0.3
        assert set(expected).isdisjoint(split["train_piles"]) and set(expected).isdisjoint(split["val_piles"])
    out = tmp_path / "eval-test"
    assert evaluate_main(["--run", str(est), "--data", str(data), "--out", str(out), "--split", "test"]) == 0
    res = json.loads((out / "metrics.json").read_text())
    assert res["split"] == "test" and res["n_test"] == int(np.isin(s.pile_index, expected).sum())
    with (out / "predictions.csv").open() as f:
        assert {int(r["pile_index"]) for r in csv.DictReader(f)} == set(expected)
    plain = tmp_path / "est-plain"
    assert train_main(["estimator", *common, "--end-to-end", "--out", str(plain)]) == 0
    capsys.readouterr()
    assert evaluate_main(["--run", str(plain), "--data", str(data), "--split", "test"]) == 2
    assert "--split test" in capsys.readouterr().err


def test_evaluate_scores_an_ensemble_by_its_mixture(runs, tmp_path):
    """learn.evaluate on an ensemble directory: the learned row is the members' equal-weight mixture
    (mean of means; variance = mean variance + variance of means), on the members' shared split."""
    from learn.ensemble import member_runs, train_ensemble
    from learn.evaluate import predict_mixture

    data, ae, _ = runs
    ens = tmp_path / "ens"
    args = ["--data", str(data), "--autoencoder", str(ae), "--epochs", "1", "--batch-size", "16", "--max-steps", "2"]
    assert train_ensemble(["--out", str(ens), "--members", "2", *args]) == 0
    out = tmp_path / "eval"
    assert evaluate_main(["--run", str(ens), "--data", str(data), "--out", str(out)]) == 0
    res = json.loads((out / "metrics.json").read_text())
    assert res["members"] == 2
    s = load_samples(data, verbose=False)
    split = json.loads((ens / "member-0" / "split.json").read_text())
    held = s.subset(np.flatnonzero(np.isin(s.pile_index, split["val_piles"])))
    members = [load_estimator(m) for m in member_runs(ens)]
    mean, std = predict_mixture(members, held)
    from learn.evaluate import predict_learned

    (m0, s0), (m1, s1) = (predict_learned(e, a, held) for e, a in members)
    np.testing.assert_allclose(mean, (m0 + m1) / 2, rtol=1e-6)
    np.testing.assert_allclose(std**2, (s0**2 + s1**2) / 2 + ((m0 - m1) / 2) ** 2, rtol=1e-5)
    assert res["metrics"]["learned"]["mae_g"] == pytest.approx(float(np.abs(mean - held.labels).mean()), rel=1e-6)


def test_an_ensemble_stops_when_its_dataset_grew_between_members(runs, tmp_path, monkeypatch, capsys):
    """A dataset still generating gives a later member more training piles: learn.ensemble says so and
    exits 2 after that member, instead of leaving members that evaluate refuses as one model."""
    import learn.train
    from learn.ensemble import train_ensemble

    data, ae, _ = runs
    ds = tmp_path / "ds"
    shutil.copytree(data, ds)
    bigger = write_synthetic_dataset(tmp_path / "big", piles=12, per_pile=16, seed=2, samples_per_shard=32)
    real = learn.train.main
    calls = []

    def grow_after_the_first_member(argv):
        code = real(argv)
        calls.append(argv)
        if len(calls) == 1:  # new shards (piles 6-11) land while member-0 is done
            for p in sorted((bigger / "data").glob("*.parquet")):
                if not (ds / "data" / p.name).exists():
                    shutil.copy2(p, ds / "data" / p.name)
        return code

    monkeypatch.setattr(learn.train, "main", grow_after_the_first_member)
    args = ["--data", str(ds), "--autoencoder", str(ae), "--epochs", "1", "--batch-size", "16", "--max-steps", "1"]
    assert train_ensemble(["--out", str(tmp_path / "ens"), "--members", "3", *args]) == 2
    err = capsys.readouterr().err
    assert "member-1 was trained on another split than" in err and "did the dataset change" in err
    assert len(calls) == 2  # member-2 was not trained


def test_a_study_folder_moved_whole_still_finds_its_dataset_and_autoencoder(runs, tmp_path):
    from noodlesim.bench.config import run_scene
    from noodlesim.io import linked_path

    from learn.calibrate import calibrate

    data, ae, est = runs
    root = data.parent
    assert data.parent == ae.parent == est.parent
    moved = tmp_path / "elsewhere" / "study"
    shutil.copytree(root, moved)
    away = root.with_name(root.name + "-away")
    root.rename(away)  # the absolute paths the runs were trained with are gone
    try:
        cfg = json.loads((moved / "est" / "config.json").read_text())
        assert cfg["data_from_run"] == "../ds" and cfg["autoencoder_run_from_run"] == "../ae"
        assert cfg["data"] == str(data.resolve())  # the absolute path stays, for a run moved alone
        assert linked_path(moved / "est", cfg, "autoencoder_run") == moved / "ae"
        est_model, ae_model = load_estimator(moved / "est")
        assert sum(p.numel() for p in ae_model.parameters()) > 0
        assert run_scene(moved / "est") is not None  # noodlesim's reading of the same link
        calibrate(moved / "est", moved / "ds", tmp_path / "cal")  # not refused as another dataset
        assert (tmp_path / "cal" / "calibration.json").is_file()
        assert (
            evaluate_main(["--run", str(moved / "est"), "--data", str(moved / "ds"), "--out", str(tmp_path / "ev")])
            == 0
        )
    finally:
        away.rename(root)
    # moved alone, a run falls back to the absolute paths it was trained with
    alone = tmp_path / "alone"
    shutil.copytree(est, alone)
    assert linked_path(alone, json.loads((alone / "config.json").read_text()), "autoencoder_run") == ae.resolve()


def _relabelled_crops(data, out, crop_side_m: float):
    """A copy of ``data`` whose info.json says its crops cover ``crop_side_m`` (a learn.recrop view's
    record, without cutting: the geometry checks read only the record)."""
    shutil.copytree(data, out)
    info = json.loads((out / "meta" / "info.json").read_text())
    info.setdefault("camera", {}).update(crop_px=50, crop_side_m=crop_side_m)
    (out / "meta" / "info.json").write_text(json.dumps(info))
    return out


def test_a_run_records_its_crop_geometry_and_refuses_data_of_another(runs, tmp_path, capsys):
    from learn.evaluate import evaluate
    from learn.runs import RunError

    data, ae, est = runs
    assert json.loads((est / "config.json").read_text())["crop"] == {"crop_px": 50, "crop_side_m": 0.1}
    wide = _relabelled_crops(data, tmp_path / "wide", 0.150)
    # an autoencoder of 100 mm crops cannot feed an estimator of 150 mm ones
    args = ["estimator", "--data", str(wide), "--autoencoder", str(ae), "--out", str(tmp_path / "e"), "--epochs", "1"]
    assert train_main(args) == 2
    assert "its crops are 50 px over 150 mm, the autoencoder run" in capsys.readouterr().err
    # trained on the wide view end to end, it says so, and the policy's loader carries it
    run = tmp_path / "e2e-wide"
    one = ["--end-to-end", "--epochs", "1", "--batch-size", "16", "--max-steps", "1"]
    assert train_main(["estimator", "--data", str(wide), "--out", str(run), *one]) == 0
    assert json.loads((run / "config.json").read_text())["crop"] == {"crop_px": 50, "crop_side_m": 0.15}
    wm = WeightModel.from_run(run)
    assert (wm.crop_px, wm.crop_side_m) == (50, 0.15)
    assert (WeightModel.from_run(est).crop_side_m) == 0.1
    # scored on crops of another geometry: refused, naming both
    with pytest.raises(RunError, match="its crops are 50 px over 100 mm, the run was trained on 50 px over 150 mm"):
        evaluate(run, data, tmp_path / "ev")
    # a resume on the other geometry is refused too
    assert train_main(["estimator", "--data", str(data), "--out", str(run), *one, "--resume"]) == 2
    assert "the run being resumed was trained on 50 px over 150 mm" in capsys.readouterr().err


def test_an_ensemble_of_members_with_different_crops_is_refused(runs, tmp_path):
    from learn.ensemble import EnsembleModel

    data, _, est = runs
    wide = _relabelled_crops(data, tmp_path / "wide", 0.150)
    run = tmp_path / "e2e-wide"
    one = ["--end-to-end", "--epochs", "1", "--batch-size", "16", "--max-steps", "1"]
    assert train_main(["estimator", "--data", str(wide), "--out", str(run), *one]) == 0
    same = EnsembleModel([WeightModel.from_run(est), WeightModel.from_run(est)])
    assert (same.crop_px, same.crop_side_m) == (50, 0.1)
    with pytest.raises(ValueError, match="different crop geometries"):
        EnsembleModel([WeightModel.from_run(est), WeightModel.from_run(run)])


def test_an_estimator_run_refuses_a_wrong_autoencoder_or_augment_before_it_makes_its_folder(runs, tmp_path, capsys):
    data, ae, est = runs
    base = ["estimator", "--data", str(data), "--epochs", "1"]
    out = tmp_path / "r"
    assert train_main([*base, "--autoencoder", str(tmp_path / "typo"), "--out", str(out)]) == 2
    assert f"error: --autoencoder: {tmp_path / 'typo' / 'config.json'} not found" in capsys.readouterr().err
    assert train_main([*base, "--autoencoder", str(est), "--out", str(out), "--preset", "fast"]) == 2
    assert f"--autoencoder: {est} is a 'estimator' run, not an autoencoder run" in capsys.readouterr().err
    assert train_main([*base, "--autoencoder", str(ae), "--out", str(out), "--augment", "flips"]) == 2
    err = capsys.readouterr().err
    assert "--augment" in err and "needs --end-to-end" in err
    args = [*base, "--end-to-end", "--use-xy", "--augment", "dihedral", "--out", str(out)]
    assert train_main(args) == 2 and "use flips with --use-xy" in capsys.readouterr().err
    assert not out.exists()  # refused before any folder, split or code was written


def test_a_calibration_of_a_run_without_validation_rows_names_the_cause(runs, tmp_path):
    from learn.calibrate import CalibrationError, calibrate

    data, ae, est = runs
    root = tmp_path / "study"
    shutil.copytree(data.parent, root)
    split = json.loads((root / "est" / "split.json").read_text())
    (root / "est" / "split.json").write_text(json.dumps({**split, "val_piles": []}))  # as --val-fraction 0
    with pytest.raises(CalibrationError, match="holds out no validation rows.*--val-fraction 0"):
        calibrate(root / "est", root / "ds", tmp_path / "cal")
    assert not (tmp_path / "cal" / "calibration.json").exists()


def test_a_checkpoint_of_another_config_and_a_crop_of_another_size_are_named_errors(runs, tmp_path):
    from learn.checkpoint import CheckpointError
    from learn.runs import RunError

    _, _, est = runs
    path = est / "best.safetensors"
    other = Estimator(EstimatorConfig(d_model=16, n_heads=2, ff_dim=32, n_layers=1))
    with pytest.raises(CheckpointError, match=f"{path}: not a checkpoint of this Estimator config"):
        checkpoint.load(path, other)
    model = WeightModel.from_run(est)
    rgb, depth = np.zeros((50, 50, 3), np.uint8), np.full((50, 50), 0.5)
    assert model.encode(rgb, depth).shape[0] == 1
    with pytest.raises(RunError, match=r"rgb: .* H = W = 50 .*got \(1, 40, 40, 3\)"):
        model.encode(rgb[:40, :40], depth[:40, :40])
    with pytest.raises(RunError, match=r"depth_m: shape \(2, 50, 50\) does not match rgb's \(1, 50, 50\)"):
        model.encode(rgb[None], np.stack([depth, depth]))


def test_the_synthetic_dataset_cli_names_a_bad_count_and_an_occupied_out(tmp_path, capsys):
    from learn.synthetic import main as synthetic_main

    with pytest.raises(SystemExit):
        synthetic_main([str(tmp_path / "s"), "--piles", "0"])
    assert "--piles: an integer >= 1, got 0" in capsys.readouterr().err
    assert synthetic_main([str(tmp_path / "s"), "--piles", "1", "--per-pile", "2"]) == 0
    assert synthetic_main([str(tmp_path / "s"), "--piles", "1", "--per-pile", "2"]) == 2
    assert "error: out: " in capsys.readouterr().err


def test_a_run_without_its_split_and_a_calibration_without_its_base_are_named_errors(runs, tmp_path, capsys):
    from learn.calibrate import CalibrationError, read
    from learn.calibrate import main as calibrate_main

    data, ae, est = runs
    root = tmp_path / "study"
    shutil.copytree(data.parent, root)
    (root / "est" / "split.json").unlink()  # a run cut short before it wrote its split
    assert evaluate_main(["--run", str(root / "est"), "--data", str(root / "ds"), "--out", str(tmp_path / "ev")]) == 2
    assert f"--run: {root / 'est' / 'split.json'} missing or unreadable" in capsys.readouterr().err
    (root / "ae" / "split.json").unlink()
    args = ["estimator", "--data", str(root / "ds"), "--autoencoder", str(root / "ae"), "--out", str(tmp_path / "e")]
    assert train_main(args) == 2
    assert f"--autoencoder: {root / 'ae' / 'split.json'} missing or unreadable" in capsys.readouterr().err
    cal = tmp_path / "cal"
    cal.mkdir()
    (cal / "calibration.json").write_text(
        json.dumps({"kind": "calibrated", "knots_pred_g": [0, 1], "knots_true_g": [0, 1], "std_scale": 1.0})
    )
    with pytest.raises(CalibrationError, match="is not readable \\(KeyError: 'base'\\)"):
        read(cal)
    with pytest.raises(SystemExit):
        calibrate_main(["--run", str(est), "--data", str(data), "--out", str(tmp_path / "c2"), "--seed", "-1"])
    assert "--seed: an integer >= 0, got -1" in capsys.readouterr().err
