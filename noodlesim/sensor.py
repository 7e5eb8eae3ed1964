"""A depth camera's errors on a rendered frame: what a policy sees through a real RGB-D sensor.

The renderer's depth is exact to float precision. A stereo depth camera (Intel RealSense D400 class)
measures disparity, so its depth error grows with the square of the distance::

    sigma_z = z**2 * sigma_d / (f * b)

with the disparity noise ``sigma_d`` (px RMS; the D435's datasheet gives 0.08 px, "subpixel"), the focal
length ``f`` (px, from the frame's intrinsics) and the stereo baseline ``b`` (m; 50 mm on the D435). The
top camera's floor is 0.5 m away, with f = 500 px at 320 x 240: about 0.8 mm RMS there, a quarter of a
strip's thickness. The noise of block matching is correlated over a few pixels (a Gaussian blur of
white noise here, rescaled to the same RMS). The sensor reports depth in units (1 mm by default on
the D400s), and it loses pixels at depth edges, where one camera of the pair sees what the other cannot;
a pipeline fills such holes before it crops (here each with the farthest depth on its rim, the surface
the shadow lies on, as RealSense's hole filling filter does in its "farthest from around" mode). The colour
image gets read noise. Pixels beyond the sensor's range (``max_range_m``: in the top camera's frames, the
renderer's far plane around the bin, where no surface is) are left as rendered.

:func:`observe` applies a :class:`SensorNoiseConfig` to a frame with a seeded generator, so a seed fixes
the noisy view. Presets (:data:`SENSOR_PRESETS`, ``--sensor-noise`` on ``noodlesim bench`` and
``noodlesim render``, ``sensor_noise=`` on the Gymnasium environments): ``none`` (exact, the default),
``d435``, and ``d435-shadows`` (also the stereo shadows, filled).

Only what a policy observes is noisy. A grasp's heights (``noodlesim.episode.plan.plan_grasp``) still
come from the exact depth, as if the stage were referenced to the pile's surface exactly, so a grasp
lifts the same strips whatever the sensor: the noise tests the decision, and a benchmark's outcome
cache stays valid across sensors.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import noodlesim  # noqa: F401  (MUJOCO_GL before mujoco; numpy's kernels pinned)
from noodlesim import io
from noodlesim.config import ConfigError, check_choice, check_range
from noodlesim.rendering import RgbdFrame

import cv2
import numpy as np

SensorName = Literal["none", "d435", "d435-shadows"]


@dataclass(frozen=True)
class SensorNoiseConfig:
    """A stereo RGB-D sensor's errors (metres, pixels). Every zero field is off; all zero: exact."""

    disparity_rms_px: float = 0.0  # sigma_d: the disparity's noise, px RMS
    baseline_m: float = 0.050  # b: the stereo baseline
    correlation_px: float = 0.0  # the noise's correlation length (Gaussian sigma, px); 0: white
    depth_unit_m: float = 0.0  # the depth's quantum as reported; 0: not quantised
    shadows: bool = False  # lose the pixels the second imager cannot see (stereo shadows), then fill them
    rgb_rms: float = 0.0  # the colour's read noise, RMS in 8-bit levels
    max_range_m: float = 3.0  # farther pixels (the renderer's far plane where no surface is) are left as rendered

    def __post_init__(self) -> None:
        check_range("disparity_rms_px", self.disparity_rms_px, 0.0, 5.0)
        check_range("baseline_m", self.baseline_m, 0.005, 1.0)
        check_range("correlation_px", self.correlation_px, 0.0, 10.0)
        check_range("depth_unit_m", self.depth_unit_m, 0.0, 0.01)
        if not isinstance(self.shadows, bool):
            raise ConfigError("shadows", f"must be true or false, got {self.shadows!r}")
        check_range("rgb_rms", self.rgb_rms, 0.0, 64.0)
        check_range("max_range_m", self.max_range_m, 0.1, 100.0)

    @property
    def exact(self) -> bool:
        """True when the config changes nothing (the frame is returned as it is)."""
        return not any(
            getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("baseline_m", "max_range_m")
        )

    def depth_rms_m(self, depth_m: float, focal_px: float) -> float:
        """The depth noise's RMS (m) at ``depth_m`` for a camera of focal length ``focal_px``, before
        quantisation: z^2 sigma_d / (f b)."""
        return depth_m**2 * self.disparity_rms_px / (focal_px * self.baseline_m)

    def to_dict(self) -> dict:
        """The fields by name."""
        return dataclasses.asdict(self)


_D435 = SensorNoiseConfig(disparity_rms_px=0.08, baseline_m=0.050, correlation_px=1.0, depth_unit_m=0.001, rgb_rms=2.0)
SENSOR_PRESETS: dict[str, SensorNoiseConfig] = {
    "none": SensorNoiseConfig(),
    "d435": _D435,
    "d435-shadows": dataclasses.replace(_D435, shadows=True),
}


def sensor_preset(name: str, field: str = "sensor_noise") -> SensorNoiseConfig:
    """The preset ``name``; a ConfigError naming ``field`` and the presets otherwise."""
    check_choice(field, name, SensorName)
    return SENSOR_PRESETS[name]


def view_rng(seed: int, pile: int, view: int) -> np.random.Generator:
    """The generator of the noise of view ``view`` (a portion's grasp index; 0 for a single grasp) of a
    benchmark's pile ``pile`` (stream :data:`noodlesim.io.SENSOR_NOISE_STREAM`). The same for every
    target's trial on that pile: one pile state, one photograph."""
    return np.random.default_rng(io.seed_sequence(seed, io.SENSOR_NOISE_STREAM, pile, view))


