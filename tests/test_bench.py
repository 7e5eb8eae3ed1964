"""noodlesim bench end to end on tiny piles: 2 targets x 2 trials, random / oracle / learned policies,
resumption, parallel workers, option errors."""

import dataclasses
import json
import math
import os
import time
from typing import Any

from noodlesim.bench import BENCH_PILE_STREAM, BenchConfig, bench_pile_seed, parse_targets, run_bench
from noodlesim.cli import main
from noodlesim.config import ConfigError, SceneConfig
from noodlesim.dataset.generate import pile_seed
from noodlesim.io import DATASET_PILE_STREAM, SAMPLE_ACTION_STREAM

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

import learn  # noqa: F401  (torch and triton before any MuJoCo EGL context: loading them after one segfaults)

TINY = ["--strips", "12", "--targets", "10,20", "--trials", "2", "--no-progress"]


def _check_outputs(out, n_rows=4, policy="random"):
    for name in ("trials.csv", "summary.json", "table.md", "figure5.png", "config.json"):
        assert (out / name).is_file(), name
    df = pd.read_csv(out / "trials.csv")
    assert len(df) == n_rows and sorted(df["target_g"].unique()) == [10.0, 20.0]
    assert set(df["policy"]) == {policy}
    for c in (
        "x_m",
        "y_m",
        "width_mm",
        "depth_m",
        "predicted_mean_g",
        "predicted_std_g",
        "lifted_mass_g",
        "decision_wall_s",
    ):
        assert c in df
    assert np.isfinite(df["lifted_mass_g"]).all()
    # paired design: trial k of every target on the same pile
    assert df.groupby("trial")["pile_seed"].nunique().eq(1).all()
    s = json.loads((out / "summary.json").read_text())
    assert s["trials_done"] == n_rows and set(s["per_target"]) == {"10", "20"}
    for key in (
        "mean_g",
        "sd_g",
        "bias_g",
        "mae_g",
        "mae_pct",
        "rmse_g",
        "within_10pct",
        "within_5g",
        "empty_rate",
        "decision_wall_s",
        "paper_mean_g",
        "paper_sd_g",
    ):
        assert key in s["per_target"]["10"], key
    assert s["per_target"]["20"]["paper_mean_g"] == 23.1 and s["per_target"]["10"]["paper_sd_g"] == 11.9
    assert "mae_g" in s["overall"]
    table = (out / "table.md").read_text()
    assert "| Mean (paper) | 12.3 | 23.1 |" in table and "| S.D. (paper) | 11.9 | 14.7 |" in table
    # scene 0.3's strips weigh 2.76 g, and the report names what no whole count of them reaches
    assert all(m["whole_strips"]["strip_mass_g"] == pytest.approx(2.76) for m in s["per_target"].values())
    assert not s["per_target"]["10"]["whole_strips"]["attainable"]["within_10pct"]
    assert "At 10 g no count lands within +/-5% or +/-10%" in table
    return df, s


def test_bench_random_cli_end_to_end_and_resume(tmp_path):
    out = tmp_path / "b"
    r = CliRunner().invoke(main, ["bench", "--policy", "random", "--out", str(out), *TINY])
    assert r.exit_code == 0, r.output
    df, _ = _check_outputs(out)
    # finished: --resume runs nothing and gives the same rows; without --resume the directory is refused
    before = (out / "trials.csv").read_text()
    (out / "trials" / "T20-K00001.json").unlink()  # as if interrupted before this trial
    r = CliRunner().invoke(main, ["bench", "--policy", "random", "--out", str(out), "--resume", *TINY])
    assert r.exit_code == 0, r.output
    assert (out / "trials.csv").read_text().split("\n")[0] == before.split("\n")[0]
    cols = ["target_g", "trial", "x_m", "lifted_mass_g"]
    pd.testing.assert_frame_equal(pd.read_csv(out / "trials.csv")[cols], df[cols])
    r = CliRunner().invoke(main, ["bench", "--policy", "random", "--out", str(out), *TINY])
    assert r.exit_code == 2 and "--out" in r.output
    # an interrupted run reports the trials it has
    (out / "trials" / "T10-K00000.json").unlink()
    r = CliRunner().invoke(main, ["bench", "--out", str(out), "--report-only"])
    assert r.exit_code == 0 and "3/4 trials reported" in r.output, r.output
    assert (
        len(pd.read_csv(out / "trials.csv")) == 3 and json.loads((out / "summary.json").read_text())["trials_done"] == 3
    )
    r = CliRunner().invoke(main, ["bench", "--out", str(tmp_path / "nothing"), "--report-only"])
    assert r.exit_code == 2 and "--out" in r.output
    r = CliRunner().invoke(main, ["bench", "--policy", "random", "--out", str(out), "--resume", "--seed", "1", *TINY])
    assert r.exit_code == 2 and "seed" in r.output


def test_bench_option_errors_name_the_option(tmp_path):
    for args, opt in (
        (["--targets", "10,abc"], "--targets"),
        (["--targets", "10,-5"], "--targets"),
        (["--targets", "10,10"], "--targets"),
        (["--policy", "paper"], "--run"),
        (["--depths", "2.5,99"], "--depths"),
        (["--trials", "0"], "--trials"),
        (["--policy", "greedy"], "--policy"),
    ):
        r = CliRunner().invoke(
            main,
            [
                "bench",
                "--out",
                str(tmp_path / "x"),
                "--strips",
                "12",
                *(["--policy", "random"] if opt != "--run" else []),
                *args,
            ],
        )
        assert r.exit_code == 2 and opt in r.output, (args, r.output)
        assert not (tmp_path / "x").exists()
    assert parse_targets("10, 20,30.5") == (10, 20, 30.5)
    with pytest.raises(ConfigError, match="targets"):
        parse_targets("")
    with pytest.raises(ConfigError) as err:
        BenchConfig(policy="random", fidelity="medium")  # type: ignore[arg-type]  # deliberately outside the Literal
    assert (err.value.field, err.value.allowed) == ("fidelity", "one of full, local")


def test_bench_piles_are_never_training_piles():
    assert BENCH_PILE_STREAM not in (SAMPLE_ACTION_STREAM, DATASET_PILE_STREAM)
    train = {pile_seed(s, p) for s in range(3) for p in range(200)}
    bench = {bench_pile_seed(s, k) for s in range(3) for k in range(200)}
    assert not train & bench


class ConstantEstimator:
    """Predicts width_mm / 4 g with std 2 g whatever the crop."""

    def encode(self, rgb, depth_m):
        return np.zeros((len(rgb), 4), np.float32)

    def score(self, code, actions):
        a = np.asarray(actions)
        return a[:, 0] / 4.0, np.full(len(a), 2.0)


