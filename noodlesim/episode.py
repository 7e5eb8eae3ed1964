"""One grasp episode from a pile snapshot, and its lifted-mass labels.

Sequence (all in simulated time, durations and speeds from :class:`EpisodeConfig`):
 0. restore the pile's exact snapshot; render the top-down RGB-D (gripper hidden) and cut the crop;
 1. measure the local pile surface under the grasp centre from the depth image; the fingertip target
    height is that surface minus the action's depth (never below 1 mm above the floor);
 2. place the open gripper (at the action's width) above (x, y), fingertips ``approach_clearance_m``
    above the highest point the depth image shows under the finger circle (moving there through free
    space is not simulated: nothing can touch it);
 3. descend to the target height; close the fingers (width servo ramped to ``close_width_mm``, the
    fingers stop where the strips push back with the servo's force limit); lift until a strip hanging
    a full strip length below the fingertips would clear the pile top; hold still and measure.

Labels (both returned):
 a. body mass: a strip is **clear** when its lowest vertex is more than ``clear_margin_m`` above the
    pile top (the highest strip vertex in the snapshot, before the grasp); it **dangles** when it is not
    clear but its highest vertex is. ``lifted_mass_g`` is the mass of the clear strips.
 b. load: the z-stage servo force averaged over the last ``measure_time_s`` of the hold, divided by g,
    minus the mass the z servo carries when empty (z carriage, palm and fingers): what a scale on the
    lifting axis reads. Moves use smooth (cosine) velocity profiles and the window starts once the
    stage has come to rest, so the stage's own inertia is not read as load. Dangling strips add part
    of their weight to it. (In MuJoCo 4.0.1 the wrist ``force`` sensor misses flex contact forces, so
    the actuator force is used.)

Fidelity ``full`` simulates the whole pile. Fidelity ``local`` simulates only the strips the grasp can
move (a vertex within ``local_margin_m`` of the finger cylinder and not more than ``local_below_m``
below the fingertips' target height) and freezes every other strip in place as static geometry of
the same shape (oriented boxes per segment from the rods' material frames), so the pile
under and around the grasp keeps its support; see experiments/bench_episode.py for its validation
against ``full``.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import asdict, dataclass, field

from noodlesim import snapshot as snapshot_mod
from noodlesim.action import FINGER_THICKNESS_M, Action, ActionSpace
from noodlesim.config import Fidelity
from noodlesim.config import check_choice as _check_choice
from noodlesim.config import check_range as _check_range
from noodlesim.pile import mujoco_warnings
from noodlesim.rendering import RgbdCamera, RgbdFrame, crop_rgbd
from noodlesim.scene import GRIPPER_PREFIX, Scene, StaticStrip, compose_spec

import mujoco
import numpy as np


@dataclass(frozen=True)
class EpisodeConfig:
    action_space: ActionSpace = field(default_factory=ActionSpace)
    # full: in the default 150 x 120 mm bin a 100 mm strip under or beside any grasp reaches most of
    # the pile, so the validated local model (see local_below_m) simulates ~98% of the strips and is
    # no faster; local pays off in larger bins (experiments/bench_episode.py measures both).
    fidelity: Fidelity = "full"
    local_margin_m: float = 0.02
    # Strips under the fingertips must move too: frozen, they form a rigid bed that squeezes the
    # bundle up into the fingers (5 mm: mean |diff| to full 4.0 g, 64% of grasps > 2 g off). 0.1 m
    # keeps the whole column under and around the grasp alive down to the floor.
    local_below_m: float = 0.10
    approach_clearance_m: float = 0.005
    descend_speed_m_s: float = 0.30
    close_time_s: float = 0.15
    close_width_mm: float = 20.0  # the gripper's fully closed width
    lift_speed_m_s: float = 0.60
    lift_clearance_m: float = 0.02
    hold_time_s: float = 0.30
    measure_time_s: float = 0.15
    # CG tolerance while a grasp runs (the pile was settled at the scene's tighter tolerance; a grasp
    # is a short forced motion, and 1e-3 halves the solver iterations with labels within the
    # validation in experiments/bench_episode.py). None keeps the scene's value.
    solver_tolerance: float | None = 1e-3
    # Time step while a grasp runs; None keeps the scene's 4 ms (the pile settles at it). 6 ms ran
    # 1.25x faster but gave 4-ms labels on only one of two test piles and doubled the load measure's
    # noise (0.5-2.7 g vs 0.1-1.1 g off the body mass with nothing dangling; MuJoCo clamps the contact
    # time constant to 2 steps, so the fingers hold softer), see README, Grasp episodes.
    timestep_s: float | None = None
    surface_radius_m: float = 0.020
    surface_quantile: float = 0.90
    clear_margin_m: float = 0.010

    def __post_init__(self) -> None:
        _check_choice("episode.fidelity", self.fidelity, Fidelity)
        _check_range("episode.local_margin_m", self.local_margin_m, 0.0, 1.0)
        _check_range("episode.local_below_m", self.local_below_m, 0.0, 1.0)
        _check_range("episode.approach_clearance_m", self.approach_clearance_m, 0.0, 0.1)
        _check_range("episode.descend_speed_m_s", self.descend_speed_m_s, 0.005, 2.0)
        _check_range("episode.close_time_s", self.close_time_s, 0.01, 5.0)
        _check_range("episode.close_width_mm", self.close_width_mm, 20.0, 92.0)
        _check_range("episode.lift_speed_m_s", self.lift_speed_m_s, 0.005, 2.0)
        _check_range("episode.lift_clearance_m", self.lift_clearance_m, 0.0, 0.2)
        _check_range("episode.hold_time_s", self.hold_time_s, 0.01, 5.0)
        _check_range("episode.measure_time_s", self.measure_time_s, 0.004, self.hold_time_s)
        _check_range("episode.surface_radius_m", self.surface_radius_m, 0.002, 0.1)
        _check_range("episode.surface_quantile", self.surface_quantile, 0.0, 1.0)
        _check_range("episode.clear_margin_m", self.clear_margin_m, 0.0, 0.1)
        if self.solver_tolerance is not None:
            _check_range("episode.solver_tolerance", self.solver_tolerance, 1e-12, 1e-1)
        if self.timestep_s is not None:
            _check_range("episode.timestep_s", self.timestep_s, 1e-4, 0.01)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class EpisodeResult:
    action: Action
    fidelity: str
    lifted_mass_g: float  # (a) body mass of the strips held clear of the pile
    load_mass_g: float  # (b) lifting-axis load / g minus the empty gripper
    n_clear: int
    n_dangling: int
    dangling_mass_g: float
    surface_z_m: float
    target_z_m: float
    depth_clamped: bool
    final_width_mm: float
    warnings: dict
    unstable: bool
    n_simulated_strips: int
    sim_time_s: float
    wall_time_s: float
    phase_wall_s: dict
    frame: RgbdFrame | None = None
    crop: np.ndarray | None = None

    @property
    def flagged(self) -> bool:
        return self.unstable or bool(self.warnings)

    def labels(self) -> dict:
        """The scalar outcome (no images), JSON-friendly."""
        out = {k: v for k, v in asdict(self).items() if k not in ("frame", "crop", "action")}
        out["action"] = self.action.to_dict()
        return out


def local_surface_z(frame: RgbdFrame, x_m: float, y_m: float, radius_m: float, quantile: float) -> float:
    """Height (world z, m) of the pile surface around (x, y): the ``quantile`` of the heights the depth
    image shows within ``radius_m`` (xy) of the point. A quantile, not the max: leaning strips
    dominate the max."""
    heights, xy = _pixel_heights(frame)
    near = np.hypot(xy[..., 0] - x_m, xy[..., 1] - y_m) <= radius_m
    if not near.any():
        raise ValueError(f"(x, y) = ({x_m}, {y_m}) is outside the camera image")
    return float(np.quantile(heights[near], quantile))


def _pixel_heights(frame: RgbdFrame) -> tuple[np.ndarray, np.ndarray]:
    """World z and (x, y) of every pixel's surface point, for the downward-looking camera."""
    cam = frame.camera
    h, w = frame.depth_m.shape
    k = cam.intrinsics
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    d = frame.depth_m.astype(np.float64)
    pc = np.stack([(u - k[0, 2]) * d / k[0, 0], (v - k[1, 2]) * d / k[1, 1], d], axis=-1)
    pw = pc @ cam.world_from_camera[:3, :3].T + cam.world_from_camera[:3, 3]
    return pw[..., 2], pw[..., :2]


