"""Benchmark runs made before the 0.3 restructuring (commit 5adf1bf) are reproduced by the code of
today: the same piles, the same decisions and the same outcomes, trial by trial (wall times aside)."""

import json
import math
from pathlib import Path

from noodlesim.bench import BenchConfig, run_bench

import pytest

FIXTURES = Path(__file__).parent / "fixtures" / "bench-5adf1bf"
WALL = {"decision_wall_s", "episode_wall_s"}  # machine time, not results


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@pytest.mark.parametrize("policy", ["random", "oracle"])
def test_a_stored_benchmark_run_is_reproduced_exactly(policy, tmp_path):
    stored = FIXTURES / policy
    cfg = BenchConfig.from_dict(json.loads((stored / "config.json").read_text()))
    assert cfg.policy == policy
    out = tmp_path / policy
    run_bench(out, cfg)
    names = sorted(p.name for p in (stored / "trials").glob("*.json"))
    assert names == sorted(p.name for p in (out / "trials").glob("*.json")) and len(names) == 4
    lifted = []
    for name in names:
        old = json.loads((stored / "trials" / name).read_text())
        new = json.loads((out / "trials" / name).read_text())
        assert set(old) <= set(new), f"{name}: fields gone {set(old) - set(new)}"
        diff = {k: (old[k], new[k]) for k in old if k not in WALL and not _same(old[k], new[k])}
        assert not diff, f"{name} differs: {diff}"
        lifted.append(old["lifted_mass_g"])
    assert max(lifted) > 0  # the fixture lifts strips, so the comparison covers contact and labels
    old_summary = json.loads((stored / "summary.json").read_text())
    new_summary = json.loads((out / "summary.json").read_text())
    assert new_summary["overall"]["mae_g"] == old_summary["overall"]["mae_g"]
