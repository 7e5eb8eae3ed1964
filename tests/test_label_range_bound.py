"""experiments/label_range_bound.py: the semi-synthetic bound of MAE given the true label."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from learn.synthetic import write_synthetic_dataset


def test_a_shrunk_predictor_beats_the_exact_median_in_the_middle_range_once_labels_are_noisy(experiment):
    # The effect the script measures, on a world known in closed form: mu spans 0-90 g evenly. Given
    # the true label in 30-60 g, a predictor pulled halfway to 45 g errs less than the exact median
    # max(0, mu) once the spread is large, and more when it is small; overall the median always wins.
    b = experiment("label_range_bound")
    rng = np.random.default_rng(0)
    mu = rng.uniform(0.0, 90.0, 200_000)
    shrunk = 45.0 + 0.5 * (mu - 45.0)
    for scale, median_wins_middle in ((1.0, True), (12.0, False)):
        y = b.synthetic_labels(mu, np.ones_like(mu), scale, rng)
        med = b.range_metrics(y, np.maximum(mu, 0.0), np.full_like(mu, scale))
        shr = b.range_metrics(y, shrunk, np.full_like(mu, scale))
        assert med["overall"]["mae_g"] < shr["overall"]["mae_g"]
        assert (med["30-60"]["mae_g"] < shr["30-60"]["mae_g"]) == median_wins_middle, scale
        assert set(med) == {"overall", "10-30", "30-60", ">60"}


def test_crossover_and_equivalent_scale_interpolate_on_the_grid(experiment):
    b = experiment("label_range_bound")
    scales = (0.0, 0.5, 1.0)
    assert b.crossover(scales, [0.0, 4.0, 8.0], [5.0, 5.0, 6.0]) == pytest.approx(0.5 + 0.5 * 1 / 3)
    assert b.crossover(scales, [0.0, 1.0, 2.0], [5.0, 5.0, 6.0]) is None  # never reached on the grid
    assert b.crossover(scales, [6.0, 7.0, 8.0], [5.0, 5.0, 5.0]) == 0.0  # lost already without noise
    assert b.equivalent_scale(scales, [0.0, 4.0, 8.0], 6.0) == pytest.approx(0.75)
    assert b.equivalent_scale(scales, [0.0, 4.0, 8.0], 9.0) is None
    with pytest.raises(SystemExit, match="--noise-scales"):
        b.parse_scales("0,1,0.5")
    with pytest.raises(SystemExit, match="--noise-scales"):
        b.parse_scales("0,x")


def test_the_bound_runs_on_a_dataset_and_on_a_run_without_reading_a_test_pile(tmp_path, capsys, experiment):
    from learn.data import load_samples, test_pile_mask
    from learn.train import main as train_main

    b = experiment("label_range_bound")
    data = write_synthetic_dataset(tmp_path / "ds", piles=10, per_pile=12, seed=4, samples_per_shard=40)
    out = tmp_path / "bound"
    argv = ["--data", str(data), "--out", str(out), "--noise-scales", "0,1", "--reps", "2"]
    assert b.main(argv) == 0
    res = json.loads((out / "label-range-bound.json").read_text())
    assert (out / "label-range-bound.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert capsys.readouterr().out.rstrip().endswith(f"wrote {out}/label-range-bound.json, .md, .png")
    assert "| noise scale |" in (out / "label-range-bound.md").read_text()
    # without noise the Bayes predictor is the label itself: no error in any range
    for metrics in res["runs"]["0.0"]["bayes"]:
        assert all(m["mae_g"] == 0.0 for m in metrics.values())
    assert set(res["runs"]["1.0"]) == {"bayes", "constant", "linear", "gbm"}
    assert res["frozen_view"]["shards"] == len(list((data / "data").glob("shard-*.parquet")))
    # the same seed draws the same worlds; a rerun reads the frozen view, not the grown dataset
    first = sorted((data / "data").glob("shard-*.parquet"))[0]
    (data / "data" / "shard-999999.parquet").write_bytes(first.read_bytes())
    assert b.main(argv) == 0
    assert json.loads((out / "label-range-bound.json").read_text())["runs"] == res["runs"]
    # rows: none of a test pile
    s = load_samples(data, verbose=False)
    test_piles = set(np.unique(s.pile_index[test_pile_mask(s.pile_index, 0.2)]).tolist())
    used = set(res["train_piles"]) | set(res["val_piles"])
    assert test_piles and not used & test_piles and used | test_piles == set(s.pile_index.tolist())

    # the truth from a run: its own split, its real figures beside the baselines'
    tiny = ["--data", str(data), "--epochs", "1", "--max-steps", "2", "--batch-size", "16"]
    ae, est = tmp_path / "ae", tmp_path / "est"
    assert train_main(["autoencoder", "--out", str(ae), *tiny, "--test-fraction", "0.2"]) == 0
    assert train_main(["estimator", "--out", str(est), "--autoencoder", str(ae), *tiny]) == 0
    split = json.loads((est / "split.json").read_text())
    assert not set(split["train_piles"] + split["val_piles"]) & test_piles
    out2 = tmp_path / "bound-run"
    assert b.main(["--run", str(est), "--out", str(out2), "--noise-scales", "0,0.5", "--reps", "1"]) == 0
    res2 = json.loads((out2 / "label-range-bound.json").read_text())
    assert set(res2["real"]["metrics"]) == {"run", "constant", "linear", "gbm"}
    n_val = sum(int((s.pile_index == p).sum()) for p in split["val_piles"])
    assert res2["real"]["metrics"]["run"]["overall"]["n"] == n_val
    assert "est's split" in res2["rows"] and res2["val_piles"] == split["val_piles"]
    # an ensemble: its members' mixture is the truth
    from learn.ensemble import train_ensemble

    ens = tmp_path / "ens"
    assert train_ensemble(["--out", str(ens), "--members", "2", "--autoencoder", str(ae), *tiny]) == 0
    assert b.main(["--run", str(ens), "--out", str(tmp_path / "bound-ens"), "--noise-scales", "0", "--reps", "1"]) == 0
    res3 = json.loads((tmp_path / "bound-ens" / "label-range-bound.json").read_text())
    assert "(2 member(s))" in res3["truth"] and res3["val_piles"] == split["val_piles"]
    with pytest.raises(SystemExit, match="--data: a run is bounded on its own dataset"):
        b.main(["--run", str(est), "--data", str(out / "data"), "--out", str(out2)])


def test_bad_arguments_are_refused_by_name(tmp_path, experiment):
    b = experiment("label_range_bound")
    with pytest.raises(SystemExit, match="--data is required"):
        b.main(["--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="--reps"):
        b.main(["--data", str(tmp_path), "--out", str(tmp_path / "o"), "--reps", "0"])
    with pytest.raises(SystemExit, match="not a noodlesim dataset"):
        b.main(["--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")])
