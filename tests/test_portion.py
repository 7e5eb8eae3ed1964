"""noodlesim.portion: several grasps toward one target with the z-stage scale in the loop, on a tiny
pile with a fixed-action stub policy (seconds); and `noodlesim bench --policy portion`."""

import dataclasses
import json
import shutil
from typing import Any

from noodlesim import snapshot
from noodlesim.action import Action
from noodlesim.config import ConfigError, PileConfig, SceneConfig
from noodlesim.episode import run as episode_run
from noodlesim.pile import make_pile
from noodlesim.policy import Decision
from noodlesim.portion import PortionConfig, held_rows, park_in_tray, run_portion

import numpy as np
import pytest


class FixedGrasp:
    """Always the same grasp; records the sub-targets it is asked for."""

    name = "fixed"

    def __init__(self, action):
        self.action = action
        self.asked = []

    def choose(self, target_g, frame, context):
        self.asked.append(float(target_g))
        return Decision(action=self.action, n_candidates=1)


@pytest.fixture(scope="module")
def pile20():
    pile = make_pile(SceneConfig(strips=20), PileConfig(seed=3), progress=False)
    pos = pile.scene.vertex_positions(pile.data)
    grasp = Action(float(pos[..., 0].mean()), float(pos[..., 1].mean()), 80.0, 0.03)
    return snapshot.capture(pile.scene, pile.data, pile.pile_config), grasp


def _summary(r):
    return (r.stop, r.tray_mass_g, r.scale_total_g, [(g.action, g.scale_reading_g, g.tray_rows) for g in r.grasps])


def test_a_portion_stops_once_the_scale_is_within_tolerance(pile20):
    snap, grasp = pile20
    one = run_portion(snap, FixedGrasp(grasp), PortionConfig(target_g=60.0, max_grasps=1), seed=0)
    (first,) = one.grasps
    assert one.stop == "budget" and first.scale_reading_g > 5.0 and first.tray_rows  # the grasp lifts strips
    reading = first.scale_reading_g
    # a target the first reading already meets (within 1 g): one grasp, stopped on tolerance
    near = run_portion(snap, FixedGrasp(grasp), PortionConfig(target_g=reading + 0.5, tolerance_g=1.0), seed=0)
    assert near.stop == "tolerance" and len(near.grasps) == 1
    assert near.grasps[0].scale_reading_g == pytest.approx(reading)  # the same first grasp
    # a target it does not meet, without shedding: the policy is asked again, for the remainder reduced
    # by the undershoot
    policy = FixedGrasp(grasp)
    cfg = PortionConfig(target_g=reading + 20.0, tolerance_g=1.0, max_grasps=3, shed_speed_mm_s=0.0)
    far = run_portion(snap, policy, cfg, seed=0)
    assert len(far.grasps) >= 2 and policy.asked[0] == pytest.approx((reading + 20.0) * 0.7)
    assert policy.asked[1] == pytest.approx(max(2.76, (reading + 20.0 - reading) * 0.7), rel=1e-6)
    # with shedding (the default) it aims above the remainder instead: the excess can be shed
    policy = FixedGrasp(grasp)
    run_portion(snap, policy, PortionConfig(target_g=reading + 20.0, tolerance_g=1.0, max_grasps=1), seed=0)
    assert policy.asked == [pytest.approx((reading + 20.0) * 1.3)]
    # the tray holds what the grasps sent there, each strip once
    rows = [r for g in far.grasps for r in g.tray_rows]
    assert len(rows) == len(set(rows)) and far.tray_mass_g == pytest.approx(2.76 * len(rows))


