"""learn.data / learn.normalize / learn.synthetic: reading the agreed dataset format, split by pile."""

import json

import numpy as np
import pytest
import torch

torch.set_num_threads(1)

from learn.data import DatasetError, NoodleDataset, load_samples, split_by_pile
from learn.normalize import DEPTH_SCALE_M, action_ranges_from_info, normalize_actions, normalize_depth
from learn.synthetic import write_synthetic_dataset


@pytest.fixture(scope="module")
def syn(tmp_path_factory):
    return write_synthetic_dataset(
        tmp_path_factory.mktemp("syn") / "ds", piles=5, per_pile=12, seed=1, samples_per_shard=16, flag_rate=0.15
    )


def test_load_drops_flagged_and_nan_and_reports(syn, capsys):
    s = load_samples(syn)
    r = s.report
    assert r["rows"] == 60 and r["shards"] == 4
    assert r["dropped_flagged"] > 0
    assert r["kept"] == len(s) == r["rows"] - r["dropped_flagged"] - r["dropped_nan_label_unflagged"]
    assert "dropped" in capsys.readouterr().out
    assert np.isfinite(s.labels).all()
    assert s.rgb.shape == (len(s), 50, 50, 3) and s.rgb.dtype == np.uint8
    assert s.depth_m.shape == (len(s), 50, 50) and 0.4 < float(np.median(s.depth_m)) < 0.5
    assert np.all(np.diff(s.sample_index) > 0)


def test_dataset_yields_rgb_depth_action_label(syn):
    s = load_samples(syn, verbose=False)
    ds = NoodleDataset(s)
    rgb, depth, action, label = ds[0]
    assert rgb.shape == (3, 50, 50) and 0 <= float(rgb.min()) and float(rgb.max()) <= 1
    assert depth.shape == (1, 50, 50) and float(depth.abs().max()) <= 1
    assert action.shape == (4,)
    assert torch.allclose(action.double(), torch.from_numpy(s.actions[0]), atol=1e-5)  # raw width_mm, depth_m, x, y
    assert float(label) == pytest.approx(s.labels[0], rel=1e-6)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    assert [t.shape[0] for t in batch] == [4, 4, 4, 4]


def test_split_by_pile_no_overlap_deterministic(syn):
    s = load_samples(syn, verbose=False)
    tr, va = split_by_pile(s.pile_index, 0.4, seed=7)
    assert len(tr) + len(va) == len(s) and len(np.intersect1d(tr, va)) == 0
    assert set(s.pile_index[tr]).isdisjoint(s.pile_index[va])
    tr2, va2 = split_by_pile(s.pile_index, 0.4, seed=7)
    assert np.array_equal(tr, tr2) and np.array_equal(va, va2)
    piles = np.repeat(np.arange(50), 3)
    splits = {tuple(np.unique(piles[split_by_pile(piles, 0.2, seed)[1]])) for seed in range(5)}
    assert len(splits) > 1  # the seed matters
    tr, va = split_by_pile(piles, 0.2, 0)
    assert len(np.unique(piles[va])) == 10 and set(piles[tr]).isdisjoint(piles[va])


def test_missing_dataset_is_refused(tmp_path):
    with pytest.raises(DatasetError, match="--data"):
        load_samples(tmp_path)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "shard-000000.parquet").write_bytes(b"not parquet")
    with pytest.raises(DatasetError, match="shard-000000"):
        load_samples(tmp_path)


def test_depth_normalisation_relative_to_median():
    d = np.full((50, 50), 0.45, np.float32)
    d[:10] = 0.45 - 0.003  # a 3 mm strip on top
    d[0, 0] = 0.0  # no return
    d[-1, -1] = 0.30  # bin wall: clipped
    h = normalize_depth(d)
    assert h.shape == (1, 50, 50)
    assert h[0, 20, 20] == 0.0 and h[0, 0, 0] == 0.0
    assert h[0, 5, 5] == pytest.approx(0.003 / DEPTH_SCALE_M, rel=1e-3)
    assert h[0, -1, -1] == 1.0
    lower = np.where(d > 0, d + 0.01, 0.0)  # the same crop 10 mm lower: same relative heights
    both = normalize_depth(np.stack([d, lower]))
    assert both.shape == (2, 1, 50, 50)
    np.testing.assert_allclose(both[1], h, atol=1e-4)


