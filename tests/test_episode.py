"""Grasp episodes on small piles (the physics is the same as at full size, only cheaper)."""

from noodlesim import snapshot
from noodlesim.action import Action, ActionError, ActionSpace
from noodlesim.config import BinConfig, PileConfig, SceneConfig
from noodlesim.episode import Episode, EpisodeConfig, classify_strips
from noodlesim.pile import make_pile

import numpy as np
import pytest

# Load-based vs body-mass label when nothing dangles. The servo force is read over the last 0.15 s of
# a still hold; what remains is the held strips' swinging and sliding in the compliant fingers (their
# vertical momentum change over the window, +/-5 g step to step): measured 0.06-1.13 g off for the
# four actions below with 2.76 g strips of 6 segments at the 4 ms step (0.5-2.7 g at 6 ms, which is
# why the episode keeps 4 ms). Tolerance: half a strip's weight, so that the load measure
# can never be one strip more or fewer than the body count.
LOAD_TOLERANCE_G = SceneConfig().strip.mass_kg * 1e3 / 2


@pytest.fixture(scope="module")
def pile40():
    pile = make_pile(SceneConfig(strips=40), PileConfig(seed=0), progress=False)
    return snapshot.capture(pile.scene, pile.data, pile.pile_config)


@pytest.fixture(scope="module")
def episode40(pile40):
    with Episode(pile40, EpisodeConfig(fidelity="full")) as ep:
        yield ep


def _comparable(result):
    labels = result.labels()
    for key in ("wall_time_s", "phase_wall_s"):
        labels.pop(key)
    return labels


def test_same_snapshot_and_action_give_identical_labels(episode40, pile40):
    action = Action(0.0, 0.0, 80.0, 0.02)
    a = episode40.run(action)
    b = episode40.run(action)
    with Episode(pile40, EpisodeConfig(fidelity="full")) as fresh:  # fresh model and data
        c = fresh.run(action)
    assert _comparable(a) == _comparable(b) == _comparable(c)
    assert a.lifted_mass_g > 0  # the case is not trivially empty


def test_local_fidelity_is_deterministic_too(pile40):
    with Episode(pile40, EpisodeConfig(fidelity="local")) as ep:
        action = Action(0.02, -0.01, 80.0, 0.02)
        assert _comparable(ep.run(action)) == _comparable(ep.run(action))


def test_load_matches_body_mass_when_nothing_dangles(episode40, pile40):
    checked = 0
    every_clear = Episode(pile40, EpisodeConfig(lifted_label="clear"))
    for action in [
        Action(0.02, 0.01, 70.0, 0.02),
        Action(0.03, 0.0, 50.0, 0.015),
        Action(0.02, -0.01, 80.0, 0.02),
        Action(0.03, 0.02, 60.0, 0.02),
    ]:
        r = episode40.run(action)
        assert not r.flagged, r.warnings
        # ...nor slips out: a strip that leaves the fingers during the measuring window is in part of
        # the load's mean and, falling at the end, not carried (the third grasp: load 16.5 g, carried 13.8 g)
        slipped = every_clear.run(action, keep_images=False).n_clear - r.n_clear
        if r.n_dangling == 0 and r.n_clear > 0 and slipped == 0:
            checked += 1
            assert abs(r.load_mass_g - r.lifted_mass_g) < LOAD_TOLERANCE_G, (action, r.load_mass_g, r.lifted_mass_g)
    every_clear.close()
    assert checked >= 3


def test_empty_spot_lifts_nothing_by_both_measures(sparse_pile_empty_spot):
    snap, x, y = sparse_pile_empty_spot
    with Episode(snap, EpisodeConfig(fidelity="full")) as ep:
        r = ep.run(Action(x, y, 30.0, 0.01))
    assert r.lifted_mass_g == 0.0 and r.n_clear == 0 and r.n_dangling == 0
    assert abs(r.load_mass_g) < 0.05


@pytest.mark.parametrize(
    "action, field",
    [
        (Action(0.0, 0.0, 20.0, 0.01), "width_mm"),
        (Action(0.0, 0.0, 85.0, 0.01), "width_mm"),
        (Action(0.0, 0.0, 50.0, 0.06), "depth_m"),
        (Action(0.0, 0.0, 50.0, -0.01), "depth_m"),
        (Action(0.09, 0.0, 50.0, 0.01), "x_m"),
        (Action(0.0, -0.07, 80.0, 0.01), "y_m"),
        (Action(float("nan"), 0.0, 50.0, 0.01), "x_m"),
    ],
)
def test_out_of_range_actions_are_refused_naming_the_field(action, field):
    with pytest.raises(ActionError) as err:
        action.validate(ActionSpace(), BinConfig())
    assert str(err.value).startswith(field + ":")