def test_bench_learned_policy_with_in_memory_estimator(tmp_path):
    cfg = BenchConfig(
        policy="tolerance",
        run="in-memory",
        targets_g=(10, 20),
        trials=2,
        scene=SceneConfig(strips=12),
        depths_m=(0.005, 0.015),
    )
    run_bench(tmp_path / "t", cfg, estimator=ConstantEstimator())
    df, s = _check_outputs(tmp_path / "t", policy="tolerance")
    # the estimator's answer: width 40 mm for 10 g, 80 mm for 20 g
    assert df[df.target_g == 10]["width_mm"].eq(40.0).all() and df[df.target_g == 20]["width_mm"].eq(80.0).all()
    assert df["predicted_mean_g"].tolist() == [10.0, 10.0, 20.0, 20.0]
    assert df["n_candidates"].eq(df["n_candidates"].iloc[0]).all()


def test_bench_oracle_and_parallel_workers(tmp_path):
    args = ["bench", "--policy", "oracle", "--oracle-budget", "3", *TINY]
    r = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "o1")])
    assert r.exit_code == 0, r.output
    df, s = _check_outputs(tmp_path / "o1", policy="oracle")
    # adaptive search (default): 2 shared design candidates + up to 1 directed step per decision
    assert df["n_candidates"].between(2, 3).all() and "oracle budget 3" in (tmp_path / "o1" / "table.md").read_text()
    assert "adaptive search" in (tmp_path / "o1" / "table.md").read_text()
    r = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "o2"), "--workers", "2"])
    assert r.exit_code == 0, r.output
    cols = ["target_g", "trial", "pile_seed", "x_m", "y_m", "width_mm", "depth_m", "lifted_mass_g"]
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "o2" / "trials.csv")[cols], df[cols])


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from learn.synthetic import write_synthetic_dataset
    from learn.train import main as train_main

    root = tmp_path_factory.mktemp("tinyrun")
    data = write_synthetic_dataset(root / "ds", piles=4, per_pile=8, seed=1, samples_per_shard=32)
    assert (
        train_main(
            [
                "autoencoder",
                "--data",
                str(data),
                "--out",
                str(root / "ae"),
                "--epochs",
                "1",
                "--batch-size",
                "8",
                "--max-steps",
                "2",
                "--val-fraction",
                "0.5",
            ]
        )
        == 0
    )
    assert (
        train_main(
            [
                "estimator",
                "--data",
                str(data),
                "--autoencoder",
                str(root / "ae"),
                "--out",
                str(root / "est"),
                "--epochs",
                "1",
                "--batch-size",
                "8",
                "--max-steps",
                "2",
            ]
        )
        == 0
    )
    return root / "est"


def test_bench_paper_policy_with_a_trained_run(tmp_path, tiny_run):
    out = tmp_path / "p"
    r = CliRunner().invoke(
        main, ["bench", "--policy", "paper", "--run", str(tiny_run), "--out", str(out), "--depths", "5,15", *TINY]
    )
    assert r.exit_code == 0, r.output
    df, s = _check_outputs(out, policy="paper")
    assert np.isfinite(df["predicted_mean_g"]).all() and (df["predicted_std_g"] > 0).all()
    assert set(df["depth_m"]) <= {0.005, 0.015}


def test_a_benchmark_moved_together_with_its_run_resumes_and_loads_the_run_at_its_new_path(tmp_path, tiny_run):
    """A bench config names its estimator run as given and, relative to the bench folder, as run_from_run:
    a study folder (runs and benchmarks) moved whole resumes under the new --run (the old path gone), its
    workers load the estimator from there, and the resumed trials equal the uninterrupted ones. Another
    run is still refused."""
    import shutil

    from noodlesim.bench.config import trial_path

    old = tmp_path / "old"
    shutil.copytree(tiny_run.parent, old / "runs")
    bench = ["bench", "--policy", "paper", "--depths", "5,15", *TINY]
    r = CliRunner().invoke(main, [*bench, "--run", str(old / "runs" / "est"), "--out", str(old / "bench")])
    assert r.exit_code == 0, r.output
    stored = json.loads((old / "bench" / "config.json").read_text())
    assert stored["run"] == str(old / "runs" / "est") and stored["run_from_run"] == os.path.join("..", "runs", "est")
    whole = pd.read_csv(old / "bench" / "trials.csv")
    trial_path(old / "bench", 20, 1).unlink()  # interrupted before its last trial
    new = tmp_path / "new"
    old.rename(new)
    resume = [*bench, "--out", str(new / "bench"), "--resume"]
    r = CliRunner().invoke(main, [*resume, "--run", str(new / "runs" / "est")])
    assert r.exit_code == 0, r.output
    assert trial_path(new / "bench", 20, 1).is_file()
    cols = ["target_g", "trial", "x_m", "y_m", "width_mm", "depth_m", "predicted_mean_g", "lifted_mass_g"]
    pd.testing.assert_frame_equal(pd.read_csv(new / "bench" / "trials.csv")[cols], whole[cols])
    shutil.copytree(new / "runs" / "est", new / "runs" / "est-copy")
    r = CliRunner().invoke(main, [*resume, "--run", str(new / "runs" / "est-copy")])
    assert r.exit_code != 0 and "run: stored" in r.output, r.output


