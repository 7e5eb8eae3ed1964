"""Reading a noodlesim dataset directory (schema versions 1 and 2; ``docs/dataset_format.md``).

``load_samples(DIR)`` reads every ``DIR/data/*.parquet`` with pyarrow, drops the rows that are
``flagged`` or have a NaN label (the counts are returned and printed), decodes the PNG crops with the
codecs of :mod:`noodlesim.sample` (the columns are those of :class:`noodlesim.sample.SampleRow`) and
returns a :class:`Samples` (numpy arrays, sorted by ``sample_index``). ``NoodleDataset`` wraps it as a
torch ``Dataset`` yielding ``(rgb[3,50,50], depth[1,50,50], action[4], label)``: crops normalised as
in :mod:`learn.normalize`, the action raw (width_mm, depth_m, x_m, y_m; the estimator normalises it
and uses x, y only when configured), the label the lifted mass in grams. ``split_by_pile`` splits
deterministically by ``pile_index``: no pile is in both parts.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from noodlesim import sample

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from learn.normalize import normalize_depth, rgb_to_float

LABELS = ("lifted_mass_g", "load_mass_g")
ACTION_COLUMNS = ("width_mm", "depth_m", "x_m", "y_m")
_COLUMNS = ("sample_index", "pile_index", "flagged", *ACTION_COLUMNS, "crop_rgb_png", "crop_depth_png")


class DatasetError(ValueError):
    """A dataset directory is missing, empty or not in the agreed format."""


@dataclass
class Samples:
    """A dataset's kept rows in memory, aligned by row (N rows; crops of the dataset's ``crop_px``,
    50 px in generated datasets). ``report`` counts what :func:`load_samples` read and dropped."""

    sample_index: np.ndarray  # (N,) int64
    pile_index: np.ndarray  # (N,) int64
    actions: np.ndarray  # (N, 4) float64: width_mm, depth_m, x_m, y_m
    labels: np.ndarray  # (N,) float64, grams
    rgb: np.ndarray  # (N, crop_px, crop_px, 3) uint8
    depth_m: np.ndarray  # (N, crop_px, crop_px) float32, metres along the optical axis
    action_sampler: np.ndarray  # (N,) str: "uniform" or "covering" (schema v1 rows: "uniform")
    report: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.labels)

    def subset(self, idx: np.ndarray) -> Samples:
        """The rows ``idx`` (integer row indices, not a boolean mask), in that order; ``report`` is copied
        unchanged (the whole load's counts). A boolean mask is a ValueError (as int64 it would read rows 0
        and 1)."""
        idx = np.asarray(idx)
        if idx.dtype == np.bool_:
            raise ValueError(f"idx: integer row indices, got a boolean mask of {idx.shape}: pass np.flatnonzero(mask)")
        idx = idx.astype(np.int64)
        return Samples(
            self.sample_index[idx],
            self.pile_index[idx],
            self.actions[idx],
            self.labels[idx],
            self.rgb[idx],
            self.depth_m[idx],
            self.action_sampler[idx],
            dict(self.report),
        )


def decode_rgb(b: bytes) -> np.ndarray:
    """A ``crop_rgb_png`` -> (H, W, 3) uint8 RGB (:func:`noodlesim.sample.decode_rgb_png`)."""
    try:
        return sample.decode_rgb_png(b)
    except ValueError as e:
        raise DatasetError(f"crop_rgb_png: {e}") from None


def decode_depth(b: bytes) -> np.ndarray:
    """A ``crop_depth_png`` -> (H, W) float32 depth in m (:func:`noodlesim.sample.decode_depth_png`)."""
    try:
        return sample.decode_depth_png(b)
    except ValueError as e:
        raise DatasetError(f"crop_depth_png: {e}") from None


def read_info(data_dir: str | Path) -> dict:
    """A dataset's ``meta/info.json``; {} when it has none."""
    path = Path(data_dir) / "meta" / "info.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def crop_record(record: dict | None) -> dict:
    """``{"crop_px": px, "crop_side_m": m at the bin floor}`` from a record holding them (an info.json
    camera, a run's ``crop``); what it lacks is the geometry every generated dataset has
    (:class:`noodlesim.config.CameraConfig`'s: 50 px over 100 mm)."""
    from noodlesim.config import CameraConfig

    record, default = record or {}, CameraConfig()
    return {
        "crop_px": int(record.get("crop_px", default.crop_px)),
        "crop_side_m": float(record.get("crop_side_m", default.crop_side_m)),
    }


