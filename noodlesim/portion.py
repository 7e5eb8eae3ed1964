"""Portioning with a scale in the loop (beyond the paper): several grasps toward one target weight.

Industrial portioners weigh after every pick and re-target the remainder. Here the z-stage's load
reading (the episode's ``load_mass_g``, what a scale on the lifting axis reads) is that scale:

1. observe the pile (top-down RGB-D of the current state) and let a single-grasp policy (paper,
   robust, oracle, random: any :class:`noodlesim.policy.Policy`) choose a grasp for a *sub-target*
   (:meth:`PortionConfig.sub_target_g`), never below one strip:

   - with shedding (``shed_speed_mm_s > 0``, the default) the remainder ``target - scale`` *raised* by
     ``overshoot`` (at most ``overshoot_max_g`` grams): over-grasp, then shed the excess (step 3);
   - without it, the remainder *reduced* by ``undershoot`` (a tray cannot give strips back, so the
     first grasps aim below);
2. execute it (:class:`noodlesim.episode.Episode`, full fidelity), lift the gripper another
   ``transfer_lift_m`` to the transfer height (:func:`transfer_lift`: a strip that hangs from the
   fingers onto the pile comes along or slides off) and read the scale there;
3. shed (:func:`shed_to`): while the gripper holds more than the remainder plus ``shed_aim`` times
   ``tolerance_g`` above the pile, open the fingers slowly (``shed_speed_mm_s``) with the scale read
   over a moving window; stop opening once it reads no more than that, close them back onto the rest
   (``shed_regrip``: a bundle that has begun to slip otherwise keeps pouring out), hold still and read
   it again (shed strips fall back into the bin);
4. the strips the gripper holds clear of the pile drop into a tray outside the bin: they leave the
   pile (parked below the bin floor, without gravity or contact, hidden from the camera); dangling
   strips fall back as the fingers open; the pile resettles for ``resettle_s``;
   every reading is a *still* one (``still_g``): windows are read until two in a row agree (three at
   the transfer height, ``transfer_still_windows``), so that strips slipping while the scale is read
   are not counted as held;
5. stop once the scale reads within ``tolerance_g`` of the target or above it, or after ``max_grasps``.

The policy never reads the body-mass label: only the scale. The portion's outcome, ``tray_mass_g``, is
the body mass of the strips in the tray (what a check-weigher after the line would read). Everything is
a function of the pile snapshot, the config and the seed: a portion is deterministic per seed.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

from noodlesim import io
from noodlesim import snapshot as snapshot_mod
from noodlesim.config import ConfigError, check_range
from noodlesim.episode.labels import gripper_carried, scale_reading_g
from noodlesim.episode.run import grasp_solver_options
from noodlesim.pile import mujoco_warnings
from noodlesim.policy import Policy, PolicyContext
from noodlesim.scene import GRIPPER_HOME_WIDTH_MM, GRIPPER_PREFIX, Scene

import mujoco
import numpy as np

if TYPE_CHECKING:
    from noodlesim.episode import Episode

PARK_DEPTH_M = 0.3  # parked (tray) strips float this far below the bin floor, under it, out of view
# While shedding, the scale is the z-stage force averaged over this window (s): a strip that slips off
# a finger loads the stage for a few steps; 0.1 s at 5 mm/s is 0.5 mm of opening per reading.
SHED_WINDOW_S = 0.1
# After the fingers stop opening: a shed strip falls clear of the gripper (12 cm in 0.16 s) before the
# scale is read again over the episode's own measuring window.
SHED_SETTLE_S = 0.2
# The transfer lift: the stage rises over TRANSFER_RISE_S (cosine ease), then holds TRANSFER_HOLD_S
# before the scale is read over the episode's measuring window.
TRANSFER_RISE_S = 0.15
TRANSFER_HOLD_S = 0.2
# A still reading: consecutive windows (the episode's measuring window) until the last two (at the
# transfer height, PortionConfig.transfer_still_windows) agree within PortionConfig.still_g, for at most
# this long (s); a bundle pouring out after a shed settles in 0.5-1.5 s.
STILL_MAX_S = 1.5
# A strip whose vertices move down faster than this on average is falling, not held (free fall reaches
# it in 15 ms; a held strip swinging under a still gripper moves a few cm/s).
FALLING_M_S = 0.15


@dataclass(frozen=True)
class PortionConfig:
    """How a portion is picked (grams and seconds)."""

    target_g: float = 40.0
    tolerance_g: float = 2.0  # stop once the scale reads within this of the target (or above it)
    max_grasps: int = 6
    undershoot: float = 0.3  # without shedding: each grasp aims at the remainder times (1 - undershoot)
    # Over-grasp, then open the fingers at this speed above the pile until the scale reads no more than
    # the remainder plus shed_aim times the tolerance (0: never shed); see shed_to. At 60-80 g targets,
    # 5 mm/s for at most 8 s landed 57% of sheds within 2 g and 10 mm/s for 4 s 21% (same grasps, shed
    # study results page): a cascade of strips starts at the jam width, and slower fingers stop nearer it.
    shed_speed_mm_s: float = 5.0
    shed_max_s: float = 8.0  # simulated seconds of shedding per grasp at most
    overshoot: float = 0.3  # with shedding: each grasp aims at the remainder times (1 + overshoot)
    # ...but at most this far above it (g; 0: no bound). In the shed study at 5 mm/s, 9 of 11 sheds of up
    # to 20 g landed within 2 g of the target and 2 of 13 larger ones did (shed study results page);
    # 15 g keeps a margin below 20 g. It is not tuned in closed loop yet.
    overshoot_max_g: float = 15.0
    # A shed stops at the remainder plus this fraction of the tolerance (1: at the tolerance's edge, where
    # a scale reading a little low puts the tray over it).
    shed_aim: float = 0.5
    # After the episode's hold, the gripper rises this much more (m) before the scale is read and the
    # held strips go to the tray (0: read and transfer at the episode's hold height).
    transfer_lift_m: float = 0.05
    # The regrip shed: the fingers open from where their grip starts to loosen (not from the grasp's far
    # narrower command, which they press against at full force), stop once half a strip's mass has left
    # as well as the limit reached (the scale's swing alone never stops them), and close back to the
    # grasp's command. False: they open from the command, stop at the limit and stay where they stop
    # (the loosened bundle keeps slipping out).
    shed_regrip: bool = True
    # Each scale reading is repeated until two windows in a row agree within this (g), for at most
    # STILL_MAX_S (0: the first window counts). Strips swinging under a steady grasp move 0.15 s windows
    # by about 0.5 g; a strip slipping out moves them by up to its mass (2.76 g).
    still_g: float = 1.0
    # The first reading, at the transfer height, needs this many windows in a row that agree (a shed's
    # readings need two). Two let a bundle that lets go strip by strip pass for still: readings of 38.2,
    # 34.6, 30.8, 31.1 g stopped at 31.1 g while two more strips were leaving (24.8 g reached the tray);
    # with three they went on (24.0, 25.3, 24.3, 24.1, 25.2 g: the strips had gone, the swing kept any
    # three from agreeing) to STILL_MAX_S, at 25.2 g. A shed's readings keep two: each one spends its
    # time budget (shed_max_s), as measured in the shed study.
    transfer_still_windows: int = 3
    # Each opening of a shed also stops once the scale has dropped this much (g); the fingers close back
    # and the scale is read still before the next, so a large excess leaves in stages (0: one opening to
    # the limit). Needs shed_regrip.
    shed_stage_g: float = 0.0
    release_s: float = 0.2  # fingers open in place before the gripper goes home
    resettle_s: float = 0.5  # the pile settles this long before the next view

    def __post_init__(self) -> None:
        check_range("portion.target_g", self.target_g, 0.1, 10_000.0)
        check_range("portion.tolerance_g", self.tolerance_g, 0.0, self.target_g)
        check_range("portion.max_grasps", self.max_grasps, 1, 100, integer=True)
        check_range("portion.undershoot", self.undershoot, 0.0, 0.9)
        check_range("portion.shed_speed_mm_s", self.shed_speed_mm_s, 0.0, 200.0)
        check_range("portion.shed_max_s", self.shed_max_s, 0.0, 30.0)
        check_range("portion.overshoot", self.overshoot, 0.0, 3.0)
        check_range("portion.overshoot_max_g", self.overshoot_max_g, 0.0, 10_000.0)
        check_range("portion.shed_aim", self.shed_aim, 0.0, 1.0)
        check_range("portion.transfer_lift_m", self.transfer_lift_m, 0.0, 0.2)
        if not isinstance(self.shed_regrip, bool):
            raise ConfigError("portion.shed_regrip", f"must be true or false, got {self.shed_regrip!r}", "true/false")
        check_range("portion.still_g", self.still_g, 0.0, 100.0)
        check_range("portion.transfer_still_windows", self.transfer_still_windows, 2, 10, integer=True)
        check_range("portion.shed_stage_g", self.shed_stage_g, 0.0, 10_000.0)
        check_range("portion.release_s", self.release_s, 0.0, 5.0)
        check_range("portion.resettle_s", self.resettle_s, 0.0, 10.0)

    def for_target(self, target_g: float) -> PortionConfig:
        """This config toward ``target_g`` (at least 0.1 g), its tolerance at most the target: the portion
        of an environment's reset."""
        target = max(float(target_g), 0.1)
        return replace(self, target_g=target, tolerance_g=min(self.tolerance_g, target))

    @property
    def sheds(self) -> bool:
        """Whether grasps shed their excess: ``shed_speed_mm_s`` and ``shed_max_s`` both > 0."""
        return self.shed_speed_mm_s > 0.0 and self.shed_max_s > 0.0

    def sub_target_g(self, remaining_g: float, strip_mass_g: float) -> float:
        """The next grasp's target for ``remaining_g`` still to pick: above it when the excess can be shed
        (by ``overshoot`` of it, at most ``overshoot_max_g``), below it when it cannot; at least one strip."""
        if not self.sheds:
            return max(strip_mass_g, remaining_g * (1.0 - self.undershoot))
        over_g = remaining_g * self.overshoot
        if self.overshoot_max_g > 0:
            over_g = min(over_g, self.overshoot_max_g)
        return max(strip_mass_g, remaining_g + over_g)