def _correlated_normal(shape: tuple[int, int], sigma_px: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-RMS Gaussian noise correlated over ``sigma_px``: white noise blurred by a Gaussian kernel and
    divided by the kernel's norm (the RMS a blur of unit white noise keeps), so its scale does not depend
    on the image."""
    white = rng.standard_normal(shape)
    if sigma_px <= 0:
        return white
    size = 2 * math.ceil(4 * sigma_px) + 1
    g = cv2.getGaussianKernel(size, sigma_px, cv2.CV_64F)
    kernel_norm = float(np.sqrt(np.sum(np.outer(g, g) ** 2)))
    return cv2.sepFilter2D(white, cv2.CV_64F, g, g, borderType=cv2.BORDER_REFLECT) / kernel_norm


def stereo_shadows(depth_m: np.ndarray, focal_baseline_px_m: float, in_range: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: the pixels of this (the reference) imager that the second one, ``b`` to its right
    along the image's u axis, cannot see, for a depth image ``depth_m`` (H, W) and ``f b`` (px m).

    A pixel u at disparity d_u = f b / z_u appears at u - d_u in the second image; a pixel v > u hides it
    there when v - d_v <= u - d_u, i.e. d_v - (v - u) >= d_u: a nearer surface to its right whose
    disparity exceeds u's by at least their distance in pixels. The shadow lies on the far side of
    every depth edge and is as wide as the edge's disparity step: at 0.45 m with f b = 25 px m, about
    1.2 px per centimetre of step. Only pixels ``in_range`` (default: all) hide or are hidden."""
    d = focal_baseline_px_m / np.asarray(depth_m, dtype=np.float64)
    valid = np.ones(d.shape, bool) if in_range is None else np.asarray(in_range, bool)
    d = np.where(valid, d, -np.inf)  # out of range: hides nothing
    finite = d[valid]
    if not finite.size:
        return np.zeros(d.shape, bool)
    span = int(math.ceil(float(finite.max() - finite.min())))
    hidden = np.zeros(d.shape, bool)
    width = d.shape[1]
    for shift in range(1, min(span, width - 1) + 1):
        hidden[:, : width - shift] |= d[:, shift:] - shift > d[:, : width - shift] + 1e-9
    return hidden & valid


def _fill_from_rim(depth: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """``depth`` with each connected region of ``lost`` pixels set to the farthest kept depth on its rim
    (its 8-neighbours): a stereo shadow belongs to the farther surface, so it is filled as that surface,
    never as the nearer edge that cast it. A region without a kept neighbour keeps its depth."""
    n, labels = cv2.connectedComponents(lost.astype(np.uint8), connectivity=8)
    best = np.full(n, -np.inf)
    h, w = depth.shape
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            if dv == du == 0:
                continue
            # a lost pixel (here) beside a kept one (there, at the offset)
            here = (slice(max(0, -dv), h - max(0, dv)), slice(max(0, -du), w - max(0, du)))
            there = (slice(max(0, dv), h - max(0, -dv)), slice(max(0, du), w - max(0, -du)))
            both = lost[here] & ~lost[there]
            if both.any():
                np.maximum.at(best, labels[here][both], depth[there][both].astype(np.float64))
    out = depth.copy()
    fill = lost & np.isfinite(best[labels])
    out[fill] = best[labels[fill]]
    return out


def observe(frame: RgbdFrame, config: SensorNoiseConfig, rng: np.random.Generator) -> RgbdFrame:
    """``frame`` as the sensor ``config`` reports it (a new frame; the same camera model). The depth: the
    disparity's noise, then the quantum, then the stereo shadows, each filled with the farthest depth on its rim; the
    colour: read noise, rounded and clipped to 8 bits. An exact config returns ``frame`` itself."""
    if config.exact:
        return frame
    exact = np.asarray(frame.depth_m, dtype=np.float64)
    if not np.all(np.isfinite(exact)) or exact.min() <= 0:
        raise ValueError("frame.depth_m: the sensor model needs finite depths > 0 m")
    in_range = exact <= config.max_range_m
    fb = float(frame.camera.intrinsics[0, 0]) * config.baseline_m  # f b, px m
    depth = exact
    if config.disparity_rms_px > 0:
        disparity = fb / exact + config.disparity_rms_px * _correlated_normal(exact.shape, config.correlation_px, rng)
        depth = fb / np.maximum(disparity, 1e-6)
    if config.depth_unit_m > 0:
        depth = np.round(depth / config.depth_unit_m) * config.depth_unit_m
    depth = np.where(in_range, depth, exact)
    depth32 = depth.astype(np.float32)
    if config.shadows:
        lost = stereo_shadows(exact, fb, in_range)
        if lost.any():
            depth32 = _fill_from_rim(depth32, lost)
    rgb = frame.rgb
    if config.rgb_rms > 0:
        noisy = rgb.astype(np.float64) + config.rgb_rms * rng.standard_normal(rgb.shape)
        rgb = np.clip(np.round(noisy), 0, 255).astype(np.uint8)
    return RgbdFrame(rgb=rgb, depth_m=depth32, camera=frame.camera)


__all__ = [
    "SENSOR_PRESETS",
    "SensorName",
    "SensorNoiseConfig",
    "observe",
    "sensor_preset",
    "view_rng",
]
