"""Datasets (issue 4): generation, resumption after SIGKILL, worker-count independence, the Ray backend,
validation, replay, summaries, and loading with pandas and Hugging Face datasets.

All on tiny piles (12 strips, ~0.5 s per grasp). Equality of two datasets means every column but
``wall_time_s`` (the only nondeterministic one), the pile files byte for byte and meta/info.json.
"""

import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import noodlesim
from noodlesim.action import ActionSpace
from noodlesim.cli import main
from noodlesim.config import BinConfig
from noodlesim.dataset import schema
from noodlesim.dataset.config import GenerationConfig
from noodlesim.dataset.generate import pile_seed, run_sample, sample_action, sample_seed

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

REPO = Path(noodlesim.__file__).resolve().parent.parent
TINY = ["--strips", "12", "--samples-per-pile", "10", "--samples-per-shard", "4", "--seed", "7", "--no-progress"]
N = 40


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _rows(root: Path) -> list[dict]:
    table = pa.concat_tables([pq.read_table(p) for p in sorted((root / "data").glob("shard-*.parquet"))])
    return [{k: v for k, v in r.items() if k not in schema.NONDETERMINISTIC_COLUMNS} for r in table.to_pylist()]


def _same_rows(a: list[dict], b: list[dict]) -> bool:
    def norm(v):
        return "NaN" if isinstance(v, float) and math.isnan(v) else v

    return [{k: norm(v) for k, v in r.items()} for r in a] == [{k: norm(v) for k, v in r.items()} for r in b]


def _pile_bytes(root: Path, piles=None) -> dict:
    files = sorted(p for p in (root / "piles").iterdir() if p.suffix in (".npz", ".png"))
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files if piles is None or int(p.name[5:11]) in piles
    }


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """The reference: 40 samples, 4 piles, 10 shards, 2 local workers, uninterrupted."""
    root = tmp_path_factory.mktemp("ds") / "ref"
    res = _run("generate", "--samples", N, "--out", root, "--workers", 2, *TINY)
    assert res.exit_code == 0, res.output
    assert f"{N} samples in 10 shards from 4 piles" in res.output
    return root


def test_layout_info_and_rows(ref):
    info = json.loads((ref / "meta" / "info.json").read_text())
    assert info["schema_version"] == schema.SCHEMA_VERSION and info["n_samples"] == N
    assert info["generation"]["scene"]["strips"] == 12 and info["seed"] == 7
    assert set(info["columns"]) == set(schema.COLUMN_NAMES)
    assert info["columns"]["lifted_mass_g"]["unit"] == "g" and info["columns"]["x_m"]["unit"] == "m"
    assert np.array(info["camera"]["intrinsics"]).shape == (3, 3)
    assert np.array(info["camera"]["world_from_camera"]).shape == (4, 4)
    assert info["camera"]["crop_px"] == 50 and len(info["model_hash"]) == 64
    assert any(k.endswith("gripper6.xml") for k in info["asset_hashes"])
    assert sorted(p.name for p in (ref / "data").iterdir()) == [f"shard-{i:06d}.parquet" for i in range(10)]
    assert len(list((ref / "meta" / "shards").glob("*.json"))) == 10
    for p in range(4):
        for suffix in (".npz", ".json", "_rgb.png", "_depth.png"):
            assert (ref / "piles" / f"pile-{p:06d}{suffix}").is_file()
    assert not (ref / ".locks").exists()
    rows = _rows(ref)
    assert [r["sample_index"] for r in rows] == list(range(N))
    assert [r["pile_index"] for r in rows] == [k // 10 for k in range(N)]
    assert all(r["pile_seed"] == pile_seed(7, r["pile_index"]) for r in rows)
    space, bin_ = ActionSpace(), BinConfig()
    for r in rows:
        a = sample_action(space, bin_, sample_seed(7, r["sample_index"]))
        assert (r["x_m"], r["y_m"], r["width_mm"], r["depth_m"]) == (a.x_m, a.y_m, a.width_mm, a.depth_m)
    ok = [r for r in rows if not r["flagged"]]
    assert len(ok) >= N // 2 and any(r["lifted_mass_g"] > 0 for r in ok)  # not trivially empty
    assert all(math.isfinite(r["lifted_mass_g"]) and math.isfinite(r["load_mass_g"]) for r in ok)


def test_seeds_depend_only_on_dataset_seed_and_index():
    assert sample_seed(7, 3) == sample_seed(7, 3) != sample_seed(7, 4)
    assert sample_seed(7, 3) != sample_seed(8, 3) and sample_seed(7, 3) != pile_seed(7, 3)
    assert 0 <= pile_seed(2**63 - 1, 10**9) < 2**63
    space, bin_ = ActionSpace(), BinConfig()
    for k in range(200):  # every drawn action is valid
        sample_action(space, bin_, sample_seed(0, k)).validate(space, bin_)


def test_png_encodings_are_lossless_and_fine_enough():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (50, 50, 3), dtype=np.uint8)
    assert np.array_equal(schema.decode_rgb_png(schema.encode_rgb_png(rgb)), rgb)
    depth = rng.uniform(0.40, 0.50, (50, 50)).astype(np.float32)
    back = schema.decode_depth_png(schema.encode_depth_png(depth))
    assert back.dtype == np.float32 and np.abs(back - depth).max() <= 0.5e-4 + 1e-7  # 0.1 mm steps
    assert schema.decode_depth_png(schema.encode_depth_png(np.full((2, 2), 30.0))).max() == pytest.approx(6.5535)