@dataclass
class PortionGrasp:
    """One grasp of a portion: what was asked, done and read (g), and the strips it sent to the tray."""

    sub_target_g: float
    action: dict
    scale_reading_g: float  # the z-stage load reading: the policy's only measurement
    scale_total_g: float  # the readings so far, this one included
    tray_rows: list[int]  # strips (rows) this grasp put in the tray
    flagged: bool
    warnings: dict
    decision_wall_s: float
    episode_wall_s: float
    predicted_mean_g: float = math.nan
    lifted_reading_g: float = math.nan  # the scale at the transfer height before shedding
    hold_reading_g: float = math.nan  # the scale at the episode's hold height (its load label)
    shed_s: float = 0.0  # simulated seconds spent shedding (0: nothing to shed)
    shed_wall_s: float = 0.0


@dataclass
class PortionResult:
    """A finished portion: the tray's true mass, the scale's sum, the grasps (each with its own record)."""

    target_g: float
    tray_mass_g: float  # body mass of the strips in the tray: the portion's outcome
    scale_total_g: float  # what the policy believed it had
    grasps: list[PortionGrasp] = field(default_factory=list)
    stop: str = ""  # "tolerance", "over", "budget" or "flagged"
    # the portion's wall time, every decision at its full cost (a view a policy had scored for an
    # earlier target is charged its scoring, as a single-grasp trial's decision is)
    wall_s: float = 0.0

    @property
    def flagged(self) -> bool:
        """Whether any grasp of the portion was flagged."""
        return any(g.flagged for g in self.grasps)

    def to_dict(self) -> dict:
        """The fields (grasps as dicts) plus ``n_grasps`` and ``flagged``."""
        d = asdict(self)
        d["n_grasps"] = len(self.grasps)
        d["flagged"] = self.flagged
        return d


