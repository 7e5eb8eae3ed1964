"""experiments/final_run_cost.py's unit costs, on benchmark and study directories made by hand."""

import json

import pytest


def _bench(tmp_path, name, policy, rows):
    d = tmp_path / name
    (d / "trials").mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"policy": policy}))
    for i, r in enumerate(rows):
        (d / "trials" / f"{i:03d}.json").write_text(json.dumps(r))
    return d


def test_a_single_grasp_trial_costs_its_decision_and_its_episode(tmp_path, experiment):
    cost = experiment("final_run_cost")
    rows = [
        {"target_g": 10, "trial": 0, "decision_wall_s": 2.0, "episode_wall_s": 10.0},
        {"target_g": 10, "trial": 1, "decision_wall_s": 2.0, "episode_wall_s": 14.0},
        {"target_g": 20, "trial": 0, "decision_wall_s": 1.0, "episode_wall_s": 20.0},
    ]
    policy, by_target, n = cost.trial_cost_by_target(_bench(tmp_path, "b", "robust", rows))
    assert (policy, n) == ("robust", 3)
    assert by_target == {10.0: 14.0, 20.0: 21.0}


def test_an_oracle_run_s_own_wall_time_per_trial_scales_its_trials_up(tmp_path, experiment):
    cost = experiment("final_run_cost")
    tried = [[0.0, 0.0, 60.0, 0.02, 5.0, False]]
    rows = [
        {"target_g": 10, "trial": 0, "decision_wall_s": 10.0, "oracle_tried": tried},
        {
            "target_g": 20,
            "trial": 0,
            "decision_wall_s": 10.0,
            "oracle_tried": tried + [[0, 0, 80.0, 0.04, 19.0, False]],
        },
    ]
    d = _bench(tmp_path, "o", "oracle", rows)
    # rows: 3 tries at 20/3 s, 2 distinct on the pile: 20/3 s per trial; the run took 10 s per trial
    (d / "summary.json").write_text(json.dumps({"wall_s": 20.0, "trials_done": 2}))
    assert cost.trial_cost_by_target(d)[1] == {10.0: pytest.approx(10.0), 20.0: pytest.approx(10.0)}
    (d / "summary.json").write_text(json.dumps({"wall_s": 2.0, "trials_done": 2}))  # never scaled down
    assert cost.trial_cost_by_target(d)[1] == {10.0: pytest.approx(20 / 3), 20.0: pytest.approx(20 / 3)}
    # a single-grasp run's rows hold its whole cost: its wall (pile builds included) is not used
    p = _bench(tmp_path, "p", "paper", [{"target_g": 10, "trial": 0, "decision_wall_s": 1.0, "episode_wall_s": 9.0}])
    (p / "summary.json").write_text(json.dumps({"wall_s": 60.0, "trials_done": 1}))
    assert cost.trial_cost_by_target(p)[1] == {10.0: 10.0}


def test_a_portion_costs_its_whole_wall_time(tmp_path, experiment):
    cost = experiment("final_run_cost")
    rows = [{"target_g": 40, "trial": 0, "decision_wall_s": 8.0, "episode_wall_s": 30.0, "portion_wall_s": 120.0}]
    assert cost.trial_cost_by_target(_bench(tmp_path, "p", "portion", rows))[1] == {40.0: 120.0}


def test_the_oracle_pays_a_pile_s_shared_simulations_once(tmp_path, experiment):
    cost = experiment("final_run_cost")
    design = [[0.0, 0.0, 60.0, 0.02, 5.0, False], [0.01, 0.0, 70.0, 0.03, 12.0, False]]
    # each decision's wall counts the simulations it used (10 s each), the shared design's included
    rows = [
        {
            "target_g": 10,
            "trial": 0,
            "decision_wall_s": 30.0,
            "oracle_tried": design + [[0, 0, 65.0, 0.02, 9.0, False]],
        },
        {"target_g": 20, "trial": 0, "decision_wall_s": 20.0, "oracle_tried": design},
    ]
    _, by_target, _ = cost.trial_cost_by_target(_bench(tmp_path, "o", "oracle", rows))
    # 3 distinct simulations of 10 s on the pile, shared by its 2 targets: 15 s per trial
    assert by_target == {10.0: pytest.approx(15.0), 20.0: pytest.approx(15.0)}


def test_the_study_scales_its_training_seconds_by_training_rows(tmp_path, experiment):
    cost = experiment("final_run_cost")
    for run, walls in (("autoencoder", [10.0, 20.0]), ("ensemble/member-0", [5.0, 5.0])):
        (tmp_path / run).mkdir(parents=True)
        (tmp_path / run / "log.csv").write_text(
            "epoch,train_wall_s\n" + "".join(f"{i},{w}\n" for i, w in enumerate(walls))
        )
    (tmp_path / "study.json").write_text(
        json.dumps({"n_train": 600, "args": {"test_fraction": "0.2", "val_fraction": "0.2"}})
    )
    st = cost.study_training(tmp_path)
    assert st == {"runs": 2, "train_s": 40.0, "n_train": 600, "train_fraction": pytest.approx(0.6)}


def test_an_empty_benchmark_directory_is_a_clear_error(tmp_path, experiment):
    cost = experiment("final_run_cost")
    with pytest.raises(SystemExit, match="no trials"):
        cost.trial_cost_by_target(_bench(tmp_path, "e", "paper", []))
