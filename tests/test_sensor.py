"""noodlesim.sensor: a stereo RGB-D sensor's errors on synthetic frames, and in the benchmark."""

import json

from noodlesim import sensor
from noodlesim.bench import BenchConfig, run_bench
from noodlesim.bench.config import upgrade_config
from noodlesim.config import ConfigError, SceneConfig
from noodlesim.rendering import CameraModel, RgbdFrame
from noodlesim.sensor import SENSOR_PRESETS, SensorNoiseConfig, observe, stereo_shadows

import numpy as np
import pandas as pd
import pytest

import learn  # noqa: F401  (torch before any MuJoCo EGL context)

FOCAL_PX = 500.0


def _frame(depth_m, rgb=None) -> RgbdFrame:
    """A top-down camera (f = 500 px) over the depth image ``depth_m``."""
    depth_m = np.asarray(depth_m, np.float32)
    h, w = depth_m.shape
    k = np.array([[FOCAL_PX, 0.0, w / 2 - 0.5], [0.0, FOCAL_PX, h / 2 - 0.5], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[2, 3] = 0.5
    if rgb is None:
        rgb = np.full((h, w, 3), 128, np.uint8)
    return RgbdFrame(rgb, depth_m, CameraModel(w, h, k, pose))


def test_the_exact_sensor_returns_the_frame_itself_and_presets_and_fields_are_checked():
    frame = _frame(np.full((8, 8), 0.5))
    assert observe(frame, SENSOR_PRESETS["none"], np.random.default_rng(0)) is frame
    assert SENSOR_PRESETS["none"].exact and not SENSOR_PRESETS["d435"].exact
    with pytest.raises(ConfigError, match="sensor_noise: must be one of none, d435, d435-shadows, got 'kinect'"):
        sensor.sensor_preset("kinect")
    with pytest.raises(ConfigError, match="disparity_rms_px"):
        SensorNoiseConfig(disparity_rms_px=-0.1)
    with pytest.raises(ConfigError, match="baseline_m"):
        SensorNoiseConfig(baseline_m=0.0)
    with pytest.raises(ConfigError, match="shadows: must be true or false"):
        SensorNoiseConfig(shadows="yes")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="finite depths > 0"):
        observe(_frame(np.zeros((4, 4))), SENSOR_PRESETS["d435"], np.random.default_rng(0))


def test_the_depth_noise_grows_with_the_square_of_the_distance_as_the_disparity_model_says():
    cfg = SensorNoiseConfig(disparity_rms_px=0.08, baseline_m=0.05)  # white, unquantised
    for z in (0.3, 0.6):
        noisy = observe(_frame(np.full((200, 200), z)), cfg, np.random.default_rng(1))
        rms = float(np.std(noisy.depth_m.astype(np.float64) - z))
        assert rms == pytest.approx(cfg.depth_rms_m(z, FOCAL_PX), rel=0.03)
    assert cfg.depth_rms_m(0.6, FOCAL_PX) / cfg.depth_rms_m(0.3, FOCAL_PX) == pytest.approx(4.0)
    assert cfg.depth_rms_m(0.5, FOCAL_PX) == pytest.approx(0.0008)  # the top camera's floor: 0.8 mm


def test_correlated_noise_keeps_its_rms_and_neighbours_agree():
    z = 0.5
    cfg = SensorNoiseConfig(disparity_rms_px=0.08, correlation_px=1.0)
    noise = observe(_frame(np.full((300, 300), z)), cfg, np.random.default_rng(2)).depth_m.astype(np.float64) - z
    assert float(noise.std()) == pytest.approx(cfg.depth_rms_m(z, FOCAL_PX), rel=0.1)
    lag1 = np.corrcoef(noise[:, :-1].ravel(), noise[:, 1:].ravel())[0, 1]
    assert lag1 == pytest.approx(np.exp(-1 / 4), abs=0.05)  # a Gaussian blur of sigma 1 px: exp(-1/(4 sigma^2))


def test_depth_is_reported_in_units_and_colour_in_8_bits_and_a_seed_fixes_the_view():
    rgb = np.random.default_rng(3).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    frame = _frame(np.random.default_rng(4).uniform(0.45, 0.5, (64, 64)), rgb)
    cfg = SENSOR_PRESETS["d435"]
    a = observe(frame, cfg, np.random.default_rng(5))
    b = observe(frame, cfg, np.random.default_rng(5))
    c = observe(frame, cfg, np.random.default_rng(6))
    assert np.array_equal(a.depth_m, b.depth_m) and np.array_equal(a.rgb, b.rgb)
    assert not np.array_equal(a.depth_m, c.depth_m)
    mm = a.depth_m.astype(np.float64) * 1e3
    assert np.allclose(mm, np.round(mm), atol=1e-3)  # whole millimetres
    assert a.rgb.dtype == np.uint8 and a.rgb.shape == rgb.shape
    diff = a.rgb.astype(float) - rgb
    assert float(diff[(rgb > 10) & (rgb < 245)].std()) == pytest.approx(cfg.rgb_rms, rel=0.1)
    assert a.camera is frame.camera and a is not frame
    assert np.array_equal(frame.depth_m, _frame(frame.depth_m).depth_m)  # the input is left alone
    v0, v0_again, v1 = (sensor.view_rng(7, 3, j).standard_normal(4) for j in (0, 0, 1))
    assert np.array_equal(v0, v0_again) and not np.array_equal(v0, v1)


def test_a_nearer_step_shadows_the_pixels_at_its_left_as_wide_as_its_disparity_step():
    depth = np.full((5, 60), 0.50)
    depth[:, 30:] = 0.40  # a step 10 cm nearer, from u = 30 on
    fb = FOCAL_PX * 0.05
    hidden = stereo_shadows(depth, fb)
    step_px = fb / 0.40 - fb / 0.50  # 12.5 px
    row = np.flatnonzero(hidden[0])
    assert row.tolist() == list(range(30 - int(np.ceil(step_px)) + 1, 30))  # the 12 floor pixels left of the edge
    assert (hidden == hidden[0]).all()
    flipped = stereo_shadows(depth[:, ::-1], fb)  # the step's far side at its right: not seen by this imager's partner
    assert not flipped.any()
    cfg = SensorNoiseConfig(shadows=True)
    seen = observe(_frame(depth), cfg, np.random.default_rng(0)).depth_m
    # a shadow is filled as the farther surface it lies on: the floor
    assert np.allclose(seen[:, :30], 0.50) and np.allclose(seen[:, 30:], 0.40)
    far = depth.copy()
    far[:, :20] = 30.0  # the renderer's far plane, beyond the sensor's range: left as rendered, hides nothing
    assert np.array_equal(
        observe(_frame(far), cfg, np.random.default_rng(0)).depth_m[:, :20], far[:, :20].astype(np.float32)
    )


class _Recorder:
    """Predicts 15 g with std 5 g for every action (every target's choice is the same grasp) and keeps
    the depth crops it was shown."""

    def __init__(self):
        self.crops = []

    def encode(self, rgb, depth_m):
        self.crops.append(np.array(depth_m))
        return np.zeros((len(rgb), 4), np.float32)

    def score(self, code, actions):
        return np.full(len(actions), 15.0), np.full(len(actions), 5.0)


def test_the_benchmark_policy_sees_the_noisy_view_one_per_pile_and_the_grasp_is_the_same(tmp_path):
    runs = {}
    for name in ("none", "d435-shadows"):
        cfg = BenchConfig(
            policy="paper",
            run="in-memory",
            targets_g=(10, 20),
            trials=1,
            scene=SceneConfig(strips=12),
            depths_m=(0.005,),
            sensor_noise=name,
        )
        rec = _Recorder()
        run_bench(tmp_path / name, cfg, estimator=rec)
        assert json.loads((tmp_path / name / "config.json").read_text())["sensor_noise"] == name
        seen = "seen through sensor d435-shadows" in (tmp_path / name / "table.md").read_text()
        assert seen == (name != "none")  # the report says what the policy saw
        runs[name] = (rec.crops, pd.read_csv(tmp_path / name / "trials.csv"))
    (exact, df_exact), (noisy, df_noisy) = runs["none"], runs["d435-shadows"]
    assert len(exact) == len(noisy) == 1  # one view a pile, scored once for both targets
    diff = noisy[0].astype(np.float64) - exact[0]
    assert 2e-4 < float(np.median(np.abs(diff))) < 3e-3  # about a millimetre
    cols = ["x_m", "y_m", "width_mm", "depth_m", "lifted_mass_g", "load_mass_g", "n_clear"]
    pd.testing.assert_frame_equal(df_exact[cols], df_noisy[cols])  # the same grasp lifts the same strips
    with pytest.raises(Exception, match="sensor_noise"):
        run_bench(
            tmp_path / "none", BenchConfig(**{**vars(cfg), "sensor_noise": "d435"}), estimator=_Recorder(), resume=True
        )


def test_a_benchmark_from_before_sensor_noise_resumes_with_the_exact_view():
    assert upgrade_config({"policy": "random"})["sensor_noise"] == "none"


def test_the_sensor_robustness_study_cuts_the_datasets_own_crops_again_and_scores_every_sensor(tmp_path, experiment):
    from noodlesim.cli import main

    from click.testing import CliRunner

    data = tmp_path / "ds"
    args = ["generate", "--samples", "12", "--strips", "6", "--samples-per-pile", "4", "--samples-per-shard", "4"]
    res = CliRunner().invoke(main, [*args, "--seed", "3", "--out", str(data), "--workers", "1", "--no-progress"])
    assert res.exit_code == 0, res.output
    study = experiment("sensor_robustness")
    out = tmp_path / "study"
    study.main(["--data", str(data), "--out", str(out), "--epochs", "1", "--test-fraction", "0", "--no-progress"])
    record = json.loads((out / "results.json").read_text())
    assert record["exact_crops_equal_stored"] == {"rgb": 12, "depth": 12, "of": 12}  # the pipeline is the dataset's
    assert record["rows"] == {"train": 8, "val": 4, "piles": 3}
    assert set(record["results"]) == {"none", "d435-shadows"}
    for trained in record["results"].values():
        scored = trained["scored_on"]
        assert set(scored) == {"none", "d435", "d435-shadows"} and scored["none"]["shift_from_exact_g"] == 0.0
        assert all(np.isfinite(s["nll"]) and s["shift_from_exact_g"] >= 0 for s in scored.values())
        assert set(trained["controls"]) == {"depth: each crop's median", "depth: one median"}
    assert (out / "sensor-robustness.png").stat().st_size > 0 and (out / "data" / "view.json").is_file()


def test_reports_and_comparisons_name_the_sensor_a_policy_saw_through():
    from noodlesim.bench.report import policy_notes

    paper = BenchConfig(policy="paper", run="in-memory", sensor_noise="d435").to_dict()
    portion = BenchConfig(policy="portion", run="in-memory", sensor_noise="d435-shadows").to_dict()
    exact = BenchConfig(policy="paper", run="in-memory").to_dict()
    notes = policy_notes({"a": {"config": paper}, "b": {"config": portion}, "c": {"config": exact}})
    assert notes["a"] == " (sensor d435)"
    assert notes["b"].startswith(" (inner robust") and notes["b"].endswith(", sensor d435-shadows)")
    assert "c" not in notes
