"""learn.recrop: crops cut again from the stored pile frames of a real `noodlesim generate` output."""

import json

from noodlesim import sample
from noodlesim.config import CameraConfig
from noodlesim.rendering import crop_rgbd

import numpy as np
import pyarrow.parquet as pq
import pytest

from learn.data import DatasetError, load_samples
from learn.recrop import camera_of, main, pile_frame, recrop


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from noodlesim.cli import main as noodlesim_main

    from click.testing import CliRunner

    data = tmp_path_factory.mktemp("recrop") / "ds"
    args = ["generate", "--samples", "4", "--strips", "12", "--samples-per-pile", "2", "--samples-per-shard", "2"]
    res = CliRunner().invoke(
        noodlesim_main, [*args, "--seed", "3", "--workers", "1", "--no-progress", "--out", str(data)]
    )
    assert res.exit_code == 0, res.output
    return data


def test_a_recrop_at_the_stored_geometry_gives_the_stored_crops_to_the_frame_quantisation(dataset, tmp_path):
    rec = recrop(dataset, tmp_path / "same", 0.100, progress=False)
    assert rec["rows"] == 4 and rec["shards"] == 2
    # the frame is stored as 8-bit RGB and 0.1 mm depth; the episode cut its crop from the float render
    assert rec["max_abs_diff_rgb"] <= 1 and rec["max_abs_diff_depth_m"] <= 1.5e-4, rec
    a, b = load_samples(dataset, verbose=False), load_samples(tmp_path / "same", verbose=False)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.actions, b.actions)
    assert np.abs(a.rgb.astype(int) - b.rgb).max() <= 1


def test_a_wider_recrop_is_cut_from_the_frame_and_recorded_in_info_json(dataset, tmp_path):
    out = tmp_path / "wide"
    rec = recrop(dataset, out, 0.150, progress=False)
    assert "max_abs_diff_rgb" not in rec  # only measured at the source's own geometry
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["camera"]["crop_side_m"] == 0.150 and info["camera"]["crop_px"] == 50
    assert info["recrop"]["source_crop_side_m"] == 0.100 and info["recrop"]["crop_side_m"] == 0.150
    src, new = (
        pq.read_table(dataset / "data" / "shard-000000.parquet"),
        pq.read_table(out / "data" / "shard-000000.parquet"),
    )
    assert src.schema == new.schema
    for col in src.column_names:  # every column but the crops is the source's, byte for byte
        if col not in ("crop_rgb_png", "crop_depth_png"):
            assert src.column(col).equals(new.column(col)), col
    row = src.slice(0, 1).to_pylist()[0]
    camera, _ = camera_of(info)
    expect = crop_rgbd(
        pile_frame(dataset, row["pile_index"], camera), row["x_m"], row["y_m"], CameraConfig(crop_side_m=0.150)
    )
    got_rgb = sample.decode_rgb_png(new.column("crop_rgb_png")[0].as_py())
    assert np.array_equal(got_rgb, sample.crop_to_uint8_rgb(expect))
    old_rgb = sample.decode_rgb_png(row["crop_rgb_png"])
    assert not np.array_equal(got_rgb, old_rgb)  # a wider view, resampled to the same 50 px
    # kept as it is when asked again; another geometry into the same folder is refused
    assert recrop(dataset, out, 0.150, progress=False) == info["recrop"]
    with pytest.raises(DatasetError, match="another recrop"):
        recrop(dataset, out, 0.120, progress=False)


def test_bad_input_names_the_option_and_writes_nothing(dataset, tmp_path, capsys):
    assert main(["--data", str(dataset), "--out", str(tmp_path / "x"), "--crop-side-mm", "2"]) == 2
    assert "--crop-side-mm: must be a number in [5, 1000] mm, got 2.0" in capsys.readouterr().err
    assert main(["--data", str(dataset), "--out", str(tmp_path / "x"), "--crop-side-mm", "100", "--crop-px", "2"]) == 2
    assert "--crop-px: must be an integer in [4, 1024]" in capsys.readouterr().err
    assert main(["--data", str(tmp_path), "--out", str(tmp_path / "x"), "--crop-side-mm", "100"]) == 2
    assert "not a noodlesim dataset" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    # a frozen view has no piles/: its frames must be named
    view = tmp_path / "view"
    (view / "meta").mkdir(parents=True)
    (view / "meta" / "info.json").write_text((dataset / "meta" / "info.json").read_text())
    (view / "data").mkdir()
    for p in (dataset / "data").glob("*.parquet"):
        (view / "data" / p.name).write_bytes(p.read_bytes())
    with pytest.raises(DatasetError, match="frame cannot be read"):
        recrop(view, tmp_path / "v1", 0.1, progress=False)
    assert not (tmp_path / "v1").exists()
    assert recrop(view, tmp_path / "v2", 0.1, frames=dataset, progress=False)["max_abs_diff_rgb"] <= 1
    # an --out that holds other files is refused before any crop is cut, and keeps them
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("ours")
    assert main(["--data", str(dataset), "--out", str(busy), "--crop-side-mm", "150"]) == 2
    assert f"--out {busy}: exists and holds files" in capsys.readouterr().err
    assert [p.name for p in busy.iterdir()] == ["notes.txt"] and not (tmp_path / "busy.partial").exists()


