"""noodlesim.warp_check: the committed fixture of C labels, the agreement statistics, and Warp's labels
of the fixture's light grasps against C's (on Warp's CPU device: the path the GPU check runs)."""

import shutil
from pathlib import Path

from noodlesim import warp_check
from noodlesim.config import scene_preset
from noodlesim.scene import build_scene
from noodlesim.warp_episodes import warp_available

import numpy as np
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
    about a minute per world here), each within one strip of what C MuJoCo gives that grasp: its stored
    label or its label with the grasp moved by 0.1 or 0.2 mm (``labels-shifted.csv``). A grasp's label is
    chaotic at that scale in C itself (sample 38: 5.52 g as stored, 8.28 g moved by -0.1 or +0.05 mm,
    11.04 g by +0.2 mm), and Warp is another float32 implementation of the same physics, so it is
    judged against C's outcomes of the grasp, not against one of them. Heavy grasps are the Warp bias
    study's (issue 18), not a test."""
    f = warp_check.load_fixture(FIXTURE)
    rows = warp_check.agreement_rows(f, device="cpu", piles=[1], per_pile=2, select="light")
    assert len(rows) == 2 and all(0 < r["c_lifted_mass_g"] < warp_check.HEAVY_G for r in rows)
    for r in rows:
        assert not r["warp_flagged"], r["warp_warnings"]
        assert len(f.shifted[r["sample_index"]]) == 4, "the fixture holds C's moved labels of these grasps"
        assert r["c_lifted_mass_g"] in r["c_envelope_g"]
        assert warp_check.within_envelope(r, f.strip_mass_g), r


@pytest.mark.skipif(not warp_available(), reason="optional extra .[warp] not installed")
def test_warp_makes_the_resting_contacts_c_makes():
    """The heavy-grasp bias of issue 18 at its root: MuJoCo Warp (4.0.0, 4.1.0) merges one flex pair's contact
    candidates within 1 mm of each other, C MuJoCo keeps them all. With WarpEpisodes' setting (no
    merging) a resting 150-strip pile has C's contacts, point for point (float32: < 0.01 mm); with
    Warp's own 1 mm it loses more than 15% of them, all strip-strip or strip-bin ones C has."""
    f = warp_check.load_fixture(FIXTURE)
    same = warp_check.rest_contacts(f.piles[1], device="cpu")
    assert abs(same["warp"] - same["c"]) <= 2 and same["c"] > 2000, same
    assert same["elem_pairs_only_c"] == 0 and same["elem_pairs_only_warp"] == 0, same
    assert same["elem_pairs_warp_more"] == 0 and same["max_pos_mismatch_m"] < 1e-5, same
    merged = warp_check.rest_contacts(f.piles[1], device="cpu", flex_dedup_m=1e-3)
    assert merged["c"] == same["c"] and merged["warp"] < 0.85 * merged["c"], merged
    assert merged["elem_pairs_only_c"] > 0 and merged["elem_pairs_only_warp"] == 0, merged
    assert merged["max_pos_mismatch_m"] < 1e-5, merged  # the points Warp keeps are C's


def test_c_shift_spread_pools_offsets_and_leaves_flagged_rows_out():
    rows = [
        {"dx_mm": 0.1, "c_lifted_mass_g": 27.6, "moved_lifted_mass_g": 30.36, "moved_flagged": False},
        {"dx_mm": -0.1, "c_lifted_mass_g": 27.6, "moved_lifted_mass_g": 27.6, "moved_flagged": False},
        {"dx_mm": -0.1, "c_lifted_mass_g": 55.2, "moved_lifted_mass_g": 46.92, "moved_flagged": False},
        {"dx_mm": 0.1, "c_lifted_mass_g": 55.2, "moved_lifted_mass_g": 0.0, "moved_flagged": True},
    ]
    s = warp_check.shift_spread(rows, strip_mass_g=2.76)
    assert s["flagged"] == 1 and s["all"]["n"] == 3
    assert s["all"]["mean_abs_diff_g"] == pytest.approx((2.76 + 0 + 8.28) / 3)
    assert s["all"]["within_one_strip"] == pytest.approx(2 / 3)
    assert s["per_offset"]["0.1"]["n"] == 1 and s["per_offset"]["-0.1"]["bias_g"] == pytest.approx(-8.28 / 2)


def test_select_grasps_refuses_an_unknown_selection():
    f = warp_check.load_fixture(FIXTURE)
    heavy = warp_check.select_grasps(f, 1, "heavy")
    assert heavy and all(g.lifted_mass_g >= warp_check.HEAVY_G for g in heavy)
    with pytest.raises(ValueError, match="select"):
        warp_check.select_grasps(f, 1, "heaviest")


