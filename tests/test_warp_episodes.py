"""Batched grasp episodes in MuJoCo Warp (on Warp's CPU device here; the same code runs on a GPU).

The first Warp call compiles its kernels (~1-2 min on a fresh machine, cached in ~/.cache/warp)."""

from noodlesim import snapshot
from noodlesim.action import Action
from noodlesim.config import PileConfig, SceneConfig
from noodlesim.episode import Episode, EpisodeConfig
from noodlesim.pile import make_pile
from noodlesim.warp_episodes import warp_available

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(not warp_available(), reason="optional extra .[warp] not installed")

# Same tolerance and reason as tests/test_episode.py: half a strip, so the load measure can never be
# one strip more or fewer than the body count.
LOAD_TOLERANCE_G = SceneConfig().strip.mass_kg * 1e3 / 2


@pytest.fixture(scope="module")
def pile20():
    pile = make_pile(SceneConfig(strips=20), PileConfig(seed=3), progress=False)
    pos = pile.scene.vertex_positions(pile.data)
    return snapshot.capture(pile.scene, pile.data, pile.pile_config), pos


@pytest.fixture(scope="module")
def batch(pile20):
    from noodlesim.warp_episodes import WarpEpisodes

    with WarpEpisodes(pile20[0], device="cpu") as b:
        yield b


GRASP = Action(0.0, 0.0, 80.0, 0.03)
BATCH = [GRASP, Action(0.02, 0.01, 50.0, 0.01), GRASP]


@pytest.fixture(scope="module")
def batch_results(batch):
    """The results of one batch of BATCH (the Warp tests' main cost: 20-30 s a world on this CPU)."""
    return batch.run(BATCH)


def _labels(r):
    return r.lifted_mass_g, r.load_mass_g, r.n_clear, r.n_dangling, r.final_width_mm


def test_a_batch_runs_every_action_in_its_own_world(batch, batch_results):
    """One result per action, in order; a repeated batch gives identical labels (Warp's CPU device is
    deterministic); the same grasp in two worlds of one batch, beside a different grasp (another
    number of steps), gives the same outcome within a strip. Not bit for bit: Warp keeps all worlds'
    contacts in one shared array, so a world's contact order, and with it the solver's rounding,
    depends on its neighbours (measured: same mass, load 11.35 vs 10.45 g). The load label agrees with
    the body mass as in C MuJoCo."""
    actions, results = BATCH, batch_results
    assert [r.action.x_m for r in results] == [0.0, 0.02, 0.0]
    assert results[0].sim_time_s != results[1].sim_time_s  # the worlds' grasps differ in length
    assert [_labels(r) for r in batch.run(actions)] == [_labels(r) for r in results]
    a, _, b = results
    for r in results:
        assert not r.flagged, r.warnings
        assert np.isfinite(r.lifted_mass_g) and np.isfinite(r.load_mass_g)
    assert a.lifted_mass_g > 0 and a.n_clear > 0  # not trivially empty
    assert abs(a.n_clear - b.n_clear) <= 1 and abs(a.load_mass_g - b.load_mass_g) < 2 * LOAD_TOLERANCE_G
    for r in (a, b):
        if r.n_dangling == 0:
            assert abs(r.load_mass_g - r.lifted_mass_g) < LOAD_TOLERANCE_G


def test_empty_spot_lifts_nothing_by_both_measures(sparse_pile_empty_spot):
    from noodlesim.warp_episodes import WarpEpisodes

    snap, x, y = sparse_pile_empty_spot
    with WarpEpisodes(snap, device="cpu") as b:
        (r,) = b.run([Action(x, y, 30.0, 0.01)])
    assert not r.flagged, r.warnings
    assert r.lifted_mass_g == 0.0 and r.n_clear == 0 and r.n_dangling == 0
    assert abs(r.load_mass_g) < 0.05


def test_warp_runs_the_grasp_the_c_episode_runs(batch, batch_results, pile20):
    """Same plan (heights and servo targets at every step) and the same simulated time as C MuJoCo;
    the label within a strip or two of C's (a different simulator on chaotic labels: see
    experiments/bench_warp.py for the statistics on the dataset's own grasps). Warp's run is the
    grasp's first world in the shared batch."""
    action = GRASP
    with Episode(pile20[0]) as ep:
        c = ep.run(action, keep_images=False)
        plan_c = ep.plan(action, keep_images=False)
    plan_w = batch.episode.plan(action, keep_images=False)
    assert plan_w.phases == plan_c.phases
    assert np.array_equal(plan_w.ctrl_z_m, plan_c.ctrl_z_m) and np.array_equal(
        plan_w.ctrl_width_mm, plan_c.ctrl_width_mm
    )
    w = batch_results[0]
    assert w.action == action
    assert w.sim_time_s == pytest.approx(c.sim_time_s, abs=1e-4)  # Warp accumulates time in float32
    assert abs(w.n_clear - c.n_clear) <= 2, (w.n_clear, c.n_clear)


