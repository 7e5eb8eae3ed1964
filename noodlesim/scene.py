"""Scene composition with ``mujoco.MjSpec``: the bin, N rubber-strip rods, the gripper and the camera.

World frame: z up, floor top of the bin at z = 0, bin centred on the origin. Strip ``i`` is the flex
``strip{i:03d}/band`` with vertex bodies ``strip{i:03d}/band_{k}``, each on three world-aligned slide
joints. All strips are compiled lying straight along x in stacked rows (their rest shape, see
:func:`compiled_strip_positions`); the pile step places them through ``qpos``, so one compiled model
serves every seed of a configuration.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import cast

import noodlesim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from noodlesim import assets
from noodlesim.config import DEFAULT_SCENE, FrictionCone, SceneConfig, Solver, StripConfig, scene_preset

import mujoco
import numpy as np

GRIPPER_PREFIX = "gripper/"
# Gripper stage pose while the pile is made and the top-down image is taken (tcp height in m).
GRIPPER_HOME_Z_M = 0.40
GRIPPER_HOME_WIDTH_MM = 80.0
# Geom groups: 0 bin/world, 2 gripper visual, 3 gripper collision (see assets/gripper6/gripper6.xml).
TOP_CAMERA_GEOMGROUPS = (1, 1, 0, 0, 0, 0)
# PhysicsConfig's choices as MuJoCo's enums (the one translation: studies that set them at run time use it).
SOLVERS: dict[Solver, mujoco.mjtSolver] = {"CG": mujoco.mjtSolver.mjSOL_CG, "Newton": mujoco.mjtSolver.mjSOL_NEWTON}
CONES: dict[FrictionCone, mujoco.mjtCone] = {
    "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL,
    "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC,
}
STRIP_COLOURS = (
    (0.85, 0.35, 0.25, 1.0),
    (0.95, 0.75, 0.20, 1.0),
    (0.30, 0.55, 0.85, 1.0),
    (0.40, 0.70, 0.35, 1.0),
)


def strip_prefix(index: int) -> str:
    """The name prefix of strip ``index``'s elements in the composed model: ``strip{index:03d}/``."""
    return f"strip{index:03d}/"


def strip_mjcf(
    strip: StripConfig, solref_timeconst_s: float, rgba: tuple[float, ...], factors: Sequence[float] = (1.0, 1.0, 1.0)
) -> str:
    """The rubber_band asset with its resolution and section rewritten from the config; ``factors`` scale
    this strip's mass, friction and Young's modulus (:meth:`StripConfig.material_factors`)."""
    mass_f, friction_f, young_f = (float(f) for f in factors)
    # An unscaled strip writes the config's own values (x 1.0 is exact), so models without a spread
    # compile to the hashes they always had; float() writes a numpy scalar as a number.
    friction = float(strip.friction * friction_f)
    root = ET.parse(assets.require(assets.RUBBER_BAND_XML)).getroot()
    # The scene's physics options come from the scene config, not from the standalone asset.
    for option in root.findall("option"):
        root.remove(option)
    flexcomp = root.find("./worldbody/flexcomp")
    if flexcomp is None:
        raise ValueError(f"{assets.RUBBER_BAND_XML}: no <flexcomp> under <worldbody>")
    segment_m = strip.length_m / strip.segments
    flexcomp.set("count", f"{strip.segments + 1} 1 1")
    flexcomp.set("spacing", f"{segment_m!r} 1 1")
    flexcomp.set("pos", "0 0 0")  # grid points are centred on the flexcomp position
    flexcomp.set("mass", repr(float(strip.mass_kg * mass_f)))
    flexcomp.set("radius", repr(strip.collision_radius_m))
    flexcomp.set("rgba", " ".join(f"{c:g}" for c in rgba))
    # The rubber_band asset's <flexcomp> holds <edge>, <elasticity> and <contact>; as before, an asset
    # without them fails at the first .set (find's None is not checked).
    elasticity = cast(ET.Element, flexcomp.find("elasticity"))
    elasticity.set("young", repr(float(strip.rod_young_pa * young_f)))
    elasticity.set("poisson", repr(float(strip.poisson)))
    elasticity.set("damping", repr(float(strip.damping_s)))
    elasticity.set("section", strip.section)
    edge = cast(ET.Element, flexcomp.find("edge"))
    if strip.edge_solref_timeconst_s is not None:
        edge.set("solref", f"{strip.edge_solref_timeconst_s!r} 1")
    else:  # MuJoCo's default time constant, whatever the asset (which shows the default scene) says
        edge.attrib.pop("solref", None)
    contact = cast(ET.Element, flexcomp.find("contact"))
    contact.set("solref", f"{solref_timeconst_s!r} 1")
    if strip.section == "box":
        elasticity.set("sectionsize", f"{strip.width_m / 2!r} {strip.thickness_m / 2!r}")
        contact.set("condim", "3")
        contact.set("friction", repr(friction))
    else:
        elasticity.attrib.pop("sectionsize", None)
        # Circle rods roll freely on contact without rolling friction and never come to rest.
        contact.set("condim", "6")
        contact.set("friction", f"{friction!r} 0.005 {strip.circle_rolling_friction_m!r}")
    return ET.tostring(root, encoding="unicode")


