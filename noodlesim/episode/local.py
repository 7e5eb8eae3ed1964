"""The ``local`` fidelity's sub-model: only the strips a grasp can move are simulated; the others are
frozen in place as static geometry of the same shape (oriented boxes per segment from the rods'
material frames), so the pile under and around the grasp keeps its support.

Masks are boolean over the full scene's strip rows (``Scene.strip_ids`` order); positions are world
metres.
"""

from __future__ import annotations

from noodlesim.action import FINGER_THICKNESS_M, Action
from noodlesim.scene import Scene, StaticStrip, compose_spec

import mujoco
import numpy as np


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