def static_strips(scene: Scene, data: mujoco.MjData, rows: np.ndarray) -> list[StaticStrip]:
    """The strips at ``rows`` (of ``scene``) frozen as they lie, for :func:`compose_spec`.

    Each segment's frame is the rod's material frame: tangent t, and (m1, m2) = the reference director
    u and t x u (stored in ``mjData.plastic``) rotated by the edge's twist angle; m1 is the width
    direction (``sectionsize[0]``), m2 the thickness direction.
    """
    m = scene.model
    n = scene.config.strip.segments
    pos = scene.vertex_positions(data)
    twist_adr = scene.strip_twist_qpos_adr
    assert scene.strip_ids is not None  # set by Scene.__post_init__
    out = []
    for row in rows:
        adr = m.flex_plasticadr[row]
        frames = data.plastic[adr : adr + 6 * n].reshape(n, 6)
        edge = np.diff(pos[row], axis=0)
        lengths = np.linalg.norm(edge, axis=1)
        t = edge / lengths[:, None]
        u = frames[:, 3:] - np.sum(frames[:, 3:] * t, axis=1, keepdims=True) * t
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        v = np.cross(t, u)
        theta = data.qpos[twist_adr[row]][:, None]
        m1 = np.cos(theta) * u + np.sin(theta) * v
        m2 = np.cross(t, m1)
        out.append(
            StaticStrip(
                index=int(scene.strip_ids[row]),
                centres=0.5 * (pos[row, 1:] + pos[row, :-1]),
                frames=np.stack([t, m1, m2], axis=2),
                lengths=lengths,
            )
        )
    return out


