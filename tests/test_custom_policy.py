"""A user's own policy in the benchmark (``--policy custom --policy-factory SPEC``), the paths that name
user code (noodlesim.plugins), and the example policy of examples/power_law_policy.py."""

import json
import os
import shutil
import sys
from pathlib import Path

from noodlesim import plugins
from noodlesim.bench import BenchConfig, run_bench
from noodlesim.bench.config import BenchError
from noodlesim.cli import main
from noodlesim.config import ConfigError, SceneConfig
from noodlesim.policy import CUSTOM_POLICY, PolicyContext, PolicyError, custom_policy, make_policy
from noodlesim.rendering import RgbdCamera
from noodlesim.scene import build_scene, new_data

import mujoco
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

import learn  # noqa: F401  (torch before any MuJoCo EGL context)

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "power_law_policy.py"
MY_ESTIMATOR = EXAMPLE.parent / "my_estimator.py"
TINY = ["--strips", "12", "--targets", "10,20", "--trials", "2", "--no-progress"]


def _example():
    return sys.modules[plugins.resolve(f"{EXAMPLE}:make_policy", "policy_factory").__module__]


# ------------------------------------------------------------------------------------ plugins
def test_a_path_names_a_module_attribute_or_a_file_attribute(tmp_path):
    assert plugins.resolve("noodlesim.policy:make_policy", "f") is make_policy
    f = tmp_path / "mine.py"
    f.write_text(
        "def factory(**kwargs):\n    return kwargs\n\nclass K:\n    class Inner:\n        make = staticmethod(factory)\n"
    )
    made = plugins.resolve(f"{f}:factory", "f")
    assert made(a=1) == {"a": 1}
    assert plugins.resolve(f"{f}:K.Inner.make", "f") is made  # dotted, and the file loaded once
    assert plugins.source_file(f"{f}:factory", "f") == f.resolve()
    assert plugins.source_file("noodlesim.policy:make_policy", "f") == Path(
        str(sys.modules["noodlesim.policy"].__file__)
    )
    # a relative file is read from the working directory
    assert plugins.source_file(f"{os.path.relpath(f)}:factory", "f") == f.resolve()


def test_a_file_or_module_edited_since_it_was_loaded_is_loaded_again(tmp_path, monkeypatch):
    f = tmp_path / "versions.py"
    f.write_text("def version(**kwargs):\n    return 1\n")
    assert plugins.resolve(f"{f}:version", "f")() == 1
    f.write_text("def version(**kwargs):\n    return 2  # edited\n")
    assert plugins.resolve(f"{f}:version", "f")() == 2
    monkeypatch.syspath_prepend(str(tmp_path))
    m = tmp_path / "versioned_user_module.py"
    m.write_text("def version(**kwargs):\n    return 1\n")
    assert plugins.resolve("versioned_user_module:version", "f")() == 1
    m.write_text("def version(**kwargs):\n    return 2  # edited\n")
    assert plugins.resolve("versioned_user_module:version", "f")() == 2


@pytest.mark.parametrize(
    "spec, message",
    [
        ("noodlesim.policy", "must be 'module:attribute' or 'file.py:attribute'"),
        (":make", "must be 'module:attribute'"),
        ("noodlesim.policy:", "must be 'module:attribute'"),
        ("no_such_module_here:f", "no module 'no_such_module_here'"),
        ("noodlesim.policy:no_such_thing", "no attribute 'no_such_thing'"),
        ("noodlesim.policy:TOLERANCE_REL", "is not callable"),
        ("missing/file.py:f", "no file missing/file.py"),
    ],
)
def test_a_bad_path_names_its_field(spec, message):
    with pytest.raises(ValueError, match=f"^policy_factory: .*{message}"):
        plugins.resolve(spec, "policy_factory")