def held_rows(scene: Scene, data: mujoco.MjData, pile_top_z_m: float, margin_m: float, exclude) -> np.ndarray:
    """Strip rows the gripper holds clear of the pile in ``data``, without the rows in ``exclude`` (already
    in the tray): a row's lowest vertex lies above the pile top plus ``margin_m``, it is not falling (a
    strip that has just let go is still above the pile but never reaches the tray), and the gripper
    carries it (:func:`gripper_carried`: a strip dragged onto the bin's rim, 2 cm above a full pile's
    top, is clear of the pile too, but stays behind)."""
    low = scene.vertex_positions(data)[..., 2].min(axis=1)
    vz = scene.vertex_velocities(data)[..., 2].mean(axis=1)
    clear = np.flatnonzero((low > pile_top_z_m + margin_m) & (vz > -FALLING_M_S))
    held = gripper_carried(scene, data, clear)
    return np.setdiff1d(held, np.asarray(list(exclude), dtype=np.int64))


def park_in_tray(scene: Scene, data: mujoco.MjData, rows: np.ndarray, already: int) -> None:
    """Moves strip ``rows`` out of the pile: their shapes translated under the bin floor (each tray strip
    at its own depth, ``already`` strips being there before), at rest, without gravity or contact
    (:meth:`Scene.set_strips_parked`: contacts off in the scene's model, the weight held in ``data``, so
    the tray strips stay put through the snapshots of later grasps); a :class:`Portion` restores the
    model's contacts when it starts and when it closes."""
    rows = np.asarray(rows, dtype=np.int64)
    if not rows.size:
        return
    pos = scene.vertex_positions(data)[rows]
    centre = pos.mean(axis=1, keepdims=True)
    depth = -PARK_DEPTH_M - 0.01 * (already + np.arange(len(rows)))
    target = pos - centre + np.stack([np.zeros(len(rows)), np.zeros(len(rows)), depth], axis=1)[:, None, :]
    scene.set_strip_positions(data, rows, target)
    adr = scene.strip_vertex_dof_adr[rows]
    data.qvel[adr[..., None] + np.arange(3)] = 0.0
    scene.set_strips_parked(data, rows, True)


