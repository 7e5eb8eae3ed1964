"""experiments/tta_study.py: test-time augmentation over the crop's flips and turns."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from learn.synthetic import write_synthetic_dataset


def test_the_groups_hold_distinct_variants_the_identity_first(experiment):
    t = experiment("tta_study")
    assert [len(t.group(m)) for m in t.MODES] == [1, 4, 8]
    assert all(t.group(m)[0] == (False, False, 0) for m in t.MODES)
    assert len(set(t.group("dihedral"))) == 8
    with pytest.raises(ValueError, match="mode: one of"):
        t.group("turns")


def test_a_variant_maps_crops_and_actions_as_training_does(tmp_path, experiment):
    from learn.data import load_samples

    t = experiment("tta_study")
    data = write_synthetic_dataset(tmp_path / "ds", piles=2, per_pile=4, seed=1, samples_per_shard=8)
    s = load_samples(data, verbose=False)
    same = t.variant_samples(s, False, False, 0)
    assert np.array_equal(same.rgb, s.rgb) and np.array_equal(same.actions, s.actions)
    lr = t.variant_samples(s, True, False, 0)
    assert np.array_equal(lr.rgb, s.rgb[:, :, ::-1]) and np.array_equal(lr.depth_m, s.depth_m[:, :, ::-1])
    assert np.allclose(lr.actions[:, 2], -s.actions[:, 2])
    assert np.allclose(lr.actions[:, [0, 1, 3]], s.actions[:, [0, 1, 3]])
    turned = t.variant_samples(s, False, False, 1)
    assert np.array_equal(turned.depth_m, np.rot90(s.depth_m, 1, (1, 2))) and np.array_equal(turned.actions, s.actions)
    assert s.rgb.dtype == lr.rgb.dtype and s.depth_m.dtype == lr.depth_m.dtype


def test_the_study_scores_a_run_as_evaluate_does_and_mixes_its_variants(tmp_path, capsys, experiment):
    from learn.evaluate import evaluate
    from learn.train import main as train_main

    t = experiment("tta_study")
    data = write_synthetic_dataset(tmp_path / "ds", piles=8, per_pile=10, seed=4, samples_per_shard=40)
    tiny = ["--data", str(data), "--epochs", "1", "--max-steps", "2", "--batch-size", "16"]
    ae, est = tmp_path / "ae", tmp_path / "est"
    assert train_main(["autoencoder", "--out", str(ae), *tiny]) == 0
    e2e = ["--end-to-end", "--augment", "dihedral"]
    assert train_main(["estimator", "--out", str(est), "--autoencoder", str(ae), *tiny, *e2e]) == 0
    out = tmp_path / "tta.md"
    assert t.main([str(est), "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    (run,) = res["runs"]
    modes = run["modes"]
    assert [modes[m]["variants"] for m in t.MODES] == [1, 4, 8]
    # no TTA is the run itself: learn.evaluate's figures on the same validation piles
    ev = evaluate(est, data, tmp_path / "eval")
    for key in ("nll", "mae_g", "bias_g", "n"):
        assert modes["none"]["metrics"][key] == pytest.approx(ev["metrics"]["learned"][key], rel=1e-5)
    # a mixture over variants is at least as wide as its members on average: the spread of the means adds
    assert modes["dihedral"]["variant_spread_g"] > 0
    assert set(res["baselines"]) == {"linear", "gbm"}
    table = capsys.readouterr().out
    assert "| est | dihedral |" in table and "| baseline gbm | - |" in table
    with pytest.raises(SystemExit):
        t.main([str(ae)])  # an autoencoder is no estimator: refused, not a traceback
