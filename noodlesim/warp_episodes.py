"""Grasp episodes of one pile batched in MuJoCo Warp: one action per simulated world, all worlds stepped
together (on a CUDA GPU when there is one; Warp's CPU device works too, slowly, for checking).

    from noodlesim.warp_episodes import WarpEpisodes
    with WarpEpisodes(snapshot.load("pile.npz")) as batch:
        results = batch.run([Action(...), Action(...), ...])     # list[EpisodeResult], in order

Every world runs exactly the grasp that :class:`noodlesim.episode.Episode` runs (same plan: heights from
the same depth image, the same servo targets at every step, the same episode options), and its labels
are computed by the same code from the world's state at the end of its own hold (a world whose
grasp is shorter keeps stepping afterwards, unobserved). What differs is the simulator: MuJoCo Warp's
collision detection and constraint solver are a separate implementation of MuJoCo's, so labels agree
with the C simulator's statistically, not bit for bit (``experiments/bench_warp.py`` measures how
well), and on a GPU its atomic additions make repeated runs differ slightly (the CPU device is
deterministic). C MuJoCo stays the reference: datasets are generated and replayed with it.

Needs the optional packages ``mujoco-warp`` and ``warp-lang`` (``pip install -e .[warp]``). Only the
``full`` fidelity is supported. MuJoCo's own warnings (``mjData.warning``) do not exist in Warp; a world
is flagged when its contact or constraint buffers overflowed (``warp_overflow`` with Warp's bitmask;
reaching the solver's iteration limit is not flagged, as in C MuJoCo),
when its state is not finite, or by the same plausibility checks as the C episodes.

Flex contacts as C makes them: MuJoCo Warp 4.0.0 (and 4.1.0) merges the candidate contacts of one flex pair that
lie within 1 mm of each other (``collision_flex._FLEX_CONTACT_DEDUP_TOLERANCE``, keeping the deepest),
which C MuJoCo does not do. On a resting scene-0.3 pile that drops 22% of the contacts (2,019 of C's
2,583: every one Warp keeps is one of C's to 1e-8 m), mostly strip-strip, and grasps lift ~10% less
(issue 18; ``experiments/warp_contacts.py``). ``WarpEpisodes`` sets that tolerance to
``flex_dedup_m`` (0 by default: every contact C makes, exactly) while it steps.
"""

from __future__ import annotations

import contextlib
import time
import warnings

from noodlesim import snapshot as snapshot_mod
from noodlesim.action import Action
from noodlesim.episode import Episode, EpisodeConfig, EpisodeResult, grasp_solver_options

import mujoco
import numpy as np

# The MuJoCo Warp releases whose private flex-contact deduplication constant WarpEpisodes overrides
# (each checked against C: tests/test_warp_check.py::test_warp_makes_the_resting_contacts_c_makes).
FLEX_DEDUP_VERSIONS = ("4.0.0", "4.1.0")


class WarpUnavailable(RuntimeError):
    """mujoco_warp / warp are not installed, or the requested device does not exist."""


def import_warp():
    """``(warp, mujoco_warp)`` imported now; :class:`WarpUnavailable` says how to install them where missing."""
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as e:  # pragma: no cover - depends on the optional extra
        raise WarpUnavailable("MuJoCo Warp is not installed: pip install -e '.[warp]' (mujoco-warp, warp-lang)") from e
    return wp, mjw


