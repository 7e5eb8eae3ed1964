"""experiments/settle_sensitivity.py's stop times and creep table, from series made by hand (no simulation)."""

import pytest


def _series(pile, speeds, check_s=0.02):
    t = [check_s * (k + 1) for k in range(len(speeds))]
    return {
        "pile": pile,
        "until_s": t[-1],
        "check_s": check_s,
        "stored_rms_speed_mm_s": 4.0,
        "t_s": t,
        "rms_speed_mm_s": speeds,
        "moved_t_s": t,
        "moved_rms_mm": [0.1 * k for k in range(len(speeds))],
        "moved_max_mm": [0.5 * k for k in range(len(speeds))],
    }


def test_a_stricter_criterion_stops_at_the_end_of_its_first_calm_window(experiment):
    ss = experiment("settle_sensitivity")
    t = [0.02 * (k + 1) for k in range(30)]
    # calm (< 2 mm/s) at checks 3-7, broken at 8, calm again from 9 on: a 0.2 s window needs 10 checks
    speeds = [3.0, 3.0] + [1.5] * 5 + [2.5] + [1.0] * 22
    assert ss.stop_time_s(t, speeds, 2.0, 0.2) == pytest.approx(t[8 + 9])
    assert ss.stop_time_s(t, speeds, 2.0, 0.1) == pytest.approx(t[6])  # 5 calm checks suffice
    assert ss.stop_time_s(t, speeds, 0.5, 0.2) is None  # never that calm
    assert ss.stop_time_s([], [], 2.0, 0.2) is None


def test_the_creep_table_reads_each_pile_at_each_time(experiment):
    ss = experiment("settle_sensitivity")
    a = _series(1, [3.0] * 10 + [1.0] * 40)
    b = _series(2, [6.0] * 50)
    lines, creep = ss.creep_lines([a, b], [0.2, 1.0], [2.0], 0.2)
    at = creep["at"]
    assert at["0.2"]["rms_speed_mm_s"] == [3.0, 6.0] and at["1"]["rms_speed_mm_s"] == [1.0, 6.0]
    assert at["1"]["moved_rms_mm"] == pytest.approx([4.9, 4.9])  # the sample at t = 1.0 s (index 49)
    assert creep["stricter"]["2"][1] is None and creep["stricter"]["2"][0] == pytest.approx(0.02 * 20)
    assert "| 2 | 1 of 2 | 0.40 | 0.40-0.40 |" in lines
    assert ss.continued_name(0.5) == "continued 0.5 s" and ss.continued_name(2.0) == "continued 2 s"


def test_a_physics_variant_changes_the_compiled_options_and_keeps_the_stored_hash(experiment):
    """Every variant sets what it names on the compiled model, and the stored piles still restore into it
    (the hash is the one compiled); the rods' damping reaches their dynamics."""
    import dataclasses

    from noodlesim import snapshot
    from noodlesim.config import PileConfig, scene_preset
    from noodlesim.scene import build_scene, new_data

    import mujoco
    import numpy as np

    ss = experiment("settle_sensitivity")
    config = dataclasses.replace(scene_preset("0.3"), strips=2)
    nominal = build_scene(config)
    data = new_data(nominal)
    data.qvel[nominal.vertex_dofs] = 0.05  # the strips moving, so that damping shows
    snap = snapshot.capture(nominal, data, PileConfig())
    after = {}
    for name, options in ss.PHYSICS.items():
        scene = ss.with_physics(build_scene(config), name)
        assert scene.model_hash == nominal.model_hash, name
        for field, value in options.items():
            got = scene.model.flex_damping if field == "flex_damping" else getattr(scene.model.opt, field)
            assert np.all(got == value), (name, field)
        scene, d = snapshot.restore(snap, scene)
        for _ in range(20):
            mujoco.mj_step(scene.model, d)
        after[name] = d.qpos.copy()
    assert not np.array_equal(after["rod-damping0.1"], after["as-built"])
    assert not np.array_equal(after["elliptic"], after["as-built"])


def test_the_comparison_reads_speed_displacement_and_creep_rate_per_interval(experiment):
    sc = experiment("settle_compare")
    t = [0.02 * (k + 1) for k in range(250)]  # 5 s
    steady = {"pile": 1, "t_s": t, "rms_speed_mm_s": [2.0] * 250, "moved_t_s": t, "moved_rms_mm": [1.0 * x for x in t]}
    resting = {
        "pile": 2,
        "t_s": t,
        "rms_speed_mm_s": [0.1] * 250,
        "moved_t_s": t,
        "moved_rms_mm": [min(x, 1.0) for x in t],
    }
    one = sc.summary([steady], [1.0, 5.0])["at"]
    assert one["1"]["speed_mm_s"] == pytest.approx(2.0) and one["5"]["moved_rms_mm"] == pytest.approx(5.0)
    assert one["1"]["creep_mm_s"] == pytest.approx(1.0) and one["5"]["creep_mm_s"] == pytest.approx(1.0)
    rest = sc.summary([resting], [1.0, 5.0])["at"]
    assert rest["5"]["creep_mm_s"] == pytest.approx(0.0) and rest["1"]["creep_mm_s"] == pytest.approx(1.0)


def test_an_out_made_with_one_physics_is_refused_for_another(experiment, tmp_path, capsys):
    """The continued and resettled piles and the grasps in OUT are reused by a rerun: under other
    physics they would be the wrong ones, so the rerun is refused before anything is read or written."""
    import json

    ss = experiment("settle_sensitivity")
    out = tmp_path / "out"
    out.mkdir()
    (out / "config.json").write_text(json.dumps({"physics": "as-built", "times_s": [0.5]}))
    with pytest.raises(SystemExit) as e:
        ss.main(["--data", str(tmp_path / "no-data"), "--out", str(out), "--piles", "0", "--physics", "elliptic"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and f"--physics: {out} was made with --physics as-built, not elliptic" in err, err
    assert sorted(p.name for p in out.iterdir()) == ["config.json"]  # nothing written
