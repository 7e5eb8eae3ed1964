"""The pile step: drop N strips from seeded random poses into the bin and let them come to rest.

Placement: strips are laid, slightly curved and wavy, in horizontal layers above the floor; within a
layer no two strips come closer than their width plus 2 mm, so the initial state has no contact
interpenetration, and each new layer is ``layer_gap_m`` above the last. The rods then fall, inside invisible guards that extend the walls upwards. During the
fall every vertex dof gets extra viscous damping that caps its fall speed at ``drop_speed_m_s``: thin
rods hitting the pile at metres per second pass through each other within one 4 ms step. Once all have
landed the extra damping is removed and the pile settles under the model's own physics until the
mass-weighted RMS vertex speed has stayed below ``rest_speed_m_s`` for ``rest_window_s``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import asdict, dataclass

from noodlesim.config import PileConfig, SceneConfig
from noodlesim.scene import GRIPPER_HOME_Z_M, Scene, build_scene, new_data

import mujoco
import numpy as np
from tqdm import tqdm


class PileError(RuntimeError):
    """The pile could not be built as configured (does not fit, or the simulation went unstable)."""


def _segment_points(shape_xy: np.ndarray, per_segment: int = 3) -> np.ndarray:
    """Densifies a polyline (n, 2) so point-to-point distances bound segment-to-segment distances."""
    t = np.linspace(0.0, 1.0, per_segment, endpoint=False)
    a, b = shape_xy[:-1], shape_xy[1:]
    pts = a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]
    return np.concatenate([pts.reshape(-1, 2), shape_xy[-1:]], axis=0)


def _strip_shape(rng: np.random.Generator, config: SceneConfig, pile: PileConfig) -> np.ndarray:
    """A strip centred on the origin: planar arc of random curvature plus a small vertical wave.

    Consecutive vertices are exactly one segment length apart (the rods' edges are inextensible).
    """
    strip = config.strip
    n = strip.segments
    seg = strip.length_m / n
    kappa = rng.uniform(-pile.max_curvature_per_m, pile.max_curvature_per_m)
    amplitude = rng.uniform(0.0, pile.max_wiggle_m)
    phase = rng.uniform(0.0, 2.0 * math.pi)
    waves = rng.uniform(0.5, 1.5)
    s = (np.arange(n) + 0.5) * seg - strip.length_m / 2  # arclength at segment midpoints
    heading = kappa * s
    dz_ds = amplitude * 2 * math.pi * waves / strip.length_m * np.cos(2 * math.pi * waves * s / strip.length_m + phase)
    direction = np.stack([np.cos(heading), np.sin(heading), dz_ds], axis=1)
    direction *= seg / np.linalg.norm(direction, axis=1, keepdims=True)
    points = np.concatenate([np.zeros((1, 3)), np.cumsum(direction, axis=0)], axis=0)
    return points - points.mean(axis=0)


def initial_positions(config: SceneConfig, pile: PileConfig) -> np.ndarray:
    """(strips, segments + 1, 3) seeded, non-overlapping drop positions of every strip vertex (m)."""
    return initial_state(config, pile).positions


@dataclass(frozen=True)
class DropPlan:
    """Where each strip starts its fall. Batch ``b > 0`` is poured after batch ``b - 1`` has landed; its
    positions are relative to the floor and are raised onto the pile then (see :func:`make_pile`)."""

    positions: np.ndarray  # (strips, segments + 1, 3) m
    twist_rad: np.ndarray  # (strips,) for Scene.set_strip_twist; zero for straight strips
    batch: np.ndarray  # (strips,) int


def initial_state(config: SceneConfig, pile: PileConfig) -> DropPlan:
    """Seeded, non-overlapping drop poses of every strip.

    Curled strips (``strip.curl_radius_m``) get their arc, opened to ``DROP_CURL_SCALE`` of its
    curvature, ends up or ends down at random, on top of the straight strip's shape; each layer is then
    raised by the tallest such arc as well as ``layer_gap_m``, so no two strips overlap in 3-D. Curled
    strips that would stack higher than the drop space are poured in further batches.
    """
    from noodlesim.scene import rigid_twist_rad, strip_rest_shape

    rng = np.random.default_rng(pile.seed)
    strip, bin_ = config.strip, config.bin
    radii = strip.curl_radii_m(config.strips)
    rise = 0.0
    if radii is not None:
        arcs = [strip_rest_shape(strip, r / DROP_CURL_SCALE)[:, 2] for r in radii]
        arcs = [z - z.mean() for z in arcs]
        rise = max(float(np.ptp(z)) for z in arcs)
    margin = strip.width_m / 2 + 0.002
    hx, hy = bin_.inner_length_m / 2 - margin, bin_.inner_width_m / 2 - margin
    clearance = strip.width_m + 0.002
    z_layer = strip.thickness_m / 2 + pile.max_wiggle_m + 0.001 + rise
    z_limit = GRIPPER_HOME_Z_M - 0.10
    layer: list[np.ndarray] = []
    out = np.zeros((config.strips, strip.segments + 1, 3))
    twist = np.zeros(config.strips)
    batch = np.zeros(config.strips, dtype=np.int64)
    z_first = z_layer
    # Curled strips try harder to fit into the current layer: each layer also costs the arcs' rise.
    tries = 200 if radii is None else 400
    for i in range(config.strips):
        for attempt in range(2 * tries):
            shape = _strip_shape(rng, config, pile)
            yaw = rng.uniform(0.0, 2.0 * math.pi)
            c, s = math.cos(yaw), math.sin(yaw)
            xy = shape[:, :2] @ np.array([[c, s], [-s, c]])
            ex, ey = np.abs(xy[:, 0]).max(), np.abs(xy[:, 1]).max()
            if ex > hx or ey > hy:
                continue
            centre = rng.uniform([-hx + ex, -hy + ey], [hx - ex, hy - ey])
            xy = xy + centre
            dense = _segment_points(xy)
            if all(np.min(np.linalg.norm(dense[:, None] - other[None], axis=2)) > clearance for other in layer):
                break
            if attempt >= tries and len(layer) > 0:
                # The layer is full: open the next one, where this strip cannot overlap anything.
                layer = []
                z_layer += pile.layer_gap_m + rise
                break
        else:
            raise PileError(
                f"strip.length_m: cannot place a {strip.length_m} m strip inside the "
                f"{bin_.inner_length_m} x {bin_.inner_width_m} m bin"
            )
        if z_layer > z_limit and radii is not None:
            layer, z_layer = [], z_first  # pour the rest later, onto the pile
            batch[i:] += 1
        elif z_layer > z_limit:
            raise PileError(
                f"strips: {config.strips} strips stack higher than {z_limit:.2f} m before the drop "
                f"(reached strip {i}); use fewer strips, a larger bin, or a smaller pile.layer_gap_m"
            )
        layer.append(dense)
        out[i, :, :2] = xy
        out[i, :, 2] = z_layer + shape[:, 2]
        if radii is not None:
            flip = bool(rng.random() < 0.5)
            out[i, :, 2] += -arcs[i] if flip else arcs[i]
            # the arc lengthened each edge a little: back to one segment each, about the same centre
            edges = np.diff(out[i], axis=0)
            edges *= (strip.length_m / strip.segments) / np.linalg.norm(edges, axis=1, keepdims=True)
            centre = out[i].mean(axis=0)
            out[i] = np.concatenate([np.zeros((1, 3)), np.cumsum(edges, axis=0)])
            out[i] += centre - out[i].mean(axis=0)
            # The strip's rest arc turned like its first edge (heading) and flipped: the twist that
            # carries its material frame along.
            heading = math.atan2(xy[1, 1] - xy[0, 1], xy[1, 0] - xy[0, 0])
            rest = strip_rest_shape(strip, radii[i])
            twist[i] = rigid_twist_rad(rest[1] - rest[0], _rotation_z_x(heading, flip))
    return DropPlan(out, twist, batch)


# Curled strips are dropped opened up to this share of their rest curvature: a heap of full arcs
# would not fit under the gripper. They curl back while they fall, the drop damping capping their speed.
DROP_CURL_SCALE = 0.05


def _rotation_z_x(yaw_rad: float, flip: bool) -> np.ndarray:
    """Rotation by ``yaw_rad`` about world z after an optional half turn about the strip's x axis."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rz @ np.diag([1.0, -1.0, -1.0]) if flip else rz


@dataclass(frozen=True)
class SettleReport:
    """How the pile came to rest. Times in simulated seconds unless named wall."""

    settled: bool
    drop_time_s: float
    settle_time_s: float
    steps: int
    kinetic_energy_j: float
    rest_kinetic_energy_j: float
    rms_speed_m_s: float
    max_vertex_speed_m_s: float
    warnings: dict
    wall_time_s: float
    batches: int = 1  # strips poured in this many batches (curled strips that would not fit at once)

    def to_dict(self) -> dict:
        """The fields by name, JSON-ready (a snapshot's ``settle_report`` is made from it)."""
        return asdict(self)


def mujoco_warnings(data: mujoco.MjData) -> dict:
    """MuJoCo warning counts of ``data`` by name, only those that occurred."""
    out = {}
    for i in range(len(data.warning)):  # index one at a time: fancy-indexing d.warning segfaults
        n = int(data.warning[i].number)
        if n:
            out[mujoco.mjtWarning(i).name] = n
    return out


def rest_kinetic_energy_j(scene: Scene, pile: PileConfig, rows: np.ndarray | None = None) -> float:
    """Kinetic energy of strip ``rows`` (None: all strips) moving at the rest speed: the rest threshold (J)."""
    mass = scene.strip_mass_kg if rows is None else scene.strip_mass_kg[rows]
    return 0.5 * float(mass.sum()) * pile.rest_speed_m_s**2


def settle(
    scene: Scene, data: mujoco.MjData, pile: PileConfig, progress: bool = True, rows: np.ndarray | None = None
) -> SettleReport:
    """Steps ``data`` until the strips are at rest (see module docstring) or ``max_settle_s`` passes.
    ``rows``: the strips whose motion counts (those poured so far; None: all of them)."""
    m = scene.model
    start_wall, start_time = time.perf_counter(), data.time
    dofs = scene.vertex_dofs
    total_mass = float((scene.strip_mass_kg if rows is None else scene.strip_mass_kg[rows]).sum())
    base_damping = m.dof_damping[dofs].copy()
    vertex_mass = np.repeat(scene.vertex_mass_kg.reshape(-1), 3)
    # Terminal speed v = m g / c for a damped falling point mass.
    m.dof_damping[dofs] = base_damping + vertex_mass * abs(m.opt.gravity[2]) / pile.drop_speed_m_s
    guards = scene.drop_guard_geom_ids
    m.geom_contype[guards] = 1
    m.geom_conaffinity[guards] = 1
    rest_ke = rest_kinetic_energy_j(scene, pile, rows)
    landed_ke = 0.5 * total_mass * (0.1 * pile.drop_speed_m_s) ** 2
    dt = m.opt.timestep
    check_every = 5
    window_checks = max(1, int(round(pile.rest_window_s / (check_every * dt))))
    calm_checks, steps, dropping, drop_time = 0, 0, True, float("nan")
    ke = scene.kinetic_energy_j(data, rows)
    bar = tqdm(
        total=round(pile.max_settle_s, 3),
        unit="sim s",
        desc="settling",
        disable=not progress,
        bar_format="{desc}: {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}] {postfix}",
    )
    try:
        while data.time - start_time < pile.max_settle_s:
            for _ in range(check_every):
                mujoco.mj_step(m, data)
            steps += check_every
            if not np.all(np.isfinite(data.qpos)):
                raise PileError(f"simulation diverged at t={data.time:.3f} s (warnings: {mujoco_warnings(data)})")
            ke = scene.kinetic_energy_j(data, rows)
            if dropping:
                if ke < landed_ke and data.time - start_time > 0.1:
                    m.dof_damping[dofs] = base_damping
                    m.geom_contype[guards] = 0
                    m.geom_conaffinity[guards] = 0
                    dropping, drop_time = False, data.time - start_time
            else:
                calm_checks = calm_checks + 1 if ke < rest_ke else 0
                if calm_checks >= window_checks:
                    break
            bar.n = round(data.time - start_time, 3)
            bar.set_postfix_str(
                f"{'drop' if dropping else 'settle'}, rms {1e3 * math.sqrt(2 * ke / total_mass):.1f} mm/s",
                refresh=False,
            )
            bar.update(0)
    finally:
        m.dof_damping[dofs] = base_damping
        m.geom_contype[guards] = 0
        m.geom_conaffinity[guards] = 0
        bar.close()
    speeds = np.linalg.norm(scene.vertex_velocities(data)[slice(None) if rows is None else rows], axis=-1)
    return SettleReport(
        settled=bool(not dropping and calm_checks >= window_checks),
        drop_time_s=float(drop_time),
        settle_time_s=float(data.time - start_time),
        steps=steps,
        kinetic_energy_j=float(ke),
        rest_kinetic_energy_j=float(rest_ke),
        rms_speed_m_s=float(math.sqrt(2 * ke / total_mass)),
        max_vertex_speed_m_s=float(speeds.max()),
        warnings=mujoco_warnings(data),
        wall_time_s=time.perf_counter() - start_wall,
    )


@dataclass
class Pile:
    """A settled pile (:func:`make_pile`): the scene, the pile config, the data holding the settled state and
    how it came to rest."""

    scene: Scene
    pile_config: PileConfig
    data: mujoco.MjData
    report: SettleReport


def make_pile(
    config: SceneConfig | None = None,
    pile: PileConfig | None = None,
    scene: Scene | None = None,
    progress: bool = True,
) -> Pile:
    """Builds (or reuses) the scene, drops the strips from seeded poses, and settles them. Without a
    config or scene, the default scene (``DEFAULT_SCENE``, as on the command line)."""
    scene = scene or build_scene(config)  # (build_scene's own default: DEFAULT_SCENE)
    config = scene.config
    pile = pile or PileConfig()
    if config.strips == 0:
        data = new_data(scene)
        report = SettleReport(True, 0.0, 0.0, 0, 0.0, 0.0, 0.0, 0.0, {}, 0.0)
        return Pile(scene, pile, data, report)
    data = new_data(scene)
    plan = initial_state(config, pile)
    if config.strip.curl_radius_m is None:
        scene.set_vertex_positions(data, plan.positions)
        mujoco.mj_forward(scene.model, data)
        report = settle(scene, data, pile, progress=progress)
        return Pile(scene, pile, data, report)
    return Pile(scene, pile, data, _pour(scene, data, pile, plan, progress))


def _pour(scene: Scene, data: mujoco.MjData, pile: PileConfig, plan: DropPlan, progress: bool) -> SettleReport:
    """Drops the plan's batches one after the other, each onto the settled strips before it; strips
    not yet poured are parked (see :meth:`Scene.set_strips_parked`) where they were compiled, and only
    the poured strips' motion counts toward rest."""
    batches = int(plan.batch.max()) + 1
    rows_of = [np.flatnonzero(plan.batch == b) for b in range(batches)]
    reports = []
    try:
        scene.set_strips_parked(data, np.flatnonzero(plan.batch > 0), True)
        for b, rows in enumerate(rows_of):
            positions = plan.positions[rows]
            if b > 0:
                below = np.flatnonzero(plan.batch < b)
                top = float(scene.vertex_positions(data)[below][..., 2].max())
                positions = positions + [0.0, 0.0, top - float(plan.positions[rows][..., 2].min()) + pile.layer_gap_m]
                scene.set_strips_parked(data, rows, False)
            scene.set_strip_positions(data, rows, positions)
            dofs = scene.strip_vertex_dof_adr[rows].reshape(-1)[:, None] + np.arange(3)
            data.qvel[dofs.reshape(-1)] = 0.0
            scene.set_strip_twist(data, rows, plan.twist_rad[rows])
            mujoco.mj_forward(scene.model, data)
            poured = None if b == batches - 1 else np.flatnonzero(plan.batch <= b)
            reports.append(settle(scene, data, pile, progress=progress, rows=poured))
    finally:
        scene.set_strips_parked(data, np.arange(len(plan.batch)), False)
    last = reports[-1]
    return dataclasses.replace(
        last,
        settled=all(r.settled for r in reports),
        steps=sum(r.steps for r in reports),
        settle_time_s=sum(r.settle_time_s for r in reports),
        wall_time_s=sum(r.wall_time_s for r in reports),
        warnings={k: sum(r.warnings.get(k, 0) for r in reports) for r in reports for k in r.warnings},
        batches=batches,
    )
