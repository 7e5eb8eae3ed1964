"""noodlesim compare: benchmarks side by side on the trials they share, paired pile by pile."""

import json
import shutil
from pathlib import Path

from noodlesim.bench.compare import compare_benchmarks, paired
from noodlesim.bench.config import BenchError
from noodlesim.cli import main

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

import learn  # noqa: F401  (torch before any MuJoCo EGL context)

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "power_law_policy.py"
TINY = ["--strips", "12", "--targets", "10,20", "--trials", "2", "--no-progress"]


@pytest.fixture(scope="module")
def benches(tmp_path_factory):
    """A random and a power-law benchmark on the same 2 piles, and a random one on other piles (seed 1)."""
    root = tmp_path_factory.mktemp("benches")
    cache = ["--pile-cache", str(root / "piles")]
    for name, args in (
        ("random", ["--policy", "random"]),
        ("power", ["--policy", "custom", "--policy-factory", f"{EXAMPLE}:make_policy"]),
        ("random-seed1", ["--policy", "random", "--seed", "1"]),
    ):
        r = CliRunner().invoke(main, ["bench", *args, "--out", str(root / name), *TINY, *cache])
        assert r.exit_code == 0, r.output
    return root


def test_compare_reports_shared_trials_side_by_side_and_paired(benches, tmp_path):
    out = tmp_path / "cmp"
    r = CliRunner().invoke(main, ["compare", str(benches / "random"), str(benches / "power"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "2 benchmarks on 4 shared trials (2 piles)" in r.output and "power_law_policy vs random: MAE" in r.output
    md = (out / "compare.md").read_text()
    assert "| Mean (ours, random) |" in md and "| Mean (ours, power_law_policy) |" in md
    assert "## Paired against random" in md and "| power_law_policy | 4 |" in md
    assert (out / "figure5_all.png").stat().st_size > 10_000
    rec = json.loads((out / "compare.json").read_text())
    # the paired MAE difference is the difference of the two benchmarks' own MAEs on the same trials
    a, b = (pd.read_csv(benches / n / "trials.csv") for n in ("random", "power"))
    mae = [float((d["lifted_mass_g"] - d["target_g"]).abs().mean()) for d in (a, b)]
    p = rec["paired"]["power_law_policy"]
    assert p["n"] == 4 and p["piles"] == 2 and p["mae_diff_g"] == pytest.approx(mae[1] - mae[0])
    lo, hi = p["mae_diff_ci_g"]
    assert lo <= p["mae_diff_g"] <= hi
    assert rec["overall"]["random"]["mae_g"] == pytest.approx(mae[0])
    # the same command gives the same report (the bootstrap is seeded)
    again = compare_benchmarks([benches / "random", benches / "power"], tmp_path / "again")
    assert again["paired"] == rec["paired"]


def test_compare_keeps_only_the_trials_every_benchmark_finished(benches, tmp_path):
    partial = tmp_path / "partial"
    shutil.copytree(benches / "power", partial)
    (partial / "trials" / "T20-K00001.json").unlink()
    rec = compare_benchmarks([benches / "random", partial], tmp_path / "cmp", names=["R", "P"])
    assert rec["cells"] == 3 and rec["paired"]["P"]["n"] == 3 and set(rec["overall"]) == {"R", "P"}
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "3 shared trials: targets 10, 20 g on 2 piles" in md and "| R | `random` | random | 4 |" in md


def test_compare_refuses_other_piles_unless_unpaired(benches, tmp_path):
    with pytest.raises(BenchError, match="did not run on the same piles: .*other piles"):
        compare_benchmarks([benches / "random", benches / "random-seed1"], tmp_path / "x")
    assert not (tmp_path / "x").exists()
    rec = compare_benchmarks([benches / "random", benches / "random-seed1"], tmp_path / "y", unpaired=True)
    assert rec["paired"] == {} and rec["unpaired"]
    md = (tmp_path / "y" / "compare.md").read_text()
    assert "**Not paired:**" in md and "Paired against" not in md
    # two of the same policy get their folder's name
    assert set(rec["overall"]) == {"random [random]", "random [random-seed1]"}


def test_compare_errors_name_what_is_wrong(benches, tmp_path):
    out = tmp_path / "o"

    def run(*args):
        return CliRunner().invoke(main, ["compare", *map(str, args), "--out", str(out)])

    random, power = benches / "random", benches / "power"
    for args, message in (
        ((random,), "at least two"),
        ((random, tmp_path), "no config.json"),
        ((random, power, "--name", "only-one"), "--name: give one per benchmark"),
        ((random, power, "--name", "a", "--name", "a"), "called the same"),
    ):
        r = run(*args)
        assert r.exit_code == 2 and message in r.output, (args, r.output)
    assert not out.exists()


def test_the_paired_interval_covers_a_known_difference():
    """Policy B errs 2 g more than A on every trial: the difference is exactly +2 g, its interval too."""
    rows = [(t, k) for t in (10.0, 20.0) for k in range(6)]
    rng = np.random.default_rng(0)
    lifted = rng.uniform(0, 30, len(rows))
    a = pd.DataFrame(
        [{"target_g": t, "trial": k, "lifted_mass_g": t + e, "flagged": False} for (t, k), e in zip(rows, lifted - 15)]
    )
    b = a.copy()
    b["lifted_mass_g"] = b["target_g"] + np.sign(lifted - 15) * (np.abs(lifted - 15) + 2)
    p = paired(a, b, np.random.default_rng(1), 200)
    assert p["n"] == 12 and p["piles"] == 6 and p["mae_diff_g"] == pytest.approx(2.0)
    assert p["mae_diff_ci_g"] == pytest.approx([2.0, 2.0])
