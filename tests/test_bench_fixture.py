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


def test_a_stored_trial_replays_exactly_on_its_own_and_a_changed_one_is_caught(tmp_path, fake_viewer):
    import shutil

    from noodlesim.cli import main

    from click.testing import CliRunner

    def replay(*args):
        return CliRunner().invoke(main, ["replay", *map(str, args)])

    out = FIXTURES / "oracle"
    files = sorted(p.relative_to(out) for p in out.rglob("*"))
    for path in sorted((out / "trials").glob("*.json")):
        target, k = path.stem[1:].split("-K")
        res = replay(out, "--target-g", target, "--trial", int(k))
        assert res.exit_code == 0, res.output
        assert "reproduced exactly (lifted_mass_g, load_mass_g, n_clear, n_dangling, flagged)" in res.output
        assert f"oracle trial {int(k)} of {target} g" in res.output
    # filmed and watched: the same outcome
    res = replay(out, "--target-g", 20, "--trial", 1, "--video", tmp_path / "t.png", "--every", 20)
    assert res.exit_code == 0 and (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"
    res = replay(out, "--target-g", 20, "--trial", 1, "--viewer", "--speed", 100, "--no-hold")
    assert res.exit_code == 0 and "reproduced exactly" in res.output
    assert fake_viewer.handles[-1].syncs > 20 and fake_viewer.handles[-1].texts[-1][2] == "20 g, trial 1  hold"
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == files  # a replay writes nothing into OUT
    res = replay(out, "--target-g", 20, "--trial", 1, "--pile-cache", tmp_path / "cache")
    assert res.exit_code == 0 and (tmp_path / "cache").is_dir() and any((tmp_path / "cache").iterdir())
    # a trial file whose outcome was changed is not reproduced (exit 1, the column named)
    changed = Path(shutil.copytree(out, tmp_path / "changed"))
    trial = changed / "trials" / "T20-K00001.json"
    row = json.loads(trial.read_text())
    row["lifted_mass_g"] += 2.76
    trial.write_text(json.dumps(row))
    res = replay(changed, "--target-g", 20, "--trial", 1)
    assert res.exit_code == 1 and "NOT reproduced: lifted_mass_g differ" in res.output
    # bad input: named, nothing simulated
    res = replay(out, "--target-g", 15, "--trial", 0)
    assert res.exit_code == 1 and "--target-g: one of this benchmark's targets 10, 20, got 15" in res.output
    res = replay(out, "--target-g", 10, "--trial", 2)
    assert res.exit_code == 1 and "--trial: must be in [0, 1]" in res.output
    assert replay(out, "--target-g", 10).exit_code == 2
    res = replay(out, "--sample", 0)
    assert res.exit_code == 2 and "benchmark directory" in res.output
    (changed / "trials" / "T10-K00000.json").unlink()
    res = replay(changed, "--target-g", 10, "--trial", 0)
    assert res.exit_code == 1 and "has not been run" in res.output
    cfg = json.loads((changed / "config.json").read_text())
    cfg.update(policy="portion", portion_inner="oracle")
    (changed / "config.json").write_text(json.dumps(cfg))
    res = replay(changed, "--target-g", 20, "--trial", 1)
    assert res.exit_code == 1 and "is a portion benchmark" in res.output