def test_action_ranges_and_normalisation(tmp_path, syn):
    r = action_ranges_from_info(syn)
    assert r["width_min_mm"] == 30 and r["depth_max_m"] == 0.02 and r["x_half_m"] == pytest.approx(0.1)
    (tmp_path / "meta").mkdir()
    info = tmp_path / "meta" / "info.json"
    info.write_text(json.dumps({"generation": {"episode": {"action_space": {"width_max_mm": 70.0}}}}))
    assert action_ranges_from_info(tmp_path)["width_max_mm"] == 70.0  # the rest: the config defaults
    assert action_ranges_from_info(tmp_path)["width_min_mm"] == 30.0
    # one layout (the dataset's): the same keys elsewhere in the file are not read
    info.write_text(json.dumps({"configs": {"episode": {"action_space": {"width_max_mm": 70.0}}}}))
    with pytest.raises(ValueError, match="no 'generation' config"):
        action_ranges_from_info(tmp_path)
    d = action_ranges_from_info(None)  # the simulator's defaults
    a = np.array(
        [
            [d["width_min_mm"], d["depth_min_m"], -d["x_half_m"], d["y_half_m"]],
            [d["width_max_mm"], d["depth_max_m"], 0.0, 0.0],
        ]
    )
    n = normalize_actions(a, d, use_xy=True)
    np.testing.assert_allclose(n, [[-1, -1, -1, 1], [1, 1, 0, 0]], atol=1e-6)
    assert normalize_actions(a, action_ranges_from_info(None), use_xy=False).shape == (2, 2)


def test_test_piles_are_fixed_by_pile_index_alone():
    """A pile is a test pile or not by its index: the same for every seed, unchanged as a dataset grows
    (a generation still running), about the asked share of many piles, none at 0."""
    from learn.data import test_pile_mask

    piles = np.repeat(np.arange(400), 2)
    mask = test_pile_mask(piles, 0.1)
    assert 0.06 < mask[::2].mean() < 0.14
    assert np.array_equal(mask[: 2 * 100], test_pile_mask(piles[: 2 * 100], 0.1))  # growing keeps status
    assert not test_pile_mask(piles, 0.0).any()
    assert (test_pile_mask(piles, 0.1) <= test_pile_mask(piles, 0.2)).all()  # a larger share adds piles
    assert np.array_equal(mask[0::2], mask[1::2])  # whole piles


def test_a_run_can_learn_from_one_sampler_s_piles_or_a_nested_share_while_val_and_test_stay(tmp_path):
    """learn.train's training-pile filters (the data levers of the estimator study): the sampler column
    is read (schema v1 rows are uniform), only the training piles change, a smaller share keeps a subset
    of a larger one's piles, and a filter that leaves nothing is refused with the option named."""
    from learn.train import UsageError, _split

    ds = write_synthetic_dataset(tmp_path / "ds", piles=12, per_pile=3, seed=2, flag_rate=0.0, covering_piles=6)
    s = load_samples(ds, verbose=False)
    assert set(s.action_sampler[s.pile_index < 6]) == {"uniform"} and set(s.action_sampler[s.pile_index >= 6]) == {
        "covering"
    }
    assert s.subset(np.array([0, 20])).action_sampler.tolist() == ["uniform", "covering"]
    with pytest.raises(ValueError, match=r"idx: integer row indices, got a boolean mask of \(36,\)"):
        s.subset(s.pile_index >= 6)  # as int64 it would have been rows 0 and 1

    def piles(rows):
        return set(s.pile_index[rows].tolist())

    tr_all, va_all, split_all = _split(s, 0.2, 0, test_fraction=0.2)
    assert "train_sampler" not in split_all  # a run without a filter writes the split.json it always did
    for sampler, want in (("uniform", {p for p in range(6)}), ("covering", {p for p in range(6, 12)})):
        tr, va, split = _split(s, 0.2, 0, test_fraction=0.2, train_sampler=sampler)
        assert piles(tr) == piles(tr_all) & want and np.array_equal(va, va_all)
        assert split["test_piles"] == split_all["test_piles"] and split["train_sampler"] == sampler
        assert split["train_piles"] == sorted(piles(tr))
    mixed = s.subset(np.arange(len(s)))  # one row of a uniform training pile drawn by the other sampler
    p0 = min(piles(tr_all) & set(range(6)))
    mixed.action_sampler[np.flatnonzero(mixed.pile_index == p0)[0]] = "covering"
    for sampler in ("uniform", "covering"):  # a pile of both samplers is neither's
        assert p0 not in piles(_split(mixed, 0.2, 0, test_fraction=0.2, train_sampler=sampler)[0])
    half = piles(_split(s, 0.2, 0, test_fraction=0.2, train_pile_fraction=0.5)[0])
    quarter = piles(_split(s, 0.2, 0, test_fraction=0.2, train_pile_fraction=0.25)[0])
    assert quarter < half < piles(tr_all) and len(half) == round(0.5 * len(piles(tr_all)))
    assert half == piles(_split(s, 0.2, 0, test_fraction=0.2, train_pile_fraction=0.5)[0])  # seeded
    uniform_only = write_synthetic_dataset(tmp_path / "u", piles=4, per_pile=3, seed=3, flag_rate=0.0)
    with pytest.raises(UsageError, match="--train-sampler covering: no training pile is left.*uniform"):
        _split(load_samples(uniform_only, verbose=False), 0.2, 0, train_sampler="covering")
