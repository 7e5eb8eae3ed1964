"""noodlesim.sample (the SampleRow contract and its Arrow row) and noodlesim.io (atomic writes, sidecars,
seed streams, run directories, the pile store)."""

import json
import math
import shutil
from dataclasses import fields
from pathlib import Path

from noodlesim import io
from noodlesim.action import Action
from noodlesim.cli import main
from noodlesim.config import SceneConfig
from noodlesim.dataset import schema
from noodlesim.sample import SampleContext, SampleRow, decode_depth_png, decode_rgb_png

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

V02 = Path(__file__).parent / "fixtures" / "dataset-v02"


def _same(a, b) -> bool:
    return (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)) or a == b


def test_sample_row_fields_are_the_schema_columns_in_order():
    assert (
        tuple(f.name for f in fields(SampleRow)) == schema.COLUMN_NAMES == tuple(c.name for c in schema.columns_of(2))
    )
    row = _failed_row()
    assert tuple(row.to_arrow()) == schema.COLUMN_NAMES
    assert tuple(row.to_arrow(1)) == tuple(c.name for c in schema.columns_of(1))  # v1: no action_sampler
    table = pa.Table.from_pylist([row.to_arrow()], schema=schema.ARROW_SCHEMA)  # the Arrow types take it
    back = SampleRow.from_arrow(table.to_pylist()[0])
    assert all(_same(getattr(back, f.name), getattr(row, f.name)) for f in fields(SampleRow))
    assert row["flagged"] is True and row["crop_rgb_png"] == row.crop_rgb_png
    with pytest.raises(KeyError):
        row["no_such_column"]


def _failed_row() -> SampleRow:
    ctx = SampleContext(3, 1, 11, 12, Action(0.01, -0.02, 50.0, 0.01), "covering")
    crop = np.zeros((50, 50, 4), np.float32)
    crop[..., 3] = 0.45
    return SampleRow.failed(ctx, ValueError("boom"), crop, 0.5)


def test_a_failed_row_keeps_its_context_and_has_nan_labels():
    row = _failed_row()
    assert (row.sample_index, row.pile_index, row.pile_seed, row.sample_seed, row.action_sampler) == (
        3,
        1,
        11,
        12,
        "covering",
    )
    assert row.action == Action(0.01, -0.02, 50.0, 0.01) and row.context.action == row.action
    assert math.isnan(row.lifted_mass_g) and row.flagged and row.unstable
    assert json.loads(row.warnings) == {"exception": "ValueError: boom"}
    assert row.rgb.shape == (50, 50, 3) and np.allclose(row.crop_depth_m, 0.45)


def test_v1_rows_read_as_uniform_and_write_back_byte_for_byte():
    """Rows of the 0.2 fixture (schema v1): from_arrow, then to_arrow(1), gives the stored row exactly."""
    rows = pq.read_table(V02 / "data" / "shard-000000.parquet").to_pylist()
    for stored in rows:
        row = SampleRow.from_arrow(stored)
        assert row.action_sampler == "uniform"
        again = row.to_arrow(1)
        assert list(again) == list(stored) and all(_same(again[k], stored[k]) for k in stored)
        assert decode_rgb_png(row.crop_rgb_png).shape == (50, 50, 3)
        assert decode_depth_png(row.crop_depth_png).dtype == np.float32


def test_a_v1_dataset_validates(tmp_path):
    data = tmp_path / "v02"
    shutil.copytree(V02, data)
    res = CliRunner().invoke(main, ["validate", str(data)])
    assert res.exit_code == 0, res.output
    assert "OK: 6 samples in 1 shards, 1 piles" in res.output


def test_seed_streams_keep_their_values():
    """The values of the seeds before the registry (noodlesim 0.3, commit 30734f2)."""
    from noodlesim.bench import bench_pile_seed, decision_seed
    from noodlesim.dataset.generate import pile_seed, sample_seed

    assert sample_seed(7, 3) == 6248955217710131343
    assert pile_seed(7, 3) == 4901673970096119456
    assert bench_pile_seed(0, 1) == 5118172827221114505
    assert decision_seed(0, 1, 2) == 3206157528097727752
    assert sample_seed(2**63 - 1, 10**9) == 4798802357564868952
    state = np.random.SeedSequence(entropy=5, spawn_key=(3, 4, 1)).generate_state(1, np.uint64)[0]
    assert io.stream_seed(5, io.BENCH_DECISION_STREAM, 4, 1) == int(state) >> 1
    assert len(set(io.SEED_STREAMS)) == len(io.SEED_STREAMS)
    with pytest.raises(ValueError, match="not a registered seed stream"):
        io.stream_seed(0, 5, 1)


