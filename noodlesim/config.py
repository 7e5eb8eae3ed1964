"""Frozen, typed configuration of a noodlesim scene and of the pile step.

Every value carries its unit in its name (SI unless the name says otherwise). Construction validates
each field and raises :class:`ConfigError` naming the field and its allowed range, so a bad value
never reaches MuJoCo. ``to_dict``/``from_dict`` give the resolved values that are saved with every
output (snapshots, renders).
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    import numpy as np


class ConfigError(ValueError):
    """A configuration value is out of range or of the wrong type.

    ``field`` is the config field, dotted as the checking config names it ("strip.young_pa",
    "generation.samples", "episode.fidelity"); ``problem`` what is wrong with its value; ``allowed``
    what it may be ("an integer in [2, 40]", "one of box, circle"), None where no single range says it.
    ``str(error)`` is "field: problem". A command line maps ``field`` to its option; a library never
    names options.
    """

    def __init__(self, field: str, problem: str, allowed: str | None = None) -> None:
        super().__init__(f"{field}: {problem}")
        self.field, self.problem, self.allowed = field, problem, allowed

    def __reduce__(self) -> tuple[Any, ...]:  # pickled across process pools: rebuild from the three parts
        return type(self), (self.field, self.problem, self.allowed)


def literal_values(choices: Any) -> tuple[str, ...]:
    """The values of a ``Literal[...]`` type (through ``X | None``), or of a sequence of strings."""
    if typing.get_origin(choices) is typing.Literal:
        return tuple(typing.get_args(choices))
    if typing.get_origin(choices) in (typing.Union, types.UnionType):
        return tuple(v for arg in typing.get_args(choices) if arg is not type(None) for v in literal_values(arg))
    return tuple(choices)


def check_range(name: str, value: Any, lo: float, hi: float, *, integer: bool = False) -> None:
    """Raises ConfigError naming field ``name`` unless ``value`` is a (finite) number, or an integer if
    ``integer``, in [lo, hi]. bool is not a number here."""
    kind = "an integer" if integer else "a number"
    allowed = f"{kind} in [{lo}, {hi}]"
    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type or (not integer and not math.isfinite(value)):
        raise ConfigError(name, f"must be {allowed}, got {value!r}", allowed)
    if not lo <= value <= hi:
        raise ConfigError(name, f"must be {allowed}, got {value!r}", allowed)


def check_divides(name: str, value: int, of_name: str, of_value: int) -> None:
    """Raises ConfigError naming field ``name`` unless ``value`` divides ``of_value`` (the field
    ``of_name``): a patch size its image, a head count its model width. Check both ranges first."""
    if of_value % value:
        raise ConfigError(name, f"must divide {of_name} {of_value}, got {value}")


def check_choice(name: str, value: Any, choices: Any) -> None:
    """Raises ConfigError naming field ``name`` unless ``value`` is one of ``choices``: a ``Literal``
    type (the field's annotation, so a choice is written once) or a sequence of strings."""
    values = literal_values(choices)
    if value not in values:
        allowed = f"one of {', '.join(values)}"
        raise ConfigError(name, f"must be {allowed}, got {value!r}", allowed)


# Choices of the configs here and in noodlesim.episode: validation (check_choice) and the command lines
# read the allowed values from these Literal types, so each is written once.
Section = Literal["box", "circle"]
Solver = Literal["CG", "Newton"]
FrictionCone = Literal["pyramidal", "elliptic"]
# Episode fidelity (noodlesim.episode): the whole pile simulated, or only the strips a grasp can move.
Fidelity = Literal["full", "local"]
# Which clear strips make the body-mass label: all of them, or those the gripper carries (see
# noodlesim.episode.labels).
LiftedLabel = Literal["clear", "carried"]
ScenePresetName = Literal["0.2", "0.3", "drape", "drape-curl", "thin-band"]
SECTIONS = literal_values(Section)
SOLVERS = literal_values(Solver)


# The StripConfig fields that change a strip's material but not its shape or the model's sizes: a
# pile's state carries over between scenes that differ only in these (noodlesim.snapshot.with_materials).
MATERIAL_FIELDS = (
    "density_kg_m3",
    "young_pa",
    "poisson",
    "damping_s",
    "friction",
    "mass_spread",
    "friction_spread",
    "young_spread",
    "material_seed",
)


@dataclass(frozen=True)
class StripConfig:
    """One rubber strip (paper: 8 mm x 100 mm rubber bands). See assets/rubber_bands/README.md."""

    segments: int = 6
    section: Section = "box"
    length_m: float = 0.100
    width_m: float = 0.008
    # 3 mm: a thick cut band / udon-like noodle (2.76 g); see assets/rubber_bands/README.md for why
    thickness_m: float = 0.003
    density_kg_m3: float = 1150.0
    young_pa: float = 3.0e6
    poisson: float = 0.45
    damping_s: float = 0.01
    friction: float = 0.8
    # Circle-section rods roll without rolling friction (condim 6); units of length (m).
    circle_rolling_friction_m: float = 0.002
    # Rest curl of a band cut from a loop: the strip's rest shape is an arc of this radius bent about
    # its width axis (flat side on the arc). None: straight. Each strip's radius is drawn once per
    # scene (from ``curl_seed``, so one compiled model serves every pile) uniformly within
    # +/- ``curl_spread`` (relative) of the nominal radius.
    curl_radius_m: float | None = None
    curl_spread: float = 0.0
    curl_seed: int = 0
    # Cut strips differ from one another. Each strip's mass, friction coefficient and Young's modulus is
    # the nominal value times a factor drawn once per scene (from ``material_seed``, so one compiled model
    # serves every pile) uniformly within +/- the spread (relative). 0: identical strips (every preset).
    # The three factors come from one draw, so a strip's friction factor does not depend on mass_spread.
    mass_spread: float = 0.0
    friction_spread: float = 0.0
    young_spread: float = 0.0
    material_seed: int = 0
    # Time constant of the edge-length equality constraints (inextensibility), s. None: MuJoCo's
    # default 0.02 s, under which a 6-segment strip hanging from one end stretches 3.5% under its own
    # weight (scene 0.2); 2 time steps (0.008 s) keep it at 1.0% (experiments/strip_theory.py).
    edge_solref_timeconst_s: float | None = None

    def __post_init__(self) -> None:
        check_range("strip.segments", self.segments, 2, 40, integer=True)
        check_choice("strip.section", self.section, Section)
        check_range("strip.length_m", self.length_m, 0.01, 0.5)
        check_range("strip.width_m", self.width_m, 0.001, 0.05)
        check_range("strip.thickness_m", self.thickness_m, 0.0002, 0.01)
        if self.thickness_m > self.width_m:
            raise ConfigError("strip.thickness_m", f"must be <= strip.width_m ({self.width_m}), got {self.thickness_m}")
        check_range("strip.density_kg_m3", self.density_kg_m3, 100.0, 5000.0)
        check_range("strip.young_pa", self.young_pa, 1e4, 1e9)
        check_range("strip.poisson", self.poisson, 0.0, 0.499)
        check_range("strip.damping_s", self.damping_s, 0.0, 1.0)
        check_range("strip.friction", self.friction, 0.0, 3.0)
        check_range("strip.circle_rolling_friction_m", self.circle_rolling_friction_m, 0.0, 0.05)
        check_range("strip.curl_spread", self.curl_spread, 0.0, 0.9)
        if self.edge_solref_timeconst_s is not None:
            check_range("strip.edge_solref_timeconst_s", self.edge_solref_timeconst_s, 0.0005, 1.0)
        check_range("strip.curl_seed", self.curl_seed, 0, 2**63 - 1, integer=True)
        check_range("strip.mass_spread", self.mass_spread, 0.0, 0.5)
        check_range("strip.friction_spread", self.friction_spread, 0.0, 0.9)
        check_range("strip.young_spread", self.young_spread, 0.0, 0.9)
        check_range("strip.material_seed", self.material_seed, 0, 2**63 - 1, integer=True)
        if self.friction * (1.0 + self.friction_spread) > 3.0:  # the range strip.friction allows
            allowed = f"a number in [0.0, {3.0 / self.friction - 1.0:.3g}] with strip.friction {self.friction}"
            raise ConfigError(
                "strip.friction_spread",
                f"must be {allowed} (the stickiest strip's friction at most 3.0), got {self.friction_spread!r}",
                allowed,
            )
        if self.curl_radius_m is not None:
            # The tightest strip must stay an open arc of at most 3/4 of a turn (its ends never meet).
            lo = self.length_m / (1.5 * math.pi) / (1.0 - self.curl_spread)
            check_range("strip.curl_radius_m", self.curl_radius_m, round(lo, 6), 10.0)
            if self.section != "box":
                raise ConfigError(
                    "strip.curl_radius_m", "a rest curl needs strip.section box (a circle rod has no flat side)"
                )
        segment_m = self.length_m / self.segments
        if segment_m <= 2.0 * self.collision_radius_m:
            raise ConfigError(
                "strip.segments",
                f"segment length {segment_m * 1e3:.2f} mm must exceed twice the "
                f"collision radius ({2e3 * self.collision_radius_m:.2f} mm); use at most "
                f"{int(self.length_m / (2.0 * self.collision_radius_m)) - 1} segments",
            )

    @property
    def mass_kg(self) -> float:
        """Mass of one strip (kg): length x width x thickness x density."""
        return self.length_m * self.width_m * self.thickness_m * self.density_kg_m3

    @property
    def bending_length_m(self) -> float:
        """(E I / (weight per length))^(1/3) about the weak axis (m): the draping scale.

        A strip much longer than this drapes over an edge; a strip shorter behaves like a stick. The
        cantilever droop of a strip depends only on length / bending length (see
        assets/rubber_bands/README.md)."""
        # A circle rod's modulus is scaled to the same weak-axis E I (see rod_young_pa).
        ei = self.young_pa * self.width_m * self.thickness_m**3 / 12.0
        weight_per_m = self.density_kg_m3 * self.width_m * self.thickness_m * 9.81
        return (ei / weight_per_m) ** (1.0 / 3.0)

    def curl_radii_m(self, count: int) -> list[float] | None:
        """Rest curl radius of each of ``count`` strips (m), or None for straight strips. Seeded by
        ``curl_seed`` and the strip index only, so the same config always compiles the same model."""
        if self.curl_radius_m is None:
            return None
        from noodlesim.io import STRIP_CURL_STREAM, seed_sequence  # io imports config only for types

        import numpy as np

        rng = np.random.default_rng(seed_sequence(self.curl_seed, STRIP_CURL_STREAM))
        return [float(self.curl_radius_m * (1.0 + self.curl_spread * u)) for u in rng.uniform(-1.0, 1.0, count)]

    @property
    def varies(self) -> bool:
        """Whether strips differ in mass, friction or stiffness (any spread above 0)."""
        return bool(self.mass_spread or self.friction_spread or self.young_spread)

    def material_factors(self, count: int) -> np.ndarray:
        """(count, 3) factors on each strip's nominal mass, friction and Young's modulus (columns in that
        order); all ones when no spread is set. Seeded by ``material_seed`` and the strip index only, so the
        same config always compiles the same model, and a strip's factors do not depend on ``count``."""
        import numpy as np

        if not self.varies:
            return np.ones((count, 3))
        from noodlesim.io import STRIP_MATERIAL_STREAM, seed_sequence  # io imports config only for types

        rng = np.random.default_rng(seed_sequence(self.material_seed, STRIP_MATERIAL_STREAM))
        u = rng.uniform(-1.0, 1.0, (count, 3))
        return 1.0 + u * np.array([self.mass_spread, self.friction_spread, self.young_spread])

    @property
    def circle_radius_m(self) -> float:
        """Radius of the circle section with the strip's cross-section area (m)."""
        return math.sqrt(self.width_m * self.thickness_m / math.pi)

    @property
    def collision_radius_m(self) -> float:
        """Flex radius: the minor half-size for a box section, the area-equivalent radius for a circle."""
        return self.thickness_m / 2.0 if self.section == "box" else self.circle_radius_m

    @property
    def rod_young_pa(self) -> float:
        """Young's modulus given to the rod model (Pa).

        A box section uses the material value. A circle section of the same area is ~5x stiffer in
        bending than the flat strip's weak axis, so its modulus is scaled to match that weak-axis
        bending stiffness E*I (the mode that decides how strips drape and tangle).
        """
        if self.section == "box":
            return self.young_pa
        i_strip = self.width_m * self.thickness_m**3 / 12.0
        i_circle = math.pi * self.circle_radius_m**4 / 4.0
        return self.young_pa * i_strip / i_circle


@dataclass(frozen=True)
class BinConfig:
    """The open bin. World frame: floor top at z = 0, bin centred on the origin."""

    inner_length_m: float = 0.150  # along world x
    inner_width_m: float = 0.120  # along world y
    wall_height_m: float = 0.100  # above the floor top
    wall_thickness_m: float = 0.020  # floor slab and walls

    def __post_init__(self) -> None:
        check_range("bin.inner_length_m", self.inner_length_m, 0.05, 1.0)
        check_range("bin.inner_width_m", self.inner_width_m, 0.05, 1.0)
        check_range("bin.wall_height_m", self.wall_height_m, 0.01, 0.5)
        check_range("bin.wall_thickness_m", self.wall_thickness_m, 0.005, 0.1)


@dataclass(frozen=True)
class PhysicsConfig:
    """MuJoCo options. Rod elasticity needs the discrete integrator; PGS is unsupported with flex."""

    timestep_s: float = 0.004
    solver: Solver = "CG"
    # 1e-3 (the usual "fast" value) leaves some piles jittering at ~10 mm/s forever; 1e-4 settles them
    # at almost the same cost per step (see experiments/bench_physics.py and the README).
    tolerance: float = 1e-4
    iterations: int = 100
    # MuJoCo clamps the contact time constant to >= 2 timesteps, so 2 x 4 ms is the stiffest contact.
    contact_solref_timeconst_s: float = 0.008
    # The arena is reserved, not touched, until used: generous costs nothing; a deep grasp makes
    # ~100 contacts per strip.
    memory_bytes_per_strip: int = 4_000_000
    # MuJoCo's friction is regularised: a contact has no exact stick state, so a pile under its own
    # weight keeps creeping (about 1 mm/s at the defaults, docs/results/2026-12-24-settle-sensitivity.md).
    # Elliptic cones with impratio > 1 make the friction dimensions harder than the normal one and cut the
    # creep tenfold (impratio 10) or more; every preset keeps MuJoCo's defaults, pyramidal and 1.
    cone: FrictionCone = "pyramidal"
    impratio: float = 1.0

    def __post_init__(self) -> None:
        check_range("physics.timestep_s", self.timestep_s, 1e-4, 0.01)
        check_choice("physics.solver", self.solver, Solver)
        check_range("physics.tolerance", self.tolerance, 1e-12, 1e-1)
        check_range("physics.iterations", self.iterations, 1, 10_000, integer=True)
        check_range("physics.contact_solref_timeconst_s", self.contact_solref_timeconst_s, 2 * self.timestep_s, 0.1)
        check_range("physics.memory_bytes_per_strip", self.memory_bytes_per_strip, 100_000, 100_000_000, integer=True)
        check_choice("physics.cone", self.cone, FrictionCone)
        check_range("physics.impratio", self.impratio, 1.0, 1000.0)
        if self.cone == "pyramidal" and self.impratio != 1.0:
            raise ConfigError(
                "physics.impratio",
                f"{self.impratio} needs elliptic cones (physics.cone); MuJoCo's pyramidal cones mix normal and "
                "friction dimensions, where a large impratio is not recommended",
                "1 with pyramidal cones, [1, 1000] with elliptic",
            )


@dataclass(frozen=True)
class CameraConfig:
    """Calibrated top-down RGB-D camera on the bin axis, looking straight down (world -z)."""

    height_m: float = 0.50  # optical centre above the floor top
    width_px: int = 320
    height_px: int = 240
    fovy_deg: float = 27.0
    crop_px: int = 50  # the paper's crop size
    crop_side_m: float = 0.100  # world side of the crop at the floor plane, resampled to crop_px
    # The "side" camera that films episodes (replay --video): position (m, world) and MuJoCo xyaxes
    # (image right, image up). The default is scene 0.2's, which looks down at the bin and loses the
    # held bundle during the hold; scene 0.3 uses SIDE_CAMERA_HOLD.
    side_pos_m: tuple[float, float, float] = (0.0, -0.45, 0.30)
    side_xyaxes: tuple[float, float, float, float, float, float] = (1.0, 0.0, 0.0, 0.0, 0.55, 0.835)
    side_fovy_deg: float = 45.0

    def __post_init__(self) -> None:
        check_range("camera.height_m", self.height_m, 0.1, 3.0)
        check_range("camera.width_px", self.width_px, 16, 4096, integer=True)
        check_range("camera.height_px", self.height_px, 16, 4096, integer=True)
        check_range("camera.fovy_deg", self.fovy_deg, 1.0, 150.0)
        check_range("camera.crop_px", self.crop_px, 4, 1024, integer=True)
        check_range("camera.crop_side_m", self.crop_side_m, 0.005, 1.0)
        check_range("camera.side_fovy_deg", self.side_fovy_deg, 1.0, 150.0)
        for name, value, size in (("side_pos_m", self.side_pos_m, 3), ("side_xyaxes", self.side_xyaxes, 6)):
            if len(value) != size or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value):
                raise ConfigError(f"camera.{name}", f"must be {size} finite numbers, got {value!r}")
            # JSON gives lists; keep the config hashable and equal to its round trip
            object.__setattr__(self, name, tuple(float(v) for v in value))

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (square pixels, MuJoCo's fovy is vertical)."""
        return 0.5 * self.height_px / math.tan(math.radians(self.fovy_deg) / 2.0)


@dataclass(frozen=True)
class SceneConfig:
    """Everything needed to compose and compile one scene: bin, strips, gripper, camera, physics."""

    strips: int = 150
    strip: StripConfig = field(default_factory=StripConfig)
    bin: BinConfig = field(default_factory=BinConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    with_gripper: bool = True

    def __post_init__(self) -> None:
        check_range("strips", self.strips, 0, 2000, integer=True)
        if not isinstance(self.with_gripper, bool):
            raise ConfigError("with_gripper", f"must be true or false, got {self.with_gripper!r}", "true or false")
        if self.strip.length_m > math.hypot(self.bin.inner_length_m, self.bin.inner_width_m) - 0.01:
            raise ConfigError(
                "strip.length_m",
                f"{self.strip.length_m} m does not fit lying in the bin "
                f"({self.bin.inner_length_m} x {self.bin.inner_width_m} m)",
            )

    def to_dict(self) -> dict[str, Any]:
        """The fields by name, nested configs as dicts (:meth:`from_dict` rebuilds the config)."""
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON with sorted keys."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> SceneConfig:
        """The config of a :meth:`to_dict` mapping; unknown keys raise ConfigError naming them."""
        return from_dict(cls, values)


@dataclass(frozen=True)
class PileConfig:
    """The pile step: seeded random drop, then settle until a measured rest criterion holds."""

    seed: int = 0
    # Strips are placed in non-overlapping layers above the floor; each layer is this far above the last.
    layer_gap_m: float = 0.004
    # Out-of-plane wiggle (m) and in-plane curvature (1/m) of the initial strip shapes: tangles the pile.
    max_wiggle_m: float = 0.0015
    max_curvature_per_m: float = 15.0
    # During the drop each vertex is damped so that its terminal fall speed is this (avoids tunnelling).
    drop_speed_m_s: float = 0.25
    # Rest: RMS vertex speed below rest_speed_m_s for rest_window_s, with the model's own damping only.
    rest_speed_m_s: float = 0.005
    rest_window_s: float = 0.2
    max_settle_s: float = 20.0

    def __post_init__(self) -> None:
        check_range("seed", self.seed, 0, 2**63 - 1, integer=True)
        check_range("pile.layer_gap_m", self.layer_gap_m, 0.002, 0.05)
        check_range("pile.max_wiggle_m", self.max_wiggle_m, 0.0, 0.02)
        check_range("pile.max_curvature_per_m", self.max_curvature_per_m, 0.0, 60.0)
        check_range("pile.drop_speed_m_s", self.drop_speed_m_s, 0.01, 5.0)
        check_range("pile.rest_speed_m_s", self.rest_speed_m_s, 1e-5, 0.1)
        check_range("pile.rest_window_s", self.rest_window_s, 0.0, 5.0)
        check_range("pile.max_settle_s", self.max_settle_s, 0.01, 600.0)

    def to_dict(self) -> dict[str, Any]:
        """The fields by name (:func:`from_dict` with PileConfig rebuilds it)."""
        return dataclasses.asdict(self)


def from_dict(cls: type, values: Mapping[str, Any]) -> Any:
    """Builds a (nested) config dataclass from a mapping; unknown keys raise ConfigError naming them."""
    if not isinstance(values, Mapping):
        raise ConfigError(cls.__name__, f"expected a mapping, got {type(values).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(cls.__name__, f"unknown field(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
    kwargs = {}
    for name, value in values.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            # a type hint is a class; is_dataclass's TypeIs also admits dataclass instances
            value = from_dict(typing.cast(type, hint), value)
        kwargs[name] = value
    return cls(**kwargs)


# ------------------------------------------------------------------------------------ scene presets
# Side camera of scene 0.3: level with the held bundle (the gripper holds it ~0.1-0.2 m above the
# floor), pitched 5 degrees down, 0.55 m away: the bin, the bundle and the fingers up to the palm.
SIDE_CAMERA_HOLD: dict[str, Any] = dict(side_pos_m=(0.0, -0.55, 0.19), side_xyaxes=(1.0, 0.0, 0.0, 0.0, 0.087, 0.996))


def _preset_configs() -> dict[ScenePresetName, SceneConfig]:
    base = SceneConfig()
    camera = dataclasses.replace(base.camera, **SIDE_CAMERA_HOLD)
    straight = base.strip
    # (b) draping-matched: the 3 mm strip given the bending length of the 1.2 mm band (E t^2 held):
    # 3 MPa x (1.2 / 3)^2 = 0.48 MPa; same mass, same number of strips.
    drape = dataclasses.replace(straight, young_pa=4.8e5, edge_solref_timeconst_s=0.008)
    # (c) drape plus the rest curl of a band cut from a loop (assets/rubber_bands/README.md).
    curl = dataclasses.replace(drape, curl_radius_m=0.040, curl_spread=0.3)
    # (d) the thin real band: 8 x 1.2 mm, 1.10 g, 3 MPa, curled; as many strips as give the default
    # pile's mass (150 x 2.76 g = 414 g).
    thin = dataclasses.replace(
        straight, thickness_m=0.0012, curl_radius_m=0.040, curl_spread=0.3, edge_solref_timeconst_s=0.008
    )
    return {
        "0.2": base,
        "drape": dataclasses.replace(base, strip=drape, camera=camera),
        "drape-curl": dataclasses.replace(base, strip=curl, camera=camera),
        "thin-band": dataclasses.replace(base, strips=375, strip=thin, camera=camera),
    }


SCENE_PRESETS: dict[ScenePresetName, SceneConfig] = _preset_configs()
# Scene 0.3: the variant chosen by experiments/bench_fidelity.py (docs/results/2026-12-16-strip-fidelity.md).
SCENE_PRESETS["0.3"] = SCENE_PRESETS["drape-curl"]
assert set(SCENE_PRESETS) == set(literal_values(ScenePresetName)), "ScenePresetName lists every preset"
# The scene that the CLI, the Gymnasium env and dataset generation use unless told otherwise.
DEFAULT_SCENE: ScenePresetName = "0.3"


def scene_preset(name: str) -> SceneConfig:
    """The named scene (see ``SCENE_PRESETS``); a ConfigError names the known ones."""
    check_choice("scene", name, ScenePresetName)
    return SCENE_PRESETS[typing.cast(ScenePresetName, name)]


def preset_name(config: SceneConfig) -> str | None:
    """The preset this config equals, or None for a custom scene."""
    # versioned names ("0.3") before the variants they alias ("drape-curl")
    for name in sorted(SCENE_PRESETS, key=lambda n: not n[0].isdigit()):
        if SCENE_PRESETS[name] == config:
            return name
    return None