def _generator_with_a_first_shard(out: Path) -> subprocess.Popen:
    """`noodlesim generate` of the reference's N samples in its own session, once its first shard exists."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "noodlesim.cli",
            "generate",
            "--samples",
            str(N),
            "--out",
            str(out),
            "--workers",
            "2",
            *TINY,
        ],
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 120
    assert proc.stderr is not None  # a pipe
    while not (out / "data" / "shard-000000.parquet").exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "no shard appeared"
        time.sleep(0.05)
    return proc


def test_kill_9_mid_run_then_resume_equals_uninterrupted(ref, tmp_path):
    """A real SIGKILL of the generator's process group once the first shard exists; --resume (with
    another worker count) completes it to exactly the reference dataset."""
    out = tmp_path / "killed"
    proc = _generator_with_a_first_shard(out)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    done = sorted((out / "data").glob("shard-*.parquet"))
    assert 1 <= len(done) < 10, "the kill must come mid-run"
    res = _run("validate", out)  # an interrupted dataset is reported incomplete
    assert res.exit_code == 1 and "missing" in res.output and "--resume" in res.output

    res = _run("generate", "--samples", N, "--out", out, "--workers", 1, "--resume", *TINY)
    assert res.exit_code == 0, res.output
    assert "were already there" in res.output
    assert _same_rows(_rows(out), _rows(ref))
    assert _pile_bytes(out) == _pile_bytes(ref)
    assert (out / "meta" / "info.json").read_text() == (ref / "meta" / "info.json").read_text()
    assert not list(out.rglob(".*.tmp"))
    assert _run("validate", out).exit_code == 0
    res = _run("generate", "--samples", N, "--out", out, "--resume", *TINY)  # complete: nothing to do
    assert res.exit_code == 0 and f"{N} were already there" in res.output


def _children(pid: int) -> set[int]:
    kids = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids |= {int(c) for c in (task / "children").read_text().split()}
    return kids


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_sigterm_to_the_generator_stops_its_workers(ref, tmp_path):
    """SIGTERM to the generator process alone (as `kill PID` or a scheduler sends it) must not leave its
    worker processes writing shards as orphans; --resume then completes the dataset."""
    out = tmp_path / "terminated"
    proc = _generator_with_a_first_shard(out)
    workers = _children(proc.pid)
    assert workers, "the generator runs its shards in worker processes"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) != 0
    deadline = time.monotonic() + 30
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "workers outlived the generator"
    res = _run("generate", "--samples", N, "--out", out, "--workers", 2, "--resume", *TINY)
    assert res.exit_code == 0, res.output
    assert _same_rows(_rows(out), _rows(ref))


def test_one_worker_gives_the_same_samples_as_two(ref, tmp_path):
    """Rows depend only on (seed, index): a 12-sample dataset made by 1 worker is the 2-worker
    reference's first 12 rows, and its piles are the same bytes."""
    out = tmp_path / "one"
    res = _run("generate", "--samples", 12, "--out", out, "--workers", 1, *TINY)
    assert res.exit_code == 0, res.output
    assert _same_rows(_rows(out), _rows(ref)[:12])
    assert _pile_bytes(out) == _pile_bytes(ref, piles={0, 1})


def test_ray_backend_gives_the_same_samples(ref, tmp_path):
    pytest.importorskip("ray", reason="ray not installed (pip install ray==2.61.0)")
    out = tmp_path / "ray"
    res = _run("generate", "--samples", 8, "--out", out, "--workers", 2, "--backend", "ray", *TINY)
    assert res.exit_code == 0, res.output
    assert "ray workers" in res.output
    assert _same_rows(_rows(out), _rows(ref)[:8])


def test_pandas_and_hugging_face_load_the_shards(ref, tmp_path, monkeypatch):
    import cv2
    import pandas as pd

    df = pd.read_parquet(ref / "data")
    assert len(df) == N and list(df.columns) == list(schema.COLUMN_NAMES)
    assert df["sample_index"].tolist() == list(range(N))
    b = df["crop_depth_png"].iloc[0]  # the spec's decoding recipe, no noodlesim
    depth_u16 = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_UNCHANGED)
    bgr = cv2.imdecode(np.frombuffer(df["crop_rgb_png"].iloc[0], np.uint8), cv2.IMREAD_COLOR)
    assert depth_u16 is not None and bgr is not None  # both decode
    depth_m, rgb = depth_u16.astype(np.float32) / 1e4, bgr[..., ::-1]
    assert depth_m.shape == (50, 50) and 0.3 < float(np.median(depth_m)) <= 0.5 and rgb.shape == (50, 50, 3)

    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    import datasets

    ds = datasets.load_dataset(
        "parquet", data_files=str(ref / "data" / "*.parquet"), split="train", cache_dir=str(tmp_path / "hf-cache")
    )
    assert len(ds) == N and set(ds.column_names) == set(schema.COLUMN_NAMES)
    assert sorted(ds["sample_index"]) == list(range(N))
    assert ds.features["crop_rgb_png"].dtype == "binary" and ds.features["lifted_mass_g"].dtype == "float64"