def test_the_c_envelope_is_the_stored_label_and_the_moved_ones(tmp_path):
    """labels-shifted.csv: C's labels of moved grasps, flagged rows left out; a grasp without any has the
    stored label alone; a Warp label counts as agreeing when within one strip of any of them."""
    root = tmp_path / "fx"
    shutil.copytree(FIXTURE, root)
    (root / warp_check.SHIFTED_FILE).write_text(
        "sample_index,pile_index,dx_mm,lifted_mass_g,flagged\n"
        "38,1,-0.1,8.28,False\n38,1,0.2,11.04,False\n38,1,0.1,5.52,False\n38,1,-0.2,99.0,True\n"
    )
    f = warp_check.load_fixture(root)
    assert f.c_envelope(38) == (5.52, 8.28, 11.04)
    assert f.c_envelope(33) == (5.52,)
    row = {"c_lifted_mass_g": 5.52, "warp_lifted_mass_g": 13.8, "c_envelope_g": list(f.c_envelope(38))}
    assert warp_check.within_envelope(row, f.strip_mass_g)
    assert not warp_check.within_envelope({**row, "c_envelope_g": [5.52]}, f.strip_mass_g)
    (root / warp_check.SHIFTED_FILE).write_text("sample_index,pile_index,dx_mm,lifted_mass_g,flagged\n38,1,x,1,False\n")
    with pytest.raises(warp_check.FixtureError, match="labels-shifted.csv row 1"):
        warp_check.load_fixture(root)


def test_heavy_study_grasps_are_deep_wide_seeded_and_inside_the_walls():
    from noodlesim.episode import EpisodeConfig

    f = warp_check.load_fixture(FIXTURE)
    grasps = warp_check.heavy_study_grasps(f, per_pile=3, seed=1)
    assert len(grasps) == 3 * len(f.piles) and grasps == warp_check.heavy_study_grasps(f, per_pile=3, seed=1)
    assert grasps != warp_check.heavy_study_grasps(f, per_pile=3, seed=2)
    space = EpisodeConfig().action_space
    for p, a in grasps:
        assert warp_check.HEAVY_WIDTH_MM[0] <= a.width_mm <= warp_check.HEAVY_WIDTH_MM[1]
        assert warp_check.HEAVY_DEPTH_M[0] <= a.depth_m <= warp_check.HEAVY_DEPTH_M[1]
        hx, hy = space.xy_limits_m(f.piles[p].scene_config.bin, a.width_mm)
        assert abs(a.x_m) <= hx and abs(a.y_m) <= hy


def test_like_for_like_takes_c_own_spread_out_of_the_bias():
    c = np.array([30.0, 40.0, 50.0, 60.0])
    moved = [c - 2.0, c - 4.0]  # C's own re-runs come out 3 g lighter on average
    warp = c - 4.0
    r = warp_check.like_for_like(c, moved, warp, boot=200)
    assert r["n"] == 4 and r["warp"]["bias_g"] == pytest.approx(-4.0)
    assert r["warp"]["bias_pct"] == pytest.approx(-4.0 / 45.0 * 100)
    assert [m["bias_g"] for m in r["c_moved"]] == pytest.approx([-2.0, -4.0])
    assert r["warp_minus_c_moved_g"] == pytest.approx(-1.0) and r["warp_minus_c_moved_95_g"] == pytest.approx(
        [-1.0, -1.0]
    )
    assert r["pairwise_mean_abs_diff_g"] == pytest.approx(
        {"warp-c_moved[0]": 2.0, "warp-c_moved[1]": 0.0, "c_moved[0]-c_moved[1]": 2.0}
    )
    strips = warp_check.like_for_like(c, moved, warp, boot=10, strip_mass_g=2.76)
    assert strips["warp"]["within_one_strip"] == 0.0 and strips["c_moved"][0]["within_one_strip"] == 1.0
    nan = warp.copy()
    nan[0] = np.nan
    assert warp_check.like_for_like(c, moved, nan, boot=10)["n"] == 3  # a flagged grasp is left out


def test_c_labels_in_parallel_processes_are_the_stored_c_labels():
    """Two spawned processes, one run each: C is deterministic, so they give exactly the labels the
    fixture stores for that grasp moved by -0.1 and +0.1 mm (sample 38: 8.28 and 5.52 g)."""
    f = warp_check.load_fixture(FIXTURE)
    g = next(x for x in f.grasps if x.sample_index == 38)
    out = warp_check.c_labels(f, [(g.pile_index, g.action)], (-0.1, 0.1), workers=2)
    assert out[-0.1][0] == pytest.approx(f.shifted[38][-0.1], abs=1e-9)
    assert out[0.1][0] == pytest.approx(f.shifted[38][0.1], abs=1e-9)
