"""experiments/warp_compare.py on device_check outputs made up from the committed fixture: the joins,
the figures of the Warp page, and the errors for missing or contradictory inputs. No simulation."""

import json
from pathlib import Path

from noodlesim import warp_check

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "warp-c-labels"


def _write(path: Path, **payload) -> Path:
    path.write_text(json.dumps(payload))
    return path


def _outputs(tmp_path, grasps, warp_dg=-2.0, moved_dg=(-1.0, -3.0)):
    """A Warp run and a C --c-shift-mm 0.1,-0.1 run, each lighter than the stored label by a constant."""
    warp = [
        {
            "pile": g.pile_index,
            "sample_index": g.sample_index,
            "c_lifted_mass_g": g.lifted_mass_g,
            "warp_lifted_mass_g": g.lifted_mass_g + warp_dg,
            "warp_flagged": False,
        }
        for g in grasps
    ]
    moved = [
        {
            "pile": g.pile_index,
            "sample_index": g.sample_index,
            "dx_mm": dx,
            "c_lifted_mass_g": g.lifted_mass_g,
            "moved_lifted_mass_g": g.lifted_mass_g + d,
            "moved_flagged": False,
        }
        for g in grasps
        for dx, d in zip((0.1, -0.1), moved_dg)
    ]
    return _write(tmp_path / "w.json", agreement_rows=warp), _write(tmp_path / "c.json", c_shift_rows=moved)


def test_the_tables_take_c_own_spread_out_of_warp_bias(tmp_path, capsys, experiment):
    cmp = experiment("warp_compare")
    f = warp_check.load_fixture(FIXTURE)
    heavy = cmp.select(f, "heavy")
    assert heavy and all(g.lifted_mass_g >= warp_check.HEAVY_G for g in heavy)
    w, c = _outputs(tmp_path, heavy)
    assert cmp.main(["--warp", str(w), "--c-moved", str(c), "--c-moved", str(c), "--out", str(tmp_path / "o")]) == 0
    r = json.loads((tmp_path / "o" / "compare-heavy.json").read_text())
    assert r["n"] == len(heavy) and r["offsets_mm"] == [0.1, -0.1]
    runs = {x["run"]: x for x in r["runs"]}
    assert runs["Warp"]["bias_g"] == pytest.approx(-2.0) and runs["Warp"]["bias_95_pct"][0] == pytest.approx(
        runs["Warp"]["bias_95_pct"][1]
    )
    assert runs["C moved by x +0.1 mm"]["mean_abs_diff_g"] == pytest.approx(1.0)
    assert runs["C moved, offsets pooled"]["bias_g"] == pytest.approx(-2.0)
    lfl = r["like_for_like"]
    assert lfl["warp_minus_c_moved_g"] == pytest.approx(0.0, abs=1e-9)
    assert lfl["pairwise_mean_abs_diff_g"] == pytest.approx(
        {"warp-c_moved[0]": 1.0, "warp-c_moved[1]": 1.0, "c_moved[0]-c_moved[1]": 2.0}
    )
    md = (tmp_path / "o" / "compare-heavy.md").read_text()
    assert "mean abs diff, C +0.1 mm vs C -0.1 mm | 2.00 g" in md and md in capsys.readouterr().out


def test_deep_wide_selects_by_the_action_alone(experiment):
    cmp = experiment("warp_compare")
    f = warp_check.load_fixture(FIXTURE)
    sel = cmp.select(f, "deep-wide")
    (w0, w1), (d0, d1) = warp_check.HEAVY_WIDTH_MM, warp_check.HEAVY_DEPTH_M
    assert sel and all(w0 <= g.action.width_mm <= w1 and d0 <= g.action.depth_m <= d1 for g in sel)
    assert any(g.lifted_mass_g < warp_check.HEAVY_G for g in sel)  # the label played no part


def test_missing_or_contradictory_inputs_are_refused(tmp_path, experiment):
    cmp = experiment("warp_compare")
    f = warp_check.load_fixture(FIXTURE)
    heavy = cmp.select(f, "heavy")
    w, c = _outputs(tmp_path / "", heavy[1:])
    with pytest.raises(SystemExit, match=f"{heavy[0].pile_index}/{heavy[0].sample_index}.*--run-missing"):
        cmp.main(["--warp", str(w), "--c-moved", str(c)])
    (tmp_path / "other").mkdir()
    _, c2 = _outputs(tmp_path / "other", heavy, moved_dg=(-1.5, -3.0))
    with pytest.raises(SystemExit, match="deterministic"):
        cmp.main(["--warp", str(w), "--c-moved", str(c), "--c-moved", str(c2)])
    with pytest.raises(SystemExit, match="no c_shift_rows"):
        cmp.main(["--warp", str(w), "--c-moved", str(w)])
