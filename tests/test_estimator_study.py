"""experiments/estimator_study.py end to end on a tiny synthetic dataset: the choice is made on the
validation piles, every model is reported on the test piles, and a rerun trains nothing again."""

import json
import shutil

import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from learn.synthetic import write_synthetic_dataset


def test_the_study_chooses_on_validation_and_reports_on_test_piles(tmp_path, capsys, experiment):
    study = experiment("estimator_study")
    data = write_synthetic_dataset(
        tmp_path / "ds", piles=12, per_pile=10, seed=5, samples_per_shard=30, covering_piles=6
    )
    out = tmp_path / "study"
    argv = ["--data", str(data), "--out", str(out), "--variants", "paper,e2e-depth", "--members", "2"]
    argv += ["--max-steps", "2", "--epochs", "1", "--ae-epochs", "1", "--batch-size", "16"]
    assert study.main(argv) == 0
    res = json.loads((out / "study.json").read_text())
    val_nll = {v: res["val"][v]["metrics"]["learned"]["nll"] for v in ("paper", "e2e-depth")}
    assert res["chosen"] == min(val_nll, key=lambda v: val_nll[v])
    name = f"ensemble 2 x {res['chosen']}"
    cal = res["calibration"]  # step 6: fitted on the validation piles, chosen by their cross-fit
    assert set(res["test"]) == {"paper", "e2e-depth", name, cal["test_row"]} and res["test"][name]["members"] == 2
    fitted = json.loads((out / f"ensemble-{res['chosen']}-calibrated" / "calibration.json").read_text())
    assert fitted["fitted_on"]["piles"] == sorted(res["val_piles"]) and cal["crossfit"] == fitted["crossfit"]
    assert res["closed_loop_estimator"] == (
        cal["run"] if cal["helps_on_crossfit"] else str(out / f"ensemble-{res['chosen']}")
    )
    assert res["test"][cal["test_row"]]["calibration"]["scored_on_its_fit_rows"] is False
    split = json.loads((out / "autoencoder" / "split.json").read_text())
    assert res["test_piles"] == split["test_piles"] and res["test_piles"]
    for v, r in res["test"].items():
        assert r["split"] == "test" and r["n_test"] == res["n_test"], v
        assert set(res["beats"][v]) == {"overall", "ranges", "empty_ranges", "all"}
    assert (out / "study.md").is_file() and (out / "study.png").is_file()
    assert "Test piles (no choice has seen them)" in (out / "study.md").read_text()
    # the data levers: the chosen variant on the uniform piles and on a random half, the same test piles
    levers = {row["lever"]: row for row in res["data_levers"]["rows"]}
    assert list(levers) == ["uniform-half", "random-half", "all"]
    main_train = json.loads((out / res["chosen"] / "split.json").read_text())["train_piles"]
    assert levers["all"]["piles"] == len(main_train) and levers["all"]["test"] == res["test"][res["chosen"]]
    for name, row in levers.items():
        lever_split = json.loads(
            (out / (f"data-{name}" if name != "all" else "") / res["chosen"] / "split.json").read_text()
        )
        assert lever_split["test_piles"] == split["test_piles"] and lever_split["val_piles"] == split["val_piles"]
        assert row["test"]["n_test"] == res["n_test"] and row["piles"] == len(lever_split["train_piles"])
    uniform_piles = json.loads((out / "data-uniform-half" / res["chosen"] / "split.json").read_text())["train_piles"]
    assert uniform_piles == [p for p in main_train if p < 6]  # the first 6 piles are uniform
    assert "## Calibration of" in (out / "study.md").read_text()
    assert levers["random-half"]["piles"] == round(0.5 * len(main_train))
    assert "## The data levers" in (out / "study.md").read_text()
    view = sorted(p.name for p in (out / "data" / "data").iterdir())
    assert view == sorted(p.name for p in (data / "data").glob("shard-*.parquet"))
    assert json.loads((out / "paper" / "config.json").read_text())["data"] == str(out / "data")
    # the dataset grows (a generation still running): the study keeps the rows it started with
    first = sorted((data / "data").glob("shard-*.parquet"))[0]
    (data / "data" / "shard-999999.parquet").write_bytes(first.read_bytes())
    capsys.readouterr()
    assert study.main(argv) == 0  # resumable: finished runs are kept
    printed = capsys.readouterr().out
    assert printed.count("done already") == 3 + 4 and "trained in" not in printed  # + the levers' 2 x 2 runs
    assert sorted(p.name for p in (out / "data" / "data").iterdir()) == view
    # the levers are report-only: one that fails is reported, and the choice the closed loop reads stands
    chosen = (res["chosen"], res["closed_loop_estimator"])

    def broken(*a, **k):
        raise SystemExit("--data: no training pile is left")

    study.data_levers, real = broken, study.data_levers
    try:
        assert study.main(argv) == 0
    finally:
        study.data_levers = real
    again = json.loads((out / "study.json").read_text())
    assert (again["chosen"], again["closed_loop_estimator"]) == chosen
    assert again["data_levers"]["skipped"].startswith("failed (SystemExit: --data: no training pile is left)")


def test_an_unknown_variant_is_refused_by_name(tmp_path, capsys, experiment):
    with pytest.raises(SystemExit):
        experiment("estimator_study").main(
            ["--data", str(tmp_path), "--out", str(tmp_path / "o"), "--variants", "paper,bigger"]
        )
    err = capsys.readouterr().err
    assert "--variants" in err and "bigger" in err