def test_an_import_that_fails_inside_the_users_module_is_not_reported_as_a_missing_module(tmp_path, monkeypatch):
    (tmp_path / "broken_user_module.py").write_text("import no_such_dependency_anywhere\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError, match="no_such_dependency_anywhere"):
        plugins.resolve("broken_user_module:f", "policy_factory")


# ------------------------------------------------------------------------------------ factories
def test_a_factory_must_take_estimator_and_depths_and_return_something_that_chooses(tmp_path):
    f = tmp_path / "factories.py"
    f.write_text(
        "def positional(a):\n    return a\n\n"
        "def not_a_policy(estimator=None, depths_m=None):\n    return 42\n\n"
        "class P:\n    name = 'p'\n    def __init__(self, estimator, depths_m):\n        self.depths_m = depths_m\n"
        "    def choose(self, target_g, frame, context):\n        raise NotImplementedError\n"
    )
    with pytest.raises(PolicyError, match="policy_factory: .* must accept the keywords estimator, depths_m"):
        custom_policy(f"{f}:positional")
    with pytest.raises(PolicyError, match="policy_factory: .* returned int, which has no choose"):
        custom_policy(f"{f}:not_a_policy")
    p = make_policy(CUSTOM_POLICY, None, [0.01, 0.02], factory=f"{f}:P")
    assert type(p).__name__ == "P" and vars(p) == {"depths_m": [0.01, 0.02]}
    with pytest.raises(PolicyError, match="policy_factory: the 'custom' policy needs a factory"):
        make_policy(CUSTOM_POLICY, None, [0.01])


def test_the_config_takes_a_factory_only_for_the_custom_policy_and_fingerprints_its_file(tmp_path):
    with pytest.raises(ConfigError) as err:
        BenchConfig(policy="custom")
    assert err.value.field == "policy_factory"
    with pytest.raises(ConfigError, match="only for the 'custom' policy") as err:
        BenchConfig(policy="random", policy_factory=f"{EXAMPLE}:make_policy")
    assert err.value.field == "policy_factory"
    with pytest.raises(ConfigError, match="no file") as err:
        BenchConfig(policy="custom", policy_factory="nowhere/p.py:make_policy")
    cfg = BenchConfig(policy="custom", policy_factory=f"{EXAMPLE}:make_policy")
    assert cfg.policy_factory == f"{EXAMPLE}:make_policy"
    assert cfg.policy_factory_sha256 == plugins.source_sha256(f"{EXAMPLE}:make_policy", "f")
    # a stored config keeps its fingerprint (run.py's workers compare it with the file)
    stored = BenchConfig.from_dict({**cfg.to_dict(), "policy_factory_sha256": "0" * 64})
    assert stored.policy_factory_sha256 == "0" * 64
    # a portion's grasps may be the custom policy's
    portion = BenchConfig(policy="portion", portion_inner="custom", policy_factory=f"{EXAMPLE}:make_policy")
    assert portion.grasp_policy == "custom"
    # configs from before custom policies resume as they were
    old = {k: v for k, v in BenchConfig(policy="random").to_dict().items() if not k.startswith("policy_factory")}
    assert BenchConfig.from_dict(old) == BenchConfig(policy="random")


# ------------------------------------------------------------------------------------ the benchmark
def test_a_custom_policy_is_benchmarked_resumed_and_refused_after_its_file_changed(tmp_path):
    policy_file = tmp_path / "policies" / "power_law.py"
    policy_file.parent.mkdir()
    shutil.copy(EXAMPLE, policy_file)
    out = tmp_path / "bench"
    args = ["bench", "--policy", "custom", "--policy-factory", f"{policy_file}:make_policy", "--out", str(out), *TINY]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    df = pd.read_csv(out / "trials.csv")
    assert len(df) == 4 and set(df["policy"]) == {"custom"} and np.isfinite(df["lifted_mass_g"]).all()
    assert not df["flagged"].any()
    # the example's rule: a heavier target asks for a grasp the law predicts heavier, at the pile's highest spot
    by_target = df.groupby("target_g")["predicted_mean_g"].mean()
    assert by_target[20.0] > by_target[10.0] and (df["predicted_mean_g"] - df["target_g"]).abs().max() < 3.0
    assert df.groupby("trial")[["x_m", "y_m"]].nunique().le(2).all().all()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["policy_factory"] == f"{policy_file}:make_policy"  # as given
    assert cfg["policy_factory_sha256"] == plugins.source_sha256(cfg["policy_factory"], "f")
    sha = cfg["policy_factory_sha256"]
    assert f"Policy `custom` (`power_law.py:make_policy, sha256 {sha[:12]}`)" in (out / "table.md").read_text()

    # a trial replays from its file alone (the action is stored: no factory is loaded)
    r = CliRunner().invoke(
        main, ["replay", str(out), "--target-g", "20", "--trial", "1", "--pile-cache", str(tmp_path / "pc")]
    )
    assert r.exit_code == 0 and "reproduced exactly" in r.output, r.output

    # interrupted, then resumed: the same rows
    rows = df.set_index(["target_g", "trial"]).sort_index()
    (out / "trials" / "T20-K00001.json").unlink()
    r = CliRunner().invoke(main, [*args, "--resume"])
    assert r.exit_code == 0, r.output
    again = pd.read_csv(out / "trials.csv").set_index(["target_g", "trial"]).sort_index()
    cols = ["x_m", "y_m", "width_mm", "depth_m", "lifted_mass_g", "load_mass_g"]
    pd.testing.assert_frame_equal(again[cols], rows[cols])

    # the policy's file changed: the command line and a worker both refuse, and nothing is lost
    (out / "trials" / "T20-K00001.json").unlink()
    before = sorted(p.name for p in (out / "trials").iterdir())
    policy_file.write_text(policy_file.read_text() + "\n# tuned\n")
    r = CliRunner().invoke(main, [*args, "--resume"])
    assert r.exit_code != 0 and "policy_factory_sha256" in r.output, r.output
    stored = BenchConfig.from_dict(json.loads((out / "config.json").read_text()))
    with pytest.raises(BenchError, match="policy_factory: the source of .* changed since this benchmark started"):
        run_bench(out, stored, resume=True)
    assert sorted(p.name for p in (out / "trials").iterdir()) == before


def test_custom_policy_option_errors_name_the_option_and_write_nothing(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def positional(a):\n    return a\n")
    for extra, needle in (
        ([], "--policy-factory"),
        (["--policy-factory", "nowhere/p.py:make_policy"], "--policy-factory"),
        (["--policy-factory", f"{EXAMPLE}"], "--policy-factory"),
        (["--policy-factory", f"{bad}:positional"], "estimator, depths_m"),
    ):
        out = tmp_path / "x"
        r = CliRunner().invoke(main, ["bench", "--policy", "custom", "--out", str(out), *TINY, *extra])
        assert r.exit_code != 0 and needle in r.output, (extra, r.output)
        assert not out.exists(), extra
    r = CliRunner().invoke(
        main, ["bench", "--policy", "random", "--policy-factory", f"{EXAMPLE}:make_policy", "--out", str(out), *TINY]
    )
    assert r.exit_code == 2 and "--policy-factory" in r.output and "only for the 'custom' policy" in r.output


def test_a_portion_picks_with_a_custom_inner_policy(tmp_path):
    cfg = BenchConfig(
        policy="portion",
        portion_inner="custom",
        policy_factory=f"{EXAMPLE}:make_policy",
        targets_g=(10,),
        trials=1,
        scene=SceneConfig(strips=12),
        portion_max_grasps=2,
    )
    s = run_bench(tmp_path / "portion", cfg)
    row = json.loads(next((tmp_path / "portion" / "trials").iterdir()).read_text())
    assert s["trials_done"] == 1 and row["policy"] == "portion" and 1 <= row["grasps"] <= 2
    assert np.isfinite(row["lifted_mass_g"]) and not row["flagged"], row["warnings"]


# ------------------------------------------------------------------------------------ the example
def test_the_example_fit_recovers_a_known_power_law():
    ex = _example()
    rng = np.random.default_rng(0)
    w, d = rng.uniform(30, 80, 400), rng.uniform(0.0025, 0.055, 400)
    f = ex.fit(w, d, ex.power_law_g(w, d, 7.0, 3.0, 1.5))
    assert (f["c_g"], f["p_width"], f["q_depth"]) == pytest.approx((7.0, 3.0, 1.5), rel=1e-6)
    assert f["mae_g"] < 1e-6 and f["r2"] == pytest.approx(1.0) and f["rows"] == 400


def test_the_example_fits_a_dataset_from_its_command_line(tmp_path, capsys):
    ex = _example()
    fixture = Path(__file__).resolve().parent / "fixtures" / "dataset-v03c-d73b645"
    with pytest.raises(SystemExit, match="usable covering rows"):  # the fixture holds too few grasps
        ex.main(["--fit", str(fixture), "--sampler", "covering"])
    with pytest.raises(SystemExit, match="no data/shard"):
        ex.main(["--fit", str(tmp_path)])


def test_the_example_policy_chooses_the_depth_its_law_inverts():
    ex = _example()
    policy = ex.make_policy(estimator=None, depths_m=[0.01, 0.02, 0.03, 0.04, 0.05])

    scene = build_scene(SceneConfig(strips=0))  # an empty bin: the policy reads only the depth image
    with RgbdCamera(scene.model, scene.config.camera) as cam:
        data = new_data(scene)
        mujoco.mj_forward(scene.model, data)
        frame = cam.render(data)
    ctx = PolicyContext(bin=scene.config.bin, camera=scene.config.camera)
    d = policy.choose(30.0, frame, ctx)
    grid = ex.power_law_g(np.array([d.action.width_mm]), np.array([d.action.depth_m]))
    assert d.predicted_mean_g == pytest.approx(float(grid[0]))
    assert abs(d.predicted_mean_g - 30.0) < 3.0 and d.action.depth_m in policy.depths_m
    d.action.validate(ctx.action_space, ctx.bin)


def test_policy_options_reach_the_factory_as_text_and_are_part_of_the_config(tmp_path):
    f = tmp_path / "scaled.py"
    f.write_text(
        "class P:\n    name = 'scaled'\n    def __init__(self, scale):\n        self.scale = scale\n"
        "    def choose(self, target_g, frame, context):\n        raise NotImplementedError\n\n"
        "def make(estimator=None, depths_m=None, scale='1'):\n    return P(float(scale))\n"
    )
    spec = f"{f}:make"
    p = make_policy(CUSTOM_POLICY, None, [0.01], factory=spec, factory_options={"scale": "2.5"})
    assert vars(p) == {"scale": 2.5}
    with pytest.raises(PolicyError, match="must accept the keywords estimator, depths_m, width"):
        make_policy(CUSTOM_POLICY, None, [0.01], factory=spec, factory_options={"width": "60"})
    cfg = BenchConfig(policy="custom", policy_factory=spec, policy_options=(("scale", "2.5"), ("alpha", "x")))
    assert cfg.policy_options == (("alpha", "x"), ("scale", "2.5"))  # sorted: one config whatever the order
    assert cfg.to_dict()["policy_options"] == {"alpha": "x", "scale": "2.5"}
    assert BenchConfig.from_dict(cfg.to_dict()) == cfg
    for options, problem in (
        ((("estimator", "x"),), "not a keyword the factory can take"),
        ((("not a name", "x"),), "not a keyword the factory can take"),
        ((("a", 1),), "the value must be text"),
        ((("a", "1"), ("a", "2")), "a name given twice"),
    ):
        with pytest.raises(ConfigError, match=problem) as err:
            BenchConfig(policy="custom", policy_factory=spec, policy_options=options)
        assert err.value.field == "policy_options"
    with pytest.raises(ConfigError, match="only for the 'custom' policy") as err:
        BenchConfig(policy="random", policy_options=(("a", "1"),))
    assert err.value.field == "policy_options"
    out = tmp_path / "x"
    for extra, needle in (
        (["--policy-option", "no-equals-sign"], "--policy-option"),
        (["--policy-option", "width=60"], "estimator, depths_m, width"),
    ):
        r = CliRunner().invoke(
            main, ["bench", "--policy", "custom", "--policy-factory", spec, "--out", str(out), *TINY, *extra]
        )
        assert r.exit_code != 0 and needle in r.output, (extra, r.output)
        assert not out.exists()


def test_your_own_estimator_trains_and_drives_the_paper_policy_in_the_benchmark(tmp_path, capsys):
    from learn.synthetic import write_synthetic_dataset

    mine = sys.modules[plugins.resolve(f"{MY_ESTIMATOR}:make_policy", "policy_factory").__module__]
    data = write_synthetic_dataset(tmp_path / "syn", piles=6, per_pile=20)
    mine.main(["--data", str(data), "--out", str(tmp_path / "mine"), "--epochs", "2"])
    assert "validation MAE" in capsys.readouterr().out
    metrics = json.loads((tmp_path / "mine" / "metrics.json").read_text())
    assert metrics["train_rows"] > 0 and metrics["val_rows"] > 0 and np.isfinite(metrics["val_nll"])
    weights = tmp_path / "mine" / "model.safetensors"
    est = mine.CropCnnEstimator(weights)
    rgb, depth = np.zeros((3, 50, 50, 3), np.uint8), np.full((3, 50, 50), 0.45, np.float32)
    code = est.encode(rgb, depth)
    mean, std = est.score(code[:1], np.array([[60.0, 0.02, 0.0, 0.0], [40.0, 0.01, 0.0, 0.0]], np.float32))
    assert mean.shape == std.shape == (2,) and (std > 0).all()
    with pytest.raises(ValueError, match="weights: give --policy-option weights="):
        mine.make_policy()
    out = tmp_path / "bench"
    args = ["--policy", "custom", "--policy-factory", f"{MY_ESTIMATOR}:make_policy"]
    args += ["--policy-option", f"weights={weights}", "--policy-option", "objective=tolerance"]
    r = CliRunner().invoke(
        main, ["bench", *args, "--out", str(out), "--strips", "12", "--targets", "20", "--trials", "1", "--no-progress"]
    )
    assert r.exit_code == 0, r.output
    row = pd.read_csv(out / "trials.csv").iloc[0]
    assert not row["flagged"] and np.isfinite(row["lifted_mass_g"]) and np.isfinite(row["predicted_mean_g"])
    assert row["n_candidates"] > 1000  # the paper's grid, scored with the CNN
    assert json.loads((out / "config.json").read_text())["policy_options"] == {
        "objective": "tolerance",
        "weights": str(weights),
    }


def test_your_own_estimator_example_refuses_an_unknown_objective(tmp_path):
    mine = sys.modules[plugins.resolve(f"{MY_ESTIMATOR}:make_policy", "policy_factory").__module__]
    with pytest.raises(ValueError, match="objective: must be one of paper, tolerance, robust"):
        mine.make_policy(weights=str(tmp_path / "w.safetensors"), objective="greedy")


def test_the_closed_loop_study_runs_the_learning_free_policy_beside_the_others(tmp_path, experiment):
    cls = experiment("closed_loop_study")
    out = tmp_path / "cl"
    argv = ["--out", str(out), "--policies", "power-law,oracle", "--scene", "0.3", "--strips", "12"]
    argv += ["--targets", "10", "--trials", "1", "--oracle-budget", "2", "--depths", "5,15", "--no-progress"]
    assert cls.main(argv) == 0
    cfg = json.loads((out / "bench-power-law" / "config.json").read_text())
    assert cfg["policy"] == "custom" and cfg["policy_factory"] == f"{os.path.relpath(EXAMPLE)}:make_policy"
    assert cfg["depths_m"] == [0.005, 0.015] and cfg["scene"]["strips"] == 12
    text = (out / "report.md").read_text()
    assert "| Mean (ours, power-law) |" in text and "power_law_policy.py:make_policy, sha256" in text


def test_your_own_estimator_example_keeps_its_gradients_where_a_clamp_would_stall():
    """A head whose std has grown far too wide, or whose mean far too heavy, still gets a gradient back
    toward the labels: a clamped log-std trained to its clamp and stayed there (NLL 5.94 on real data)."""
    import torch

    mine = sys.modules[plugins.resolve(f"{MY_ESTIMATOR}:make_policy", "policy_factory").__module__]
    labels = torch.tensor([20.0, 25.0, 30.0, 35.0])
    actions = torch.tensor([[60.0, 0.03, 0.0, 0.0]] * 4)
    for bias, check in (
        ([0.0, 10.0], lambda g: g[1] > 0.05),  # mean 30 g, std ~290 g: narrow the std
        ([3.0, 0.0], lambda g: g[0] > 0.05),  # mean ~550 g, std ~20 g: lighten the mean
    ):
        model = mine.CropCnn()
        with torch.no_grad():
            model.head[-1].weight.zero_()
            model.head[-1].bias.copy_(torch.tensor(bias))
        mean, log_std = model.head_of(model.encode(torch.rand(4, 3, 50, 50), torch.zeros(4, 1, 50, 50)), actions)
        mine.gaussian_nll(mean, log_std, labels).backward()
        grad = model.head[-1].bias.grad
        assert grad is not None and check(grad), (bias, grad)  # gradient descent moves the bias against it


def test_a_ray_task_reads_a_relative_factory_from_the_drivers_working_directory(tmp_path, monkeypatch):
    """Ray may start its workers elsewhere: each task gets the driver's working directory (called here
    as the Ray worker calls it, without Ray)."""
    from noodlesim.bench.run import _ray_pile

    home = tmp_path / "checkout"
    (home / "examples").mkdir(parents=True)
    shutil.copy(EXAMPLE, home / "examples" / "power_law_policy.py")
    monkeypatch.chdir(home)
    out = tmp_path / "bench"
    cfg = BenchConfig(
        policy="custom",
        policy_factory="examples/power_law_policy.py:make_policy",
        targets_g=(10, 20),
        trials=1,
        scene=SceneConfig(strips=12),
    )
    run_bench(out, cfg, pile_cache=tmp_path / "piles")
    assert json.loads((out / "config.json").read_text())["policy_factory"] == "examples/power_law_policy.py:make_policy"
    (out / "trials" / "T20-K00000.json").unlink()
    monkeypatch.chdir(tmp_path)  # elsewhere: the relative path names no file here
    with pytest.raises(BenchError, match="no file examples/power_law_policy.py"):
        _ray_pile(str(out), 0, str(tmp_path / "piles"), None)
    assert _ray_pile(str(out), 0, str(tmp_path / "piles"), None, str(home)) == 1
    assert (out / "trials" / "T20-K00000.json").is_file()