def test_out_of_range_action_in_an_episode(episode40):
    with pytest.raises(ActionError, match=r"x_m: must be a number in \[-0\.0270, 0\.0270\]"):
        episode40.run(Action(0.06, 0.0, 80.0, 0.01))


def test_classify_strips_definition():
    top = 0.03
    pos = np.zeros((4, 3, 3))
    pos[0, :, 2] = [0.05, 0.06, 0.07]  # all above top + margin: clear
    pos[1, :, 2] = [0.02, 0.05, 0.08]  # partly lifted: dangling
    pos[2, :, 2] = [0.0, 0.01, 0.02]  # in the pile
    pos[3, :, 2] = [0.0401, 0.05, 0.05]  # lowest vertex just above 0.04: clear
    clear, dangling = classify_strips(pos, top, 0.01)
    assert clear.tolist() == [True, False, False, True]
    assert dangling.tolist() == [False, True, False, False]


def test_episode_config_errors():
    from noodlesim.config import ConfigError

    with pytest.raises(ConfigError, match="episode.fidelity"):
        EpisodeConfig(fidelity="fast")  # type: ignore[arg-type]  # deliberately outside the Literal
    with pytest.raises(ConfigError, match="episode.measure_time_s"):
        EpisodeConfig(hold_time_s=0.1, measure_time_s=0.2)


def test_static_strips_match_the_rods_they_freeze(pile40):
    """Frozen strips keep their shape: segment boxes centred between the vertices, flat side down for
    strips lying on the floor (the width axis m1 horizontal, the thickness axis m2 vertical)."""
    from noodlesim.episode import static_strips

    with Episode(pile40, EpisodeConfig()) as ep:
        scene, data = ep.scene, ep.start_data
        assert scene.strip_ids is not None  # set at construction
        rows = np.arange(len(scene.strip_ids))
        statics = static_strips(scene, data, rows)
        pos = scene.vertex_positions(data)
        on_floor = 0
        for row, st in zip(rows, statics):
            np.testing.assert_allclose(st.centres, 0.5 * (pos[row, 1:] + pos[row, :-1]))
            for frame in st.frames:
                np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-9)
            if pos[row, :, 2].max() < scene.config.strip.thickness_m:  # lying flat on the floor
                on_floor += 1
                assert np.all(np.abs(st.frames[:, 2, 2]) > 0.99)
                assert np.all(np.abs(st.frames[:, 2, 1]) < 0.1)
        assert on_floor >= 1


def test_local_model_keeps_the_state_of_the_strips_it_simulates(pile40):
    from noodlesim.episode import active_strips, local_scene

    with Episode(pile40, EpisodeConfig()) as ep:
        action = Action(0.04, 0.03, 30.0, 0.01)  # a corner of the bin: some strips stay out of reach
        mask = active_strips(ep.scene, ep.start_data, action, 0.005, 0.01, 0.005)
        assert 0 < mask.sum() < len(mask)
        sub, sub_data = local_scene(ep.scene, ep.start_data, mask)
        assert ep.scene.strip_ids is not None  # set at construction
        np.testing.assert_array_equal(sub.strip_ids, ep.scene.strip_ids[mask])
        np.testing.assert_array_equal(sub.vertex_positions(sub_data), ep.scene.vertex_positions(ep.start_data)[mask])
        # Every inactive strip is there as static geometry (10 boxes each).
        n_static = sum(1 for g in range(sub.model.ngeom) if "static_" in (sub.model.geom(g).name or ""))
        assert n_static == (~mask).sum() * sub.config.strip.segments


