"""One dataset sample: :class:`SampleRow`, its Arrow row, and the crop image codecs.

A sample is one grasp episode (:class:`noodlesim.episode.EpisodeResult`) with its context
(:class:`SampleContext`: indices, seeds, the drawn action and its sampler). :meth:`SampleRow.to_arrow`
gives the row of the dataset's Parquet shards, with the columns of :mod:`noodlesim.dataset.schema`
(names, order and Arrow types per schema version); :meth:`SampleRow.from_arrow` reads one back (a
schema v1 row, which has no ``action_sampler``, reads as ``uniform``: v1 datasets drew nothing else).

Images are PNG (cv2, compression 6): the RGB crop 8-bit RGB, the depth crop 16-bit grey in units of
0.1 mm (``value = round(depth_m * 10000)``, clamped to [0, 65535], i.e. 0 to 6.5535 m). Every encoder
and decoder of the project is here; readers without noodlesim follow ``docs/dataset_format.md``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

if TYPE_CHECKING:
    from noodlesim.action import Action
    from noodlesim.episode import EpisodeResult

# Depth PNGs: uint16 value = round(depth_m * DEPTH_UNITS_PER_M), i.e. 0.1 mm per unit. 65535 (6.5535 m)
# is the largest storable depth: farther pixels (the background beyond the camera's far plane) are
# clamped to it.
DEPTH_UNITS_PER_M = 10_000
DEPTH_MAX_VALUE = 65535
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 6]


# ----------------------------------------------------------------------------------------- codecs
def encode_rgb_png(rgb: np.ndarray) -> bytes:
    """(H, W, 3) uint8 RGB -> PNG bytes (RGB order inside the PNG, as every viewer expects)."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]), PNG_PARAMS)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def depth_to_uint16(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) depth in m -> uint16 in units of 0.1 mm (rounded, clamped to [0, 65535])."""
    return np.clip(np.rint(np.asarray(depth_m, np.float64) * DEPTH_UNITS_PER_M), 0, DEPTH_MAX_VALUE).astype(np.uint16)


def encode_depth_png(depth_m: np.ndarray) -> bytes:
    """(H, W) depth in m -> 16-bit grey PNG in units of 0.1 mm (clamped to [0, 6.5535] m)."""
    if depth_m.ndim != 2:
        raise ValueError(f"expected (H, W) depth, got {depth_m.shape}")
    ok, buf = cv2.imencode(".png", depth_to_uint16(depth_m), PNG_PARAMS)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def decode_rgb_png(data: bytes) -> np.ndarray:
    """PNG bytes -> (H, W, 3) uint8 RGB; raises ValueError if they do not decode to that."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if img is None or img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        desc = "undecodable" if img is None else f"{img.shape} {img.dtype}"
        raise ValueError(f"not an 8-bit RGB PNG ({desc})")
    return img[..., ::-1]


def decode_depth_png(data: bytes) -> np.ndarray:
    """PNG bytes -> (H, W) float32 depth in m; raises ValueError if not a 16-bit grey PNG."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        desc = "undecodable" if img is None else f"{img.shape} {img.dtype}"
        raise ValueError(f"not a 16-bit grey PNG ({desc})")
    return img.astype(np.float32) / DEPTH_UNITS_PER_M


def crop_to_uint8_rgb(crop: np.ndarray) -> np.ndarray:
    """The float RGB channels (0-1) of an RGB-D crop as uint8 (nearest)."""
    return np.clip(np.rint(crop[..., :3].astype(np.float64) * 255.0), 0, 255).astype(np.uint8)


def encode_crop(crop: np.ndarray) -> tuple[bytes, bytes]:
    """An RGB-D crop ((H, W, 4) float32: RGB in [0, 1], depth in m, see
    :func:`noodlesim.rendering.crop_rgbd`) -> (RGB PNG, depth PNG) as stored in a row."""
    return encode_rgb_png(crop_to_uint8_rgb(crop)), encode_depth_png(crop[..., 3])