def test_the_ray_backend_runs_the_same_trials_as_the_local_one(tmp_path, tiny_run):
    """A task per pile on a local Ray instance: its workers load the estimator and run the same trials
    (the learned paper policy, so torch in a Ray worker too)."""
    pytest.importorskip("ray", reason="ray not installed (pip install ray==2.61.0)")
    from noodlesim.bench import BenchError

    bench = ["bench", "--policy", "paper", "--depths", "5,15", "--run", str(tiny_run), *TINY]
    r = CliRunner().invoke(main, [*bench, "--out", str(tmp_path / "local")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, [*bench, "--out", str(tmp_path / "ray"), "--backend", "ray", "--workers", "2"])
    assert r.exit_code == 0, r.output
    cols = ["target_g", "trial", "pile_seed", "x_m", "y_m", "width_mm", "depth_m", "predicted_mean_g", "lifted_mass_g"]
    local, ray = (pd.read_csv(tmp_path / d / "trials.csv")[cols] for d in ("local", "ray"))
    pd.testing.assert_frame_equal(ray, local)
    with pytest.raises(BenchError, match="in-memory estimator needs workers=1 and the local backend"):
        run_bench(tmp_path / "mem", BenchConfig(policy="random"), estimator=object(), backend="ray")  # type: ignore[arg-type]
    with pytest.raises(BenchError, match="backend: must be one of local, ray"):
        run_bench(tmp_path / "bad", BenchConfig(policy="random"), backend="slurm")  # type: ignore[arg-type]


def test_a_config_of_noodlesim_0_1_upgrades_and_refuses_a_resume_under_other_depths(tmp_path):
    from noodlesim.bench import BenchConfig, BenchError, prepare

    old = BenchConfig(policy="oracle", oracle_budget=16).to_dict()
    del old["oracle_search"]
    old["depths_m"] = None  # 0.1 wrote null for its default 2.5-45 mm grid
    (tmp_path / "config.json").write_text(json.dumps(old))
    cfg = BenchConfig.from_dict(old)
    assert cfg.depths_m is not None  # resolved at construction
    assert cfg.oracle_search == "random" and cfg.depths_m[-1] == pytest.approx(0.045) and len(cfg.depths_m) == 18
    prepare(tmp_path, cfg, resume=True)  # the same run resumes
    with pytest.raises(BenchError, match="depths_m"):
        prepare(tmp_path, BenchConfig(policy="oracle", oracle_budget=16, oracle_search="random"), resume=True)
    default = BenchConfig(policy="random").depths_m
    assert default is not None and default[-1] == pytest.approx(0.055)  # None resolves to the current default grid


class FlatEstimator:
    """Predicts 15 g with std 5 g for every action: every target's best candidate is the same grasp."""

    def encode(self, rgb, depth_m):
        return np.zeros((len(rgb), 4), np.float32)

    def score(self, code, actions):
        return np.full(len(actions), 15.0), np.full(len(actions), 5.0)


def test_a_grasp_executed_twice_on_a_pile_is_simulated_once(tmp_path):
    cfg = BenchConfig(
        policy="paper", run="in-memory", targets_g=(10, 20), trials=2, scene=SceneConfig(strips=12), depths_m=(0.005,)
    )
    run_bench(tmp_path / "p", cfg, estimator=FlatEstimator())
    df, s = _check_outputs(tmp_path / "p", policy="paper")
    a, b = df[df.target_g == 10].set_index("trial"), df[df.target_g == 20].set_index("trial")
    cols = ["x_m", "y_m", "width_mm", "depth_m", "lifted_mass_g", "load_mass_g", "n_clear"]
    pd.testing.assert_frame_equal(a[cols], b[cols])  # same grasp, same outcome
    assert not a["outcome_stored"].any() and b["outcome_stored"].all()
    assert s["overall"]["outcomes_stored"] == 2


def test_the_portions_of_a_pile_score_their_shared_first_view_once(tmp_path):
    """Every target's portion starts from the pile's snapshot and renders its first view again: the
    same pixels, so the inner policy scores the grid once for all of them."""

    class Counting(FlatEstimator):
        encodes = 0

        def encode(self, rgb, depth_m):
            Counting.encodes += 1
            time.sleep(2.0)  # a costly scoring, so that its charge to the second portion shows
            return super().encode(rgb, depth_m)

    cfg = BenchConfig(
        policy="portion",
        portion_inner="paper",
        run="in-memory",
        targets_g=(10, 20),
        trials=1,
        scene=SceneConfig(strips=12),
        depths_m=(0.005,),
        portion_max_grasps=1,
        portion_shed_speed_mm_s=0.0,
        portion_transfer_lift_m=0.0,
    )
    run_bench(tmp_path / "p", cfg, estimator=Counting())
    df = pd.read_csv(tmp_path / "p" / "trials.csv")
    assert len(df) == 2 and df["grasps"].eq(1).all() and not df["flagged"].any()
    assert Counting.encodes == 1  # one scoring of the first view, for both targets
    # yet each portion's seconds count that scoring, as each single-grasp trial's decision does
    assert (df["decision_wall_s"] >= 2.0).all()
    assert (df["portion_wall_s"] >= df["decision_wall_s"] + df["episode_wall_s"]).all(), df


def test_the_reports_of_a_target_whose_trials_were_all_flagged():
    from noodlesim.bench.metrics import summarize
    from noodlesim.bench.report import compare_metrics, compare_table1, table_markdown

    df = pd.DataFrame(
        {
            "target_g": [10.0, 10.0, 20.0, 20.0],
            "trial": [0, 1, 0, 1],
            "lifted_mass_g": [9.0, 11.0, 25.0, 30.0],
            "flagged": [False, False, True, True],
            "decision_wall_s": [0.1] * 4,
            "episode_wall_s": [1.0] * 4,
            "predicted_mean_g": [10.0] * 4,
            "outcome_stored": [False] * 4,
        }
    )
    s = summarize(df, BenchConfig(policy="random", targets_g=(10, 20), trials=2))
    assert s["per_target"]["20"]["n"] == 0 and s["per_target"]["20"]["flagged"] == 2
    o = s["overall"]
    assert o["n"] == 2 and o["cv"] == pytest.approx(np.std([0.9, 1.1], ddof=1) / 1.0)  # of picked / target
    for table in table_markdown(s).split("\n\n"):
        rows = [r for r in table.splitlines() if r.startswith("|")]
        assert len({r.count("|") for r in rows}) <= 1, table  # every row as wide as its header
    t1 = compare_table1({"a": s, "b": s})
    assert "| Mean (ours, a) | 10.0 | - |" in t1 and "| S.D. (ours, b) | 1.4 | - |" in t1
    assert compare_metrics({"a": s}, {}).splitlines()[-1].startswith("| a | 4 | 0.0 | 0.0 | 1.4 | 1.4 |")
    # a portion's first-grasp prediction is of a sub-target, not of the portion: no picked - predicted
    portion = summarize(df, BenchConfig(policy="portion", run="in-memory", targets_g=(10, 20), trials=2))
    assert math.isnan(portion["overall"]["picked_minus_predicted_g"])
    assert math.isnan(portion["per_target"]["10"]["predicted_mean_g"])


def test_a_shared_outcome_cache_returns_exactly_what_the_simulation_gives(tmp_path):
    from noodlesim import snapshot
    from noodlesim.action import Action
    from noodlesim.episode import EpisodeConfig
    from noodlesim.outcome_cache import OutcomeCache, outcome_key

    cache = tmp_path / "outcomes"
    args = ["bench", "--policy", "random", *TINY, "--outcome-cache", str(cache)]
    r = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "r1")])
    assert r.exit_code == 0, r.output
    first = pd.read_csv(tmp_path / "r1" / "trials.csv")
    assert not first["outcome_stored"].any() and len(list(cache.rglob("*.json"))) == 4
    # corrupt one stored outcome: it is a miss, simulated again and rewritten
    victim = sorted(cache.rglob("*.json"))[0]
    victim.write_text("{not json")
    r = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "r2")])
    assert r.exit_code == 0, r.output
    second = pd.read_csv(tmp_path / "r2" / "trials.csv")
    assert second["outcome_stored"].sum() == 3
    cols = [
        "target_g",
        "trial",
        "x_m",
        "y_m",
        "width_mm",
        "depth_m",
        "lifted_mass_g",
        "load_mass_g",
        "n_clear",
        "n_dangling",
        "flagged",
    ]
    pd.testing.assert_frame_equal(second[cols], first[cols])
    assert json.loads(victim.read_text())["key"] == victim.stem
    # the key changes with anything the outcome depends on
    snap = snapshot.load(sorted((tmp_path / "r1" / "piles").glob("*.npz"))[0])
    a = Action(x_m=0.0, y_m=0.0, width_mm=60.0, depth_m=0.01)
    k = outcome_key(snap, EpisodeConfig(), a)
    assert k == outcome_key(snap, EpisodeConfig(), Action(x_m=0.0, y_m=0.0, width_mm=60.0, depth_m=0.01))
    assert k != outcome_key(snap, EpisodeConfig(), Action(x_m=0.0, y_m=0.0, width_mm=60.0, depth_m=0.011))
    assert k != outcome_key(snap, EpisodeConfig(fidelity="local"), a)
    assert OutcomeCache(cache).get(k) is None