def test_the_data_levers_are_skipped_with_the_reason_on_a_dataset_of_one_sampler(tmp_path, experiment):
    import argparse

    study = experiment("estimator_study")
    data = write_synthetic_dataset(tmp_path / "ds", piles=3, per_pile=2, seed=1, flag_rate=0.0)
    args = argparse.Namespace(data=data, out=tmp_path / "study")
    assert study.data_levers(args, [], [], "paper", {}, {}) == {"skipped": "the dataset's actions are all uniform"}


def test_compare_runs_tables_runs_and_members_on_one_split_and_refuses_another_split(tmp_path, capsys, experiment):
    from learn.ensemble import train_ensemble
    from learn.train import main as train_main

    compare = experiment("compare_runs")
    data = write_synthetic_dataset(tmp_path / "ds", piles=8, per_pile=10, seed=3, samples_per_shard=40)
    tiny = ["--data", str(data), "--epochs", "1", "--max-steps", "2", "--batch-size", "16"]
    ae = tmp_path / "ae"
    assert train_main(["autoencoder", "--out", str(ae), *tiny, "--test-fraction", "0.25"]) == 0
    single, ens = tmp_path / "single", tmp_path / "ens"
    assert train_main(["estimator", "--out", str(single), "--autoencoder", str(ae), *tiny]) == 0
    assert train_ensemble(["--out", str(ens), "--members", "2", "--autoencoder", str(ae), *tiny]) == 0
    table_md = tmp_path / "val.md"
    argv = ["--data", str(data), str(single), str(ens), "--members", "--out", str(table_md)]
    assert compare.main([*argv, "--plot", str(tmp_path / "val.png")]) == 0
    assert (tmp_path / "val.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = table_md.read_text()
    assert capsys.readouterr().out.endswith(table)  # after learn.evaluate's own lines
    names = [line.split(" | ")[0].lstrip("| ") for line in table.splitlines() if line.startswith("| ")][1:]
    assert names == [
        "single", "ens", "ens / member-0", "ens / member-1", "ens: 2 members, mean ± SD",
        "baseline: constant", "baseline: linear", "baseline: gbm",
    ]  # fmt: skip
    members = [json.loads((ens / m / "eval-val" / "metrics.json").read_text()) for m in ("member-0", "member-1")]
    nlls = [m["metrics"]["learned"]["nll"] for m in members]
    spread = next(line for line in table.splitlines() if "mean ± SD" in line)
    mean, sd = sum(nlls) / 2, abs(nlls[0] - nlls[1]) / 2**0.5
    assert f"| {mean:.3f} ± {sd:.3f} |" in spread
    assert "validation piles" in table.splitlines()[0]
    # a second call reuses every result: nothing is evaluated again
    made = (single / "eval-val" / "metrics.json").stat().st_mtime_ns
    assert compare.main(argv) == 0 and (single / "eval-val" / "metrics.json").stat().st_mtime_ns == made
    capsys.readouterr()
    # a run that holds out other piles (its own autoencoder's split, another seed) is refused by name
    other_ae, other = tmp_path / "ae2", tmp_path / "other"
    assert train_main(["autoencoder", "--out", str(other_ae), *tiny, "--seed", "9"]) == 0
    assert train_main(["estimator", "--out", str(other), "--autoencoder", str(other_ae), *tiny]) == 0
    assert compare.main(["--data", str(data), str(single), str(other)]) == 2
    assert f"{other}: holds out other rows" in capsys.readouterr().err


def test_compare_runs_scores_each_run_on_its_own_crops_with_own_data(tmp_path, capsys, experiment):
    from learn.train import main as train_main

    compare = experiment("compare_runs")
    data = write_synthetic_dataset(tmp_path / "ds", piles=6, per_pile=10, seed=4, samples_per_shard=30)
    wide = tmp_path / "wide"  # the same rows, recorded as 150 mm crops (what learn.recrop records)
    shutil.copytree(data, wide)
    info = json.loads((wide / "meta" / "info.json").read_text())
    info.setdefault("camera", {}).update(crop_px=50, crop_side_m=0.150)
    (wide / "meta" / "info.json").write_text(json.dumps(info))
    tiny = ["--epochs", "1", "--max-steps", "2", "--batch-size", "16", "--end-to-end"]
    narrow_run, wide_run = tmp_path / "r100", tmp_path / "r150"
    assert train_main(["estimator", "--data", str(data), "--out", str(narrow_run), *tiny]) == 0
    assert train_main(["estimator", "--data", str(wide), "--out", str(wide_run), *tiny]) == 0
    capsys.readouterr()
    assert compare.main(["--data", str(data), str(narrow_run), str(wide_run)]) == 2
    assert "the run was trained on 50 px over 150 mm" in capsys.readouterr().err
    assert compare.main(["--data", str(data), str(narrow_run), str(wide_run), "--own-data"]) == 0
    table = capsys.readouterr().out
    assert "| r100 |" in table and "| r150 |" in table
    res = json.loads((wide_run / "eval-val" / "metrics.json").read_text())
    assert res["data"] == str(wide.resolve())
    from pathlib import Path

    runs = [Path("study-a/e2e"), Path("study-b/e2e"), Path("study-b/other")]
    assert list(compare.run_names(runs).values()) == ["study-a/e2e", "study-b/e2e", "other"]
