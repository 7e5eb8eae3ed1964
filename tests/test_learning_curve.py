"""experiments/learning_curve.py: nested training shares, the same validation rows, baselines per size."""

import json

import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from learn.synthetic import write_synthetic_dataset


def test_the_slope_per_doubling_and_its_forecast(experiment):
    lc = experiment("learning_curve")
    assert lc.per_doubling([1000, 2000, 4000], [9.0, 8.5, 8.0]) == pytest.approx(-0.5)
    assert lc.forecast([1000, 2000, 4000], [9.0, 8.5, 8.0], 16000) == pytest.approx(7.0)
    assert lc.per_doubling([1000], [9.0]) != lc.per_doubling([1000], [9.0])  # NaN: one point has no slope


def test_a_curve_of_nested_shares_tables_every_model_and_refuses_mixed_rows(tmp_path, capsys, experiment):
    from learn.train import main as train_main

    lc = experiment("learning_curve")
    data = write_synthetic_dataset(tmp_path / "ds", piles=10, per_pile=10, seed=2, samples_per_shard=50)
    tiny = ["--data", str(data), "--epochs", "1", "--max-steps", "2", "--batch-size", "16"]
    ae = tmp_path / "ae"
    assert train_main(["autoencoder", "--out", str(ae), *tiny]) == 0
    runs = []
    for frac in ("0.5", "1"):
        run = tmp_path / f"est-{frac}"
        assert (
            train_main(["estimator", "--out", str(run), "--autoencoder", str(ae), *tiny, "--train-pile-fraction", frac])
            == 0
        )
        runs.append(run)
    out = tmp_path / "lc"
    assert lc.main([*map(str, runs[::-1]), "--forecast-rows", "1000", "--out", str(out)]) == 0
    rec = json.loads((out / "learning-curve.json").read_text())
    assert rec["rows"] == sorted(rec["rows"]) and rec["rows"][0] < rec["rows"][1]  # sorted by size
    assert rec["runs"] == [str(r) for r in runs]  # given largest first: each run beside its own figures
    assert set(rec["points"][0]) == {"learned", "linear", "gbm"}
    assert (out / "learning-curve.png").read_bytes()[:4] == b"\x89PNG"
    text = capsys.readouterr().out
    assert "| estimator | 30-60 g std |" in text and "fit's value at 1,000 rows" in text
    with pytest.raises(SystemExit):
        lc.main([str(runs[1]), str(runs[1]), "--out", str(out)])  # one run per size
    with pytest.raises(SystemExit):
        lc.main([str(runs[1]), "--forecast-rows", "0", "--out", str(out)])