def test_static_capsules_lie_along_the_strip():
    """Circle-section strips freeze as capsules whose axis is the segment (not the thickness axis)."""
    from noodlesim.config import StripConfig
    from noodlesim.episode import static_strips
    from noodlesim.scene import Scene, compose_spec

    import mujoco

    pile = make_pile(SceneConfig(strips=3, strip=StripConfig(section="circle")), PileConfig(seed=1), progress=False)
    statics = static_strips(pile.scene, pile.data, np.arange(3))
    cfg = SceneConfig(strips=0, strip=StripConfig(section="circle"))
    m = Scene(cfg, compose_spec(cfg, static_strips=statics).compile()).model
    pos = pile.scene.vertex_positions(pile.data)
    for st in statics:
        for k in range(cfg.strip.segments):
            g = m.geom(f"strip{st.index:03d}/static_{k}")
            axis = g.quat  # capsule axis = local z rotated by quat
            z = np.zeros(3)
            mujoco.mju_rotVecQuat(z, np.array([0.0, 0.0, 1.0]), axis)
            edge = pos[st.index, k + 1] - pos[st.index, k]
            assert abs(np.dot(z, edge / np.linalg.norm(edge))) > 0.999
            assert g.size[1] == pytest.approx(0.5 * np.linalg.norm(edge))


def test_the_body_mass_label_counts_only_strips_the_gripper_carries(pile40):
    # Grasps drag strips onto the bin's rim, 2 cm above a full pile: clear of the pile, but no grasp
    # carries them. Here a grasp's end state gets one more strip laid on the rim; the "carried" label
    # leaves it out, the "clear" label (the rule of datasets made before it) counts it.
    from noodlesim.episode import FinalState, grasp_labels

    import mujoco

    rec = FinalState()
    with Episode(pile40, EpisodeConfig()) as ep:
        r = ep.run(Action(0.0, 0.0, 80.0, 0.03), keep_images=False, recorder=rec)
        pile_top, gripper_kg = ep.pile_top_z_m, ep.gripper_mass_kg
    scene, data = ep.scene, rec.data
    assert data is not None and r.n_clear >= 3 and not r.flagged
    resting = np.flatnonzero(scene.vertex_positions(data)[..., 2].max(axis=1) < pile_top)  # in the pile
    k = int(resting[0])
    b = scene.config.bin
    n = scene.config.strip.segments + 1
    on_wall = np.stack(
        [
            np.linspace(-0.05, 0.05, n),  # along the middle of the +y wall's top, beside the gripper
            np.full(n, b.inner_width_m / 2 + b.wall_thickness_m / 2),
            np.full(n, b.wall_height_m + 0.003),
        ],
        axis=1,
    )
    scene.set_strip_positions(data, np.array([k]), on_wall[None])
    data.qvel[scene.strip_vertex_dof_adr[k][..., None] + np.arange(3)] = 0.0
    for _ in range(int(0.3 / scene.model.opt.timestep)):  # the gripper holds its grasp meanwhile
        mujoco.mj_step(scene.model, data)
    assert scene.vertex_positions(data)[k, :, 2].min() > max(pile_top + 0.01, b.wall_height_m)  # on the rim
    labels = {
        rule: grasp_labels(scene, data, [0.0], False, None, pile_top, 0.01, gripper_kg, 1e3, lifted_label=rule)
        for rule in ("carried", "clear")
    }
    carried, clear = labels["carried"], labels["clear"]
    assert carried.n_clear >= 3 and clear.n_clear == carried.n_clear + 1
    assert clear.lifted_mass_g == pytest.approx(carried.lifted_mass_g + 1e3 * scene.strip_mass_kg[k])


def test_stored_configs_from_before_the_carried_label_count_every_clear_strip():
    from noodlesim.dataset.config import GenerationConfig
    from noodlesim.dataset.generate import config_from_info
    from noodlesim.episode.config import upgrade_episode

    assert EpisodeConfig().lifted_label == "carried"
    assert upgrade_episode({"fidelity": "full"}) == {"fidelity": "full", "lifted_label": "clear"}
    assert upgrade_episode({"lifted_label": "carried"})["lifted_label"] == "carried"
    info = {"generation": GenerationConfig(samples=4).to_dict()}
    assert config_from_info(info).episode.lifted_label == "carried"
    del info["generation"]["episode"]["lifted_label"]  # as an info.json of 0.3's first datasets holds it
    assert config_from_info(info).episode.lifted_label == "clear"
    from noodlesim.config import ConfigError

    with pytest.raises(ConfigError, match="episode.lifted_label"):
        EpisodeConfig(lifted_label="felt")  # type: ignore[arg-type]  # deliberately outside the Literal