def crop_text(crop: dict) -> str:
    """A crop geometry as people read it: ``"50 px over 100 mm"``."""
    return f"{crop['crop_px']} px over {crop['crop_side_m'] * 1000:g} mm"


def crop_geometry(data_dir: str | Path) -> dict:
    """The crops' geometry of a dataset (:func:`crop_record`) from its info.json camera;
    :mod:`learn.recrop` views record theirs there."""
    return crop_record(read_info(data_dir).get("camera"))


def load_samples(data_dir: str | Path, label: str = "lifted_mass_g", verbose: bool = True) -> Samples:
    """Every row of ``data_dir``'s shards (a dataset or a frozen view of one) with ``label`` (g:
    ``lifted_mass_g``, the body mass, or ``load_mass_g``, the scale's) as the target, leaving out
    flagged rows and rows whose label is NaN (counted in ``Samples.report``; printed with
    ``verbose``). Crops are decoded from their PNGs (RGB uint8, depth in m)."""
    if label not in LABELS:
        raise DatasetError(f"label: must be one of {', '.join(LABELS)}, got {label!r}")
    data_dir = Path(data_dir)
    shards = sorted((data_dir / "data").glob("*.parquet"))
    if not shards:
        raise DatasetError(f"--data: no {data_dir}/data/*.parquet (is it a noodlesim dataset directory?)")
    cols: dict[str, list] = {c: [] for c in (*_COLUMNS, label)}
    samplers: list[np.ndarray] = []
    for shard in shards:
        try:
            f = pq.ParquetFile(shard)
            # schema v1 (noodlesim 0.2) has no action_sampler column: its grasps are all uniform
            has_sampler = "action_sampler" in f.schema_arrow.names
            t = f.read(columns=list(cols) + (["action_sampler"] if has_sampler else []))
        except (pa.ArrowException, KeyError, OSError) as e:
            raise DatasetError(f"--data: {shard} is not a readable shard with columns {', '.join(cols)}: {e}") from None
        samplers.append(
            np.asarray(t.column("action_sampler").to_pylist(), dtype=object)
            if has_sampler
            else np.full(t.num_rows, "uniform", dtype=object)
        )
        for c in cols:
            if c.endswith("_png"):
                cols[c].extend(t.column(c).to_pylist())
            else:
                cols[c].append(t.column(c).to_numpy(zero_copy_only=False))
    arr: dict[str, Any] = {c: (v if c.endswith("_png") else np.concatenate(v)) for c, v in cols.items()}
    n_rows = len(arr["sample_index"])
    y = arr[label].astype(np.float64)
    flagged = arr["flagged"].astype(bool)
    nan = ~np.isfinite(y)
    keep = ~flagged & ~nan
    report = {
        "rows": int(n_rows),
        "dropped_flagged": int(flagged.sum()),
        "dropped_nan_label_unflagged": int((nan & ~flagged).sum()),
        "kept": int(keep.sum()),
        "label": label,
        "shards": len(shards),
    }
    if verbose:
        print(
            f"data: {n_rows} rows in {len(shards)} shards; dropped {report['dropped_flagged']} flagged and "
            f"{report['dropped_nan_label_unflagged']} more with NaN {label}; kept {report['kept']}"
        )
    idx = np.flatnonzero(keep)
    order = idx[np.argsort(arr["sample_index"][idx], kind="stable")]
    rgb = (
        np.stack([decode_rgb(arr["crop_rgb_png"][i]) for i in order])
        if len(order)
        else np.zeros((0, 50, 50, 3), np.uint8)
    )
    depth = (
        np.stack([decode_depth(arr["crop_depth_png"][i]) for i in order])
        if len(order)
        else np.zeros((0, 50, 50), np.float32)
    )
    actions = np.stack([arr[c][order].astype(np.float64) for c in ACTION_COLUMNS], axis=1)
    return Samples(
        arr["sample_index"][order].astype(np.int64),
        arr["pile_index"][order].astype(np.int64),
        actions,
        y[order],
        rgb,
        depth,
        np.concatenate(samplers)[order].astype(str),
        report,
    )


