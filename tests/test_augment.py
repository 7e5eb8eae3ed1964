"""learn.augment: mirror flips carry x and y with them, turns are refused with x and y, and an end-to-end
estimator trains on augmented crops (deterministically: the same seed gives the same weights)."""

import json

import numpy as np
import pytest
import torch

from learn.augment import augment_batch, variant


def _batch(n=6):
    g = torch.Generator().manual_seed(0)
    rgb = torch.rand(n, 3, 50, 50, generator=g)
    depth = torch.rand(n, 1, 50, 50, generator=g)
    actions = torch.tensor([[60.0, 0.02, 0.03, -0.01]] * n)
    return rgb, depth, actions


def test_a_left_right_flip_mirrors_the_crop_and_x():
    rgb, depth, actions = _batch(1)
    r, d, a = variant(rgb, depth, actions, flip_lr=True, flip_ud=False, turns=0)
    assert torch.equal(r[0, :, :, 0], rgb[0, :, :, -1]) and torch.equal(d[0, 0, :, 0], depth[0, 0, :, -1])
    assert a.tolist() == [[60.0, pytest.approx(0.02), pytest.approx(-0.03), pytest.approx(-0.01)]]
    r, d, a = variant(rgb, depth, actions, flip_lr=False, flip_ud=True, turns=0)
    assert torch.equal(r[0, :, 0, :], rgb[0, :, -1, :]) and a[0, 3].item() == pytest.approx(0.01)
    # applied twice, a flip is the identity
    back = variant(*variant(rgb, depth, actions, True, True, 0), True, True, 0)
    assert all(torch.equal(x, y) for x, y in zip(back, (rgb, depth, actions)))


def test_random_variants_keep_width_and_depth_and_pair_each_flip_with_its_axis():
    rgb, depth, actions = _batch(64)
    r, d, a = augment_batch(rgb, depth, actions, "flips", torch.Generator().manual_seed(1))
    assert torch.equal(a[:, :2], actions[:, :2])
    for i in range(64):
        lr, ud = bool(a[i, 2] < 0), bool(a[i, 3] > 0)
        expect = variant(rgb[i : i + 1], depth[i : i + 1], actions[i : i + 1], lr, ud, 0)
        assert torch.equal(r[i : i + 1], expect[0]) and torch.equal(d[i : i + 1], expect[1])
    assert 10 < int((a[:, 2] < 0).sum()) < 54  # both kinds drawn
    r2, _, _ = augment_batch(rgb, depth, actions, "dihedral", torch.Generator().manual_seed(1))
    assert not torch.equal(r2, r)  # turns too
    same = augment_batch(rgb, depth, actions, "none", torch.Generator())
    assert same[0] is rgb


def test_an_end_to_end_estimator_trains_on_augmented_crops_and_checks_the_option(tmp_path, capsys):
    from learn.synthetic import write_synthetic_dataset
    from learn.train import main as train_main

    data = write_synthetic_dataset(tmp_path / "ds", piles=4, per_pile=8, seed=1, samples_per_shard=32)
    base = ["estimator", "--data", str(data), "--end-to-end", "--epochs", "1", "--batch-size", "8", "--max-steps", "2"]
    assert train_main([*base, "--out", str(tmp_path / "a"), "--augment", "flips", "--use-xy"]) == 0
    assert train_main([*base, "--out", str(tmp_path / "b"), "--augment", "flips", "--use-xy"]) == 0
    cfg = json.loads((tmp_path / "a" / "config.json").read_text())
    assert cfg["train"]["augment"] == "flips"
    from safetensors.torch import load_file

    wa, wb = load_file(tmp_path / "a" / "last.safetensors"), load_file(tmp_path / "b" / "last.safetensors")
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)  # deterministic per seed
    steps = [json.loads(json.dumps(r)) for r in (tmp_path / "a" / "steps.csv").read_text().splitlines()[1:]]
    assert len(steps) == 2 and np.isfinite([float(s.split(",")[2]) for s in steps]).all()
    # turns have no matching x, y; frozen codes cannot be augmented
    assert train_main([*base, "--out", str(tmp_path / "n"), "--use-xy"]) == 0  # not augmented: other weights
    wn = load_file(tmp_path / "n" / "last.safetensors")
    assert any(not torch.equal(wa[k], wn[k]) for k in wa)
    capsys.readouterr()
    assert train_main([*base, "--out", str(tmp_path / "c"), "--augment", "dihedral", "--use-xy"]) == 2
    assert "--augment" in capsys.readouterr().err
    ae = ["autoencoder", "--data", str(data), "--out", str(tmp_path / "ae"), "--epochs", "1", "--max-steps", "1"]
    assert train_main(ae) == 0
    frozen = ["estimator", "--data", str(data), "--autoencoder", str(tmp_path / "ae"), "--augment", "flips"]
    capsys.readouterr()
    assert train_main([*frozen, "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "--augment" in err and "--end-to-end" in err
    assert train_main([*ae[:-4], "--out", str(tmp_path / "ae2"), "--augment", "flips"]) == 2