def test_an_over_grasp_is_shed_down_to_the_target(pile20):
    snap, grasp = pile20
    # the transfer read over two windows, as in the sheds measured in session 16 that the asserts below
    # follow (three, the default since session 20, changes this grasp's trajectory)
    two: dict[str, Any] = {"transfer_still_windows": 2}
    one = run_portion(snap, FixedGrasp(grasp), PortionConfig(target_g=60.0, max_grasps=1, **two), seed=0)
    (lifted,) = one.grasps
    assert lifted.shed_s == 0.0 and lifted.lifted_reading_g == lifted.scale_reading_g  # nothing to shed
    n_lifted = len(lifted.tray_rows)
    assert n_lifted >= 3, "the fixture's grasp must lift a few strips for this test"
    # a target two strips below what the grasp lifts: the fingers open until the scale reads at most
    # the target plus the tolerance, and the shed strips stay in the bin
    target = lifted.scale_reading_g - 2 * 2.76
    cfg = PortionConfig(target_g=target, tolerance_g=1.0, max_grasps=1, **two)
    r = run_portion(snap, FixedGrasp(grasp), cfg, seed=0)
    (g,) = r.grasps
    assert g.lifted_reading_g == pytest.approx(lifted.scale_reading_g)  # the same grasp, then the shedding
    assert 0.0 < g.shed_s <= cfg.shed_max_s + 1.0 and not g.flagged
    assert g.scale_reading_g <= target + cfg.shed_aim * cfg.tolerance_g
    assert 0 < len(g.tray_rows) < n_lifted and set(g.tray_rows) <= set(lifted.tray_rows)
    assert abs(r.tray_mass_g - g.scale_reading_g) < 2.76  # the scale still tells the tray within a strip
    # a limit just under the first reading: at 10 mm/s (the default until session 16) the scale's swing
    # (about 0.5 g) does not end the shed, a strip has to leave (half its mass at least, by the scale)
    just_under = lifted.scale_reading_g - 0.3 - cfg.shed_aim * cfg.tolerance_g
    fast = dataclasses.replace(cfg, target_g=just_under, shed_speed_mm_s=10.0, shed_max_s=4.0)
    (near,) = run_portion(snap, FixedGrasp(grasp), fast, seed=0).grasps
    assert near.scale_reading_g <= near.lifted_reading_g - 2.76 / 2 and len(near.tray_rows) < n_lifted
    # at 5 mm/s this grasp's still reading after the regrip ended 0.4 g under the first (session 16),
    # under the limit 0.3 g below it: such a shed can end with less than half a strip gone by the scale,
    # and the aim (half the tolerance) keeps the tray within the tolerance all the same
    slow = run_portion(snap, FixedGrasp(grasp), dataclasses.replace(cfg, target_g=just_under), seed=0)
    assert slow.grasps[0].shed_s > 0 and slow.grasps[0].scale_reading_g <= just_under + cfg.shed_aim * cfg.tolerance_g
    assert abs(slow.tray_mass_g - just_under) <= cfg.tolerance_g
    # no shedding: the whole grasp goes to the tray
    off = run_portion(snap, FixedGrasp(grasp), dataclasses.replace(cfg, shed_speed_mm_s=0.0), seed=0)
    assert off.grasps[0].shed_s == 0.0 and len(off.grasps[0].tray_rows) == n_lifted and off.stop == "over"


def test_a_shed_closes_the_fingers_back_and_reads_a_still_scale(pile20):
    from noodlesim.episode import Episode, EpisodeConfig, FinalState
    from noodlesim.episode.labels import scale_reading_g
    from noodlesim.episode.run import grasp_solver_options
    from noodlesim.portion import STILL_MAX_S, shed_to, still_reading
    from noodlesim.scene import GRIPPER_PREFIX

    import mujoco

    snap, grasp = pile20

    def lifted():  # the fixture's grasp, held above the pile: (scene, data, gripper mass, its reading)
        ep = Episode(snap, EpisodeConfig())
        rec = FinalState()
        r = ep.run(grasp, keep_images=False, recorder=rec)
        assert rec.data is not None
        return ep, rec.data, ep.gripper_mass_kg, float(r.load_mass_g)

    ep, data, mass_kg, reading = lifted()
    scene, m = ep.scene, ep.scene.model
    w_act, z_act = m.actuator(GRIPPER_PREFIX + "width").id, m.actuator(GRIPPER_PREFIX + "stage_z").id
    grip = float(data.ctrl[w_act])
    limit = reading - 2 * 2.76
    with grasp_solver_options(m, ep.config):
        # a still reading of a steady hold: a few windows of the episode's measuring window, the last two
        # agreeing; without still_g one window
        window = ep.config.measure_time_s
        t0 = data.time
        assert abs(still_reading(scene, data, mass_kg, window, 0.0) - reading) < 1.0
        assert data.time - t0 == pytest.approx(window, abs=m.opt.timestep)
        t0 = data.time
        assert abs(still_reading(scene, data, mass_kg, window, 1.0) - reading) < 1.0
        assert 2 * window - m.opt.timestep < data.time - t0 < STILL_MAX_S - window  # found still, not timed out
        t0 = data.time  # three windows in a row (PortionConfig's default): at least three are read
        assert abs(still_reading(scene, data, mass_kg, window, 1.0, agree=3) - reading) < 1.0
        assert 3 * window - m.opt.timestep < data.time - t0 < STILL_MAX_S - window
        res = shed_to(scene, data, limit, mass_kg, PortionConfig(), ep.config.measure_time_s)
        assert res.stable and res.reading_g <= limit and res.width_mm > grip
        assert float(data.ctrl[w_act]) == grip  # the fingers closed back onto what is left
        forces = []
        for _ in range(int(0.5 / m.opt.timestep)):  # and what is left stays: the scale half a second on
            mujoco.mj_step(m, data)
            forces.append(float(data.actuator_force[z_act]))
        assert abs(scale_reading_g(forces[-75:], abs(m.opt.gravity[2]), mass_kg) - res.reading_g) < 1.0
    ep.close()
    # without the regrip the fingers stay where the shed stopped opening
    ep, data, mass_kg, _ = lifted()
    with grasp_solver_options(ep.scene.model, ep.config):
        cfg = PortionConfig(shed_regrip=False, still_g=0.0)
        res = shed_to(ep.scene, data, limit, mass_kg, cfg, ep.config.measure_time_s)
    assert float(data.ctrl[w_act]) == res.width_mm > grip
    ep.close()