def test_pile_mask(pile_index: np.ndarray, test_fraction: float) -> np.ndarray:
    """(N,) bool of ``pile_index`` (N,): True for the rows whose pile is a **test pile**: a fixed share
    of a dataset's piles that no training seed, model or hyperparameter choice depends on. A pile is a
    test pile when the hash of its index (sha256 of ``noodlesim-test-pile-<index>``) falls below
    ``test_fraction`` of the hash range, so a pile's status never changes as a dataset grows (a
    generation still running) and the same piles are held out for every run of a study that uses the
    same ``test_fraction``."""
    pile_index = np.asarray(pile_index, dtype=np.int64)
    if test_fraction <= 0 or pile_index.size == 0:
        return np.zeros(pile_index.shape, dtype=bool)
    piles = np.unique(pile_index)
    frac = np.array(
        [int(hashlib.sha256(f"noodlesim-test-pile-{int(p)}".encode()).hexdigest()[:8], 16) / 2**32 for p in piles]
    )
    return np.isin(pile_index, piles[frac < test_fraction])


def split_by_pile(pile_index: np.ndarray, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (train, val) into ``pile_index`` (N,), int64 each. Piles are shuffled with ``seed``;
    the first ``ceil(val_fraction * piles)`` (at least one when there are two or more piles and
    val_fraction > 0, at most all piles but one, so that one pile always trains) go to validation."""
    piles = np.unique(np.asarray(pile_index))
    if val_fraction <= 0 or len(piles) < 2:
        return np.arange(len(pile_index)), np.zeros(0, dtype=np.int64)
    perm = np.random.default_rng(seed).permutation(piles)
    n_val = min(len(piles) - 1, max(1, math.ceil(val_fraction * len(piles))))
    val_piles = np.sort(perm[:n_val])
    is_val = np.isin(pile_index, val_piles)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


try:
    import torch
    from torch.utils.data import Dataset
except ImportError:  # pragma: no cover - torch is a project dependency
    torch = None  # type: ignore[assignment]  # fallback without torch; mypy sees the installed module
    Dataset = object  # type: ignore[misc,assignment]  # same fallback: a plain base class


class NoodleDataset(Dataset):
    """``(rgb[3,H,W] float32 in [0,1], depth[1,H,W] float32 normalised, action[4] float32 raw, label)``,
    the label a float32 in g.

    Crops are normalised once at construction (50 x 50 crops: ~40 kB per sample)."""

    def __init__(self, samples: Samples, indices: np.ndarray | None = None):
        s = samples if indices is None else samples.subset(indices)
        self.samples = s
        self.rgb = torch.from_numpy(rgb_to_float(s.rgb)) if len(s) else torch.zeros(0, 3, 50, 50)
        self.depth = torch.from_numpy(normalize_depth(s.depth_m)) if len(s) else torch.zeros(0, 1, 50, 50)
        self.actions = torch.from_numpy(s.actions.astype(np.float32))
        self.labels = torch.from_numpy(s.labels.astype(np.float32))

    def __len__(self) -> int:
        return len(self.labels)

    def __getitem__(self, i):
        return self.rgb[i], self.depth[i], self.actions[i], self.labels[i]

    @property
    def pile_index(self) -> np.ndarray:
        """(N,) int64: the pile of every row."""
        return self.samples.pile_index


def frozen_view(data: Path, out: Path) -> tuple[Path, dict]:
    """``out/data``: a view of the dataset ``data`` as it is now, for runs that must read the same rows
    while a generation still adds shards: its complete shards now (written atomically by the generator, so any
    ``shard-*.parquet`` there is whole) and its ``meta/info.json`` and shard sidecars; made once, then
    reused as it is. Returns the view and its record (source, shards, when)."""
    import os
    import shutil
    import time

    view = out / "data"
    if (view / "view.json").is_file():
        return view, json.loads((view / "view.json").read_text())
    if not (data / "meta" / "info.json").is_file():
        raise DatasetError(f"--data {data}: not a noodlesim dataset (no meta/info.json)")
    tmp = out / "data.partial"
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "data").mkdir(parents=True)
    (tmp / "meta" / "shards").mkdir(parents=True)
    shutil.copy2(data / "meta" / "info.json", tmp / "meta" / "info.json")
    shards = sorted((data / "data").glob("shard-*.parquet"))
    for src in shards:
        try:
            os.link(src, tmp / "data" / src.name)
        except OSError:  # another file system
            shutil.copy2(src, tmp / "data" / src.name)
        side = data / "meta" / "shards" / (src.stem + ".json")
        if side.is_file():
            shutil.copy2(side, tmp / "meta" / "shards" / side.name)
    record = {"source": str(data), "shards": len(shards), "frozen_at": time.strftime("%Y-%m-%d %H:%M:%S")}
    (tmp / "view.json").write_text(json.dumps(record, indent=2))
    tmp.rename(view)
    return view, record
