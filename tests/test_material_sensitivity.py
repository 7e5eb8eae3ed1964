"""experiments/material_sensitivity.py's arms and table, from rows made by hand (no simulation)."""

from noodlesim.config import scene_preset

import pytest


def _row(stored, arms):
    return {
        "sample_index": 0,
        "pile": 0,
        "stored_lifted_g": stored,
        "stored_load_g": stored + 0.5,
        "arms": {a: {"lifted_g": v, "load_g": v + 0.5, "flagged": f} for a, (v, f) in arms.items()},
    }


def test_arm_scenes_scale_friction_and_stiffness_and_set_spreads(experiment):
    ms = experiment("material_sensitivity")
    nominal = scene_preset("0.3")
    sticky = ms.arm_scene(nominal, {"friction": 1.25})
    assert sticky.strip.friction == pytest.approx(1.0) and sticky.strip.young_pa == nominal.strip.young_pa
    soft = ms.arm_scene(nominal, {"young_pa": 0.5})
    assert soft.strip.young_pa == pytest.approx(2.4e5)
    differ = ms.arm_scene(nominal, ms.ARMS["strips differ"][1])
    assert differ.strip.friction == nominal.strip.friction and differ.strip.friction_spread == 0.3
    assert ms.arm_scene(nominal, {}) == nominal


def test_the_tables_pair_each_arm_with_its_baseline_and_leave_flagged_runs_out(experiment):
    ms = experiment("material_sensitivity")
    rows = [
        _row(10.0, {"shift": (12.76, False), "friction x0.75": (10.0, False), "resettled": (12.0, False)}),
        _row(20.0, {"shift": (20.0, False), "friction x0.75": (99.0, True), "resettled": (20.0, False)}),
        _row(30.0, {"shift": (30.0, False), "friction x0.75": (24.48, False), "resettled": (31.0, False)}),
    ]
    for r, v in zip(rows, (15.0, 21.0, 30.0)):
        r["arms"]["friction x0.75 resettled"] = {"lifted_g": v, "load_g": v + 0.5, "flagged": False}
    text, stats = ms.report(rows, half_strip_g=1.38, replay_mismatches=0)
    shift, fric = stats["against_stored"]["shift"], stats["against_stored"]["friction x0.75"]
    assert shift["grasps"] == 3 and shift["flagged"] == 0
    assert shift["lifted"]["mean_diff_g"] == pytest.approx(2.76 / 3)
    assert shift["lifted"]["changed_share"] == pytest.approx(1 / 3)
    assert fric["grasps"] == 2 and fric["flagged"] == 1  # the flagged run is left out, and counted
    assert fric["lifted"]["mean_diff_g"] == pytest.approx(-2.76)
    assert fric["lifted"]["mean_abs_diff_g"] == pytest.approx(2.76)
    assert fric["load"]["mean_diff_g"] == pytest.approx(-2.76)  # the load label pairs with the stored load
    lo, hi = fric["lifted"]["mean_diff_ci_g"]
    assert lo <= -2.76 <= hi
    # a resettled material arm is paired with the resettled control, not with the stored labels
    paired = stats["against_control"]["friction x0.75 resettled"]
    assert paired["baseline"] == "resettled" and paired["grasps"] == 3
    assert paired["lifted"]["mean_diff_g"] == pytest.approx((3.0 + 1.0 - 1.0) / 3)
    assert set(stats["against_control"]) == {a for a in ms.ARMS if a.endswith(" resettled")}
    assert "| stiffness x2 | 0 (0) |" in text  # an arm that has not run yet has an empty row
    assert text.startswith("3 grasps on 1 piles; nominal replays not reproduced: 0")
    assert "against the resettled control ('resettled')" in text


def test_the_first_unflagged_grasps_of_each_pile_are_taken_whatever_they_lifted():
    import argparse

    from noodlesim.cli_options import comma_ints, int_in
    from noodlesim.dataset.summarize import first_grasps

    import numpy as np

    cols = {
        "pile_index": np.array([1, 0, 0, 1, 0, 0, 2]),
        "sample_index": np.array([10, 3, 1, 11, 2, 0, 20]),
        "flagged": np.array([False, False, False, True, True, False, True]),
        "lifted_mass_g": np.array([0.0, 5.0, 9.0, 2.0, 1.0, 0.0, 3.0]),
    }
    # pile 0: samples 0, 1, 3 (2 is flagged), first two by sample index; pile 1: sample 10; pile 2: none
    assert first_grasps(cols, [0, 1, 2], 2) == {0: [5, 2], 1: [0]}
    assert comma_ints("400, 401,") == [400, 401]
    for bad in ("", "a,1"):
        with pytest.raises(argparse.ArgumentTypeError):
            comma_ints(bad)
    with pytest.raises(argparse.ArgumentTypeError, match=r"\[1, 1000\]"):
        int_in(1, 1000)("0")