def still_reading(
    scene: Scene, data: mujoco.MjData, gripper_mass_kg: float, measure_s: float, still_g: float, agree: int = 2
) -> float:
    """The scale (g) read over windows of ``measure_s`` while the gripper holds its command in ``data``,
    until the last ``agree`` windows lie within ``still_g`` of each other or :data:`STILL_MAX_S` has
    passed (the last window's reading); ``still_g`` 0 reads one window."""
    m = scene.model
    z_act = m.actuator(GRIPPER_PREFIX + "stage_z").id
    g = abs(float(m.opt.gravity[2]))
    dt = float(m.opt.timestep)
    n = max(1, int(round(measure_s / dt)))
    windows = 1 if still_g <= 0 else max(agree, int(STILL_MAX_S / (n * dt)))
    readings: list[float] = []
    for _ in range(windows):
        forces = []
        for _ in range(n):
            mujoco.mj_step(m, data)
            forces.append(float(data.actuator_force[z_act]))
        readings.append(scale_reading_g(forces, g, gripper_mass_kg))
        last = readings[-agree:]
        if (len(last) == agree and max(last) - min(last) <= still_g) or not np.all(np.isfinite(data.qpos)):
            break
    return readings[-1]


def transfer_lift(
    scene: Scene,
    data: mujoco.MjData,
    lift_m: float,
    gripper_mass_kg: float,
    measure_s: float,
    still_g: float = 0.0,
    transfer_still_windows: int = 2,
) -> tuple[float, bool]:
    """Raises the z stage ``lift_m`` above where it holds in ``data`` (within its control range), holds,
    and reads the scale (:func:`still_reading`): (reading in g, whether the state stayed finite). The
    fingers keep their command."""
    m = scene.model
    z_act = m.actuator(GRIPPER_PREFIX + "stage_z").id
    dt = float(m.opt.timestep)
    z0 = float(data.ctrl[z_act])
    z1 = min(float(m.actuator_ctrlrange[z_act, 1]), z0 + lift_m)
    rise = max(1, int(round(TRANSFER_RISE_S / dt)))
    for i in range(rise):
        data.ctrl[z_act] = z0 + (z1 - z0) * 0.5 * (1.0 - math.cos(math.pi * (i + 1) / rise))
        mujoco.mj_step(m, data)
    for _ in range(int(round(TRANSFER_HOLD_S / dt))):
        mujoco.mj_step(m, data)
    reading = still_reading(scene, data, gripper_mass_kg, measure_s, still_g, transfer_still_windows)
    return reading, bool(np.all(np.isfinite(data.qpos)))