def test_atomic_writes_and_sidecars(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    io.atomic_write_text(target, "hello")
    assert target.read_text() == "hello"

    def broken(tmp):
        tmp.write_text("half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        io.atomic_write(target, broken)
    assert target.read_text() == "hello" and not list(target.parent.glob(".*.tmp"))
    side = io.write_with_sidecar(tmp_path / "d.bin", lambda tmp: tmp.write_bytes(b"xyz"), tmp_path / "d.json", {"n": 3})
    assert side == {"n": 3, "sha256": io.sha256_bytes(b"xyz")} == json.loads((tmp_path / "d.json").read_text())
    assert io.sha256_file(tmp_path / "d.bin") == side["sha256"]
    (tmp_path / ".x.tmp").write_text("")
    assert io.remove_stray_temps(tmp_path) == [tmp_path / ".x.tmp"]
    plain = tmp_path / "plain.txt"
    plain.write_text("")  # a file open() makes: the umask's mode, not mkstemp's owner-only 0o600
    for made in (target, tmp_path / "d.bin", tmp_path / "d.json"):
        assert made.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777 == io.FILE_MODE


def test_run_dir_refuses_to_mix_runs(tmp_path):
    run = io.RunDir(tmp_path / "r", noun="benchmark")
    (tmp_path / "r" / "empty").mkdir(parents=True)  # folders alone: still empty
    assert run.open({"a": 1, "b": {"c": 2}}, resume=False) is None
    assert json.loads(run.config_path.read_text()) == {"a": 1, "b": {"c": 2}}
    with pytest.raises(io.RunDirError, match="exists and is not empty: pass --resume"):
        run.open({"a": 1, "b": {"c": 2}}, resume=False)
    assert run.open({"a": 1, "b": {"c": 2}}, resume=True) == {"a": 1, "b": {"c": 2}}
    with pytest.raises(io.RunDirError, match=r"cannot resume .*\n  b.c: stored 2, requested 3"):
        run.open({"a": 1, "b": {"c": 3}}, resume=True)
    other = tmp_path / "other"
    other.mkdir()
    (other / "x.csv").write_text("")
    with pytest.raises(io.RunDirError, match="holds no benchmark"):
        io.RunDir(other, noun="benchmark").open({}, resume=True)
    with pytest.raises(io.RunDirError, match="not a directory"):
        io.RunDir(other / "x.csv").open({}, resume=False)


def test_pile_store_settles_once_then_loads(tmp_path):
    scene = SceneConfig(strips=3)
    store = io.PileStore(scene, [tmp_path / "a", tmp_path / "cache"])
    snap, built = store.fetch(5, 0)
    assert built and (tmp_path / "a" / "pile-00000.npz").is_file() and (tmp_path / "cache" / "pile-00000.npz").is_file()
    (tmp_path / "a" / "pile-00000.npz").unlink()
    from noodlesim import snapshot

    cached = snapshot.save(tmp_path / "cache" / "pile-00000.npz", snap, reproducible=True)  # zip dated 1980
    again, built = io.PileStore(scene, [tmp_path / "a", tmp_path / "cache"]).fetch(5, 0)
    assert not built and np.array_equal(again.state, snap.state)  # from the cache, and copied back
    # the very bytes (one git blob however many benchmarks hold the pile), not a save stamped with the time
    assert (tmp_path / "a" / "pile-00000.npz").read_bytes() == cached.read_bytes()
    assert io.PileStore(scene, [tmp_path / "a"]).load(tmp_path / "a" / "pile-00000.npz", 6) is None  # other seed
    assert io.PileStore(SceneConfig(strips=4), [tmp_path / "a"]).load(tmp_path / "a" / "pile-00000.npz", 5) is None
    memory = io.PileStore(scene, memory=True)
    assert memory.get(5) is memory.get(5)
    assert np.array_equal(memory.get(5).state, snap.state)  # settled again: the same pile
