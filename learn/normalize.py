"""Fixed, documented normalisation of crops, actions and labels (no statistics fitted to data).

RGB
    uint8 -> float32 in [0, 1] (``rgb / 255``), channels first.

Depth (per crop, relative to the local surface)
    ``h = (median(depth_m) - depth_m) / DEPTH_SCALE_M``, clipped to [-1, 1]. The camera looks straight
    down, so ``median - depth`` is the height in metres above the crop's median surface (positive =
    higher than the typical point, e.g. a strip lying on top). ``DEPTH_SCALE_M`` = 0.02 m maps +-20 mm
    of relief to +-1 (a strip of the default 3 mm thickness is 0.15 per layer); relief beyond that (bin
    walls, deep holes between strips) is clipped. The scale is fixed, not tied to the action's depth
    range (2.5-55 mm in the default ActionSpace): trained runs depend on it. Pixels with depth 0 (no
    return) are replaced by the median first. The crop's absolute level (median depth) is dropped here;
    it is kept in :func:`depth_stats` for the baselines and the estimator's optional depth token.

Action
    ``2 * (v - lo) / (hi - lo) - 1`` for width and depth, ``v / half extent`` for x and y, with the
    ranges of the dataset: :func:`action_ranges_from_info` reads its ``meta/info.json``
    (``generation.episode.action_space`` and ``generation.scene.bin``, the layout every noodlesim
    dataset, synthetic ones included, writes); :data:`DEFAULT_RANGES` (the default ActionSpace and
    BinConfig: width 30-80 mm, depth 2.5-55 mm, x and y within 0.075 and 0.060 m) without one.

Label
    The estimator standardises the lifted mass with the training labels' mean and std (stored in its
    config) and reports mean and std back in grams.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

DEPTH_SCALE_M = 0.02


def _ranges(space: Any, bin_: Any) -> dict[str, float]:
    """The normalisation ranges of an ActionSpace and a BinConfig."""
    return {
        "width_min_mm": space.width_min_mm,
        "width_max_mm": space.width_max_mm,
        "depth_min_m": space.depth_min_m,
        "depth_max_m": space.depth_max_m,
        "x_half_m": bin_.inner_length_m / 2,
        "y_half_m": bin_.inner_width_m / 2,
    }


def _default_ranges() -> dict[str, float]:
    """The simulator's default action space and bin (used when a dataset has no meta/info.json)."""
    from noodlesim.action import ActionSpace
    from noodlesim.config import BinConfig

    return _ranges(ActionSpace(), BinConfig())


DEFAULT_RANGES = _default_ranges()


def rgb_to_float(rgb: np.ndarray) -> np.ndarray:
    """(..., H, W, 3) uint8 -> (..., 3, H, W) float32 in [0, 1]."""
    x = np.asarray(rgb, dtype=np.float32) / 255.0
    return np.moveaxis(x, -1, -3)


def normalize_depth(depth_m: np.ndarray) -> np.ndarray:
    """(..., H, W) metric depth -> (..., 1, H, W) float32 height above the crop's median, /0.02 m, clipped."""
    d = np.asarray(depth_m, dtype=np.float32).copy()
    flat = d.reshape(-1, d.shape[-2] * d.shape[-1]) if d.ndim > 2 else d.reshape(1, -1)
    valid = flat > 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-invalid crops: median 0
        med = np.nanmedian(np.where(valid, flat, np.nan), axis=1) if not valid.all() else np.median(flat, axis=1)
    med = np.nan_to_num(med, nan=0.0).astype(np.float32)
    flat = np.where(valid, flat, med[:, None])
    h = (med[:, None] - flat) / DEPTH_SCALE_M
    h = np.clip(h, -1.0, 1.0).reshape(d.shape)
    return h[..., None, :, :].astype(np.float32)


# The columns of depth_stats, in order (heights are above the crop's median surface, positive up).
DEPTH_STATS = (
    "median_depth_m",
    "std_depth_m",
    "p10_height_m",
    "p90_height_m",
    "share_above_3mm",
    "centre_mean_height_m",
    "centre_p90_height_m",
)
N_DEPTH_STATS = len(DEPTH_STATS)


CENTRE_SHARE = 0.4  # the central window's side over the crop's: 20 px of the default 50 px crop