def test_only_full_fidelity(pile20):
    from noodlesim.warp_episodes import WarpEpisodes

    with pytest.raises(ValueError, match="episode.fidelity"):
        WarpEpisodes(pile20[0], EpisodeConfig(fidelity="local"), device="cpu")


def test_a_world_that_overflows_its_contact_buffer_is_flagged(pile20):
    """A deliberately small contact buffer (the pile's resting contacts plus 4, where a grasp adds
    hundreds): the world is flagged (warp_overflow), never silently truncated."""
    from noodlesim.warp_episodes import WarpEpisodes

    snap, pos = pile20
    x, y = float(pos[..., 0].mean()), float(pos[..., 1].mean())
    _, rest = snapshot.restore(snap)
    # room for the pile at rest (Warp refuses less), not for the fingers' contacts
    with WarpEpisodes(snap, device="cpu", contacts_per_world=rest.ncon + 4) as small:
        (r,) = small.run([Action(x_m=x, y_m=y, width_mm=70.0, depth_m=0.02)])
    assert r.flagged and "warp_overflow" in r.warnings, r.warnings


def test_the_flex_contact_merge_distance_is_checked_and_restored(pile20, monkeypatch):
    """WarpEpisodes overrides a private constant of MuJoCo Warp: only for the release it was checked
    on, restored after each run, and a distance outside [0, 10 mm] is refused by name."""
    from noodlesim.warp_episodes import WarpEpisodes, WarpUnavailable, flex_dedup

    import mujoco_warp
    from mujoco_warp._src import collision_flex

    own = collision_flex._FLEX_CONTACT_DEDUP_TOLERANCE
    with flex_dedup(mujoco_warp, 0.0):
        assert collision_flex._FLEX_CONTACT_DEDUP_TOLERANCE == 0.0
    assert collision_flex._FLEX_CONTACT_DEDUP_TOLERANCE == own
    with pytest.raises(ValueError, match="flex_dedup_m"):
        WarpEpisodes(pile20[0], device="cpu", flex_dedup_m=-1e-3)
    monkeypatch.setattr(mujoco_warp, "__version__", "9.9.9")
    with pytest.raises(WarpUnavailable, match="9.9.9"):
        WarpEpisodes(pile20[0], device="cpu")


def test_a_graph_replay_steps_as_mjw_step_does(batch, pile20):
    """WarpEpisodes replays one captured step (graph=True, the default): 12 steps of a two-world batch
    mid-grasp, by the graph and by mjw.step from Python, end in the same state bit for bit."""
    from noodlesim.warp_episodes import flex_dedup

    starts, _ = batch.start_states([batch.episode.plan(a, keep_images=False) for a in BATCH[:2]])
    states = []
    for replay in (True, False):
        batch.graph = replay
        try:
            dw = batch.put_batch(starts)
            with flex_dedup(batch.mjw, batch.flex_dedup_m):
                step = batch.stepper(dw)
                for _ in range(12):
                    step()
            batch.wp.synchronize()
            states.append({k: getattr(dw, k).numpy().copy() for k in ("qpos", "qvel", "nefc", "solver_niter")})
        finally:
            batch.graph = True
    graphed, plain = states
    assert plain["nefc"].min() > 0  # the pile's contacts: a constraint solve every step
    for k in graphed:
        assert np.array_equal(graphed[k], plain[k]), k


def test_a_failed_graph_capture_warns_and_steps_from_python(batch, monkeypatch):
    """Where Warp cannot capture a graph (a device or driver without support), the batch says so and
    steps through mjw.step instead of failing; ``graph`` then reads False (device_check reports it)."""

    class NoCapture:
        def __init__(self, *a, **k):
            pass

        def __enter__(self):
            raise RuntimeError("graph capture is not supported here")

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(batch.wp, "ScopedCapture", NoCapture)
    stepped = []
    monkeypatch.setattr(batch.mjw, "step", lambda m, d: stepped.append(d))
    try:
        with pytest.warns(UserWarning, match="graph capture failed.*not supported here"):
            step = batch.stepper("dw")
        assert batch.graph is False
        step()
        assert stepped == ["dw"]
    finally:
        batch.graph = True