def release_and_resettle(scene: Scene, data: mujoco.MjData, config: PortionConfig) -> None:
    """Opens the fingers where they are (dangling strips fall back), sends the gripper home and lets the
    pile settle: ``release_s`` + ``resettle_s`` of simulated time."""
    m = scene.model
    width = m.actuator(GRIPPER_PREFIX + "width").id
    data.ctrl[width] = GRIPPER_HOME_WIDTH_MM
    for _ in range(int(round(config.release_s / m.opt.timestep))):
        mujoco.mj_step(m, data)
    scene.gripper_home(data)
    mujoco.mj_forward(m, data)
    for _ in range(int(round(config.resettle_s / m.opt.timestep))):
        mujoco.mj_step(m, data)


@dataclass(frozen=True)
class ShedResult:
    """What :func:`shed_to` did: the scale's last still reading (g), the simulated time it took (s),
    the width it stopped opening at (mm, commanded) and whether the state stayed finite."""

    reading_g: float
    sim_s: float
    width_mm: float
    stable: bool


def loosening_width_mm(m: mujoco.MjModel, data: mujoco.MjData, w_act: int) -> float:
    """The width command (mm) below which the width servo presses at its force limit in ``data``: the
    fingers' opening less the position error that saturates the servo (forcerange / kp), never below the
    present command. Opening from here loosens the grip at once."""
    kp = float(m.actuator_gainprm[w_act, 0])
    saturation_mm = float(m.actuator_forcerange[w_act, 1]) / kp if kp > 0 else 0.0
    return max(float(data.ctrl[w_act]), float(data.actuator_length[w_act]) - saturation_mm)