def strip_rest_shape(strip: StripConfig, curl_radius_m: float | None) -> np.ndarray:
    """(segments + 1, 3) vertex positions of one strip in its rest shape, strip frame (m).

    Straight: along x, centred on the origin, z = 0. Curled: a circular arc of radius
    ``curl_radius_m`` in the x-z plane (bent about the width axis y, the weak axis), its middle at the
    origin and its ends up; consecutive vertices are exactly one segment apart (chords of the arc).
    """
    n = strip.segments
    seg = strip.length_m / n
    k = np.arange(n + 1) - n / 2
    if curl_radius_m is None:
        return np.stack([k * seg, np.zeros(n + 1), np.zeros(n + 1)], axis=1)
    phi = k * 2.0 * np.arcsin(seg / (2.0 * curl_radius_m))
    return np.stack([curl_radius_m * np.sin(phi), np.zeros(n + 1), curl_radius_m * (1.0 - np.cos(phi))], axis=1)


def compose_spec(
    config: SceneConfig,
    strip_ids: Sequence[int] | None = None,
    static_strips: Sequence[StaticStrip] = (),
) -> mujoco.MjSpec:
    """Builds the scene's MjSpec from the MJCF assets; call ``.compile()`` or use :func:`build_scene`.

    ``strip_ids`` selects which of the config's strips are simulated (default: all); each keeps its
    name and compiled pose, so its qpos means the same as in the full scene. ``static_strips`` adds
    strips frozen in place as static world geometry (see :func:`noodlesim.episode.static_strips`), for local models.
    """
    spec = mujoco.MjSpec.from_file(str(assets.require(assets.BIN_XML)))
    spec.modelname = "noodlesim"
    _set_options(spec, config)
    _size_bin(spec, config)

    world = spec.worldbody
    world.add_light(
        name="top_light",
        pos=[0, 0, 1.5],
        dir=[0, 0, -1],
        castshadow=False,
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.6, 0.6, 0.6],
        ambient=[0.25, 0.25, 0.25],
    )
    # Oblique fill light so that vertical faces (bin walls, strips on edge) are not black.
    world.add_light(
        name="fill_light",
        pos=[0.5, -0.5, 1.0],
        dir=[-0.35, 0.35, -0.87],
        castshadow=False,
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.35, 0.35, 0.35],
        specular=[0.1, 0.1, 0.1],
    )
    cam = config.camera
    # Identity orientation: MuJoCo cameras look along their -z axis, so this one looks straight down
    # with image right = world +x and image up = world +y.
    world.add_camera(name="top", pos=[0.0, 0.0, cam.height_m], fovy=cam.fovy_deg)
    world.add_camera(name="side", pos=list(cam.side_pos_m), xyaxes=list(cam.side_xyaxes), fovy=cam.side_fovy_deg)

    if config.with_gripper:
        gripper = mujoco.MjSpec.from_file(str(assets.require(assets.GRIPPER_XML)))
        frame = world.add_frame(pos=[0.0, 0.0, 0.0])
        spec.attach(gripper, frame=frame, prefix=GRIPPER_PREFIX)

    positions = compiled_strip_positions(config)
    radii = config.strip.curl_radii_m(config.strips)
    # one draw for every strip, frozen ones included (a strip's factors do not depend on the count drawn)
    factors = config.strip.material_factors(max([config.strips, *(s.index + 1 for s in static_strips)]))
    ids = range(config.strips) if strip_ids is None else strip_ids
    for i in ids:
        pos = positions[i]
        rgba = STRIP_COLOURS[i % len(STRIP_COLOURS)]
        mjcf = strip_mjcf(config.strip, config.physics.contact_solref_timeconst_s, rgba, factors[i])
        child = mujoco.MjSpec.from_string(mjcf)
        if radii is not None:
            # A rod's rest curvature is its curvature in qpos0: compile the vertices on the arc.
            for k, vertex in enumerate(strip_rest_shape(config.strip, radii[i])):
                child.body(f"band_{k}").pos = vertex
        frame = world.add_frame(pos=list(pos))
        spec.attach(child, frame=frame, prefix=strip_prefix(i))

    for static in static_strips:
        _add_static_strip(spec, config, static, float(factors[static.index, 1]))

    # Static strips near moving rods add many flex-geom candidate pairs to the narrow phase: budget
    # them like moving strips.
    spec.memory = 16_000_000 + (len(ids) + len(static_strips)) * config.physics.memory_bytes_per_strip
    return spec


