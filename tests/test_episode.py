"""Grasp episodes on small piles (the physics is the same as at full size, only cheaper)."""

import dataclasses

import numpy as np
import pytest

from noodlesim import snapshot
from noodlesim.action import Action, ActionError, ActionSpace
from noodlesim.config import BinConfig, PileConfig, SceneConfig
from noodlesim.episode import Episode, EpisodeConfig, classify_strips
from noodlesim.pile import make_pile

# Load-based vs body-mass label when nothing dangles. The servo force is read over the last 0.15 s of
# a still hold; what remains is the held strips' own swinging and sliding in the fingers (their vertical
# momentum change over the window), measured at 0.0-0.2 g on these piles: 0.5 g is a third of one strip.
LOAD_TOLERANCE_G = 0.5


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
    action = Action(0.0, 0.0, 60.0, 0.015)
    a = episode40.run(action)
    b = episode40.run(action)
    with Episode(pile40, EpisodeConfig(fidelity="full")) as fresh:  # fresh model and data
        c = fresh.run(action)
    assert _comparable(a) == _comparable(b) == _comparable(c)
    assert a.lifted_mass_g > 0  # the case is not trivially empty


def test_local_fidelity_is_deterministic_too(pile40):
    with Episode(pile40, EpisodeConfig(fidelity="local")) as ep:
        action = Action(0.03, -0.02, 80.0, 0.02)
        assert _comparable(ep.run(action)) == _comparable(ep.run(action))


def test_load_matches_body_mass_when_nothing_dangles(episode40):
    checked = 0
    for action in [Action(0.0, 0.0, 60.0, 0.015), Action(0.03, -0.02, 80.0, 0.02), Action(-0.04, 0.02, 40.0, 0.01)]:
        r = episode40.run(action)
        assert not r.flagged, r.warnings
        if r.n_dangling == 0 and r.n_clear > 0:
            checked += 1
            assert abs(r.load_mass_g - r.lifted_mass_g) < LOAD_TOLERANCE_G, (action, r.load_mass_g, r.lifted_mass_g)
    assert checked >= 2


def test_empty_spot_lifts_nothing_by_both_measures():
    pile = make_pile(SceneConfig(strips=3), PileConfig(seed=0), progress=False)
    snap = snapshot.capture(pile.scene, pile.data, pile.pile_config)
    pos = pile.scene.vertex_positions(pile.data)
    grid = [(x, y) for x in np.linspace(-0.05, 0.05, 11) for y in np.linspace(-0.03, 0.03, 7)]
    x, y = max(grid, key=lambda p: np.hypot(pos[..., 0] - p[0], pos[..., 1] - p[1]).min())
    assert np.hypot(pos[..., 0] - x, pos[..., 1] - y).min() > 0.03  # really empty under the fingers
    with Episode(snap, EpisodeConfig(fidelity="full")) as ep:
        r = ep.run(Action(x, y, 30.0, 0.01))
    assert r.lifted_mass_g == 0.0 and r.n_clear == 0 and r.n_dangling == 0
    assert abs(r.load_mass_g) < 0.05


@pytest.mark.parametrize("action, field", [
    (Action(0.0, 0.0, 20.0, 0.01), "width_mm"),
    (Action(0.0, 0.0, 85.0, 0.01), "width_mm"),
    (Action(0.0, 0.0, 50.0, 0.05), "depth_m"),
    (Action(0.0, 0.0, 50.0, -0.01), "depth_m"),
    (Action(0.09, 0.0, 50.0, 0.01), "x_m"),
    (Action(0.0, -0.07, 80.0, 0.01), "y_m"),
    (Action(float("nan"), 0.0, 50.0, 0.01), "x_m"),
])
def test_out_of_range_actions_are_refused_naming_the_field(action, field):
    with pytest.raises(ActionError) as err:
        action.validate(ActionSpace(), BinConfig())
    assert str(err.value).startswith(field + ":")


def test_out_of_range_action_in_an_episode(episode40):
    with pytest.raises(ActionError, match=r"x_m: must be a number in \[-0\.052, 0\.052\]"):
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
        EpisodeConfig(fidelity="fast")
    with pytest.raises(ConfigError, match="episode.measure_time_s"):
        EpisodeConfig(hold_time_s=0.1, measure_time_s=0.2)