def shed_to(
    scene: Scene,
    data: mujoco.MjData,
    limit_g: float,
    gripper_mass_kg: float,
    config: PortionConfig,
    measure_s: float,
    from_g: float = math.inf,
    min_drop_g: float = 0.0,
) -> ShedResult:
    """Sheds strips from a lifted grasp in ``data`` until the scale reads at most ``limit_g``.

    The z stage holds where it is; the fingers open at ``config.shed_speed_mm_s`` from the commanded
    width (with ``config.shed_regrip`` from :func:`loosening_width_mm`) while the scale is read over
    :data:`SHED_WINDOW_S`. Once it reads ``limit_g`` or less, and at least ``min_drop_g`` less than
    ``from_g`` (the reading before, then each still reading), they stop, close back to the grasp's
    width command (``config.shed_regrip``), the gripper holds still for :data:`SHED_SETTLE_S` and the
    scale is read again (:func:`still_reading` over ``measure_s``, the episode's measuring window): a
    reading still above the limit opens them again, from where they hold. With ``config.shed_stage_g``
    an opening also stops once the scale has dropped that much, so a large excess leaves in several
    openings, each closed back and read still. It stops at the gripper's home width or after
    ``config.shed_max_s``. Only the z-stage force is read, never a body's mass.

    Strips often let go in a cascade once the fingers pass the bundle's jam width: a strip that has
    begun to slip keeps falling when the fingers stop, and without the regrip the loosened bundle goes
    on pouring out for a second or more. A shed can end a few strips below the limit (the portion then
    grasps again); the still reading keeps the strips still slipping out of what the scale reports."""
    m = scene.model
    z_act = m.actuator(GRIPPER_PREFIX + "stage_z").id
    w_act = m.actuator(GRIPPER_PREFIX + "width").id
    g = abs(float(m.opt.gravity[2]))
    dt = float(m.opt.timestep)
    window = max(1, int(round(SHED_WINDOW_S / dt)))
    settle = int(round(SHED_SETTLE_S / dt))
    budget = int(round(config.shed_max_s / dt))
    grip = width = float(data.ctrl[w_act])
    if config.shed_regrip:
        width = loosening_width_mm(m, data, w_act)
    t0 = float(data.time)

    def steps() -> int:  # the budget's clock: every step of the shed, its readings included
        return int(round((float(data.time) - t0) / dt))

    while True:
        recent: list[float] = []
        stop_g = min(limit_g, from_g - min_drop_g)
        if config.shed_stage_g > 0 and math.isfinite(from_g):  # shed a large excess in stages
            stop_g = min(from_g - min_drop_g, max(limit_g, from_g - config.shed_stage_g))
        while steps() < budget and width < GRIPPER_HOME_WIDTH_MM:
            width = min(GRIPPER_HOME_WIDTH_MM, width + config.shed_speed_mm_s * dt)
            data.ctrl[w_act] = width
            mujoco.mj_step(m, data)
            recent.append(float(data.actuator_force[z_act]))
            if len(recent) >= window and scale_reading_g(recent[-window:], g, gripper_mass_kg) <= stop_g:
                break
        stopped_at = width
        if config.shed_regrip:
            data.ctrl[w_act] = grip
        for _ in range(settle):
            mujoco.mj_step(m, data)
        reading = still_reading(scene, data, gripper_mass_kg, measure_s, config.still_g)
        stable = bool(np.all(np.isfinite(data.qpos)))
        if reading <= limit_g or steps() >= budget or stopped_at >= GRIPPER_HOME_WIDTH_MM or not stable:
            return ShedResult(reading, float(data.time) - t0, stopped_at, stable)
        if config.shed_regrip:  # open again from where the grip loosens, not from the far wider stop
            width = min(stopped_at, loosening_width_mm(m, data, w_act))
        from_g = reading