def centre_window(side_px: int) -> slice:
    """The central window of a crop side of ``side_px`` px, as a slice: the width of the side's parity
    nearest to ``CENTRE_SHARE`` of the side (the wider on a tie), so that the window is centred exactly
    (a flip or a 90-degree turn of a square crop maps it onto itself), at least 1 px (2 on an even
    side). 50 px -> pixels 15-34, as since 0.2."""
    share = CENTRE_SHARE * side_px
    k = round(share)
    if (side_px - k) % 2:
        k = k + 1 if k + 1 - share <= share - (k - 1) else k - 1
    k = min(side_px, max(k, 2 - side_px % 2))
    start = (side_px - k) // 2
    return slice(start, start + k)


def depth_stats(depth_m: np.ndarray) -> np.ndarray:
    """Simple per-crop depth features, (N, H, W) metric depth -> (N, 7) float64 (:data:`DEPTH_STATS`):

    median depth (m), std (m), p10 and p90 of the height above the median (m), share of pixels more
    than 3 mm above the median, and the mean and p90 height in the central window
    (:func:`centre_window`: 20 x 20 px of the default 50 px crop, 40 mm of its 100 mm). The baselines'
    features (learn.evaluate) and the estimator's depth token (``depth_token``) read them; all seven are
    invariant under flips and 90-degree turns of a square crop of any size (learn.augment).
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 3 or 0 in d.shape:
        raise ValueError(f"depth_m: expected shape (N, H, W) with N, H, W >= 1, got {d.shape}")
    n, h, w = d.shape
    flat = d.reshape(n, -1)
    med = np.median(flat, axis=1)
    rel = med[:, None] - flat
    rows, cols = centre_window(h), centre_window(w)
    centre = (med[:, None, None] - d[:, rows, cols]).reshape(n, -1)
    return np.stack(
        [  # the order of DEPTH_STATS
            med,
            flat.std(axis=1),
            np.percentile(rel, 10, axis=1),
            np.percentile(rel, 90, axis=1),
            (rel > 0.003).mean(axis=1),
            centre.mean(axis=1),
            np.percentile(centre, 90, axis=1),
        ],
        axis=1,
    )


def normalize_actions(actions: Any, ranges: dict, use_xy: bool) -> Any:
    """Raw (N, >=2) actions (width_mm, depth_m[, x_m, y_m]) -> (N, 2 or 4) in [-1, 1] (numpy or torch)."""
    w = 2 * (actions[..., 0] - ranges["width_min_mm"]) / (ranges["width_max_mm"] - ranges["width_min_mm"]) - 1
    dp = 2 * (actions[..., 1] - ranges["depth_min_m"]) / (ranges["depth_max_m"] - ranges["depth_min_m"]) - 1
    cols = [w, dp]
    if use_xy:
        cols += [actions[..., 2] / ranges["x_half_m"], actions[..., 3] / ranges["y_half_m"]]
    if isinstance(actions, np.ndarray):
        return np.stack(cols, axis=-1).astype(np.float32)
    import torch

    return torch.stack(cols, dim=-1)


def action_ranges_from_info(data_dir: str | Path | None) -> dict:
    """Action normalisation ranges of the dataset in ``data_dir``: the ``action_space`` of its episode
    config and the inner half extents of its scene's bin, read from ``meta/info.json`` (``generation``;
    fields it lacks take the config defaults); :data:`DEFAULT_RANGES` when there is no info.json.
    ValueError if the file is not a dataset's info.json."""
    from noodlesim.action import ActionSpace
    from noodlesim.config import BinConfig, ConfigError, from_dict

    if data_dir is None:
        return dict(DEFAULT_RANGES)
    path = Path(data_dir) / "meta" / "info.json"
    if not path.is_file():
        return dict(DEFAULT_RANGES)
    info = json.loads(path.read_text())
    if not isinstance(info, dict) or not isinstance(info.get("generation"), dict):
        raise ValueError(f"{path}: no 'generation' config (not a noodlesim dataset's meta/info.json)")
    gen = info["generation"]
    try:
        space = from_dict(ActionSpace, gen.get("episode", {}).get("action_space", {}))
        bin_ = from_dict(BinConfig, gen.get("scene", {}).get("bin", {}))
    except ConfigError as e:
        raise ValueError(f"{path}: generation config: {e}") from e
    return _ranges(space, bin_)