def test_paper_table1_report_reads_budgets_and_counts_from_the_runs(tmp_path, experiment):
    """experiments/paper_table1.py --report-only on finished benchmarks: the oracle's search and budget come
    from its own config.json (not the script's defaults), and the goal check is written."""

    from learn.synthetic import write_synthetic_dataset

    t1 = experiment("paper_table1")
    data = write_synthetic_dataset(tmp_path / "ds", piles=2, per_pile=4, seed=1, samples_per_shard=8)
    for policy, extra in (("random", []), ("oracle", ["--oracle-budget", "3"])):
        r = CliRunner().invoke(
            main,
            [
                "bench",
                "--policy",
                policy,
                *extra,
                *TINY,
                "--out",
                str(tmp_path / "t1" / f"bench-{policy}"),
                "--pile-cache",
                str(tmp_path / "piles"),
            ],
        )
        assert r.exit_code == 0, r.output
    # an estimator evaluation beside them (metrics from learn.evaluate's own functions on known arrays)
    from learn.evaluate import by_label_range
    from learn.train import gaussian_metrics

    y, mean, std = np.array([0.0, 5.0, 20.0, 40.0]), np.array([1.0, 4.0, 22.0, 30.0]), np.full(4, 3.0)
    ev = tmp_path / "t1" / "est" / "eval"
    ev.mkdir(parents=True)
    (ev / "metrics.json").write_text(
        json.dumps(
            {
                "metrics": {"learned": gaussian_metrics(y, mean, std)},
                "by_label_range": {"learned": by_label_range(y, mean, std)},
                "n_test": 4,
                "rows": "test rows",
                "verdict": "a verdict",
            }
        )
    )
    assert (
        t1.main(["--out", str(tmp_path / "t1"), "--data", str(data), "--policies", "random,oracle", "--report-only"])
        == 0
    )
    text = (tmp_path / "t1" / "report.md").read_text()
    assert "(held-out rows: empty 1, 0-10 1, 10-30 1, 30-60 1, >60 0)" in text
    assert "| learned | 1.00 (+1.00) | 1.00 (-1.00) | 2.00 (+2.00) | 10.00 (-10.00) | - |" in text
    assert "| oracle (adaptive search, budget 3) | 4 |" in text
    assert "| random | 4 |" in text and "## Goal check (issue 6)" in text
    assert f"Command: `python experiments/paper_table1.py --out {tmp_path / 't1'} --data {data} " in text  # main's argv
    assert (tmp_path / "t1" / "figure5_all.png").is_file()


def test_portioning_figures_on_known_trials():
    """The food-industry figures of noodlesim.bench.metrics on hand-made trials: 4 portions for 20 g."""
    from noodlesim.bench.metrics import figures

    trials = pd.DataFrame(
        {
            "decision_wall_s": [0.5, 0.5, 1.0, 1.0],
            "episode_wall_s": [8.0, 8.0, 9.0, 9.0],
            "lifted_mass_g": [19.0, 21.5, 23.0, 10.0],
        }
    )
    picked = trials["lifted_mass_g"].to_numpy(float)
    f = figures(np.full(4, 20.0), picked, trials)
    assert f["n"] == 4 and f["bias_g"] == pytest.approx((-1 + 1.5 + 3 - 10) / 4)
    assert f["within_2g"] == 0.5 and f["within_5pct"] == 0.25 and f["within_10pct"] == 0.5
    assert f["giveaway_g"] == pytest.approx((0 + 1.5 + 3 + 0) / 4)
    assert f["giveaway_pct"] == pytest.approx(100 * 4.5 / 80)
    assert f["underweight_rate"] == 0.5 and f["grasps_per_portion"] == 1.0
    assert f["decision_wall_s"] == pytest.approx(0.75) and f["portion_wall_s"] == pytest.approx(9.25)
    # a multi-grasp policy's rows carry their grasps and the portion's wall time
    multi = trials.assign(grasps=[1, 2, 3, 2], portion_wall_s=[9.0, 20.0, 31.0, 19.0])
    g = figures(np.full(4, 20.0), picked, multi)
    assert g["grasps_per_portion"] == 2.0 and g["portion_wall_s"] == pytest.approx(19.75)
    assert figures(np.zeros(0), np.zeros(0), trials.iloc[:0]) == {"n": 0}


def test_whole_strips_say_which_shares_no_pick_can_reach():
    """A pick weighs a whole number of strips: no count of 2.76 g strips lies within +/-10% of 10 g
    (8.28 and 11.04 g), and whole_strips says so exactly where the figures of every possible pick agree."""
    from noodlesim.bench.metrics import TOLERANCES, figures, whole_strips
    from noodlesim.bench.report import whole_strips_markdown

    w = whole_strips(10.0, 2.76)
    assert w["below"] == {"strips": 3, "g": pytest.approx(8.28)} and w["above"]["g"] == pytest.approx(11.04)
    assert w["floor_abs_error_g"] == pytest.approx(1.04)
    assert w["attainable"] == {"within_2g": True, "within_5g": True, "within_5pct": False, "within_10pct": False}
    assert whole_strips(60.0, 2.76)["below"]["strips"] == 21 and whole_strips(60.0, 2.76)["floor_abs_error_g"] == (
        pytest.approx(0.72)
    )
    assert whole_strips(5.52, 2.76)["floor_abs_error_g"] == pytest.approx(0.0, abs=1e-9)  # on a count
    with pytest.raises(ValueError, match="strip_mass_g"):
        whole_strips(10.0, 0.0)
    with pytest.raises(ValueError, match="target_g"):
        whole_strips(0.0, 2.76)
    # every pick a whole count from 0 to 100 strips: a share is ever above 0 exactly where it is attainable
    counts = np.arange(101)
    trials = pd.DataFrame({"decision_wall_s": np.ones(101), "episode_wall_s": np.ones(101)})
    for strip_g in (2.76, 1.10):
        for target in (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0):
            f = figures(np.full(101, target), counts * strip_g, trials)
            reach = whole_strips(target, strip_g)
            assert set(reach["attainable"]) == set(TOLERANCES)
            assert {k: f[k] > 0 for k in TOLERANCES} == reach["attainable"], (strip_g, target)
            assert np.abs(counts * strip_g - target).min() == pytest.approx(reach["floor_abs_error_g"])
    per = {f"{t:g}": {"whole_strips": whole_strips(t, 2.76)} for t in (10.0, 20.0)}
    text = whole_strips_markdown({"per_target": per})
    assert "every strip weighs 2.76 g" in text and "10 g: 1.04, 20 g: 0.68" in text
    assert "At 10 g no count lands within +/-5% or +/-10% (the nearest are 8.28 and 11.04 g)" in text
    assert "At 20 g" not in text
    assert whole_strips_markdown({"per_target": {"10": {"n": 0}}}) == ""  # a summary from before