# ----------------------------------------------------------------------------------------- rows
def warnings_json(warnings: dict) -> str:
    """An episode's warnings as stored in a row: a JSON object with sorted keys."""
    return json.dumps(warnings, sort_keys=True)


def exception_json(error: BaseException) -> str:
    """The ``warnings`` of a row whose episode raised: ``{"exception": "Type: message"}`` (400 chars at most)."""
    return json.dumps({"exception": f"{type(error).__name__}: {error}"[:400]})


@dataclass(frozen=True)
class SampleContext:
    """What a sample is besides its episode: where it sits in the dataset and where its action came from."""

    sample_index: int  # 0..n_samples-1
    pile_index: int  # sample_index // samples_per_pile
    pile_seed: int  # PileConfig.seed of the pile (noodlesim.io DATASET_PILE_STREAM)
    sample_seed: int  # seed of the action draw (noodlesim.io SAMPLE_ACTION_STREAM)
    action: Action  # the drawn (or stored) action, world frame
    action_sampler: str = "uniform"  # "uniform" or "covering" (noodlesim.dataset.actions)


@dataclass(frozen=True)
class SampleRow:
    """One row of a dataset shard, typed. Fields are the Arrow columns of schema v2, in order
    (:mod:`noodlesim.dataset.schema` holds each column's Arrow type, unit and description).

    Frames: x, y and heights are in the world frame (floor top at z = 0, bin centred on the origin).
    Labels are NaN only for a failed simulation, which is then ``flagged`` and ``unstable``.
    ``row[column]`` is the column's value, as in the Arrow row.
    """

    sample_index: int  # index in the dataset, 0..n_samples-1
    pile_index: int  # sample_index // samples_per_pile; the pile is piles/pile-{pile_index:06d}.npz
    pile_seed: int  # PileConfig.seed of the pile (63 bits)
    sample_seed: int  # seed of the action draw (63 bits)
    action_sampler: str  # "uniform" (the paper's random grasp) or "covering"; not stored in schema v1
    x_m: float  # action: grasp centre x, m, world frame
    y_m: float  # action: grasp centre y, m, world frame
    width_mm: float  # action: gripper opening width, mm
    depth_m: float  # action: fingertip depth below the local pile surface, m
    lifted_mass_g: float  # label a: body mass of the strips held clear of the pile (lifted_label's rule), g
    load_mass_g: float  # label b: lifting-axis load / g minus the empty gripper, g
    n_clear: int  # strips lifted_mass_g counts
    n_dangling: int  # strips lifted only partly (highest vertex clear, lowest not)
    dangling_mass_g: float  # body mass of the dangling strips, g
    surface_z_m: float  # local pile surface height under the grasp centre (depth image), m, world z
    target_z_m: float  # fingertip target height (surface - depth, at least 1 mm), m, world z
    depth_clamped: bool  # the target height was raised to 1 mm above the floor
    final_width_mm: float  # gripper width at the end of the hold, mm
    flagged: bool  # unstable or MuJoCo warnings: the labels are not trustworthy
    unstable: bool  # the simulation failed or diverged
    warnings: str  # JSON object: MuJoCo warning counts by name, FatalError / exception text
    n_simulated_strips: int  # strips simulated (all for fidelity full, the local set for local)
    sim_time_s: float  # simulated time of the episode, s
    wall_time_s: float  # wall-clock time of the episode, s (the only nondeterministic field)
    # (crop_px, crop_px, 3) uint8 RGB crop around (x, y), PNG; row 0 = world +y, column 0 = world -x
    crop_rgb_png: bytes
    crop_depth_png: bytes  # (crop_px, crop_px) depth crop along the optical axis, 16-bit PNG in 0.1 mm

    @classmethod
    def from_episode(cls, context: SampleContext, result: EpisodeResult) -> SampleRow:
        """The row of an episode run with images kept (``result.crop`` set)."""
        if result.crop is None:
            raise ValueError("result.crop: the episode ran with keep_images=False; a row needs its crop")
        rgb_png, depth_png = encode_crop(result.crop)
        r = result
        return cls(
            **_context_fields(context),
            lifted_mass_g=r.lifted_mass_g,
            load_mass_g=r.load_mass_g,
            n_clear=r.n_clear,
            n_dangling=r.n_dangling,
            dangling_mass_g=r.dangling_mass_g,
            surface_z_m=r.surface_z_m,
            target_z_m=r.target_z_m,
            depth_clamped=r.depth_clamped,
            final_width_mm=r.final_width_mm,
            flagged=r.flagged,
            unstable=r.unstable,
            warnings=warnings_json(r.warnings),
            n_simulated_strips=r.n_simulated_strips,
            sim_time_s=r.sim_time_s,
            wall_time_s=r.wall_time_s,
            crop_rgb_png=rgb_png,
            crop_depth_png=depth_png,
        )

    @classmethod
    def failed(cls, context: SampleContext, error: BaseException, crop: np.ndarray, wall_time_s: float) -> SampleRow:
        """The row of an episode that raised (outside MuJoCo's own failures, which the episode already
        catches): kept and flagged, never dropped, with NaN labels and the exception in ``warnings``.
        ``crop``: the pile's crop at the action, (H, W, 4) as :func:`encode_crop` takes it."""
        rgb_png, depth_png = encode_crop(crop)
        nan = math.nan
        return cls(
            **_context_fields(context),
            lifted_mass_g=nan,
            load_mass_g=nan,
            n_clear=0,
            n_dangling=0,
            dangling_mass_g=nan,
            surface_z_m=nan,
            target_z_m=nan,
            depth_clamped=False,
            final_width_mm=nan,
            flagged=True,
            unstable=True,
            warnings=exception_json(error),
            n_simulated_strips=0,
            sim_time_s=0.0,
            wall_time_s=wall_time_s,
            crop_rgb_png=rgb_png,
            crop_depth_png=depth_png,
        )

    @property
    def action(self) -> Action:
        """The row's action (x_m, y_m, width_mm, depth_m), world frame."""
        from noodlesim.action import Action

        return Action(self.x_m, self.y_m, self.width_mm, self.depth_m)

    @property
    def context(self) -> SampleContext:
        """The row's :class:`SampleContext` (indices, seeds, action, sampler)."""
        return SampleContext(
            self.sample_index, self.pile_index, self.pile_seed, self.sample_seed, self.action, self.action_sampler
        )

    @property
    def rgb(self) -> np.ndarray:
        """The decoded RGB crop, (crop_px, crop_px, 3) uint8."""
        return decode_rgb_png(self.crop_rgb_png)

    @property
    def crop_depth_m(self) -> np.ndarray:
        """The decoded depth crop, (crop_px, crop_px) float32, m along the optical axis."""
        return decode_depth_png(self.crop_depth_png)

    def __getitem__(self, column: str) -> Any:
        if column not in _FIELD_NAMES:
            raise KeyError(column)
        return getattr(self, column)

    def to_arrow(self, version: int | None = None) -> dict[str, Any]:
        """The Arrow row (column name -> value) of schema ``version`` (default: the current one)."""
        from noodlesim.dataset import schema

        v = schema.SCHEMA_VERSION if version is None else version
        return {c.name: getattr(self, c.name) for c in schema.columns_of(v)}

    @classmethod
    def from_arrow(cls, row: Mapping[str, Any]) -> SampleRow:
        """A row as pyarrow's ``to_pylist`` gives it, schema v1 or v2; KeyError names a missing column."""
        values = {name: row[name] for name in _FIELD_NAMES if name != "action_sampler"}
        return cls(action_sampler=row.get("action_sampler", "uniform"), **values)


_FIELD_NAMES = tuple(f.name for f in fields(SampleRow))


def _context_fields(c: SampleContext) -> dict[str, Any]:
    a = c.action
    return dict(
        sample_index=c.sample_index,
        pile_index=c.pile_index,
        pile_seed=c.pile_seed,
        sample_seed=c.sample_seed,
        action_sampler=c.action_sampler,
        x_m=a.x_m,
        y_m=a.y_m,
        width_mm=a.width_mm,
        depth_m=a.depth_m,
    )