class WarpEpisodes:
    """Runs batches of grasp episodes on one pile snapshot in MuJoCo Warp.

    ``contacts_per_world`` and ``constraints_per_world`` size Warp's fixed buffers (the default pile has
    ~2,600 contacts at rest and up to ~5,700 during a grasp, 10-24k constraint rows); a world that
    overflows them is flagged, never silently truncated. ``flex_dedup_m``: the distance (m) within
    which MuJoCo Warp merges one flex pair's contact candidates (0: none merged, as C MuJoCo).

    ``graph``: capture one ``mjw.step`` of the batch as a Warp graph and replay it every step (the same
    kernels on the same arrays in the same order, so the same numbers: tested against plain stepping).
    A step launches ~1,400 kernels; replaying them from the graph skips Python's per-launch cost, which
    is a third to a half of a step on Warp's CPU device (``experiments/bench_warp_graph.py``) and more of one on a
    GPU. ``False`` steps through ``mjw.step`` from Python."""

    def __init__(
        self,
        snap: snapshot_mod.Snapshot,
        config: EpisodeConfig | None = None,
        device: str | None = None,
        contacts_per_world: int = 24_000,
        constraints_per_world: int = 32_000,
        nnz_per_constraint: int = 48,
        flex_dedup_m: float = 0.0,
        graph: bool = True,
    ):
        self.wp, self.mjw = import_warp()
        self.graph = bool(graph)
        self.config = config or EpisodeConfig()
        if self.config.fidelity != "full":
            raise ValueError(
                f"episode.fidelity: WarpEpisodes simulates the whole pile ('full'), got {self.config.fidelity!r}"
            )
        if device is not None:
            try:
                self.wp.set_device(device)
            except Exception as e:
                raise WarpUnavailable(
                    f"device: {device!r} is not available to Warp ({e}); "
                    f"available: {[str(d) for d in self.wp.get_devices()]}"
                ) from e
        self.device = str(self.wp.get_device())
        self.episode = Episode(snap, self.config)  # the depth image, the plans and the labels
        self.contacts_per_world = int(contacts_per_world)
        self.constraints_per_world = int(constraints_per_world)
        self.nnz_per_constraint = int(nnz_per_constraint)
        if not 0.0 <= flex_dedup_m <= 0.01:
            raise ValueError(f"flex_dedup_m: must be in [0, 0.01] m, got {flex_dedup_m!r}")
        self.flex_dedup_m = float(flex_dedup_m)
        flex_dedup_module(self.mjw)  # refuses a release whose constant is not known, before any work
        with grasp_solver_options(self.episode.scene.model, self.config) as m:
            self.model = self.mjw.put_model(m)
        self.model.opt.warn_overflow = 0  # overflows are read per world and flagged instead of printed
        ov = self.mjw.OverflowType
        # Buffer overflows drop contacts or constraints: flagged. Reaching the solver's iteration limit
        # (ITERATIONS, LS_ITERATIONS) is not: C MuJoCo stops there silently too.
        self._buffer_overflow_bits = int(ov.ALL & ~ov.ITERATIONS & ~ov.LS_ITERATIONS)

    def close(self) -> None:
        """Closes the C MuJoCo :class:`~noodlesim.episode.Episode` it plans and labels with (its renderer)."""
        self.episode.close()

    def __enter__(self) -> WarpEpisodes:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, actions: list[Action], keep_images: bool = False, probe=None) -> list[EpisodeResult]:
        """One world per action; returns their results in order. ``wall_time_s`` of each result is the
        batch's wall time divided by the number of worlds (the cost per sample).

        ``probe(k, data)``, when given, is called after every step ``k`` (0-based) with Warp's batched
        data (diagnostics only: ``experiments/warp_contacts.py`` counts contacts with it)."""
        wp, mjw = self.wp, self.mjw
        ep = self.episode
        scene = ep.scene
        m = scene.model
        t_start = time.perf_counter()
        plans = [ep.plan(a, keep_images) for a in actions]
        n = len(plans)
        if n == 0:
            return []
        starts, act = self.start_states(plans)
        t_put = time.perf_counter()
        dw = self.put_batch(starts)
        put_s = time.perf_counter() - t_put

        steps = np.array([p.steps for p in plans])
        horizon = int(steps.max())
        # servo targets per step and world; a world past its own end holds its last targets
        ctrl_z = np.stack([np.pad(p.ctrl_z_m, (0, horizon - p.steps), mode="edge") for p in plans], axis=1)
        ctrl_w = np.stack([np.pad(p.ctrl_width_mm, (0, horizon - p.steps), mode="edge") for p in plans], axis=1)
        measure = np.stack([np.pad(p.measure, (0, horizon - p.steps)) for p in plans], axis=1)
        ctrl = np.stack([d.ctrl for d in starts])
        forces: list[list[float]] = [[] for _ in range(n)]
        end_state: list[tuple[np.ndarray, np.ndarray, np.ndarray, int, float] | None] = [None] * n
        iz, iw = act["stage_z"], act["width"]

        t_sim = time.perf_counter()
        with flex_dedup(mjw, self.flex_dedup_m):
            step = self.stepper(dw)
            for k in range(horizon):
                ctrl[:, iz], ctrl[:, iw] = ctrl_z[k], ctrl_w[k]
                dw.ctrl.assign(ctrl)  # into the same buffer the graph reads
                step()
                if probe is not None:
                    probe(k, dw)
                if measure[k].any():
                    f = dw.actuator_force.numpy()[:, iz]
                    for w in np.flatnonzero(measure[k]):
                        forces[w].append(float(f[w]))
                done = np.flatnonzero(steps == k + 1)
                if done.size:
                    qpos, qvel = dw.qpos.numpy(), dw.qvel.numpy()
                    length, overflow = dw.actuator_length.numpy(), dw.overflow.numpy()
                    time_w = dw.time.numpy()
                    for w in done:
                        end_state[w] = (
                            qpos[w].copy(),
                            qvel[w].copy(),
                            length[w].copy(),
                            int(overflow[w]),
                            float(time_w[w]),
                        )
        wp.synchronize()
        sim_s = time.perf_counter() - t_sim

        per_sample = (time.perf_counter() - t_start) / n
        results = []
        for i, plan in enumerate(plans):
            state = end_state[i]
            assert state is not None  # world i ended at step plan.steps <= horizon (each phase has >= 1 step)
            qpos, qvel, length, overflow, time_w = state
            d = starts[i]
            d.qpos[:], d.qvel[:], d.actuator_length[:] = qpos, qvel, length
            d.time = time_w
            mujoco.mj_kinematics(m, d)
            unstable = not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)))
            r = ep.result(
                plan,
                scene,
                d,
                act,
                forces[i],
                unstable,
                None,
                {"put_data": put_s / n, "simulate": sim_s / n},
                t_start,
                keep_images,
            )
            if overflow & self._buffer_overflow_bits:
                r.warnings["warp_overflow"] = overflow
            r.wall_time_s = per_sample
            results.append(r)
        return results

    def start_states(self, plans) -> tuple[list[mujoco.MjData], dict[str, int]]:
        """The C state each of ``plans`` (one or more) starts from, as ``Episode.run`` makes it (the
        grasp's solver options set), and the actuator indices of the gripper."""
        ep = self.episode
        m = ep.scene.model
        starts, act = [], None
        with grasp_solver_options(m, self.config):
            for plan in plans:
                d = mujoco.MjData(m)
                mujoco.mj_copyData(d, m, ep.start_data)
                act = ep.start_state(ep.scene, d, plan)
                starts.append(d)
        assert act is not None, "start_states needs at least one plan"
        return starts, act

    def put_batch(self, starts: list[mujoco.MjData]):
        """Warp's batched data of one world per C state in ``starts`` (their qpos, qvel, ctrl and
        warm start; everything else as ``starts[0]``), with this batch's buffer sizes."""
        dw = self.mjw.put_data(
            self.episode.scene.model,
            starts[0],
            nworld=len(starts),
            nconmax=self.contacts_per_world,
            njmax=self.constraints_per_world,
            njmax_nnz=self.constraints_per_world * self.nnz_per_constraint,
        )
        for name in ("qpos", "qvel", "ctrl", "qacc_warmstart"):
            getattr(dw, name).assign(np.stack([getattr(d, name) for d in starts]))
        self.wp.synchronize()
        return dw

    def stepper(self, dw):
        """A function that advances Warp's batched data ``dw`` by one step: the replay of a graph
        captured on ``dw`` (``graph=True``; capturing runs nothing, so ``dw`` is unchanged by this
        call), or ``mjw.step``. Call it where the flex merge distance is set (:func:`flex_dedup`): a
        graph keeps the value it was captured with."""
        wp, mjw, model = self.wp, self.mjw, self.model
        if not self.graph:
            return lambda: mjw.step(model, dw)
        try:
            with wp.ScopedCapture() as capture:
                mjw.step(model, dw)
        except Exception as e:  # a device or driver without graph support
            warnings.warn(
                f"WarpEpisodes: graph capture failed on {self.device} ({e}); stepping without graphs", stacklevel=3
            )
            self.graph = False
            return lambda: mjw.step(model, dw)
        graph = capture.graph
        return lambda: wp.capture_launch(graph)