def test_validate_passes_then_names_every_problem(ref, tmp_path):
    res = _run("validate", ref)
    assert res.exit_code == 0 and f"OK: {N} samples in 10 shards, 4 piles" in res.output
    bad = tmp_path / "bad"
    shutil.copytree(ref, bad)
    shard1 = bad / "data" / "shard-000001.parquet"
    shard1.write_bytes(shard1.read_bytes()[: shard1.stat().st_size // 2])  # truncated
    shard2 = bad / "data" / "shard-000002.parquet"
    rows = pq.read_table(shard2).to_pylist()
    rows[1]["crop_rgb_png"] = rows[1]["crop_rgb_png"][:40]  # corrupt PNG (sample 9)
    pq.write_table(pa.Table.from_pylist(rows, schema=schema.ARROW_SCHEMA), shard2)
    meta_path = bad / "piles" / "pile-000002.json"
    meta = json.loads(meta_path.read_text())
    meta["sha256"]["npz"] = "0" * 64  # wrong hash
    meta_path.write_text(json.dumps(meta))
    (bad / "data" / "shard-000009.parquet").unlink()  # missing shard
    res = _run("validate", bad)
    assert res.exit_code == 1
    out = res.output
    assert "data/shard-000001.parquet: unreadable Parquet (truncated or corrupt?)" in out
    assert "data/shard-000002.parquet sample 9: crop_rgb_png not an 8-bit RGB PNG" in out
    assert "data/shard-000002.parquet: sha256" in out  # rewritten after its hash was recorded
    assert "piles/pile-000002.npz: sha256" in out and "does not match the recorded 000000000000" in out
    assert "data/shard-000009.parquet: missing" in out
    assert "6 problem(s)" in out  # the truncated shard: its hash and its unreadability
    # a file the writers never make (theirs are hidden: ".NAME.XXXX.tmp") is named, even one ending in .tmp
    odd = tmp_path / "odd"
    shutil.copytree(ref, odd)
    (odd / "data" / "shard-000001.parquet.tmp").write_bytes(b"?")
    res = _run("validate", odd)
    assert res.exit_code == 1 and "data/shard-000001.parquet.tmp: unexpected file" in res.output


def test_partial_validation_counts_what_is_not_made_yet_and_checks_what_is(ref, tmp_path):
    """A dataset stopped after 7 of its 10 shards: the full check lists the missing shards and piles as
    runs, one line each, and says --partial; --partial passes it, notes a temporary file, and still
    fails a pile that a written shard uses or a corrupt shard."""
    from noodlesim.dataset.validate import validate

    grow = tmp_path / "grow"
    shutil.copytree(ref, grow)
    for i in (7, 8, 9):  # samples 28-39: the end of pile 2 and all of pile 3
        (grow / "data" / f"shard-00000{i}.parquet").unlink()
        (grow / "meta" / "shards" / f"shard-00000{i}.json").unlink()
    for f in (grow / "piles").glob("pile-000003*"):
        f.unlink()
    (grow / "data" / ".shard-000007.parquet.tmp").write_bytes(b"half a shard")
    res = _run("validate", grow)
    assert res.exit_code == 1
    assert "data/shard-000007..shard-000009.parquet: 3 shards missing (samples 28-39)" in res.output
    assert "piles/pile-000003.json: missing (pile 3; no written shard uses it yet" in res.output
    assert "--partial checks what is there" in res.output and "3 problem(s)" in res.output  # and the .tmp

    rep = validate(grow, partial=True)
    assert rep.ok and not rep.complete
    assert (rep.missing_shards, rep.missing_piles, rep.samples, rep.pending_samples) == ([7, 8, 9], [3], 28, 12)
    res = _run("validate", "--partial", grow)
    assert res.exit_code == 0, res.output
    assert "OK so far: 28 of 40 samples, 7 of 10 shards, 3 of 4 piles" in res.output
    assert "note: data/.shard-000007.parquet.tmp: temporary file" in res.output
    res = _run("validate", "--partial", "--json", grow)
    out = json.loads(res.output)
    assert res.exit_code == 0 and out["ok"] and not out["complete"]
    assert (out["missing_shards"], out["missing_piles"], out["pending_samples"]) == ([[7, 9]], [[3, 3]], 12)

    (grow / "piles" / "pile-000002.json").unlink()  # shards 5 and 6 use pile 2: it must be there
    shard0 = grow / "data" / "shard-000000.parquet"
    shard0.write_bytes(shard0.read_bytes()[:100])
    res = _run("validate", "--partial", grow)
    assert res.exit_code == 1 and "2 problem(s)" not in res.output
    assert "piles/pile-000002.json: missing (pile 2 incomplete)" in res.output
    assert "data/shard-000000.parquet: unreadable Parquet" in res.output
    assert "still to make" not in res.output


def test_replay_in_the_viewer_reproduces_the_labels_and_view_opens_a_pile(ref, monkeypatch, fake_viewer):
    from noodlesim import snapshot

    rows = _rows(ref)
    k = next(r["sample_index"] for r in rows if r["n_clear"] > 0 and not r["flagged"])
    res = _run("replay", ref, "--sample", k, "--viewer", "--speed", 100, "--no-hold")
    assert res.exit_code == 0, res.output
    assert "reproduced exactly" in res.output and "viewer: closed" not in res.output
    (handle,) = fake_viewer.handles
    assert handle.syncs > 20 and handle.closed and handle.texts[-1][2] == f"sample {k}  hold"
    # the user closes the window half way: the episode runs on and still reproduces
    fake_viewer.running_for = 5
    res = _run("replay", ref, "--sample", k, "--viewer", "--speed", 100)
    assert res.exit_code == 0 and "reproduced exactly" in res.output
    assert "viewer: closed during the episode" in res.output and fake_viewer.handles[-1].syncs == 5
    # view: the pile's snapshot restored into the managed viewer, bit for bit
    pile = ref / "piles" / "pile-000000.npz"
    assert _run("view", pile).exit_code == 0
    ((model, data),) = fake_viewer.launched
    _, expect = snapshot.restore(snapshot.load(pile))
    np.testing.assert_array_equal(data.qpos, expect.qpos)
    assert model.nq == len(expect.qpos)
    res = CliRunner().invoke(main, ["view", str(ref / "meta" / "info.json")])
    assert res.exit_code == 2 and "info.json" in res.output  # not a snapshot: refused by name
    # no display: refused by name before anything is simulated, the headless alternative named
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for args in (["replay", ref, "--sample", k, "--viewer"], ["view", pile]):
        res = CliRunner().invoke(main, [str(a) for a in args])
        assert res.exit_code == 2 and "no display" in res.output and "--video" in res.output
    assert len(fake_viewer.handles) == 2 and len(fake_viewer.launched) == 1


def test_replay_reproduces_stored_labels_and_films_it(ref, tmp_path):
    rows = _rows(ref)
    k = next((r["sample_index"] for r in rows if r["n_clear"] > 0 and not r["flagged"]), 0)
    video = tmp_path / "replay.mp4"
    res = _run("replay", ref, "--sample", k, "--video", video, "--every", 10)
    assert res.exit_code == 0, res.output
    assert "reproduced exactly" in res.output and "differs" not in res.output
    assert "lifted_label" not in res.output  # made under today's (carried) body-mass rule: no note
    assert video.is_file() and video.stat().st_size > 1000
    res = _run("replay", ref, "--sample", 3, "--video", tmp_path / "keys.png", "--every", 20)
    assert res.exit_code == 0 and (tmp_path / "keys.png").is_file()

    other = tmp_path / "other"
    shutil.copytree(ref, other, ignore=shutil.ignore_patterns("shard-00000[1-9]*"))
    info = json.loads((other / "meta" / "info.json").read_text())
    info["model_hash"], info["mujoco_version"] = "f" * 64, "3.9.9"
    (other / "meta" / "info.json").write_text(json.dumps(info))
    res = CliRunner().invoke(main, ["replay", str(other), "--sample", "0"])
    assert res.exit_code == 1
    assert "cannot replay: model hash differs" in res.output and "MuJoCo 3.9.9" in res.output
    res = CliRunner().invoke(main, ["replay", str(ref), "--sample", str(N)])
    assert res.exit_code == 1 and "--sample: must be in [0, 39]" in res.output


def test_a_folder_that_is_no_dataset_or_has_a_broken_config_is_named_not_a_traceback(ref, tmp_path):
    """replay, summarize and validate on a folder without meta/info.json, and on one whose stored
    generation config is invalid: a one-line error naming the file and the field, no traceback."""
    empty = tmp_path / "empty"
    empty.mkdir()
    broken = tmp_path / "broken"
    shutil.copytree(ref, broken)
    info = json.loads((broken / "meta" / "info.json").read_text())
    info["generation"]["samples"] = -5
    (broken / "meta" / "info.json").write_text(json.dumps(info))
    for root, says in (
        (empty, "meta/info.json: missing (not a noodlesim dataset"),
        (broken, "meta/info.json: 'generation' is not a valid config (ConfigError: generation.samples: must be"),
    ):
        # replay and validate fail (exit 1), summarize as a usage error (exit 2), as each does for other input
        for args, code in (
            (["replay", str(root), "--sample", "0"], 1),
            (["summarize", str(root)], 2),
            (["validate", str(root)], 1),
        ):
            res = CliRunner().invoke(main, args)
            assert res.exit_code == code, (args, res.output)
            assert isinstance(res.exception, SystemExit), (args, res.exception)  # not an uncaught error
            assert says in res.output, (args, res.output)
    (broken / "meta" / "info.json").write_text(json.dumps({**info, "generation": "nothing here"}))
    res = CliRunner().invoke(main, ["replay", str(broken), "--sample", "0"])
    assert res.exit_code == 1 and "'generation' must be the generation config (a JSON object), got str" in res.output
    assert (broken / "data" / "shard-000000.parquet").read_bytes() == (
        ref / "data" / "shard-000000.parquet"
    ).read_bytes()


def test_summarize_prints_statistics_and_writes_the_figure(ref, tmp_path):
    fig = tmp_path / "summary.png"
    res = _run("summarize", ref, "--out", fig)
    assert res.exit_code == 0, res.output
    assert f"{N} of {N} samples from 4 piles" in res.output and "lifted_mass_g" in res.output
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s = json.loads(_run("summarize", ref, "--out", fig, "--json").output)
    assert s["samples"] == N and s["lifted_mass_g"]["n"] == N - s["flagged"]
    g = s["generation"]  # the cost of making it, from the shard sidecars
    assert g["samples"] == N and g["piles_built"] == 4 and g["worker_s"] > 0
    assert g["samples_per_worker_s"] == pytest.approx(N / g["worker_s"])
    assert g["paused_rows"] == 0 and g["active_worker_s"] == g["worker_s"]  # nothing stopped this run
    assert g["piles"] == 4 and g["piles_built_elsewhere"] == 0
    # each shard records its worker's CPU seconds: a per-core rate whatever else ran beside it
    assert 0 < g["cpu_s"] and g["samples_per_cpu_s"] == pytest.approx(N / g["cpu_s"])
    d = s["disk_bytes"]
    parts = {k: v for k, v in d.items() if not k.startswith("total")}
    assert d["data"] > 0 and d["piles"] > 0 and d["total"] == sum(parts.values()) and d["total_allocated"] > 0
    assert "worker-hours" in res.output and "on disk:" in res.output and "samples/s per core" in res.output
    # a figure path without a suffix: the file matplotlib writes (".png" added) is the one named
    bare = tmp_path / "bare"
    bare_res = _run("summarize", ref, "--out", bare, "--no-gallery", "--no-card")
    assert f"figure -> {bare}.png" in bare_res.output and Path(f"{bare}.png").is_file()
    # the crop gallery beside the figure, and none with --no-gallery
    crops = tmp_path / "summary-crops.png"
    assert f"crops -> {crops}" in res.output and crops.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    crops.unlink()
    assert _run("summarize", ref, "--out", fig, "--no-gallery", "--no-card").exit_code == 0
    assert not crops.exists()


def test_the_gallery_draws_unflagged_samples_per_label_range_lightest_first(ref):
    from noodlesim.dataset.gallery import LABEL_RANGES_G, choose, read_crops

    rows = _rows(ref)
    index = np.array([r["sample_index"] for r in rows])
    lifted = np.array([r["lifted_mass_g"] for r in rows], dtype=float)
    ok = np.array([not r["flagged"] for r in rows])
    ok[0] = False  # a flagged row is never shown
    chosen = choose(index, lifted, ok, per_range=3, seed=1)
    assert list(chosen) == [name for name, _, _ in LABEL_RANGES_G]
    assert chosen == choose(index, lifted, ok, per_range=3, seed=1)  # seeded
    by_index = dict(zip(index.tolist(), lifted.tolist(), strict=True))
    for (_name, lo, hi), ks in zip(LABEL_RANGES_G, chosen.values(), strict=True):
        masses = [by_index[k] for k in ks]
        assert len(ks) <= 3 and masses == sorted(masses) and int(index[0]) not in ks
        assert all(m == 0.0 for m in masses) if hi == 0.0 else all(lo < m <= hi for m in masses)
        n_in = sum(1 for m, good in zip(lifted, ok, strict=True) if good and (m == 0 if hi == 0 else lo < m <= hi))
        assert len(ks) == min(3, n_in)
    wanted = {k for ks in chosen.values() for k in ks}
    crops = read_crops(ref, wanted)
    assert set(crops) == wanted
    some = crops[min(wanted)]
    assert some["crop_rgb"].shape == (50, 50, 3) and some["crop_depth_m"].shape == (50, 50)
    assert some["lifted_mass_g"] == by_index[min(wanted)]


def test_stopped_workers_are_told_apart_from_slow_grasps():
    """A row far above the median wall time (a SIGSTOP, a suspended machine) counts as stopped beyond the
    median; a slow grasp (5x the median) or a short pause under PAUSE_MIN_S does not."""
    from noodlesim.dataset.summarize import PAUSE_MIN_S, paused_seconds

    w = np.array([20.0] * 50 + [100.0, 950.0, 1000.0, float("nan")])
    assert paused_seconds(w) == (2, (950.0 - 20.0) + (1000.0 - 20.0))
    assert paused_seconds(np.array([1.0] * 9 + [0.9 * PAUSE_MIN_S])) == (0, 0.0)  # 270x, but under 300 s
    assert paused_seconds(np.array([])) == (0, 0.0)


def test_generation_cost_skips_unreadable_sidecars_and_missing_shards(ref, tmp_path):
    """The cost figures count only shards that are there with a readable sidecar (validate reports
    the others); a corrupt sidecar or a deleted shard is left out, never an exception."""
    import shutil

    from noodlesim.dataset.summarize import generation_cost

    ds = tmp_path / "ds"
    shutil.copytree(ref, ds)
    full = generation_cost(ds)
    assert full["shards"] == 10 and full["samples"] == N
    (ds / "meta" / "shards" / "shard-000003.json").write_text("{not json")
    (ds / "data" / "shard-000005.parquet").unlink()
    cost = generation_cost(ds)
    assert cost["shards"] == 8 and cost["samples"] == N - 2 * (N // 10)
    assert cost["worker_s"] < full["worker_s"]
    assert full["remaining_samples"] == 0 and full["remaining_worker_s"] == 0.0
    assert cost["remaining_samples"] == 2 * (N // 10)
    assert cost["remaining_worker_s"] == pytest.approx(cost["remaining_samples"] / cost["samples_per_active_worker_s"])


def test_generation_cost_counts_the_pile_builds_of_shards_lost_and_made_again(ref, tmp_path):
    """A pile is saved before its shards; a shard lost afterwards is made again on the kept pile, and its
    sidecar lists no build. The pile's own build_wall_s still counts in the worker time, and a shard made
    by a commit that did not record CPU seconds leaves the per-core rate out (NaN), never a wrong one."""
    import shutil

    from noodlesim.dataset.summarize import generation_cost

    ds = tmp_path / "ds"
    shutil.copytree(ref, ds)
    full = generation_cost(ds)
    sides = {p: json.loads(p.read_text()) for p in sorted((ds / "meta" / "shards").glob("shard-*.json"))}
    builder, side = next((p, v) for p, v in sides.items() if v["piles_built"])
    pile = side["piles_built"][0]
    build_s = json.loads((ds / "piles" / f"pile-{pile:06d}.json").read_text())["build_wall_s"]
    side = {**side, "piles_built": [], "wall_s": side["wall_s"] - build_s}  # as the shard made again
    side.pop("cpu_s")
    builder.write_text(json.dumps(side))
    cost = generation_cost(ds)
    assert cost["piles_built"] == full["piles_built"] - 1 and cost["piles"] == 4
    assert cost["piles_built_elsewhere"] == 1 and cost["elsewhere_build_s"] == pytest.approx(build_s)
    assert cost["worker_s"] == pytest.approx(full["worker_s"])
    assert cost["cpu_s"] is None and math.isnan(cost["samples_per_cpu_s"])


def test_a_failing_episode_is_kept_flagged(ref):
    """An exception inside an episode gives a row with NaN labels and the reason, never no row."""
    from noodlesim import snapshot
    from noodlesim.dataset.generate import config_from_info, read_info
    from noodlesim.episode import Episode

    cfg = config_from_info(read_info(ref))

    class Broken:
        def __init__(self, ep):
            self.frame = ep.frame

        def run(self, action):
            raise ValueError("boom")

    with Episode(snapshot.load(ref / "piles" / "pile-000000.npz"), cfg.episode) as ep:
        row = run_sample(Broken(ep), cfg, 3)
    assert row["flagged"] and row["unstable"] and math.isnan(row["lifted_mass_g"]) and math.isnan(row["load_mass_g"])
    assert json.loads(row["warnings"]) == {"exception": "ValueError: boom"}
    assert schema.decode_rgb_png(row["crop_rgb_png"]).shape == (50, 50, 3)
    assert row["crop_depth_png"] == _rows(ref)[3]["crop_depth_png"]  # same crop as the real sample


def test_bad_generate_values_name_the_option(ref, tmp_path):
    out = tmp_path / "x"
    for args in (
        ["--samples", "0"],
        ["--workers", "0"],
        ["--backend", "spark"],
        ["--fidelity", "medium"],
        ["--samples-per-pile", "0"],
        ["--samples-per-shard", "-1"],
        ["--seed", "-3"],
        ["--samples", "20000000"],
        ["--strips", "0"],
    ):  # the last two: GenerationConfig's range checks
        res = CliRunner().invoke(main, ["generate", "--out", str(out), *args])
        option = args[0]
        assert res.exit_code == 2, (args, res.output)
        assert f"Invalid value for '{option}'" in res.output or f"Invalid value for {option}:" in res.output, res.output
    assert not out.exists()  # nothing written
    res = CliRunner().invoke(main, ["generate", "--samples", str(N), "--out", str(ref), *TINY])
    assert res.exit_code == 2 and "exists and is not empty" in res.output and "--resume" in res.output
    res = CliRunner().invoke(
        main,
        ["generate", "--samples", str(N), "--out", str(ref), "--resume", *TINY[:-3], "--seed", "8", "--no-progress"],
    )
    assert (
        res.exit_code == 2 and "cannot resume" in res.output and "generation.seed: stored 7, requested 8" in res.output
    )
    res = CliRunner().invoke(main, ["validate", str(tmp_path / "nope")])
    assert res.exit_code == 2 and "does not exist" in res.output


def test_a_failing_task_stops_with_a_clear_message_and_keeps_what_is_done(tmp_path, monkeypatch):
    """A worker's exception (here: the pile cannot be built) ends the run with exit 1, says how to go on."""
    import noodlesim.dataset.generate as gen

    def broken(*args, **kwargs):
        raise RuntimeError("pile exploded")

    monkeypatch.setattr(gen, "_run_local", broken)
    res = CliRunner().invoke(main, ["generate", "--samples", "4", "--out", str(tmp_path / "f"), *TINY])
    assert res.exit_code == 1
    assert "pile exploded" in res.output and "--resume continues" in res.output
    assert (tmp_path / "f" / "meta" / "info.json").is_file()


def test_covering_generation_records_its_sampler_and_fit_and_refuses_another_on_resume(ref, tmp_path, experiment):
    """--actions covering with the reference dataset as the pilot: rows name their sampler, info.json
    holds the fit, validate and replay accept it, and a resume with another sampler or fit is refused."""
    from noodlesim.dataset.generate import fit_from_pilot

    out = tmp_path / "cov"
    base = ["--samples", 4, "--out", out, "--workers", 1, *TINY]
    res = _run("generate", *base, "--actions", "covering", "--uniform-samples", 2, "--pilot", ref)
    assert res.exit_code == 0, res.output
    info = json.loads((out / "meta" / "info.json").read_text())
    cfg = GenerationConfig.from_dict(info["generation"])
    assert info["schema_version"] == 2 and info["scene_preset"] == "custom"  # 12 strips: not a preset
    assert cfg.covering == fit_from_pilot(ref, cfg.scene, cfg.episode.action_space).to_dict()
    rows = _rows(out)
    assert [r["action_sampler"] for r in rows] == ["uniform", "uniform", "covering", "covering"]
    res = _run("validate", out)
    assert res.exit_code == 0 and "OK: 4 samples" in res.output, res.output
    res = _run("replay", out, "--sample", 3)
    assert res.exit_code == 0 and "reproduced exactly" in res.output and "note: the stored action" not in res.output, (
        res.output
    )
    for other in (["--actions", "uniform"], ["--actions", "covering", "--uniform-samples", 1, "--pilot", ref]):
        res = _run("generate", *base, *other, "--resume")
        assert res.exit_code == 2 and "cannot resume" in res.output, (other, res.output)
    res = _run("generate", *base, "--actions", "covering")
    assert res.exit_code == 2 and "--actions covering and --pilot go together" in res.output
    # experiments/dataset_report.py --forecast, as if the covering rows were not written yet: it draws the
    # covering actions the generator drew and labels them with the uniform rows' labels
    from noodlesim.dataset.summarize import read_scalars

    _, cols, _ = read_scalars(out)
    uni = cols["action_sampler"] == "uniform"
    fc = experiment("dataset_report").forecast_covering(out, {k: v[uni] for k, v in cols.items()}, k=2)
    assert fc["covering_samples_to_come"] == 2 and fc["uniform_rows_used"] == 2
    assert fc["mean_width_mm"] == pytest.approx(np.mean([r["width_mm"] for r in rows[2:]]))
    assert experiment("dataset_report").forecast_covering(out, cols, k=2) is None  # nothing left to forecast
    # the cost per sampler: the one shard holds both, its wall time is shared by row count
    from noodlesim.dataset.summarize import generation_cost

    cost = generation_cost(out, cols["wall_time_s"], cols["action_sampler"])
    by = cost["by_sampler"]
    assert sorted(by) == ["covering", "uniform"] and by["uniform"]["samples"] == by["covering"]["samples"] == 2
    assert by["uniform"]["worker_s"] == pytest.approx(cost["worker_s"] / 2) == by["covering"]["worker_s"]
    assert cost["remaining_worker_s"] == 0.0 and all(b["remaining_samples"] == 0 for b in by.values())


def test_shards_alternate_between_the_samplers_and_the_data_is_the_same(ref, tmp_path):
    """--shard-order alternate (the default) makes a shard of each sampler's part in turn, so a dataset
    read while it generates holds both; it is the dataset --shard-order index makes, row for row, pile
    byte for byte and meta/info.json."""
    from noodlesim.dataset.generate import GenerationError, shard_order

    made = {}
    for order in ("index", "alternate"):
        out = tmp_path / order
        res = _run(
            "generate", "--samples", 8, "--out", out, "--workers", 1, "--actions", "covering",
            "--uniform-samples", 4, "--pilot", ref, "--shard-order", order, "--strips", 12,
            "--samples-per-pile", 10, "--samples-per-shard", 2, "--seed", 7, "--no-progress",
        )  # fmt: skip
        assert res.exit_code == 0, res.output
        made[order] = out
    shards = sorted((made["alternate"] / "data").glob("shard-*.parquet"), key=lambda p: p.stat().st_mtime_ns)
    assert [int(p.name[6:12]) for p in shards] == [0, 2, 1, 3]  # uniform, covering, uniform, covering
    assert _same_rows(_rows(made["alternate"]), _rows(made["index"]))
    assert _pile_bytes(made["alternate"]) == _pile_bytes(made["index"])
    info = (made["alternate"] / "meta" / "info.json").read_text()
    assert info == (made["index"] / "meta" / "info.json").read_text()
    cfg = GenerationConfig.from_dict(json.loads(info)["generation"])
    assert shard_order(cfg, [1, 2, 3]) == [1, 2, 3]  # a resume: what is left, still alternating
    assert shard_order(cfg, [3, 2, 1, 0], "index") == [0, 1, 2, 3]
    uniform = GenerationConfig.from_dict(json.loads((ref / "meta" / "info.json").read_text())["generation"])
    assert shard_order(uniform, [4, 1, 7]) == [1, 4, 7]  # one sampler: ascending
    # what finishing costs is priced per sampler: a covering shard left costs the covering rate
    from noodlesim.dataset.summarize import generation_cost

    sides = [json.loads((made["index"] / "meta" / "shards" / f"shard-00000{i}.json").read_text()) for i in range(4)]
    (made["index"] / "data" / "shard-000003.parquet").unlink()
    cost = generation_cost(made["index"])
    cov, uni = cost["by_sampler"]["covering"], cost["by_sampler"]["uniform"]
    assert (cov["samples"], cov["remaining_samples"], uni["samples"], uni["remaining_samples"]) == (2, 2, 4, 0)
    assert cov["samples_per_active_worker_s"] == pytest.approx(2 / sides[2]["wall_s"])
    assert uni["samples_per_active_worker_s"] == pytest.approx(4 / (sides[0]["wall_s"] + sides[1]["wall_s"]))
    assert cost["remaining_worker_s"] == pytest.approx(sides[2]["wall_s"])  # 2 samples at shard 2's rate
    with pytest.raises(GenerationError, match="shard order.*alternate, index"):
        shard_order(cfg, [0], "random")


def test_an_unknown_backend_is_refused_before_anything_is_written(tmp_path):
    from noodlesim.dataset.generate import GenerationError, generate

    cfg = GenerationConfig(samples=2, samples_per_pile=2, samples_per_shard=2)
    with pytest.raises(GenerationError, match="backend: must be one of local, ray, got 'slurm'"):
        generate(tmp_path / "ds", cfg, backend="slurm")  # type: ignore[arg-type]
    assert not (tmp_path / "ds").exists()


def test_dataset_report_while_generating_then_on_a_corrupt_shard(ref, tmp_path, capsys, experiment):
    """experiments/dataset_report.py on a dataset whose last shard is not written yet: missing shards are
    counted, not failed, the replays reproduce, and the covering goal is pending with no covering rows.
    A corrupt shard then fails it, naming the file."""
    rep = experiment("dataset_report")
    ds = tmp_path / "ds"
    shutil.copytree(ref, ds)
    (ds / "data" / "shard-000009.parquet").unlink()
    (ds / "meta" / "shards" / "shard-000009.json").unlink()
    # strict by default: the final report of a dataset fails on a missing shard, naming it
    assert rep.main([str(ds), "--replays", "0", "--out", str(tmp_path / "strict")]) == 1
    strict = json.loads((tmp_path / "strict" / "report.json").read_text())
    assert not strict["validate"]["ok"] and "shard-000009" in strict["validate"]["verdict"]
    capsys.readouterr()
    args = [str(ds), "--partial", "--replays", "2", "--seed", "3", "--out", str(tmp_path / "r")]
    assert rep.main(args) == 0
    out = json.loads((tmp_path / "r" / "report.json").read_text())
    assert out["validate"]["verdict"].startswith("OK so far") and out["validate"]["missing_shards"] == 1
    assert [r["reproduced"] for r in out["replays"]] == [True, True]
    assert all(r["sample"] < N - N // 10 for r in out["replays"])  # drawn from the rows written
    assert out["goal"] == {"share_10_80_g": "pending", "share_60_80_g": "pending", "flagged": "pending"}
    assert (tmp_path / "r" / "summary.png").read_bytes()[:4] == b"\x89PNG"
    assert "2 of 2 reproduced exactly" in capsys.readouterr().out
    # the cost bullet is summarize's cost lines, the first as the bullet and the rest as its sub-bullets
    from noodlesim.dataset.summarize import cost_lines

    cost = cost_lines(out["summary"]["generation"])
    md = (tmp_path / "r" / "report.md").read_text().splitlines()
    at = md.index("- cost: " + cost[0])
    assert md[at + 1 : at + len(cost)] == ["  - " + line.strip() for line in cost[1:]]
    # a file missing from a pile whose shards are all written is a problem, not a generation under way
    pile0 = sorted((ds / "piles").glob("pile-000000*"))
    assert pile0
    moved = {f: f.read_bytes() for f in pile0}
    for f in pile0:
        f.unlink()
    assert rep.main([str(ds), "--partial", "--replays", "0"]) == 1
    assert "pile-000000" in capsys.readouterr().out
    for f, data in moved.items():
        f.write_bytes(data)
    (ds / "data" / "shard-000002.parquet").write_bytes(b"not parquet")
    assert rep.main([str(ds), "--partial", "--replays", "0"]) == 1
    assert "shard-000002" in capsys.readouterr().out


def test_dataset_report_goal_needs_covering_rows_and_compares_flags(experiment):
    goal = experiment("dataset_report").goal
    uni = {"samples": 10, "flagged_per_100": 1.0, "share_10_80_g": 0.3, "share_60_80_g": 0.02}
    cov = {"samples": 10, "flagged_per_100": 1.0, "share_10_80_g": 0.55, "share_60_80_g": 0.09}
    assert goal({"uniform": uni}) == {"share_10_80_g": "pending", "share_60_80_g": "pending", "flagged": "pending"}
    assert goal({"uniform": uni, "covering": cov}) == {
        "share_10_80_g": "met",
        "share_60_80_g": "missed",
        "flagged": "met",
    }
    assert goal({"uniform": uni, "covering": {**cov, "flagged_per_100": 2.0}})["flagged"] == "missed"


def test_summarize_names_an_unreadable_shard(ref, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(ref, ds)
    (ds / "data" / "shard-000004.parquet").write_bytes(b"PAR1 truncated")
    before = sorted(p.name for p in ds.rglob("*"))
    res = CliRunner().invoke(main, ["summarize", str(ds)])
    assert res.exit_code != 0 and "shard-000004.parquet: unreadable shard" in res.output
    assert "noodlesim validate" in res.output
    assert sorted(p.name for p in ds.rglob("*")) == before  # nothing written, nothing removed


def test_cost_lines_say_every_figure_of_a_generation_in_words():
    from noodlesim.dataset.summarize import cost_lines

    sampler = {"samples_per_active_worker_s": 0.1, "remaining_worker_s": 3600.0}
    uniform = {**sampler, "samples": 50, "remaining_samples": 0}
    g: dict = {
        "shards": 3, "samples": 75, "piles": 4, "worker_s": 7200.0, "worker_processes": 2,
        "samples_per_worker_s": 75 / 7200, "piles_built_elsewhere": 1, "elsewhere_build_s": 90.0,
        "cpu_s": None, "paused_rows": 2, "paused_builds": 1, "paused_s": 1800.0,
        "samples_per_active_worker_s": 75 / 5400, "remaining_samples": 25, "remaining_worker_s": 7200.0,
        "by_sampler": {
            "covering": {**sampler, "samples": 25, "remaining_samples": 25},
            "uniform": uniform,
        },
    }  # fmt: skip
    lines = cost_lines(g)
    assert lines[0].startswith("75 samples on 4 piles in 2.00 worker-hours over 2 worker processes: 0.010")
    assert all(line.startswith("  ") for line in lines[1:])
    text = "\n".join(lines)
    assert "1 pile builds (0.03 h) of shards lost and made again" in text
    assert "no CPU time recorded" in text and "CPU-hours" not in text
    assert "of which 0.50 h stopped (2 rows and 1 pile builds over 10x the median" in text
    assert "0.014 samples/s per working worker" in text
    assert "  covering: 25 samples, 0.100 samples/s per working worker, 25 to make" in lines
    assert "to finish: 25 samples, about 2 worker-hours at the working rate of each sampler" in text
    g.update(cpu_s=3600.0, samples_per_cpu_s=75 / 3600, paused_rows=0, paused_builds=0, remaining_samples=0)
    g.update(piles_built_elsewhere=0, by_sampler={"uniform": uniform})
    assert cost_lines(g)[1:] == ["  1.00 CPU-hours: 0.021 samples/s per core"]
    assert cost_lines({**g, "shards": 0}) == []