@dataclass(frozen=True)
class StaticStrip:
    """A strip frozen where it lies: one oriented box (or capsule) per segment, world frame."""

    index: int
    centres: np.ndarray  # (segments, 3) segment midpoints (m)
    frames: np.ndarray  # (segments, 3, 3) columns: tangent, width direction, thickness direction
    lengths: np.ndarray  # (segments,) segment lengths (m)


def _add_static_strip(spec: mujoco.MjSpec, config: SceneConfig, static: StaticStrip, friction_factor: float) -> None:
    """``friction_factor``: the frozen strip's own (StripConfig.material_factors), as when it moved."""
    strip = config.strip
    rgba = STRIP_COLOURS[static.index % len(STRIP_COLOURS)]
    friction = [
        strip.friction * friction_factor,
        0.005,
        strip.circle_rolling_friction_m if strip.section == "circle" else 0.0001,
    ]
    common = dict(
        contype=1,
        conaffinity=3,
        friction=friction,
        rgba=rgba,
        condim=6 if strip.section == "circle" else 3,
        solref=[config.physics.contact_solref_timeconst_s, 1.0],
    )
    for k, (centre, frame, length) in enumerate(zip(static.centres, static.frames, static.lengths)):
        name = f"{strip_prefix(static.index)}static_{k}"
        if strip.section == "box":
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, np.ascontiguousarray(frame).reshape(-1))
            size = [length / 2, strip.width_m / 2, strip.thickness_m / 2]
            spec.worldbody.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=size, pos=centre, quat=quat, **common
            )
        else:
            # A capsule's axis is its z axis, not the frame's tangent column: place it by its end points.
            half = 0.5 * length * np.asarray(frame)[:, 0]
            spec.worldbody.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                size=[strip.circle_radius_m, 0, 0],
                fromto=np.concatenate([centre - half, centre + half]),
                **common,
            )