def flex_dedup_module(mjw):
    """MuJoCo Warp's ``collision_flex`` module, whose private merge distance :func:`flex_dedup` sets;
    raises :class:`WarpUnavailable` for a release other than :data:`FLEX_DEDUP_VERSIONS`."""
    from mujoco_warp._src import collision_flex

    version = getattr(mjw, "__version__", "unknown")
    if version not in FLEX_DEDUP_VERSIONS or not hasattr(collision_flex, "_FLEX_CONTACT_DEDUP_TOLERANCE"):
        raise WarpUnavailable(
            f"mujoco_warp {version}: WarpEpisodes sets the flex-contact deduplication of releases "
            f"{', '.join(FLEX_DEDUP_VERSIONS)} only (check experiments/warp_contacts.py against C, then add it)"
        )
    return collision_flex


@contextlib.contextmanager
def flex_dedup(mjw, tolerance_m: float):
    """MuJoCo Warp's flex-contact merge distance set to ``tolerance_m`` while the block runs (its own
    again afterwards). Refuses a MuJoCo Warp release other than :data:`FLEX_DEDUP_VERSIONS`: the
    constant is private, and a release that renames or removes it must be checked again against C."""
    collision_flex = flex_dedup_module(mjw)
    saved = collision_flex._FLEX_CONTACT_DEDUP_TOLERANCE
    collision_flex._FLEX_CONTACT_DEDUP_TOLERANCE = float(tolerance_m)
    try:
        yield
    finally:
        collision_flex._FLEX_CONTACT_DEDUP_TOLERANCE = saved


def warp_available() -> bool:
    """True when mujoco_warp and warp import."""
    try:
        import_warp()
    except WarpUnavailable:
        return False
    return True