def _dof_map(src: mujoco.MjModel, dst: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """qpos and dof indices of every joint of ``dst`` and its counterpart in ``src``.

    Joints are matched through their bodies' names (flex vertex joints have no names of their own)
    and their order within the body.
    """
    widths = {mujoco.mjtJoint.mjJNT_FREE: (7, 6), mujoco.mjtJoint.mjJNT_BALL: (4, 3)}
    sq: list[int] = []
    dq: list[int] = []
    sv: list[int] = []
    dv: list[int] = []
    for b in range(1, dst.nbody):
        n = dst.body_jntnum[b]
        if n == 0:
            continue
        bs = src.body(dst.body(b).name).id
        if src.body_jntnum[bs] != n:
            raise ValueError(f"body {dst.body(b).name!r}: {n} joints here, {src.body_jntnum[bs]} in the source model")
        for k in range(n):
            j, js = dst.body_jntadr[b] + k, src.body_jntadr[bs] + k
            nq, nv = widths.get(dst.jnt_type[j], (1, 1))
            sq.extend(range(src.jnt_qposadr[js], src.jnt_qposadr[js] + nq))
            dq.extend(range(dst.jnt_qposadr[j], dst.jnt_qposadr[j] + nq))
            sv.extend(range(src.jnt_dofadr[js], src.jnt_dofadr[js] + nv))
            dv.extend(range(dst.jnt_dofadr[j], dst.jnt_dofadr[j] + nv))
    return (
        np.array(sq, dtype=np.int64),
        np.array(dq, dtype=np.int64),
        np.array(sv, dtype=np.int64),
        np.array(dv, dtype=np.int64),
    )


def active_strips(
    full: Scene, data: mujoco.MjData, action: Action, target_z_m: float, margin_m: float, below_m: float
) -> np.ndarray:
    """Boolean mask of the strips the grasp can move: those with a vertex inside the finger cylinder
    widened by ``margin_m`` and no lower than ``below_m`` under the fingertips' target height. Strips
    wholly outside, or wholly below the fingertips, only support the others."""
    pos = full.vertex_positions(data)
    reach = action.width_mm / 2000.0 + FINGER_THICKNESS_M + margin_m
    near = np.hypot(pos[..., 0] - action.x_m, pos[..., 1] - action.y_m) <= reach
    high = pos[..., 2] >= target_z_m - below_m
    active = np.any(near & high, axis=1)
    # A frozen strip lying across a moving one would anchor it (an immovable knot the gripper pulls
    # against at full servo force): strips touching an active strip move too, unless they lie wholly
    # below the fingertips (they only support).
    above = np.any(high, axis=1)
    pairs = np.array(data.contact.flex[: data.ncon]).reshape(-1, 2)
    pairs = pairs[(pairs[:, 0] >= 0) & (pairs[:, 1] >= 0) & (pairs[:, 0] != pairs[:, 1])]
    touching = np.zeros_like(active)
    for a, b in ((pairs[:, 0], pairs[:, 1]), (pairs[:, 1], pairs[:, 0])):
        touching[b[active[a]]] = True
    return active | (touching & above)


def local_scene(
    full: Scene, data: mujoco.MjData, active_mask: np.ndarray, static_mask: np.ndarray | None = None
) -> tuple[Scene, mujoco.MjData]:
    """A model of only the ``active_mask`` strips, the ``static_mask`` ones frozen as static geometry
    (default: all inactive strips) and any others left out, in the same state."""
    assert full.strip_ids is not None  # set by Scene.__post_init__
    active = np.flatnonzero(active_mask)
    frozen = np.flatnonzero(~active_mask if static_mask is None else static_mask & ~active_mask)
    spec = compose_spec(
        full.config, strip_ids=full.strip_ids[active].tolist(), static_strips=static_strips(full, data, frozen)
    )
    sub = Scene(full.config, spec.compile(), strip_ids=full.strip_ids[active])
    sub_data = mujoco.MjData(sub.model)
    sq, dq, sv, dv = _dof_map(full.model, sub.model)
    sub_data.time = data.time
    sub_data.qpos[dq] = data.qpos[sq]
    sub_data.qvel[dv] = data.qvel[sv]
    sub_data.qacc_warmstart[dv] = data.qacc_warmstart[sv]
    sub_data.ctrl[:] = data.ctrl  # the gripper's actuators, same order
    sizes = np.diff(np.append(full.model.flex_plasticadr, len(data.plastic)))
    for row, f in enumerate(active):
        a_src, a_dst = full.model.flex_plasticadr[f], sub.model.flex_plasticadr[row]
        sub_data.plastic[a_dst : a_dst + sizes[f]] = data.plastic[a_src : a_src + sizes[f]]
    mujoco.mj_forward(sub.model, sub_data)
    return sub, sub_data


@contextlib.contextmanager
def grasp_solver_options(model: mujoco.MjModel, config: EpisodeConfig):
    """The episode's solver tolerance and time step (``config``, where not None) on ``model`` while the
    block runs, the model's own again afterwards: a scene's model is shared with later episodes and
    with pile settling, which needs the tighter tolerance."""
    saved = model.opt.tolerance, model.opt.timestep
    try:
        if config.solver_tolerance is not None:
            model.opt.tolerance = config.solver_tolerance
        if config.timestep_s is not None:
            model.opt.timestep = config.timestep_s
        yield model
    finally:
        model.opt.tolerance, model.opt.timestep = saved


def _smooth(a: float, b: float, s: float, duration: float) -> float:
    """Cosine ease from a to b over ``duration`` (zero velocity at both ends; mean speed |b-a|/duration)."""
    if s >= duration:
        return b
    return a + (b - a) * 0.5 * (1.0 - math.cos(math.pi * s / duration))


def classify_strips(
    vertex_positions: np.ndarray, pile_top_z_m: float, margin_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(clear, dangling) boolean masks over strips from their (strips, vertices, 3) positions.

    clear: lowest vertex above ``pile_top_z_m + margin_m``; dangling: not clear, highest vertex above it.
    """
    threshold = pile_top_z_m + margin_m
    if vertex_positions.size == 0:
        empty = np.zeros(0, dtype=bool)
        return empty, empty
    low = vertex_positions[..., 2].min(axis=1)
    high = vertex_positions[..., 2].max(axis=1)
    clear = low > threshold
    return clear, ~clear & (high > threshold)


class FinalState:
    """A recorder for :meth:`Episode.run` that keeps the episode's own scene and data, so that after the
    run they hold the state at the end of the hold (``scene`` and ``data`` stay None if no step ran)."""

    def __init__(self) -> None:
        self.scene: Scene | None = None
        self.data: mujoco.MjData | None = None

    def __call__(self, phase: str, scene: Scene, data: mujoco.MjData) -> None:
        self.scene, self.data = scene, data


class Episode:
    """Runs grasp episodes on one pile snapshot. Reuses the compiled full model and the renderer."""

    def __init__(
        self,
        snap: snapshot_mod.Snapshot,
        config: EpisodeConfig | None = None,
        scene: Scene | None = None,
        camera: RgbdCamera | None = None,
    ):
        self.snapshot = snap
        self.config = config or EpisodeConfig()
        self.scene, self._data0 = snapshot_mod.restore(snap, scene)
        self._own_camera = camera is None
        self.camera = camera or RgbdCamera(self.scene.model, self.scene.config.camera)
        self.frame = self.camera.render(self._data0)
        pos = self.scene.vertex_positions(self._data0)
        self.pile_top_z_m = float(pos[..., 2].max()) if pos.size else 0.0
        m = self.scene.model
        self.gripper_mass_kg = float(m.body_subtreemass[m.body(f"{GRIPPER_PREFIX}carriage_z").id])

    @property
    def start_data(self) -> mujoco.MjData:
        """The pile's state as restored, before any grasp (every run starts from a copy; do not step it)."""
        return self._data0

    def close(self) -> None:
        if self._own_camera:
            self.camera.close()

    def __enter__(self) -> Episode:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def plan(self, action: Action, keep_images: bool = True) -> GraspPlan:
        """The grasp's heights from the depth image and its commanded (z, width) for every time step."""
        cfg = self.config
        full = self.scene
        action = action.validate(cfg.action_space, full.config.bin)
        surface_z = local_surface_z(self.frame, action.x_m, action.y_m, cfg.surface_radius_m, cfg.surface_quantile)
        finger_r = action.width_mm / 2000.0 + FINGER_THICKNESS_M
        top_under_fingers = local_surface_z(self.frame, action.x_m, action.y_m, finger_r, 1.0)
        floor_min = 0.001
        target_z = surface_z - action.depth_m
        depth_clamped = target_z < floor_min
        target_z = max(target_z, floor_min)
        approach_z = max(top_under_fingers, target_z) + cfg.approach_clearance_m
        crop = crop_rgbd(self.frame, action.x_m, action.y_m, full.config.camera) if keep_images else None
        z_lift = self.pile_top_z_m + full.config.strip.length_m + cfg.lift_clearance_m
        dt = cfg.timestep_s if cfg.timestep_s is not None else full.model.opt.timestep

        phases, zs, widths, measure = [], [], [], []

        def phase(name: str, duration_s: float, z_of, width_of, measure_from_s: float | None = None) -> None:
            steps = max(1, int(round(duration_s / dt)))
            for i in range(steps):
                s = (i + 1) * dt
                zs.append(z_of(s))
                widths.append(width_of(s))
                measure.append(measure_from_s is not None and s > measure_from_s)
            phases.append((name, steps))

        descend_s = (approach_z - target_z) / cfg.descend_speed_m_s
        phase(
            "descend",
            descend_s + 0.05,
            lambda s: _smooth(approach_z, target_z, s, descend_s),
            lambda s: action.width_mm,
        )
        close_w = cfg.close_width_mm
        phase(
            "close",
            cfg.close_time_s + 0.05,
            lambda s: target_z,
            lambda s: action.width_mm + (close_w - action.width_mm) * min(1.0, s / cfg.close_time_s),
        )
        lift_s = (z_lift - target_z) / cfg.lift_speed_m_s
        phase("lift", lift_s, lambda s: _smooth(target_z, z_lift, s, lift_s), lambda s: close_w)
        phase(
            "hold",
            cfg.hold_time_s,
            lambda s: z_lift,
            lambda s: close_w,
            measure_from_s=cfg.hold_time_s - cfg.measure_time_s,
        )
        return GraspPlan(
            action,
            surface_z,
            target_z,
            approach_z,
            bool(depth_clamped),
            crop,
            tuple(phases),
            np.array(zs),
            np.array(widths),
            np.array(measure, dtype=bool),
        )

    def start_state(self, scene: Scene, data: mujoco.MjData, plan: GraspPlan) -> dict[str, int]:
        """Puts the open gripper above the grasp in ``data`` (pile state as restored); returns the
        actuator ids by name (stage_x, stage_y, stage_z, width)."""
        m = scene.model
        p = GRIPPER_PREFIX
        action = plan.action
        act = {name: m.actuator(p + name).id for name in ("stage_x", "stage_y", "stage_z", "width")}
        jq = {
            name: m.jnt_qposadr[m.joint(p + name).id]
            for name in ["stage_x", "stage_y", "stage_z"] + [f"finger_{k}" for k in range(6)]
        }
        gripper_dofs = [m.jnt_dofadr[m.joint(p + name).id] for name in jq]
        data.qpos[jq["stage_x"]], data.qpos[jq["stage_y"]], data.qpos[jq["stage_z"]] = (
            action.x_m,
            action.y_m,
            plan.approach_z_m,
        )
        for k in range(6):
            data.qpos[jq[f"finger_{k}"]] = action.width_mm / 2000.0
        data.qvel[gripper_dofs] = 0.0
        data.qacc_warmstart[gripper_dofs] = 0.0
        data.ctrl[act["stage_x"]], data.ctrl[act["stage_y"]] = action.x_m, action.y_m
        data.ctrl[act["stage_z"]], data.ctrl[act["width"]] = plan.approach_z_m, action.width_mm
        mujoco.mj_forward(m, data)
        return act

    def run(self, action: Action, keep_images: bool = True, recorder=None) -> EpisodeResult:
        cfg = self.config
        full = self.scene
        t_start = time.perf_counter()
        phases: dict[str, float] = {}

        t = time.perf_counter()
        plan = self.plan(action, keep_images)
        phases["observe"] = time.perf_counter() - t

        t = time.perf_counter()
        if cfg.fidelity == "full":
            scene = full
            data = mujoco.MjData(full.model)
            mujoco.mj_copyData(data, full.model, self._data0)
        else:
            mask = active_strips(full, self._data0, plan.action, plan.target_z_m, cfg.local_margin_m, cfg.local_below_m)
            # Frozen strips matter only where the moving ones can reach them: within a strip length
            # of the finger cylinder. Farther ones are left out (they only cost collision checks).
            keep = active_strips(
                full, self._data0, plan.action, -np.inf, cfg.local_margin_m + full.config.strip.length_m, 0.0
            )
            scene, data = local_scene(full, self._data0, mask, keep)
        m = scene.model
        phases["build"] = time.perf_counter() - t

        force_samples: list[float] = []
        unstable = False
        fatal = None
        with grasp_solver_options(m, cfg):
            act = self.start_state(scene, data, plan)
            try:
                k = 0
                for name, steps in plan.phases:
                    t0 = time.perf_counter()
                    for _ in range(steps):
                        data.ctrl[act["stage_z"]] = plan.ctrl_z_m[k]
                        data.ctrl[act["width"]] = plan.ctrl_width_mm[k]
                        mujoco.mj_step(m, data)
                        if plan.measure[k]:
                            force_samples.append(float(data.actuator_force[act["stage_z"]]))
                        if recorder is not None:
                            recorder(name, scene, data)
                        k += 1
                    if not np.all(np.isfinite(data.qpos)):
                        unstable = True
                    phases[name] = time.perf_counter() - t0
            except mujoco.FatalError as e:
                # Kept and flagged, never dropped: the labels of a failed simulation are NaN.
                fatal = " ".join(str(e).split())[:400]
                unstable = True
        return self.result(plan, scene, data, act, force_samples, unstable, fatal, phases, t_start, keep_images)

    def result(
        self,
        plan: GraspPlan,
        scene: Scene,
        data: mujoco.MjData,
        act: dict[str, int],
        force_samples: list[float],
        unstable: bool,
        fatal: str | None,
        phases: dict[str, float],
        t_start: float,
        keep_images: bool,
    ) -> EpisodeResult:
        """Both labels and the flags from the state at the end of the hold (``data``) and the z-stage
        forces sampled over the measuring window."""
        full = self.scene
        m = scene.model
        assert scene.strip_ids is not None  # set by Scene.__post_init__
        g = abs(m.opt.gravity[2])
        clear, dangling = classify_strips(scene.vertex_positions(data), self.pile_top_z_m, self.config.clear_margin_m)
        mass = scene.strip_mass_kg
        warnings = mujoco_warnings(data)
        if fatal is not None:
            warnings["FatalError"] = fatal
        unstable = unstable or bool(np.abs(data.qvel).max(initial=0.0) > 1e3)
        load_g = 1e3 * (np.mean(force_samples) / g - self.gripper_mass_kg) if force_samples else math.nan
        pile_mass_g = 1e3 * float(full.strip_mass_kg.sum())
        if fatal is None and not -5.0 <= load_g <= pile_mass_g + 5.0:
            # More than the whole pile weighs (or a push): the simulation went wrong somewhere.
            warnings["implausible_load_g"] = round(float(load_g), 1)
            unstable = True
        if fatal is not None:
            force_samples = [math.nan]
            clear = dangling = np.zeros(len(scene.strip_ids), dtype=bool)
        return EpisodeResult(
            action=plan.action,
            fidelity=self.config.fidelity,
            lifted_mass_g=math.nan if fatal is not None else float(1e3 * mass[clear].sum()),
            load_mass_g=math.nan if fatal is not None else float(load_g),
            n_clear=int(clear.sum()),
            n_dangling=int(dangling.sum()),
            dangling_mass_g=float(1e3 * mass[dangling].sum()),
            surface_z_m=plan.surface_z_m,
            target_z_m=plan.target_z_m,
            depth_clamped=plan.depth_clamped,
            final_width_mm=float(data.actuator_length[act["width"]]),
            warnings=warnings,
            unstable=unstable,
            n_simulated_strips=int(len(scene.strip_ids)),
            sim_time_s=float(data.time - self._data0.time),
            wall_time_s=time.perf_counter() - t_start,
            phase_wall_s=phases,
            frame=self.frame if keep_images else None,
            crop=plan.crop,
        )


@dataclass(frozen=True)
class GraspPlan:
    """One grasp as commanded: heights (m, world z) from the depth image, and the z-stage and width
    servo targets for every simulated step (``phases`` gives each phase's name and step count)."""

    action: Action
    surface_z_m: float
    target_z_m: float
    approach_z_m: float
    depth_clamped: bool
    crop: np.ndarray | None
    phases: tuple[tuple[str, int], ...]
    ctrl_z_m: np.ndarray
    ctrl_width_mm: np.ndarray
    measure: np.ndarray  # True where the z-stage force is sampled for the load label

    @property
    def steps(self) -> int:
        return len(self.ctrl_z_m)


def run_episode(snap: snapshot_mod.Snapshot, action: Action, config: EpisodeConfig | None = None) -> EpisodeResult:
    """Convenience: one episode on a snapshot (compiles the model; use :class:`Episode` for many)."""
    with Episode(snap, config) as ep:
        return ep.run(action)
