"""noodlesim.warp_check: the committed fixture of C labels, the agreement statistics, and Warp's labels
of the fixture's light grasps against C's (on Warp's CPU device: the path the GPU check runs)."""

import shutil
from pathlib import Path

from noodlesim import warp_check
from noodlesim.config import scene_preset
from noodlesim.scene import build_scene
from noodlesim.warp_episodes import warp_available

import pytest

FIXTURE = Path(__file__).parent / "fixtures" / "warp-c-labels"


def test_the_fixture_loads_and_is_of_the_default_scene():
    f = warp_check.load_fixture(FIXTURE)
    assert sorted(f.piles) == [1, 4, 5, 6] and len(f.grasps) == 100
    assert sum(g.lifted_mass_g >= warp_check.HEAVY_G for g in f.grasps) >= 20  # the heavy-grasp study's size
    assert f.source["scene_preset"] == "0.3"
    assert f.source["model_hash"] == build_scene(scene_preset("0.3")).model_hash
    assert f.strip_mass_g == pytest.approx(2.76)


def test_a_broken_fixture_names_the_file_and_row(tmp_path):
    bad = tmp_path / "f"
    shutil.copytree(FIXTURE, bad)
    (bad / "pile-000004.npz").unlink()
    with pytest.raises(warp_check.FixtureError, match="pile-000004.npz is missing"):
        warp_check.load_fixture(bad)
    lines = (FIXTURE / "labels.csv").read_text().splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[2], "abc", 1)
    (bad / "labels.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(warp_check.FixtureError, match="labels.csv row 3"):
        warp_check.load_fixture(bad)
    (bad / "source.json").unlink()
    with pytest.raises(warp_check.FixtureError, match="source.json is missing"):
        warp_check.load_fixture(bad)


def _row(c, w, flagged=False):
    return {
        "c_lifted_mass_g": c,
        "warp_lifted_mass_g": w,
        "c_load_mass_g": c,
        "warp_load_mass_g": w,
        "warp_flagged": flagged,
    }


def test_agreement_splits_light_and_heavy_and_leaves_flagged_worlds_out():
    rows = [_row(0.0, 0.0), _row(10.0, 12.76), _row(30.0, 27.0), _row(50.0, 45.0), _row(40.0, 0.0, flagged=True)]
    a = warp_check.agreement(rows, strip_mass_g=2.76)
    assert a["grasps"] == 5 and a["flagged"] == 1
    assert a["light"]["n"] == 2 and a["light"]["within_one_strip"] == 1.0
    heavy = a["heavy"]
    assert heavy["n"] == 2 and heavy["bias_g"] == pytest.approx(-4.0) and heavy["bias_pct"] == pytest.approx(-10.0)
    assert heavy["mean_abs_diff_g"] == pytest.approx(4.0) and heavy["within_one_strip"] == 0.0
    assert heavy["lighter_share"] == 1.0
    assert a["all"]["n"] == 4 and a["all"]["bias_g"] == pytest.approx((2.76 - 3 - 5) / 4)


@pytest.mark.skipif(not warp_available(), reason="optional extra .[warp] not installed")
def test_warp_labels_of_the_fixture_light_grasps_are_within_one_strip_of_c():
    """Two light, non-empty stored grasps of a 150-strip scene-0.3 pile in one Warp batch (CPU device,
    about a minute per world here). Heavy grasps are the Warp bias study's (issue 18), not a test."""
    f = warp_check.load_fixture(FIXTURE)
    rows = warp_check.agreement_rows(f, device="cpu", piles=[1], per_pile=2, select="light")
    assert len(rows) == 2 and all(0 < r["c_lifted_mass_g"] < warp_check.HEAVY_G for r in rows)
    for r in rows:
        assert not r["warp_flagged"], r["warp_warnings"]
        assert abs(r["warp_lifted_mass_g"] - r["c_lifted_mass_g"]) <= f.strip_mass_g + 1e-6, r
