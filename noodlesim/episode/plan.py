"""The grasp as commanded (:class:`GraspPlan`), from the top-down RGB-D frame and the action.

Heights are world z in metres, read from the frame's depth image (:func:`local_surface_z`); the plan
gives the z-stage and width servo targets of every simulated step of the four phases (descend, close,
lift, hold) and which steps sample the z-stage force for the load label.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from noodlesim.action import FINGER_THICKNESS_M, Action
from noodlesim.config import SceneConfig
from noodlesim.episode.config import EpisodeConfig
from noodlesim.rendering import RgbdFrame, crop_rgbd

import numpy as np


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
        """Simulated steps over all phases."""
        return len(self.ctrl_z_m)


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
    """World z (H, W) and (x, y) (H, W, 2) of every pixel's surface point, for the downward-looking camera."""
    cam = frame.camera
    h, w = frame.depth_m.shape
    k = cam.intrinsics
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    d = frame.depth_m.astype(np.float64)
    pc = np.stack([(u - k[0, 2]) * d / k[0, 0], (v - k[1, 2]) * d / k[1, 1], d], axis=-1)
    pw = pc @ cam.world_from_camera[:3, :3].T + cam.world_from_camera[:3, 3]
    return pw[..., 2], pw[..., :2]


def _smooth(a: float, b: float, s: float, duration: float) -> float:
    """Cosine ease from a to b over ``duration`` (zero velocity at both ends; mean speed |b-a|/duration)."""
    if s >= duration:
        return b
    return a + (b - a) * 0.5 * (1.0 - math.cos(math.pi * s / duration))


def plan_grasp(
    frame: RgbdFrame,
    action: Action,
    config: EpisodeConfig,
    scene_config: SceneConfig,
    pile_top_z_m: float,
    model_timestep_s: float,
    keep_images: bool = True,
) -> GraspPlan:
    """The grasp's heights from ``frame``'s depth image and its commanded (z, width) for every time step.

    ``action`` is validated against ``config.action_space`` and the scene's bin; ``pile_top_z_m`` (world
    z, m) is the highest strip vertex before the grasp (the lift clears it by a strip length);
    ``model_timestep_s`` is the model's own step, used where ``config.timestep_s`` is None. The crop
    (50 x 50 RGB-D, :func:`noodlesim.rendering.crop_rgbd`) is cut only with ``keep_images``.
    """
    cfg = config
    action = action.validate(cfg.action_space, scene_config.bin)
    surface_z = local_surface_z(frame, action.x_m, action.y_m, cfg.surface_radius_m, cfg.surface_quantile)
    finger_r = action.width_mm / 2000.0 + FINGER_THICKNESS_M
    top_under_fingers = local_surface_z(frame, action.x_m, action.y_m, finger_r, 1.0)
    floor_min = 0.001
    target_z = surface_z - action.depth_m
    depth_clamped = target_z < floor_min
    target_z = max(target_z, floor_min)
    approach_z = max(top_under_fingers, target_z) + cfg.approach_clearance_m
    crop = crop_rgbd(frame, action.x_m, action.y_m, scene_config.camera) if keep_images else None
    z_lift = pile_top_z_m + scene_config.strip.length_m + cfg.lift_clearance_m
    dt = cfg.timestep_s if cfg.timestep_s is not None else model_timestep_s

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
