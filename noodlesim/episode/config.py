"""The episode's options (:class:`EpisodeConfig`) and its outcome (:class:`EpisodeResult`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from noodlesim.action import Action, ActionSpace
from noodlesim.config import Fidelity, LiftedLabel, check_choice, check_range, literal_values
from noodlesim.rendering import RgbdFrame

import numpy as np

FIDELITIES = literal_values(Fidelity)  # ("full", "local")


@dataclass(frozen=True)
class EpisodeConfig:
    """How a grasp episode runs (:mod:`noodlesim.episode`): the allowed actions, the fidelity ("full" or
    "local"), the grasp's motion and timing (m, m/s, s; widths in mm), the solver settings while it runs,
    the depth-image surface estimate and the label rule. Ranges are checked on construction."""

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
    # The body-mass label: the clear strips the gripper carries, or every clear strip ("clear": the
    # rule of configs stored before this field, see noodlesim.episode.labels and upgrade_episode).
    lifted_label: LiftedLabel = "carried"

    def __post_init__(self) -> None:
        check_choice("episode.fidelity", self.fidelity, Fidelity)
        check_range("episode.local_margin_m", self.local_margin_m, 0.0, 1.0)
        check_range("episode.local_below_m", self.local_below_m, 0.0, 1.0)
        check_range("episode.approach_clearance_m", self.approach_clearance_m, 0.0, 0.1)
        check_range("episode.descend_speed_m_s", self.descend_speed_m_s, 0.005, 2.0)
        check_range("episode.close_time_s", self.close_time_s, 0.01, 5.0)
        check_range("episode.close_width_mm", self.close_width_mm, 20.0, 92.0)
        check_range("episode.lift_speed_m_s", self.lift_speed_m_s, 0.005, 2.0)
        check_range("episode.lift_clearance_m", self.lift_clearance_m, 0.0, 0.2)
        check_range("episode.hold_time_s", self.hold_time_s, 0.01, 5.0)
        check_range("episode.measure_time_s", self.measure_time_s, 0.004, self.hold_time_s)
        check_range("episode.surface_radius_m", self.surface_radius_m, 0.002, 0.1)
        check_range("episode.surface_quantile", self.surface_quantile, 0.0, 1.0)
        check_range("episode.clear_margin_m", self.clear_margin_m, 0.0, 0.1)
        check_choice("episode.lifted_label", self.lifted_label, LiftedLabel)
        if self.solver_tolerance is not None:
            check_range("episode.solver_tolerance", self.solver_tolerance, 1e-12, 1e-1)
        if self.timestep_s is not None:
            check_range("episode.timestep_s", self.timestep_s, 1e-4, 0.01)

    def to_dict(self) -> dict:
        """The fields by name, ``action_space`` as a nested dict (JSON-ready)."""
        return asdict(self)


def upgrade_episode(d: dict) -> dict:
    """A stored EpisodeConfig dict as it ran: one written before ``lifted_label`` counted every clear
    strip ("clear")."""
    return {"lifted_label": "clear", **d}


@dataclass
class EpisodeResult:
    """The outcome of one grasp (:meth:`noodlesim.episode.Episode.run`): both labels in grams (NaN where
    MuJoCo failed), the strip counts, the heights the plan used (world z, m), the flags and the timings
    (simulated and wall seconds). ``frame`` (the top view before the grasp) and ``crop`` (the
    (crop_px, crop_px, 4) float32 RGB-D crop at the grasp centre) are None when images were not kept."""

    action: Action
    fidelity: str
    lifted_mass_g: float  # (a) body mass of the strips held clear of the pile (lifted_label's rule)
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
        """Whether the episode is untrustworthy: unstable, or any warning (MuJoCo's, a FatalError, an
        implausible load)."""
        return self.unstable or bool(self.warnings)

    def labels(self) -> dict:
        """The scalar outcome (no images), JSON-friendly."""
        out = {k: v for k, v in asdict(self).items() if k not in ("frame", "crop", "action")}
        out["action"] = self.action.to_dict()
        return out
