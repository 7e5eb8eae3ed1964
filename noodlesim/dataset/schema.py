"""The dataset's on-disk layout and its columns (arrow types, units) per schema version.

See ``docs/dataset_format.md``. Everything here is readable without noodlesim: Parquet shards
(pyarrow), PNG images (8-bit RGB, 16-bit depth in 0.1 mm), JSON metadata. A row is a
:class:`noodlesim.sample.SampleRow`; the PNG codecs are in :mod:`noodlesim.sample` (their old names
here still import).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from noodlesim.sample import (  # noqa: F401  (moved to noodlesim.sample; the old names still import)
    DEPTH_MAX_VALUE,
    DEPTH_UNITS_PER_M,
    PNG_PARAMS,
    crop_to_uint8_rgb,
    decode_depth_png,
    decode_rgb_png,
    depth_to_uint16,
    encode_depth_png,
    encode_rgb_png,
)

import pyarrow as pa

# v2 (noodlesim 0.3) adds the action_sampler column; v1 datasets (0.2) are still read, validated and
# replayed with their own columns (see columns_of).
SCHEMA_VERSION = 2
SCHEMA_VERSIONS_KNOWN = (1, 2)


@dataclass(frozen=True)
class Column:
    """One dataset column: its name, Arrow type, unit ("1" where unitless) and description."""

    name: str
    type: pa.DataType
    unit: str
    description: str

    def to_dict(self) -> dict:
        """``{"dtype", "unit", "description"}``, the dtype as Arrow prints it (meta/info.json's ``columns``)."""
        return {"dtype": str(self.type), "unit": self.unit, "description": self.description}


_V1_COLUMNS: tuple[Column, ...] = (
    Column("sample_index", pa.int64(), "1", "index of the sample in the dataset, 0..n_samples-1"),
    Column(
        "pile_index", pa.int64(), "1", "sample_index // samples_per_pile; the pile is piles/pile-{pile_index:06d}.npz"
    ),
    Column(
        "pile_seed",
        pa.int64(),
        "1",
        "PileConfig.seed of the pile, from SeedSequence(dataset seed, spawn_key=(1, pile_index))",
    ),
    Column(
        "sample_seed",
        pa.int64(),
        "1",
        "seed of the action draw, from SeedSequence(dataset seed, spawn_key=(0, sample_index))",
    ),
    Column("x_m", pa.float64(), "m", "action: grasp centre x, world frame"),
    Column("y_m", pa.float64(), "m", "action: grasp centre y, world frame"),
    Column("width_mm", pa.float64(), "mm", "action: gripper opening width"),
    Column("depth_m", pa.float64(), "m", "action: fingertip depth below the local pile surface"),
    Column(
        "lifted_mass_g",
        pa.float64(),
        "g",
        "label a: body mass of the strips clear of the pile that the gripper carries (lifted_label carried,"
        " the default; clear: every clear strip); NaN if the simulation failed",
    ),
    Column(
        "load_mass_g",
        pa.float64(),
        "g",
        "label b: lifting-axis load / g minus the empty gripper; NaN if the simulation failed",
    ),
    Column("n_clear", pa.int32(), "1", "strips the lifted_mass_g label counts (held clear of the pile)"),
    Column("n_dangling", pa.int32(), "1", "strips lifted only partly (highest vertex clear, lowest not)"),
    Column("dangling_mass_g", pa.float64(), "g", "body mass of the dangling strips"),
    Column("surface_z_m", pa.float64(), "m", "local pile surface height under the grasp centre (depth image)"),
    Column("target_z_m", pa.float64(), "m", "fingertip target height (surface - depth, at least 1 mm)"),
    Column("depth_clamped", pa.bool_(), "1", "the target height was raised to 1 mm above the floor"),
    Column("final_width_mm", pa.float64(), "mm", "gripper width at the end of the hold"),
    Column("flagged", pa.bool_(), "1", "unstable or MuJoCo warnings: the labels are not trustworthy"),
    Column("unstable", pa.bool_(), "1", "the simulation failed or diverged (labels NaN when it failed)"),
    Column("warnings", pa.string(), "JSON", "JSON object: MuJoCo warning counts by name, FatalError / exception text"),
    Column("n_simulated_strips", pa.int32(), "1", "strips simulated (all for fidelity full, the local set for local)"),
    Column("sim_time_s", pa.float64(), "s", "simulated time of the episode"),
    Column("wall_time_s", pa.float64(), "s", "wall-clock time of the episode (the only nondeterministic column)"),
    Column(
        "crop_rgb_png",
        pa.binary(),
        "PNG",
        "crop_px x crop_px x 3 uint8 RGB crop around (x, y) (50 px by default); row 0 = world +y, column 0 = world -x",
    ),
    Column("crop_depth_png", pa.binary(), "PNG 0.1 mm", "crop_px x crop_px uint16 depth crop, depth_m = value / 10000"),
)
_SAMPLER = Column(
    "action_sampler",
    pa.string(),
    "1",
    "how the action was drawn: uniform (the paper's random grasp) or covering (noodlesim.dataset.actions)",
)
_COLUMNS_OF = {1: _V1_COLUMNS, 2: _V1_COLUMNS[:4] + (_SAMPLER,) + _V1_COLUMNS[4:]}


def columns_of(version: int) -> tuple[Column, ...]:
    """The columns of a schema version (a KeyError names nothing: check SCHEMA_VERSIONS_KNOWN first)."""
    return _COLUMNS_OF[version]


def arrow_schema(version: int = SCHEMA_VERSION) -> pa.Schema:
    """The Parquet shards' Arrow schema of a schema version: its columns in order, none nullable."""
    return pa.schema([pa.field(c.name, c.type, nullable=False) for c in columns_of(version)])


def scalar_columns(version: int = SCHEMA_VERSION) -> tuple[str, ...]:
    """Everything but the images: what summaries and label checks read."""
    return tuple(c.name for c in columns_of(version) if c.type != pa.binary())


COLUMNS = columns_of(SCHEMA_VERSION)
COLUMN_NAMES = tuple(c.name for c in COLUMNS)
ARROW_SCHEMA = arrow_schema()
SCALAR_COLUMNS = scalar_columns()
# Columns that differ between two runs of the same command (the equality tests skip only these).
NONDETERMINISTIC_COLUMNS = ("wall_time_s",)


def columns_info(version: int = SCHEMA_VERSION) -> dict:
    """``{name: Column.to_dict()}`` of a schema version's columns, in order (meta/info.json's ``columns``)."""
    return {c.name: c.to_dict() for c in columns_of(version)}


class Layout:
    """Paths inside a dataset directory."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.meta = self.root / "meta"
        self.data = self.root / "data"
        self.piles = self.root / "piles"
        self.locks = self.root / ".locks"
        self.info = self.meta / "info.json"

    def shard(self, i: int) -> Path:
        """``data/shard-{i:06d}.parquet``."""
        return self.data / f"shard-{i:06d}.parquet"

    def shard_sidecar(self, i: int) -> Path:
        """``meta/shards/shard-{i:06d}.json``: the shard's sha256 and row count (:mod:`noodlesim.dataset.writer`)."""
        # Not in data/: that folder holds only Parquet files, so pandas.read_parquet(DIR/data) works.
        return self.meta / "shards" / f"shard-{i:06d}.json"

    def pile_npz(self, p: int) -> Path:
        """``piles/pile-{p:06d}.npz``: the pile's snapshot (:mod:`noodlesim.snapshot`)."""
        return self.piles / f"pile-{p:06d}.npz"

    def pile_json(self, p: int) -> Path:
        """``piles/pile-{p:06d}.json``: the pile's configs, settle report and its other files' sha256."""
        return self.piles / f"pile-{p:06d}.json"

    def pile_rgb(self, p: int) -> Path:
        """``piles/pile-{p:06d}_rgb.png``: the pile's top-down RGB render."""
        return self.piles / f"pile-{p:06d}_rgb.png"

    def pile_depth(self, p: int) -> Path:
        """``piles/pile-{p:06d}_depth.png``: the pile's top-down depth render (16-bit, 0.1 mm)."""
        return self.piles / f"pile-{p:06d}_depth.png"

    def pile_files(self, p: int) -> dict[str, Path]:
        """The files of pile ``p`` whose sha256 its ``.json`` records, by their key there."""
        return {"npz": self.pile_npz(p), "rgb_png": self.pile_rgb(p), "depth_png": self.pile_depth(p)}

    def pile_lock(self, p: int) -> Path:
        """``.locks/pile-{p:06d}.lock``: the file lock its builders hold."""
        return self.locks / f"pile-{p:06d}.lock"
