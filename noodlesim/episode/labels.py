"""The episode's two lifted-mass labels from the state at the end of the hold, and its flags.

a. body mass: a strip is **clear** when its lowest vertex is more than ``clear_margin_m`` above the
   pile top (the highest strip vertex in the snapshot, before the grasp); it **dangles** when it is not
   clear but its highest vertex is. ``lifted_mass_g`` is the mass of the clear strips that the gripper
   **carries** (``lifted_label="carried"``, :func:`gripper_carried`: it touches the gripper, or a
   carried strip): grasps drag strips onto the bin's rim, 2 cm above a full pile, and strips slip out
   of the fingers during the hold; these are clear of the pile but never reach a scale.
   ``lifted_label="clear"`` counts every clear strip: the label of datasets and benchmarks made before
   the rule, one strip too heavy in 9-15% of the 20k dataset's first grasps
   (docs/results/2026-12-17-label-rules.md).
b. load: the z-stage servo force (N) averaged over the measuring window, divided by g, minus the mass
   the z servo carries when empty (z carriage, palm and fingers): what a scale on the lifting axis reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from noodlesim.config import LiftedLabel
from noodlesim.pile import mujoco_warnings
from noodlesim.scene import Scene

import mujoco
import numpy as np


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


def gripper_carried(scene: Scene, data: mujoco.MjData, rows) -> np.ndarray:
    """Those of strip ``rows`` (flex order) that the gripper carries in ``data``: they touch one of its
    geoms, or touch a strip that does through a chain of contacts between such rows and strips touching
    the gripper; sorted. Contacts are detected afresh at ``data``'s positions, on a copy (``data`` is not
    changed; its own contacts may be a step old, or absent in a state set from outside)."""
    rows = np.asarray(rows, dtype=np.int64)
    if not rows.size or not scene.gripper_geom_ids.size:
        return rows[:0]
    wanted = {int(r) for r in rows}
    m = scene.model
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, data)
    mujoco.mj_fwdPosition(m, d)
    flex = np.asarray(d.contact.flex[: d.ncon], dtype=np.int64).reshape(-1, 2)
    geom = np.asarray(d.contact.geom[: d.ncon], dtype=np.int64).reshape(-1, 2)
    on_gripper = np.isin(geom, scene.gripper_geom_ids)
    touching = {int(f) for f in flex[:, 0][on_gripper[:, 1] & (flex[:, 0] >= 0)]}
    touching |= {int(f) for f in flex[:, 1][on_gripper[:, 0] & (flex[:, 1] >= 0)]}
    nodes = wanted | touching
    linked: dict[int, set[int]] = {}
    for a, b in flex[(flex[:, 0] >= 0) & (flex[:, 1] >= 0)].tolist():
        if a in nodes and b in nodes:
            linked.setdefault(a, set()).add(b)
            linked.setdefault(b, set()).add(a)
    seen, frontier = set(touching), list(touching)
    while frontier:
        for nxt in linked.get(frontier.pop(), ()):
            if nxt not in seen:
                seen.add(nxt)
                frontier.append(nxt)
    return np.array(sorted(seen & wanted), dtype=np.int64)


def scale_reading_g(force_samples_n, gravity_m_s2: float, gripper_mass_kg: float) -> float:
    """What a scale on the lifting axis reads (g): the mean z-stage servo force (N) over a window, as a
    mass, minus the mass the z servo carries when empty (NaN for no samples)."""
    if not len(force_samples_n):
        return math.nan
    return 1e3 * (float(np.mean(force_samples_n)) / gravity_m_s2 - gripper_mass_kg)


@dataclass(frozen=True)
class GraspLabels:
    """Both labels (g; NaN when the simulation failed) and the flags of one grasp."""

    lifted_mass_g: float
    load_mass_g: float
    n_clear: int
    n_dangling: int
    dangling_mass_g: float
    warnings: dict
    unstable: bool


def grasp_labels(
    scene: Scene,
    data: mujoco.MjData,
    force_samples_n: list[float],
    unstable: bool,
    fatal: str | None,
    pile_top_z_m: float,
    clear_margin_m: float,
    gripper_mass_kg: float,
    pile_mass_g: float,
    lifted_label: LiftedLabel = "carried",
) -> GraspLabels:
    """The labels from ``data`` (the state of ``scene``'s model at the end of the hold) and the z-stage
    forces (N) sampled over the measuring window.

    ``unstable``: the stepper saw a non-finite state; ``fatal``: MuJoCo's FatalError text, or None.
    ``pile_mass_g`` is the whole pile's strip mass: a load outside [-5 g, pile + 5 g] flags the grasp
    (``implausible_load_g``). Warnings are MuJoCo's (:func:`noodlesim.pile.mujoco_warnings`) plus
    ``FatalError``. ``lifted_label`` is the rule of the body-mass label ("carried" or "clear", see the
    module docstring).
    """
    m = scene.model
    assert scene.strip_ids is not None  # set by Scene.__post_init__
    g = abs(m.opt.gravity[2])
    clear, dangling = classify_strips(scene.vertex_positions(data), pile_top_z_m, clear_margin_m)
    if lifted_label == "carried" and fatal is None and clear.any():
        carried = np.zeros_like(clear)
        carried[gripper_carried(scene, data, np.flatnonzero(clear))] = True
        clear = carried
    mass = scene.strip_mass_kg
    warnings = mujoco_warnings(data)
    if fatal is not None:
        warnings["FatalError"] = fatal
    unstable = unstable or bool(np.abs(data.qvel).max(initial=0.0) > 1e3)
    load_g = scale_reading_g(force_samples_n, g, gripper_mass_kg)
    if fatal is None and not -5.0 <= load_g <= pile_mass_g + 5.0:
        # More than the whole pile weighs (or a push): the simulation went wrong somewhere.
        warnings["implausible_load_g"] = round(float(load_g), 1)
        unstable = True
    if fatal is not None:
        clear = dangling = np.zeros(len(scene.strip_ids), dtype=bool)
    return GraspLabels(
        lifted_mass_g=math.nan if fatal is not None else float(1e3 * mass[clear].sum()),
        load_mass_g=math.nan if fatal is not None else float(load_g),
        n_clear=int(clear.sum()),
        n_dangling=int(dangling.sum()),
        dangling_mass_g=float(1e3 * mass[dangling].sum()),
        warnings=warnings,
        unstable=unstable,
    )