def test_a_staged_shed_closes_and_reads_between_openings(pile20, monkeypatch):
    from noodlesim import portion
    from noodlesim.episode import Episode, EpisodeConfig, FinalState
    from noodlesim.episode.run import grasp_solver_options

    snap, grasp = pile20
    readings: list[float] = []

    def counted(*args, **kwargs):
        readings.append(still(*args, **kwargs))
        return readings[-1]

    still = portion.still_reading
    monkeypatch.setattr(portion, "still_reading", counted)

    def shed(cfg):  # the fixture's grasp held above the pile, shed three strips down
        ep = Episode(snap, EpisodeConfig())
        rec = FinalState()
        reading = float(ep.run(grasp, keep_images=False, recorder=rec).load_mass_g)
        assert rec.data is not None
        readings.clear()
        limit = reading - 3 * 2.76
        with grasp_solver_options(ep.scene.model, ep.config):
            res = portion.shed_to(
                ep.scene, rec.data, limit, ep.gripper_mass_kg, cfg, ep.config.measure_time_s, reading, 1.38
            )
        ep.close()
        return reading, limit, res, list(readings)

    reading, limit, one, _ = shed(PortionConfig(shed_max_s=8.0))
    _, _, staged, steps = shed(PortionConfig(shed_max_s=8.0, shed_stage_g=4.0))  # about 1.5 strips a stage
    assert one.reading_g <= limit and staged.reading_g <= limit, (reading, one, staged, steps)
    # the first opening stopped once a strip or more had left, above the limit; a later one reached it
    assert len(steps) >= 2 and limit < steps[0] < reading - 2.76, (reading, limit, steps)
    with pytest.raises(ConfigError, match="portion.shed_stage_g"):
        PortionConfig(shed_stage_g=-1.0)


def test_the_scale_is_read_at_the_transfer_height(pile20):
    snap, grasp = pile20
    cfg = PortionConfig(target_g=60.0, max_grasps=1)
    (up,) = run_portion(snap, FixedGrasp(grasp), cfg, seed=0).grasps
    (low,) = run_portion(snap, FixedGrasp(grasp), dataclasses.replace(cfg, transfer_lift_m=0.0), seed=0).grasps
    assert low.hold_reading_g == up.hold_reading_g  # the same episode, whose load label is the hold reading
    assert low.scale_reading_g == low.hold_reading_g  # no transfer lift: read at the hold height
    assert up.scale_reading_g != up.hold_reading_g and not up.flagged  # read again, 5 cm higher
    assert abs(up.scale_reading_g - 2.76 * len(up.tray_rows)) < 1.0  # and it tells the tray within 1 g


def test_a_portion_never_reads_the_body_mass_label(pile20, monkeypatch):
    snap, grasp = pile20
    several = PortionConfig(target_g=30.0, tolerance_g=1.0, max_grasps=3, shed_speed_mm_s=0.0)
    first = run_portion(snap, FixedGrasp(grasp), PortionConfig(target_g=60.0, max_grasps=1), seed=0).grasps[0]
    shedding = PortionConfig(target_g=first.scale_reading_g - 5.0, tolerance_g=1.0, max_grasps=2)
    honest = [run_portion(snap, FixedGrasp(grasp), cfg, seed=0) for cfg in (several, shedding)]
    real_run = episode_run.Episode.run

    def poisoned(self, action, keep_images=True, recorder=None):  # the body-mass labels become nonsense
        r = real_run(self, action, keep_images, recorder)
        return dataclasses.replace(r, lifted_mass_g=float("nan"), n_clear=-1, dangling_mass_g=1e9, n_dangling=-1)

    monkeypatch.setattr(episode_run.Episode, "run", poisoned)
    blind = [run_portion(snap, FixedGrasp(grasp), cfg, seed=0) for cfg in (several, shedding)]
    assert [_summary(r) for r in blind] == [_summary(r) for r in honest]
    assert len(honest[0].grasps) >= 2 and honest[1].grasps[0].shed_s > 0  # several grasps; a shed one