def test_a_deep_ensemble_shares_its_split_and_drives_the_robust_policy(tmp_path, tiny_run):
    """learn.ensemble trains 3 members that differ only in --init-seed (same split as the autoencoder's),
    loads as an EnsembleEstimator, and `bench --policy robust --run ENS` runs on it."""
    from noodlesim.estimator import EnsembleEstimator, load_weight_estimator

    from learn.ensemble import EnsembleModel, train_ensemble

    root = tiny_run.parent
    ens = tmp_path / "ens"
    args = ["--data", str(root / "ds"), "--autoencoder", str(root / "ae"), "--epochs", "1", "--batch-size", "8"]
    assert train_ensemble(["--out", str(ens), "--members", "3", *args, "--max-steps", "2"]) == 0
    splits = [json.loads((ens / f"member-{k}" / "split.json").read_text()) for k in range(3)]
    assert splits[0]["val_piles"] == splits[1]["val_piles"] == splits[2]["val_piles"]
    seeds = [json.loads((ens / f"member-{k}" / "config.json").read_text())["train"]["init_seed"] for k in range(3)]
    assert seeds == [0, 1, 2]
    model = load_weight_estimator(ens)
    assert isinstance(model, EnsembleModel) and isinstance(model, EnsembleEstimator)
    rgb = np.zeros((2, 50, 50, 3), np.uint8)
    codes = model.encode(rgb, np.full((2, 50, 50), 0.45, np.float32))
    actions = np.array([[40.0, 0.01, 0.0, 0.0], [70.0, 0.03, 0.0, 0.0]], np.float32)
    means, stds = model.score_members(codes[0:1], actions)
    assert means.shape == stds.shape == (3, 2) and not np.allclose(means[0], means[1])  # members differ
    m, s = model.score(codes[0:1], actions)
    np.testing.assert_allclose(m, means.mean(axis=0), rtol=1e-6)
    assert (s >= stds.min(axis=0)).all()
    # a second call resumes: finished members are kept
    before = (ens / "member-0" / "best.safetensors").read_bytes()
    assert train_ensemble(["--out", str(ens), "--members", "3", *args, "--max-steps", "2"]) == 0
    assert (ens / "member-0" / "best.safetensors").read_bytes() == before
    out = tmp_path / "rob"
    r = CliRunner().invoke(
        main, ["bench", "--policy", "robust", "--run", str(ens), "--out", str(out), "--depths", "5,15", *TINY]
    )
    assert r.exit_code == 0, r.output
    df, _ = _check_outputs(out, policy="robust")
    assert (df["predicted_std_g"] > 0).all() and df["objective"].between(0, 1).all()


def test_picked_minus_predicted_is_the_optimisers_curse_over_trials_with_a_prediction():
    """The chosen-vs-predicted gap of issue 17 (robust next to paper): the mean of picked minus
    predicted over trials that have a prediction; a policy without one (random, oracle) has NaN."""
    from noodlesim.bench.metrics import picked_minus_predicted

    d = pd.DataFrame({"lifted_mass_g": [10.0, 20.0, 30.0], "predicted_mean_g": [14.0, 21.0, np.nan]})
    assert picked_minus_predicted(d) == pytest.approx(((10 - 14) + (20 - 21)) / 2)
    assert np.isnan(picked_minus_predicted(d.assign(predicted_mean_g=np.nan)))
    assert np.isnan(picked_minus_predicted(d.drop(columns="predicted_mean_g")))


def test_the_scene_is_a_preset_by_default_and_old_configs_keep_theirs(tmp_path):
    """The benchmark runs scene 0.3 unless told otherwise; a config.json from before the scene field
    (strips, section, segments of scene 0.2's strips) upgrades to exactly that scene and resumes."""
    from noodlesim.bench import prepare
    from noodlesim.config import StripConfig, scene_preset

    assert BenchConfig(policy="random").scene == scene_preset("0.3")
    assert BenchConfig(policy="random").scene_name == "0.3"
    old = BenchConfig(policy="random", scene=SceneConfig(strips=12)).to_dict()
    del old["scene"]
    old.update(strips=12, section="box", segments=6)
    cfg = BenchConfig.from_dict(old)
    assert cfg.scene == SceneConfig(strips=12, strip=StripConfig(section="box", segments=6))
    assert BenchConfig.from_dict({**old, "strips": 150}).scene_name == "0.2"
    (tmp_path / "config.json").write_text(json.dumps(old))
    prepare(tmp_path, cfg, resume=True)  # the old run resumes under the upgraded config
    with pytest.raises(ConfigError, match="gripper"):
        BenchConfig(policy="random", scene=SceneConfig(with_gripper=False))


def test_a_portion_config_from_before_shedding_resumes_as_it_ran(tmp_path):
    from noodlesim.bench import BenchError, prepare

    assert BenchConfig(policy="portion", portion_inner="random").portion_shed_speed_mm_s > 0  # sheds by default
    old = BenchConfig(policy="portion", portion_inner="random").to_dict()
    del old["portion_shed_speed_mm_s"], old["portion_overshoot"], old["portion_transfer_lift_m"]
    cfg = BenchConfig.from_dict(old)
    assert cfg.portion_shed_speed_mm_s == 0.0 and cfg.portion_overshoot == BenchConfig.portion_overshoot
    assert cfg.portion_transfer_lift_m == 0.0  # nor lifted before the scale was read
    (tmp_path / "config.json").write_text(json.dumps(old))
    prepare(tmp_path, cfg, resume=True)  # the old run resumes as it ran: no shedding
    with pytest.raises(BenchError, match="portion_shed_speed_mm_s"):
        prepare(tmp_path, BenchConfig(policy="portion", portion_inner="random"), resume=True)
    with pytest.raises(ConfigError, match="portion_shed_speed_mm_s"):
        BenchConfig(policy="portion", portion_inner="random", portion_shed_speed_mm_s=-1.0)