class Portion:
    """One portion in progress on a pile: the state behind :func:`run_portion` and the Gymnasium
    ``noodlesim/PickPortion-v0`` environment (an episode is a portion, a step a grasp).

    ``frame`` is the current top-down view, ``episode`` an open :class:`~noodlesim.episode.Episode` on
    the current pile state (the oracle simulates on it), ``sub_target_g`` the next grasp's target,
    ``grasp(action)`` executes one grasp (scale read, held strips to the tray, resettle), ``done`` and
    ``stop`` say whether and why the portion ended, ``result()`` the outcome."""

    def __init__(self, snap: snapshot_mod.Snapshot, config: PortionConfig, episode_config=None, scene=None):
        from noodlesim.episode import EpisodeConfig

        self.config = config
        self.episode_config = episode_config or EpisodeConfig()
        if self.episode_config.fidelity != "full":
            raise ConfigError("episode.fidelity", "a portion simulates the whole pile ('full')", "full")
        self.snap = snap
        self.strip_mass_g = snap.scene_config.strip.mass_kg * 1e3
        self.tray: list[int] = []
        self.result_ = PortionResult(target_g=float(config.target_g), tray_mass_g=0.0, scale_total_g=0.0)
        self._t0 = time.perf_counter()
        self._reused_s = 0.0  # scoring the policies reused from earlier targets' views (see wall_s)
        self._scene = scene
        if scene is not None:
            scene.reset_strip_contacts()
        self._episode: Episode | None = None
        self._current = snap
        self.done = False
        self._check_done()

    @property
    def remaining_g(self) -> float:
        """The target minus the scale's sum so far (g; negative once over)."""
        return self.config.target_g - self.result_.scale_total_g

    @property
    def sub_target_g(self) -> float:
        """The next grasp's target (g, :meth:`PortionConfig.sub_target_g` of :attr:`remaining_g`)."""
        return self.config.sub_target_g(self.remaining_g, self.strip_mass_g)

    @property
    def stop(self) -> str:
        """Why the portion ended ("tolerance", "over", "budget", "flagged"), or "" while it runs."""
        return self.result_.stop

    @property
    def episode(self):
        """An open Episode on the current pile state (made on first use, closed by :meth:`grasp`)."""
        from noodlesim.episode import Episode

        if self.done:
            raise RuntimeError(f"the portion is done ({self.stop})")
        if self._episode is None:
            self._episode = Episode(self._current, self.episode_config, scene=self._scene)
            self._scene = self._episode.scene  # one compiled scene for the whole portion
        return self._episode

    @property
    def frame(self):
        """The top-down :class:`~noodlesim.rendering.RgbdFrame` of the current pile state (opens :attr:`episode`)."""
        return self.episode.frame

    def _check_done(self) -> None:
        remaining = self.remaining_g
        if remaining <= self.config.tolerance_g:
            self.result_.stop = "tolerance" if remaining >= -self.config.tolerance_g else "over"
        elif len(self.result_.grasps) >= self.config.max_grasps:
            self.result_.stop = "budget"
        self.done = bool(self.result_.stop)

    def grasp(self, action, decision=None) -> PortionGrasp:
        """Executes ``action`` (an :class:`~noodlesim.action.Action`) on the current pile; ``decision`` (the
        policy's :class:`~noodlesim.policy.Decision`, optional) adds its timing and prediction."""
        from noodlesim.episode import FinalState

        ep = self.episode
        sub = self.sub_target_g
        rec = FinalState()
        t1 = time.perf_counter()
        r = ep.run(action, keep_images=False, recorder=rec)
        episode_s = time.perf_counter() - t1
        pile_top = ep.pile_top_z_m
        gripper_mass_kg = ep.gripper_mass_kg
        ep.close()
        self._episode = None
        reading = lifted = float(r.load_mass_g)  # the scale; the body-mass label is never read here
        flagged = bool(r.flagged) or rec.data is None
        warnings = dict(r.warnings)
        limit = self.remaining_g + self.config.shed_aim * self.config.tolerance_g
        shed_s = shed_wall_s = 0.0

        def still_sound(stable: bool, name: str) -> bool:
            """Adds MuJoCo's warnings since the episode (and ``name`` for a non-finite state): False if any."""
            warnings.update(mujoco_warnings(rec.data))
            if not stable:
                warnings[name] = True
            return not warnings

        if not flagged and math.isfinite(reading):
            scene, data = self._scene, rec.data
            assert scene is not None and data is not None
            measure_s = self.episode_config.measure_time_s
            with grasp_solver_options(scene.model, self.episode_config):
                if self.config.transfer_lift_m > 0:
                    reading, stable = transfer_lift(
                        scene,
                        data,
                        self.config.transfer_lift_m,
                        gripper_mass_kg,
                        measure_s,
                        self.config.still_g,
                        self.config.transfer_still_windows,
                    )
                    lifted = reading
                    flagged = not still_sound(stable, "transfer_unstable")
                if self.config.sheds and not flagged and reading > limit:
                    t2 = time.perf_counter()
                    drop = self.strip_mass_g / 2 if self.config.shed_regrip else 0.0
                    shed = shed_to(scene, data, limit, gripper_mass_kg, self.config, measure_s, reading, drop)
                    shed_wall_s, shed_s, reading = time.perf_counter() - t2, shed.sim_s, shed.reading_g
                    flagged = not still_sound(shed.stable, "shed_unstable")
        grasp = PortionGrasp(
            sub_target_g=float(sub),
            action=action.to_dict(),
            scale_reading_g=reading,
            scale_total_g=self.result_.scale_total_g + (reading if math.isfinite(reading) else 0.0),
            tray_rows=[],
            flagged=flagged,
            warnings=warnings,
            decision_wall_s=float(decision.wall_s) if decision is not None else 0.0,
            episode_wall_s=episode_s,
            predicted_mean_g=float(decision.predicted_mean_g) if decision is not None else math.nan,
            lifted_reading_g=lifted,
            hold_reading_g=float(r.load_mass_g),
            shed_s=shed_s,
            shed_wall_s=shed_wall_s,
        )
        self.result_.grasps.append(grasp)
        if grasp.flagged or rec.data is None or not math.isfinite(reading):
            self.result_.stop, self.done = "flagged", True
            return grasp
        scene, data = self._scene, rec.data
        assert scene is not None  # set by the episode property
        rows = held_rows(scene, data, pile_top, self.episode_config.clear_margin_m, self.tray)
        park_in_tray(scene, data, rows, len(self.tray))
        self.tray += [int(i) for i in rows]
        grasp.tray_rows = [int(i) for i in rows]
        self.result_.scale_total_g = grasp.scale_total_g
        release_and_resettle(scene, data, self.config)
        self._current = snapshot_mod.capture(scene, data, self.snap.pile_config)
        self._check_done()
        return grasp

    @property
    def tray_mass_g(self) -> float:
        """Body mass (g) of the strips in the tray: the portion's true outcome, never shown to the policy."""
        if not self.tray or self._scene is None:
            return 0.0
        return float(self._scene.strip_mass_kg[np.asarray(self.tray, dtype=np.int64)].sum() * 1e3)

    def result(self) -> PortionResult:
        """The outcome so far, its ``tray_mass_g`` and ``wall_s`` brought up to date (the same object each call)."""
        self.result_.tray_mass_g = self.tray_mass_g
        self.result_.wall_s = time.perf_counter() - self._t0 + self._reused_s
        return self.result_

    def charge_reused(self, seconds: float) -> None:
        """Adds ``seconds`` of a decision's cost that did not run now (a kept view's scoring) to the
        portion's wall time."""
        self._reused_s += max(0.0, float(seconds))

    def close(self) -> None:
        """Closes the open episode and un-parks the tray strips (the compiled model as it was)."""
        if self._episode is not None:
            self._episode.close()
            self._episode = None
        if self._scene is not None:
            self._scene.reset_strip_contacts()