def test_a_strip_resting_on_the_bin_rim_is_not_held(pile20):
    # Grasps drag strips onto the walls' top, 2 cm above a full pile: clear of the pile and at rest, but
    # the gripper does not carry them (in the shed study, 1 of 24 grasps put one in the tray unweighed).
    import mujoco

    snap, _ = pile20
    scene, data = snapshot.restore(snap)
    b = scene.config.bin
    pile_top = float(scene.vertex_positions(data)[..., 2].max())
    n = scene.config.strip.segments + 1
    on_wall = np.stack(
        [
            np.full(n, b.inner_length_m / 2 + b.wall_thickness_m / 2),  # along the middle of the +x wall's top
            np.linspace(-0.05, 0.05, n),
            np.full(n, b.wall_height_m + 0.003),
        ],
        axis=1,
    )
    scene.set_strip_positions(data, np.array([0]), on_wall[None])
    data.qvel[:] = 0.0
    for _ in range(int(0.5 / scene.model.opt.timestep)):
        mujoco.mj_step(scene.model, data)
    low = scene.vertex_positions(data)[0, :, 2].min()
    still = np.abs(scene.vertex_velocities(data)[0]).max()
    assert low > b.wall_height_m and low > pile_top + 0.05 and still < 0.01  # on the rim, at rest
    assert held_rows(scene, data, pile_top, 0.01, []).size == 0
    # the gripper at home touches nothing: no strip is held however low the pile top is taken to be
    assert held_rows(scene, data, -1.0, 0.0, []).size == 0


def test_strips_in_the_tray_are_gone_from_the_next_view(pile20):
    from noodlesim.rendering import RgbdCamera

    snap, grasp = pile20
    scene, data = snapshot.restore(snap)
    with RgbdCamera(scene.model, scene.config.camera) as cam:
        before = cam.render(data)
        park_in_tray(scene, data, np.arange(20), 0)  # every strip to the tray
        import mujoco

        mujoco.mj_forward(scene.model, data)
        after = cam.render(data)
    scene.set_strips_parked(data, np.arange(20), False)
    # the empty bin: no surface above the floor anywhere inside the walls (the pile rose > 1 cm before)
    b = scene.config.bin
    h, w = after.depth_m.shape
    v, u = np.mgrid[0:h, 0:w]
    uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)

    def heights(frame):  # world z of every pixel's surface, and whether it lies inside the walls
        p = frame.camera.unproject(uv, frame.depth_m.ravel().astype(np.float64))
        inside = (np.abs(p[:, 0]) < b.inner_length_m / 2 - 0.005) & (np.abs(p[:, 1]) < b.inner_width_m / 2 - 0.005)
        return p[:, 2][inside]

    assert heights(after).max() < 1e-3 and heights(before).max() > 0.01
    # in a portion, the second view misses the strips the first grasp sent to the tray
    frames = []
    r = run_portion(
        snap, FixedGrasp(grasp), PortionConfig(target_g=60.0, max_grasps=2), 0, observe=lambda k, f: frames.append(f)
    )
    assert len(frames) == 2 and r.grasps[0].tray_rows
    assert np.abs(frames[0].depth_m - frames[1].depth_m).max() > 0.005


def test_a_resumed_portion_benchmark_equals_an_uninterrupted_one(tmp_path):
    from noodlesim.cli import main

    from click.testing import CliRunner

    args = ["bench", "--policy", "portion", "--portion-inner", "random", "--strips", "20", "--targets", "10,20"]
    args += ["--trials", "1", "--no-progress"]
    full, cut = tmp_path / "full", tmp_path / "cut"
    assert CliRunner().invoke(main, [*args, "--out", str(full)]).exit_code == 0
    # as if stopped before the second portion on the pile: only the first target's trial is there
    shutil.copytree(full / "piles", cut / "piles")
    (cut / "trials").mkdir()
    shutil.copy(full / "trials" / "T10-K00000.json", cut / "trials")
    shutil.copy(full / "config.json", cut / "config.json")
    res = CliRunner().invoke(main, [*args, "--out", str(cut), "--resume"])
    assert res.exit_code == 0, res.output
    wall = {"decision_wall_s", "episode_wall_s", "portion_wall_s"}
    for f in sorted((full / "trials").glob("*.json")):
        a, b = json.loads(f.read_text()), json.loads((cut / "trials" / f.name).read_text())
        for g in a["portion"] + b["portion"]:
            for key in ("decision_wall_s", "episode_wall_s", "shed_wall_s"):
                g.pop(key)
        assert {k: v for k, v in a.items() if k not in wall} == {k: v for k, v in b.items() if k not in wall}, f.name
    s = json.loads((full / "summary.json").read_text())
    assert s["overall"]["grasps_per_portion"] >= 1 and "within_2g" in s["per_target"]["10"]