def test_a_portion_config_from_before_the_regrip_resumes_as_it_ran(tmp_path):
    from noodlesim.bench import BenchError, prepare

    new = BenchConfig(policy="portion", portion_inner="random")
    assert new.portion_shed_regrip and new.portion_still_g > 0  # regrip and still readings by default
    old = new.to_dict()
    del old["portion_shed_regrip"], old["portion_still_g"], old["portion_shed_aim"]
    cfg = BenchConfig.from_dict(old)
    assert cfg.portion_shed_regrip is False and cfg.portion_still_g == 0.0  # a shed as it ran: no regrip, one window
    assert cfg.portion_shed_aim == 1.0  # to the tolerance's edge
    assert cfg.portion_shed_speed_mm_s == new.portion_shed_speed_mm_s  # it did shed
    (tmp_path / "config.json").write_text(json.dumps(old))
    prepare(tmp_path, cfg, resume=True)
    with pytest.raises(BenchError, match="portion_shed_regrip"):
        prepare(tmp_path, new, resume=True)
    with pytest.raises(ConfigError, match="portion_shed_aim"):
        BenchConfig(policy="portion", portion_inner="random", portion_shed_aim=1.5)
    with pytest.raises(ConfigError, match="portion_still_g"):
        BenchConfig(policy="portion", portion_inner="random", portion_still_g=-0.1)
    with pytest.raises(ConfigError, match="portion_shed_regrip"):
        BenchConfig(policy="portion", portion_inner="random", portion_shed_regrip="yes")  # type: ignore[arg-type]


def test_a_portion_config_from_before_three_still_windows_at_the_transfer_resumes_with_two(tmp_path):
    from noodlesim.bench import BenchError, prepare

    new = BenchConfig(policy="portion", portion_inner="random")
    assert new.portion_transfer_still_windows == 3 and new.portion_config(40.0).transfer_still_windows == 3
    old = new.to_dict()
    del old["portion_transfer_still_windows"]
    cfg = BenchConfig.from_dict(old)
    assert cfg.portion_transfer_still_windows == 2 and cfg.portion_config(40.0).transfer_still_windows == 2  # as it ran
    (tmp_path / "config.json").write_text(json.dumps(old))
    prepare(tmp_path, cfg, resume=True)
    with pytest.raises(BenchError, match="portion_transfer_still_windows"):
        prepare(tmp_path, new, resume=True)
    for bad in (1, 11, 2.5):
        with pytest.raises(ConfigError, match="portion_transfer_still_windows"):
            BenchConfig(policy="portion", portion_inner="random", portion_transfer_still_windows=bad)  # type: ignore[arg-type]


def test_run_scene_reads_the_scene_of_the_estimator_training_data(tmp_path):
    from noodlesim.bench.config import run_scene
    from noodlesim.config import scene_preset

    data = tmp_path / "data"
    (data / "meta").mkdir(parents=True)
    (data / "meta" / "info.json").write_text(json.dumps({"generation": {"scene": scene_preset("0.3").to_dict()}}))
    run = tmp_path / "ens" / "member-0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"data": str(data)}))
    assert run_scene(run) == scene_preset("0.3")
    (tmp_path / "ens" / "ensemble.json").write_text(json.dumps({"kind": "ensemble", "members": ["member-0"]}))
    assert run_scene(tmp_path / "ens") == scene_preset("0.3")  # an ensemble: its first member's data
    cal = tmp_path / "ens-cal"
    cal.mkdir()
    (cal / "calibration.json").write_text(json.dumps({"kind": "calibrated", "base": "../ens"}))
    assert run_scene(cal) == scene_preset("0.3")  # a calibrated run: its base's (a path relative to it)
    (data / "meta" / "info.json").unlink()
    assert run_scene(run) is None and run_scene(tmp_path / "nowhere") is None  # moved data: unknown


def test_bench_cli_records_the_scene_it_ran(tmp_path):
    out = tmp_path / "b"
    args = ["bench", "--policy", "random", "--out", str(out), "--scene", "0.2", "--targets", "10", "--trials", "1"]
    r = CliRunner().invoke(main, [*args, "--strips", "12", "--no-progress"])
    assert r.exit_code == 0, r.output
    cfg = BenchConfig.from_dict(json.loads((out / "config.json").read_text()))
    assert cfg.scene == SceneConfig(strips=12) and "scene 0.2" not in (out / "table.md").read_text()
    assert "scene custom, 12 strips" in (out / "table.md").read_text()
    r = CliRunner().invoke(main, [*args, "--strips", "13", "--resume", "--no-progress"])
    assert r.exit_code == 2 and "scene.strips" in r.output  # another scene is refused on resume


def test_paper_table1_benchmarks_every_policy_on_the_dataset_scene(tmp_path, experiment):
    import dataclasses

    from noodlesim.config import scene_preset

    t1 = experiment("paper_table1")
    (tmp_path / "meta").mkdir()
    for scene, want in (
        (scene_preset("0.2"), ["--scene", "0.2"]),
        (dataclasses.replace(scene_preset("0.3"), strips=12), ["--scene", "0.3", "--strips", "12"]),
    ):
        info = {"generation": {"scene": json.loads(json.dumps(scene.to_dict()))}}
        (tmp_path / "meta" / "info.json").write_text(json.dumps(info))
        assert t1.dataset_scene(tmp_path) == want
    odd = dataclasses.replace(scene_preset("0.3"), strip=dataclasses.replace(scene_preset("0.3").strip, segments=9))
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"generation": {"scene": odd.to_dict()}}))
    with pytest.raises(SystemExit, match="no preset"):
        t1.dataset_scene(tmp_path)