def compiled_strip_positions(config: SceneConfig) -> np.ndarray:
    """(strips, 3) frame origins of the strips in the compiled pose (qpos = 0).

    Rows of parallel strips along x, stacked in 4 mm layers from the floor (curled strips: 4 mm plus
    the tallest arc's rise): no two overlap, so the compiled model is a valid state (the rest
    curvature is taken from this pose, see :func:`strip_rest_shape`).
    """
    strip = config.strip
    radii = strip.curl_radii_m(config.strips)
    layer_m = (
        0.004
        if radii is None
        else 0.004 + max((float(strip_rest_shape(strip, r)[:, 2].max()) for r in radii), default=0.0)
    )
    pitch = strip.width_m + 0.004
    per_row = max(1, int((config.bin.inner_width_m - strip.width_m) // pitch) + 1)
    i = np.arange(config.strips)
    y0 = -(per_row - 1) * pitch / 2
    return np.stack(
        [np.zeros(config.strips), y0 + (i % per_row) * pitch, 0.002 + strip.thickness_m / 2 + (i // per_row) * layer_m],
        axis=1,
    )


def _set_options(spec: mujoco.MjSpec, config: SceneConfig) -> None:
    phys = config.physics
    spec.option.timestep = phys.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
    spec.option.solver = SOLVERS[phys.solver]
    spec.option.tolerance = phys.tolerance
    spec.option.iterations = phys.iterations
    spec.option.cone = CONES[phys.cone]
    spec.option.impratio = phys.impratio
    cam = config.camera
    spec.visual.global_.offwidth = max(cam.width_px, 640)
    spec.visual.global_.offheight = max(cam.height_px, 480)
    # Fast CPU rendering: no MSAA, small shadow map (lights cast no shadows anyway).
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 0
    spec.visual.headlight.active = 0
    spec.stat.center = [0.0, 0.0, 0.05]
    spec.stat.extent = 0.6


def _size_bin(spec: mujoco.MjSpec, config: SceneConfig) -> None:
    b = config.bin
    hx, hy, t, h = b.inner_length_m / 2, b.inner_width_m / 2, b.wall_thickness_m, b.wall_height_m
    geoms = {
        "bin_floor": ([hx + t, hy + t, t / 2], [0, 0, -t / 2]),
        "bin_wall_px": ([t / 2, hy + t, h / 2], [hx + t / 2, 0, h / 2]),
        "bin_wall_nx": ([t / 2, hy + t, h / 2], [-hx - t / 2, 0, h / 2]),
        "bin_wall_py": ([hx, t / 2, h / 2], [0, hy + t / 2, h / 2]),
        "bin_wall_ny": ([hx, t / 2, h / 2], [0, -hy - t / 2, h / 2]),
    }
    for name, (size, pos) in geoms.items():
        geom = spec.geom(name)
        if geom is None:
            raise ValueError(f"{assets.BIN_XML}: geom {name!r} is missing")
        geom.size = size
        geom.pos = pos
    # Drop guards: invisible walls from the wall tops up to the gripper's parking height. They collide
    # with nothing (contype = conaffinity = 0) except while the pile step drops strips (see
    # noodlesim.pile), so no strip can land on a wall top or outside the bin.
    guard_h = (GRIPPER_HOME_Z_M - 0.02 - h) / 2
    bin_body = spec.body("bin")
    for name, (size, pos) in geoms.items():
        if name == "bin_floor":
            continue
        bin_body.add_geom(
            name=name.replace("bin_wall", "drop_guard"),
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[size[0], size[1], guard_h],
            pos=[pos[0], pos[1], h + guard_h],
            contype=0,
            conaffinity=0,
            group=5,
            rgba=[0, 0, 0, 0],
        )


@dataclass
class Scene:
    """A compiled scene and the indices that address its strips and gripper."""

    config: SceneConfig
    model: mujoco.MjModel
    # Indices (into the config's strips) of the simulated strips, in flex order; None = all of them.
    strip_ids: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.strip_ids is None:
            self.strip_ids = np.arange(self.config.strips)
        self.strip_ids = np.asarray(self.strip_ids, dtype=np.int64)
        if len(self.strip_ids) != self.model.nflex:
            raise ValueError(f"strip_ids: {len(self.strip_ids)} ids for {self.model.nflex} flexes")
        self.flex_collision_masks  # noqa: B018  (cached now, while no strip is parked)

    @cached_property
    def strip_vertex_body_ids(self) -> np.ndarray:
        """(strips, segments + 1) body ids of each strip's vertices, in order along the strip."""
        m = self.model
        assert self.strip_ids is not None  # set by __post_init__
        ids = [m.flex_vertbodyid[m.flex_vertadr[f] : m.flex_vertadr[f] + m.flex_vertnum[f]] for f in range(m.nflex)]
        return np.array(ids, dtype=np.int64).reshape(len(self.strip_ids), self.config.strip.segments + 1)

    @cached_property
    def strip_vertex_qpos_adr(self) -> np.ndarray:
        """(strips, segments + 1) qpos address of each vertex's x slide (y and z follow)."""
        m = self.model
        return m.jnt_qposadr[m.body_jntadr[self.strip_vertex_body_ids]]

    @cached_property
    def strip_vertex_dof_adr(self) -> np.ndarray:
        """(strips, segments + 1) dof address of each vertex's x slide (y and z follow)."""
        return self.model.body_dofadr[self.strip_vertex_body_ids]

    @cached_property
    def strip_twist_qpos_adr(self) -> np.ndarray:
        """(strips, segments) qpos address of each edge's twist hinge (``band_twist_{e}``, last ``band_twist``)."""
        m = self.model
        n = self.config.strip.segments
        assert self.strip_ids is not None  # set by __post_init__
        out = np.empty((len(self.strip_ids), n), dtype=np.int64)
        for row, strip in enumerate(self.strip_ids):
            prefix = f"{strip_prefix(int(strip))}band_twist"
            for e in range(n):
                out[row, e] = m.jnt_qposadr[m.joint(f"{prefix}_{e}" if e < n - 1 else prefix).id]
        return out

    @cached_property
    def vertex_dofs(self) -> np.ndarray:
        """Flat array of all strip-vertex translational dofs."""
        adr = self.strip_vertex_dof_adr.reshape(-1)
        return (adr[:, None] + np.arange(3)).reshape(-1)

    @cached_property
    def vertex_mass_kg(self) -> np.ndarray:
        """(strips, segments + 1) mass of each vertex body (kg)."""
        return self.model.body_mass[self.strip_vertex_body_ids]

    @cached_property
    def strip_mass_kg(self) -> np.ndarray:
        """(strips,) mass of each strip (kg), summed over its vertex bodies."""
        return self.vertex_mass_kg.sum(axis=1)

    @cached_property
    def vertex_qpos0(self) -> np.ndarray:
        """(strips, segments + 1, 3) world position of each vertex at qpos = 0 (the compiled pose)."""
        return self.model.body_pos[self.strip_vertex_body_ids].copy()

    def vertex_positions(self, data: mujoco.MjData) -> np.ndarray:
        """(strips, segments + 1, 3) world positions of the strip vertices (m)."""
        return data.xpos[self.strip_vertex_body_ids].copy()

    def vertex_velocities(self, data: mujoco.MjData) -> np.ndarray:
        """(strips, segments + 1, 3) world velocities of the strip vertices (m/s)."""
        adr = self.strip_vertex_dof_adr
        return data.qvel[adr[..., None] + np.arange(3)]

    def set_vertex_positions(self, data: mujoco.MjData, positions: np.ndarray) -> None:
        """Places every strip vertex at ``positions`` (strips, segments + 1, 3) in the world frame."""
        self.set_strip_positions(data, np.arange(len(self.vertex_qpos0)), positions)

    def set_strip_positions(self, data: mujoco.MjData, rows: np.ndarray, positions: np.ndarray) -> None:
        """Places the vertices of strip rows ``rows`` at ``positions`` (len(rows), segments + 1, 3), world (m)."""
        rows = np.asarray(rows, dtype=np.int64)
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (len(rows),) + self.vertex_qpos0.shape[1:]:
            raise ValueError(
                f"positions: expected shape {(len(rows),) + self.vertex_qpos0.shape[1:]}, got {positions.shape}"
            )
        adr = self.strip_vertex_qpos_adr[rows]
        data.qpos[adr[..., None] + np.arange(3)] = positions - self.vertex_qpos0[rows]

    def set_strip_twist(self, data: mujoco.MjData, rows: np.ndarray, twist_rad: np.ndarray) -> None:
        """Sets every edge twist hinge of strip row ``rows[i]`` to ``twist_rad[i]`` (rad), and clears those
        rods' reference frames (their share of ``mjData.plastic``) so that MuJoCo rebuilds them from each
        rod's first edge.

        Moving a curved rod rigidly through vertex qpos alone leaves its material frame behind (the
        frame is parallel-transported from qpos0, not rotated with the rod): this twist, from
        :func:`rigid_twist_rad`, puts it back so the moved rod is at rest.
        """
        rows = np.asarray(rows, dtype=np.int64)
        twist_rad = np.asarray(twist_rad, dtype=np.float64)
        if twist_rad.shape != rows.shape:
            raise ValueError(f"twist_rad: expected shape {rows.shape}, got {twist_rad.shape}")
        data.qpos[self.strip_twist_qpos_adr[rows]] = twist_rad[:, None]
        n = self.config.strip.segments
        for row in rows:
            adr = self.model.flex_plasticadr[row]
            data.plastic[adr : adr + 6 * n + n - 1] = 0.0

    def set_strips_parked(self, data: mujoco.MjData, rows: np.ndarray, parked: bool) -> None:
        """Parks strip rows (no contacts, and gravity held off their vertices, so a parked strip at rest
        stays where it is) or brings them back. Contacts are switched in the model (the pile step parks
        the strips it pours in later and un-parks them all; :meth:`reset_strip_contacts`), gravity in
        ``data``: each vertex body gets its weight back as an upward ``xfrc_applied``, which a snapshot
        keeps with the state. (``body_gravcomp`` set after compiling does nothing here: MuJoCo skips
        gravity compensation in a model compiled without a compensated body, ``ngravcomp`` 0.)"""
        m = self.model
        rows = np.asarray(rows, dtype=np.int64)
        contype, conaffinity = self.flex_collision_masks  # as compiled (read before any strip is parked)
        m.flex_contype[rows] = 0 if parked else contype[rows]
        m.flex_conaffinity[rows] = 0 if parked else conaffinity[rows]
        ids = self.strip_vertex_body_ids[rows].reshape(-1)
        data.xfrc_applied[ids] = 0.0
        if parked:
            data.xfrc_applied[ids, :3] = -m.body_mass[ids, None] * m.opt.gravity

    def reset_strip_contacts(self) -> None:
        """Every strip's contacts as compiled: the model's side of un-parking all strips (a data made
        later from a snapshot of an un-parked pile has no parking force)."""
        contype, conaffinity = self.flex_collision_masks
        self.model.flex_contype[:] = contype
        self.model.flex_conaffinity[:] = conaffinity

    @cached_property
    def flex_collision_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """(contype, conaffinity) of every strip's flex as compiled."""
        return self.model.flex_contype.copy(), self.model.flex_conaffinity.copy()

    def kinetic_energy_j(self, data: mujoco.MjData, rows: np.ndarray | None = None) -> float:
        """Translational kinetic energy of the vertices of strip ``rows`` (J); None: every strip."""
        v = self.vertex_velocities(data)
        if rows is None:
            return float(0.5 * np.sum(self.vertex_mass_kg[..., None] * v * v))
        return float(0.5 * np.sum(self.vertex_mass_kg[rows, :, None] * v[rows] * v[rows]))

    def gripper_home(self, data: mujoco.MjData) -> None:
        """Puts the gripper at its parking pose (above the camera's field of interest) and holds it."""
        if not self.config.with_gripper:
            return
        m = self.model
        p = GRIPPER_PREFIX
        targets = {f"{p}stage_x": 0.0, f"{p}stage_y": 0.0, f"{p}stage_z": GRIPPER_HOME_Z_M}
        for name, value in targets.items():
            data.qpos[m.jnt_qposadr[m.joint(name).id]] = value
            data.ctrl[m.actuator(name).id] = value
        radius_m = GRIPPER_HOME_WIDTH_MM / 2000.0
        for k in range(6):
            data.qpos[m.jnt_qposadr[m.joint(f"{p}finger_{k}").id]] = radius_m
        data.ctrl[m.actuator(f"{p}width").id] = GRIPPER_HOME_WIDTH_MM

    @cached_property
    def gripper_geom_ids(self) -> np.ndarray:
        """Ids of the gripper's geoms (those of bodies named under :data:`GRIPPER_PREFIX`); empty
        without a gripper."""
        m = self.model
        bodies = [b for b in range(m.nbody) if m.body(b).name.startswith(GRIPPER_PREFIX)]
        return np.flatnonzero(np.isin(m.geom_bodyid, bodies)).astype(np.int64)

    @cached_property
    def drop_guard_geom_ids(self) -> np.ndarray:
        """Ids of the four invisible drop guards above the bin walls (px, nx, py, ny), which collide only while
        :func:`noodlesim.pile.settle` drops the strips."""
        m = self.model
        return np.array([m.geom(f"drop_guard_{side}").id for side in ("px", "nx", "py", "ny")])

    @cached_property
    def model_hash(self) -> str:
        """SHA-256 of the compiled model (MJB bytes) when first asked (cached): identical configs give
        identical hashes; a change to the model after that is not seen."""
        return model_hash(self.model)


def rigid_twist_rad(rest_first_edge: np.ndarray, rotation: np.ndarray) -> float:
    """Twist (rad) that keeps a rod's material frame attached when the rod is rotated by ``rotation``.

    MuJoCo rebuilds a free rod's reference frame by transporting its first edge's qpos0 frame along
    the minimal rotation onto the edge's current tangent; the rigid rotation and that minimal rotation
    differ by a turn about the new tangent, returned here (see :meth:`Scene.set_strip_twist`).
    """
    t0 = np.asarray(rest_first_edge, dtype=np.float64)
    t0 = t0 / np.linalg.norm(t0)
    t1 = rotation @ t0
    # any unit vector normal to t0 gives the same angle
    u0 = np.cross(t0, [0.0, 0.0, 1.0] if abs(t0[2]) < 0.9 else [1.0, 0.0, 0.0])
    u0 /= np.linalg.norm(u0)
    axis = np.cross(t0, t1)
    sin_a, cos_a = np.linalg.norm(axis), float(t0 @ t1)
    if sin_a < 1e-12:
        if cos_a > 0:
            transported = u0
        else:  # opposite tangents: any half turn normal to t0 is minimal; MuJoCo's choice is not pinned
            transported = -u0
    else:
        axis = axis / sin_a
        angle = math.atan2(sin_a, cos_a)
        transported = (
            u0 * math.cos(angle) + np.cross(axis, u0) * math.sin(angle) + axis * (axis @ u0) * (1.0 - math.cos(angle))
        )
    wanted = rotation @ u0
    return float(math.atan2(np.cross(transported, wanted) @ t1, transported @ wanted))


def model_hash(model: mujoco.MjModel) -> str:
    """Hex SHA-256 of ``model``'s MJB bytes (``mj_saveModel``) as the model is now."""
    buffer = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buffer)
    return hashlib.sha256(buffer.tobytes()).hexdigest()


def build_scene(config: SceneConfig | None = None) -> Scene:
    """Composes and compiles a scene (about 1 ms per strip); without a config, the default scene
    (``DEFAULT_SCENE``, the CLI's default: not ``SceneConfig()``, which holds scene 0.2's strip)."""
    config = config if config is not None else scene_preset(DEFAULT_SCENE)
    model = compose_spec(config).compile()
    return Scene(config=config, model=model)


def new_data(scene: Scene) -> mujoco.MjData:
    """A fresh MjData with the gripper parked at home and kinematics computed."""
    data = mujoco.MjData(scene.model)
    scene.gripper_home(data)
    mujoco.mj_forward(scene.model, data)
    return data
