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
    clear but its highest vertex is. ``lifted_mass_g`` is the mass of the clear strips the gripper
    carries (the default ``lifted_label="carried"``; ``"clear"``: of every clear strip,
    :mod:`noodlesim.episode.labels`).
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

Modules: :mod:`~noodlesim.episode.config` (EpisodeConfig, EpisodeResult), :mod:`~noodlesim.episode.plan`
(GraspPlan from the frame and the action; depth-image heights), :mod:`~noodlesim.episode.local` (the
local-fidelity sub-model), :mod:`~noodlesim.episode.labels` (the labels and flags from the end state),
:mod:`~noodlesim.episode.run` (the C MuJoCo stepper :class:`Episode`). Everything is importable from
``noodlesim.episode`` itself.
"""

from __future__ import annotations

from noodlesim.episode.config import FIDELITIES, EpisodeConfig, EpisodeResult
from noodlesim.episode.labels import GraspLabels, classify_strips, grasp_labels
from noodlesim.episode.local import active_strips, local_scene, static_strips
from noodlesim.episode.plan import GraspPlan, local_surface_z, plan_grasp
from noodlesim.episode.run import Episode, FinalState, grasp_solver_options, run_episode

__all__ = [
    "FIDELITIES",
    "Episode",
    "EpisodeConfig",
    "EpisodeResult",
    "FinalState",
    "GraspLabels",
    "GraspPlan",
    "active_strips",
    "classify_strips",
    "grasp_labels",
    "grasp_solver_options",
    "local_scene",
    "local_surface_z",
    "plan_grasp",
    "run_episode",
    "static_strips",
]