def test_closed_loop_study_runs_every_policy_on_shared_piles_and_resumes(tmp_path, tiny_run, experiment):
    """experiments/closed_loop_study.py on 12-strip piles, 1 target x 1 trial: paper, robust, portion and
    oracle share one pile file and one outcome store, the report has Table 1, the curse table and the
    goals, and a second run simulates nothing again."""

    cls = experiment("closed_loop_study")
    ens = tmp_path / "ens"
    ens.mkdir()
    (ens / "ensemble.json").write_text(json.dumps({"kind": "ensemble", "members": [str(tiny_run)] * 2}))
    out = tmp_path / "cl"
    argv = ["--out", str(out), "--paper-run", str(tiny_run), "--ensemble", str(ens), "--targets", "10"]
    argv += ["--trials", "1", "--strips", "12", "--depths", "5,15", "--oracle-budget", "2"]
    argv += ["--portion-max-grasps", "2", "--portion-shed-stage-g", "15", "--no-portion-shed-regrip", "--no-progress"]
    assert cls.main(argv) == 0
    for pol in ("paper", "robust", "portion", "oracle"):
        cfg = json.loads((out / f"bench-{pol}" / "config.json").read_text())
        assert cfg["scene"]["strips"] == 12 and cfg["policy"] == pol
    portion = json.loads((out / "bench-portion" / "config.json").read_text())
    assert portion["portion_inner"] == "robust" and portion["portion_max_grasps"] == 2  # the study's options
    assert portion["portion_shed_stage_g"] == 15.0 and portion["portion_shed_regrip"] is False
    assert len(list((out / "piles").glob("*.npz"))) == 1  # one pile, settled once for all four
    text = (out / "report.md").read_text()
    assert "| Mean (published) |" in text and "picked - predicted" in text
    assert "- robust: |bias| <= 2 g" in text and "the oracle's on the same 1 piles" not in text  # SD needs 2+
    assert "- portion: not judged (no target of 20-80 g was run)" in text
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("trials/*.json")}
    assert len(stamps) == 4
    assert cls.main(argv) == 0  # resumes: every trial is done
    assert {p: p.stat().st_mtime_ns for p in out.rglob("trials/*.json")} == stamps
    with pytest.raises(SystemExit, match="ensemble"):
        cls.main(["--out", str(tmp_path / "x"), "--paper-run", str(tiny_run), "--policies", "robust"])


def test_the_oracle_of_a_closed_loop_study_runs_before_any_estimator_and_the_later_study_resumes_it(
    tmp_path, experiment
):
    """--policies oracle --scene 0.3 needs no estimator; the same study given an estimator trained on scene
    0.3 makes the same oracle config and simulates nothing again; a --scene the estimator was not trained
    on, or no scene at all, is refused."""
    from noodlesim.config import scene_preset

    cls = experiment("closed_loop_study")
    data = tmp_path / "data"  # an estimator run whose training data is scene 0.3 (it is never loaded here)
    (data / "meta").mkdir(parents=True)
    (data / "meta" / "info.json").write_text(json.dumps({"generation": {"scene": scene_preset("0.3").to_dict()}}))
    run = tmp_path / "paper-run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"data": str(data)}))
    out = tmp_path / "cl"
    common = ["--out", str(out), "--policies", "oracle", "--targets", "10", "--trials", "1", "--strips", "12"]
    common += ["--depths", "5,15", "--oracle-budget", "2", "--no-progress"]
    assert cls.main([*common, "--scene", "0.3"]) == 0
    cfg = json.loads((out / "bench-oracle" / "config.json").read_text())
    assert cfg["policy"] == "oracle" and cfg["run"] is None and cfg["scene"]["strips"] == 12
    text = (out / "report.md").read_text()
    assert "(no estimator yet: --scene)" in text and "- Estimators: none (no learned policy)." in text
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("trials/*.json")}
    assert len(stamps) == 1
    assert cls.main([*common, "--paper-run", str(run)]) == 0  # the estimator's scene: the same config
    assert json.loads((out / "bench-oracle" / "config.json").read_text()) == cfg
    assert {p: p.stat().st_mtime_ns for p in out.rglob("trials/*.json")} == stamps
    with pytest.raises(SystemExit, match="--scene 0.2: the estimator was trained on scene 0.3"):
        cls.main([*common, "--paper-run", str(run), "--scene", "0.2"])
    with pytest.raises(SystemExit, match="no scene"):
        cls.main(common)


def test_closed_loop_goals_compare_robust_with_the_oracle_on_its_piles(tmp_path, experiment):

    cls = experiment("closed_loop_study")
    dirs = {n: tmp_path / n for n in ("robust", "oracle")}
    rows = {  # robust: 4 piles, the oracle 3 of them; robust's SD on those 3 is 2x the oracle's
        "robust": [(20.0, k, m) for k, m in enumerate((18.0, 20.0, 22.0, 60.0))],
        "oracle": [(20.0, k, m) for k, m in enumerate((19.0, 20.0, 21.0))],
    }
    for n, d in dirs.items():
        d.mkdir()
        pd.DataFrame(rows[n], columns=["target_g", "trial", "lifted_mass_g"]).assign(flagged=False).to_csv(
            d / "trials.csv", index=False
        )
    summaries = {
        "robust": {"per_target": {"20": {"n": 4, "bias_g": 1.5}}},
        "portion": {
            "per_target": {
                "10": {"n": 5, "within_10pct": 0.0, "within_2g": 0.0},
                "20": {"n": 5, "within_10pct": 0.95, "within_2g": 0.7},
            },
            "overall": {"within_2g": 0.5, "grasps_per_portion": 2.5},
        },
        "oracle": {},
    }
    robust, portion = cls.goals(summaries, dirs)
    assert "every target: yes (worst 1.50 g at 20 g)" in robust
    assert "same piles at every target (3 piles a target): no (worst 2.00x at 20 g)" in robust  # pile 3 left out
    assert "within +/-10% at every target of 20-80 g: yes (lowest 95%)" in portion  # 10 g is outside the band
    assert "within +/-2 g: yes (lowest 70%, overall 50%)" in portion and "average: yes (2.50)" in portion