def test_crop_views_draws_the_same_grasps_in_each_view(dataset, tmp_path, experiment):
    views = experiment("crop_views")
    wide = tmp_path / "wide"
    recrop(dataset, wide, 0.150, progress=False)
    out = tmp_path / "crops.png"
    picks = views.draw([dataset, wide], 2, 0, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(picks) == 2 and set(picks) <= set(load_samples(dataset, verbose=False).sample_index.tolist())
    with pytest.raises(SystemExit):
        views.main([str(dataset), "--rows", "0", "--out", str(out)])


def test_learn_trains_on_a_view_of_another_pixel_count(dataset, tmp_path):
    """A 32 px view: the autoencoder's decoders follow the data's crops, the estimator reads that
    autoencoder, and the run says which crops it knows."""
    from learn.runs import WeightModel
    from learn.train import main as train_main

    view = tmp_path / "px32"
    recrop(dataset, view, 0.100, crop_px=32, progress=False)
    assert load_samples(view, verbose=False).rgb.shape[1:] == (32, 32, 3)
    one = ["--data", str(view), "--epochs", "1", "--batch-size", "2", "--max-steps", "1", "--val-fraction", "0"]
    assert train_main(["autoencoder", "--out", str(tmp_path / "ae"), *one]) == 0
    ae_cfg = json.loads((tmp_path / "ae" / "config.json").read_text())
    assert ae_cfg["model"]["crop_px"] == 32 and ae_cfg["crop"] == {"crop_px": 32, "crop_side_m": 0.1}
    assert train_main(["estimator", "--out", str(tmp_path / "est"), "--autoencoder", str(tmp_path / "ae"), *one]) == 0
    wm = WeightModel.from_run(tmp_path / "est")
    assert (wm.crop_px, wm.crop_side_m) == (32, 0.1)
    s = load_samples(view, verbose=False)
    mean, std = wm.predict(s.rgb[0], s.depth_m[0], np.array([[50.0, 0.02, 0.0, 0.0]]))
    assert np.isfinite(mean).all() and (std > 0).all()


def test_a_frame_that_is_not_the_rows_pile_is_refused(dataset, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(dataset, bad)
    frame = bad / "piles" / "pile-000000_rgb.png"
    rgb = sample.decode_rgb_png(frame.read_bytes()).copy()
    rgb[0, 0] ^= 1
    frame.write_bytes(sample.encode_rgb_png(rgb))
    with pytest.raises(DatasetError, match="rgb_png does not match the sha256"):
        recrop(dataset, tmp_path / "v1", 0.15, frames=bad, progress=False)
    other = tmp_path / "other"
    shutil.copytree(dataset, other)
    meta_path = other / "piles" / "pile-000000.json"
    meta = json.loads(meta_path.read_text())
    meta["pile_seed"] += 1
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="another dataset than --data"):
        recrop(dataset, tmp_path / "v2", 0.15, frames=other, progress=False)
    assert not (tmp_path / "v1").exists() and not (tmp_path / "v2").exists()


def test_training_on_crops_wider_than_the_autoencoder_reads_names_the_data(dataset, tmp_path, capsys):
    from learn.train import main as train_main

    wide = tmp_path / "wide"
    recrop(dataset, wide, 0.150, crop_px=100, progress=False)
    assert train_main(["autoencoder", "--data", str(wide), "--out", str(tmp_path / "ae")]) == 2
    err = capsys.readouterr().err
    assert "--data: crops of 100 px; the autoencoder reads 4-64 px" in err and "learn.recrop --crop-px 64" in err
    assert train_main(["estimator", "--data", str(wide), "--end-to-end", "--out", str(tmp_path / "est")]) == 2
    assert "--data: crops of 100 px" in capsys.readouterr().err