def run_portion(
    snap: snapshot_mod.Snapshot,
    policy: Policy,
    config: PortionConfig,
    seed: int,
    episode_config=None,
    scene: Scene | None = None,
    observe=None,
    view=None,
) -> PortionResult:
    """Picks one portion from the pile ``snap`` with ``policy`` (see the module docstring). ``seed`` fixes
    the policy's per-grasp seeds (stream :data:`noodlesim.io.PORTION_GRASP_STREAM`); ``observe(k, frame)``
    is called with each view before its grasp (tests, films); ``view(k, frame)``, where given, is what the
    policy sees of the exact view before grasp k (a sensor's noise: :func:`noodlesim.sensor.observe`)."""
    p = Portion(snap, config, episode_config, scene)
    try:
        while not p.done:
            k = len(p.result_.grasps)
            ep = p.episode
            if observe is not None:
                observe(k, ep.frame)
            cfg = snap.scene_config
            ctx = PolicyContext(
                action_space=p.episode_config.action_space,
                bin=cfg.bin,
                camera=cfg.camera,
                seed=io.stream_seed(seed, io.PORTION_GRASP_STREAM, k),
                episode=ep,
            )
            t0 = time.perf_counter()
            d = policy.choose(p.sub_target_g, ep.frame if view is None else view(k, ep.frame), ctx)
            p.charge_reused(d.wall_s - (time.perf_counter() - t0))
            p.grasp(d.action, d)
        result = p.result()
    finally:
        p.close()
    return result