def test_portion_options_are_checked():
    from noodlesim.cli import main

    from click.testing import CliRunner

    r = CliRunner().invoke(main, ["bench", "--policy", "portion", "--out", "x", "--no-progress"])
    assert r.exit_code == 2 and "--run" in r.output  # its default grasp policy, robust, needs an estimator
    r = CliRunner().invoke(main, ["bench", "--policy", "portion", "--portion-inner", "portion", "--out", "x"])
    assert r.exit_code == 2 and "--portion-inner" in r.output
    r = CliRunner().invoke(
        main, ["bench", "--policy", "portion", "--portion-inner", "random", "--portion-undershoot", "2", "--out", "x"]
    )
    assert r.exit_code == 2 and "--portion-undershoot" in r.output
    for flag, bad in (
        ("--portion-overshoot-max-g", "-1"),
        ("--portion-shed-max-s", "40"),
        ("--portion-shed-stage-g", "-3"),
    ):
        r = CliRunner().invoke(
            main, ["bench", "--policy", "portion", "--portion-inner", "random", flag, bad, "--out", "x"]
        )
        assert r.exit_code == 2 and flag in r.output, r.output


def test_an_over_grasp_aims_at_most_overshoot_max_g_above_the_remainder():
    cfg = PortionConfig(target_g=80.0, overshoot=0.3, overshoot_max_g=15.0)
    assert cfg.sub_target_g(20.0, 2.76) == pytest.approx(26.0)  # 30% over: 6 g, inside the bound
    assert cfg.sub_target_g(80.0, 2.76) == pytest.approx(95.0)  # 30% would be 24 g over: bounded to 15 g
    assert cfg.sub_target_g(1.0, 2.76) == pytest.approx(2.76)  # never below one strip
    unbounded = dataclasses.replace(cfg, overshoot_max_g=0.0)
    assert unbounded.sub_target_g(80.0, 2.76) == pytest.approx(104.0)
    no_shed = dataclasses.replace(cfg, shed_speed_mm_s=0.0, undershoot=0.3)
    assert no_shed.sub_target_g(80.0, 2.76) == pytest.approx(56.0)  # the bound is for over-grasps only
    with pytest.raises(ConfigError, match="portion.overshoot_max_g"):
        PortionConfig(overshoot_max_g=-1.0)


def test_the_transfer_reading_needs_three_still_windows_and_a_shed_s_readings_two(pile20, monkeypatch):
    from noodlesim import portion

    snap, grasp = pile20
    agrees: list[int] = []
    still = portion.still_reading

    def counted(scene, data, mass_kg, measure_s, still_g, agree=2):
        agrees.append(agree)
        return still(scene, data, mass_kg, measure_s, still_g, agree)

    monkeypatch.setattr(portion, "still_reading", counted)
    one = run_portion(snap, FixedGrasp(grasp), PortionConfig(target_g=60.0, max_grasps=1), seed=0)
    assert agrees == [3] and one.grasps[0].shed_s == 0.0  # the reading at the transfer height, nothing to shed
    agrees.clear()
    target = one.grasps[0].scale_reading_g - 2 * 2.76  # two strips to shed
    shed = run_portion(snap, FixedGrasp(grasp), PortionConfig(target_g=target, tolerance_g=1.0, max_grasps=1), seed=0)
    assert shed.grasps[0].shed_s > 0 and agrees[0] == 3 and set(agrees[1:]) == {2} and len(agrees) >= 2


def test_the_portion_profile_finds_the_time_in_mujoco_s_step(small_pile, experiment, tmp_path, capsys):
    import re

    path = snapshot.save(
        tmp_path / "pile.npz", snapshot.capture(small_pile.scene, small_pile.data, small_pile.pile_config)
    )
    assert experiment("profile_portion").main([str(path), "--target-g", "5", "--top", "3"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"portion of 5 g: 1 grasp\(s\), .* s wall, ([0-9.]+) s in mj_step \(([0-9.]+)%\)", out)
    assert m is not None, out
    assert float(m.group(1)) > 0 and 50.0 < float(m.group(2)) <= 100.0  # the physics, even on 12 strips
    assert "  grasp: episode " in out and "mj_step" in out.split("Ordered by")[1]