def test_closed_loop_goals_compare_each_target_on_the_piles_both_policies_have(tmp_path, experiment):
    """At each target the SD ratio uses the piles with an unflagged trial of both policies (a pile the oracle
    flagged at one target drops out there only), and a target whose robust trials were all flagged is not
    judged: the bias goal is then not met, and nothing crashes."""
    cls = experiment("closed_loop_study")
    dirs = {n: tmp_path / n for n in ("robust", "oracle")}
    rows = {
        "robust": [(20.0, k, m, False) for k, m in enumerate((18.0, 20.0, 22.0, 60.0))]
        + [(30.0, k, m, False) for k, m in enumerate((28.0, 30.0, 32.0, 30.0))]
        + [(40.0, 0, 40.0, True)],
        # the oracle flagged pile 3 at 20 g only: robust's 60 g there is left out at 20 g
        "oracle": [(20.0, k, m, k == 3) for k, m in enumerate((19.0, 20.0, 21.0, 20.0))]
        + [(30.0, k, m, False) for k, m in enumerate((28.5, 30.0, 31.5, 30.0))],  # robust's SD 1.33x
    }
    for n, d in dirs.items():
        d.mkdir()
        pd.DataFrame(rows[n], columns=["target_g", "trial", "lifted_mass_g", "flagged"]).to_csv(
            d / "trials.csv", index=False
        )
    summaries = {
        "robust": {"per_target": {"20": {"n": 4, "bias_g": 0.5}, "30": {"n": 4, "bias_g": 0.0}, "40": {"n": 0}}},
        "oracle": {},
    }
    (robust,) = cls.goals(summaries, dirs)
    assert "at every target: no (worst 0.50 g at 20 g; not judged at 40 g: every trial flagged)" in robust
    assert "(3-4 piles a target): no (worst 2.00x at 20 g)" in robust
    (none,) = cls.goals({"robust": {"per_target": {"40": {"n": 0}}}}, dirs)
    assert none == "- robust: not judged (no unflagged trial at any target)"
    flagged_40 = {
        "per_target": {"20": {"n": 5, "within_10pct": 1.0, "within_2g": 1.0}, "40": {"n": 0}},
        "overall": {"within_2g": 1.0, "grasps_per_portion": 1.5},
    }
    (portion,) = cls.goals({"portion": flagged_40}, dirs)  # 40 g's portions all flagged: not met
    assert "every target of 20-80 g: no (lowest 100%; not judged at 40 g: every trial flagged)" in portion
    assert "within +/-2 g: no (lowest 100%" in portion
    (none,) = cls.goals({"portion": {"per_target": {"40": {"n": 0}}, "overall": {}}}, dirs)
    assert none == "- portion: not judged (every trial at 20-80 g flagged); nan grasps on average"


def _evaluation(run, mae: dict, nll: dict) -> dict:
    """An evaluate() result with the learned and baseline rows of MAE/NLL ``mae[model]``, ``nll[model]``
    overall and in every range above 10 g."""
    ranges = ("10-30", "30-60", ">60")
    metric = {m: {"mae_g": mae[m], "nll": nll[m], "bias_g": 0.0} for m in mae}
    return {
        "run": str(run),
        "metrics": metric,
        "by_label_range": {m: {r: {"n": 5, **metric[m]} for r in ranges} for m in mae},
    }


def test_the_closed_loop_report_shows_the_estimators_it_drives_against_the_baselines(tmp_path, experiment):
    """The report's estimator section: each policy's estimator on the study's test piles beside constant,
    ridge and gradient boosting, whether it beats them, and an estimator the study did not evaluate that
    cannot be evaluated named with the reason (never a crash)."""
    cls = experiment("closed_loop_study")
    study = tmp_path / "study"
    study.mkdir()
    paper, ens, other = study / "paper", study / "ensemble-paper-depth", study / "robust-calibrated-on-trials"
    mae = {"learned": 3.0, "constant": 9.0, "linear": 3.5, "gbm": 3.2}
    nll = {"learned": 2.5, "constant": 4.0, "linear": 2.9, "gbm": 2.8}
    test = {
        "paper": _evaluation(paper, {**mae, "learned": 3.4}, nll),
        "ensemble 5 x paper-depth": _evaluation(ens, mae, nll),
    }
    (study / "study.json").write_text(
        json.dumps({"test": test, "n_test": 40, "test_piles": [7, 8], "data": str(tmp_path / "no-data")})
    )
    cfgs = {
        "paper": BenchConfig(policy="random", run=str(paper)),
        "robust": BenchConfig(policy="random", run=str(ens)),
        "portion": BenchConfig(policy="random", run=str(other)),
        "oracle": BenchConfig(policy="random"),
    }
    text = "\n".join(cls.estimator_section(study, cfgs))
    assert "| paper (paper) | 2.500 | 3.40 |" in text and "| ensemble 5 x paper-depth (robust) | 2.500 | 3.00 |" in text
    assert "| baseline: linear | 2.900 | 3.50 |" in text and "| baseline: gbm | 2.800 | 3.20 |" in text
    assert "- paper (paper): beats every baseline on MAE and NLL overall: no" in text  # 3.4 > gbm's 3.2
    assert "- ensemble 5 x paper-depth (robust): beats every baseline on MAE and NLL overall: yes" in text
    assert "30-60: yes" in text and "test piles [7, 8]" in text
    assert "- portion's `robust-calibrated-on-trials`: not evaluated on the test piles" in text
    assert "No estimator figures" in cls.estimator_section(tmp_path / "none", cfgs)[0]


def test_a_portion_config_from_before_the_overshoot_bound_resumes_as_it_ran(tmp_path):
    from noodlesim.bench import BenchError, prepare

    new = BenchConfig(policy="portion", portion_inner="random")
    assert new.portion_overshoot_max_g > 0  # bounded by default
    old = new.to_dict()
    del old["portion_overshoot_max_g"], old["portion_shed_max_s"], old["portion_shed_stage_g"]
    cfg = BenchConfig.from_dict(old)
    assert cfg.portion_overshoot_max_g == 0.0  # no bound, as it ran
    assert cfg.portion_shed_max_s == 4.0 and cfg.portion_shed_stage_g == 0.0  # one opening of at most 4 s
    (tmp_path / "config.json").write_text(json.dumps(old))
    prepare(tmp_path, cfg, resume=True)
    with pytest.raises(BenchError, match="portion_overshoot_max_g"):
        prepare(tmp_path, new, resume=True)
    for name, bad in (("portion_overshoot_max_g", -1.0), ("portion_shed_max_s", 31.0), ("portion_shed_stage_g", -2.0)):
        with pytest.raises(ConfigError, match=name):
            kwargs: dict[str, Any] = {name: bad}
            BenchConfig(policy="portion", portion_inner="random", **kwargs)


def test_a_bench_config_gives_every_portion_field_to_the_portion():
    from noodlesim.portion import PortionConfig

    values: dict[str, Any] = dict(
        tolerance_g=3.0, max_grasps=4, overshoot=0.5, overshoot_max_g=12.0, shed_speed_mm_s=5.0, shed_max_s=8.0,
        shed_stage_g=15.0, shed_aim=0.25, shed_regrip=False, still_g=0.5, transfer_lift_m=0.02, undershoot=0.2,
    )  # fmt: skip
    cfg = BenchConfig(policy="portion", portion_inner="random", **{f"portion_{k}": v for k, v in values.items()})
    assert cfg.portion_config(40.0) == PortionConfig(target_g=40.0, **values)
    assert cfg.portion_config(2.0).tolerance_g == 2.0  # at most the target
    assert BenchConfig(policy="portion", portion_inner="random").portion_config(40.0) == PortionConfig(target_g=40.0)
    # every BenchConfig portion_ field but the inner policy reaches the portion
    bench_fields = {
        f.name.removeprefix("portion_") for f in dataclasses.fields(BenchConfig) if f.name.startswith("portion_")
    }
    assert bench_fields - {f.name for f in dataclasses.fields(PortionConfig)} == {"inner"}
