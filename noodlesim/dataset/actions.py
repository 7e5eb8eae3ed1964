"""Random grasp actions for a dataset: the paper's uniform draw, and a draw that covers the targets.

``uniform`` (the paper): width, then depth, uniform over their ranges; x and y uniform over the range
that keeps the finger circle inside the walls at that width.

``covering``: uniform random grasps spend most samples where no target lies (on the 0.2 scene 44%
lifted nothing and 1.5% landed in 60-80 g). A covering draw first draws a target mass uniformly in
``target_range_g``, then a width uniformly among the widths whose mean lift can reach it, then the
depth at which the fitted mean lift at that width equals the target; x and y stay uniform. The mean
lift surface over (width, depth) is fitted once from a pilot of uniform grasps on the dataset's own
scene (:func:`fit_covering`): the mean label per cell of a width x depth grid, made non-decreasing in
depth and in width (a deeper or wider grasp never lifts less on average), interpolated bilinearly.
The fit is a plain JSON mapping stored in the dataset's ``meta/info.json`` (``CoveringFit.to_dict``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from noodlesim.action import Action, ActionSpace
from noodlesim.config import BinConfig, ConfigError, literal_values

import numpy as np

ActionSampler = Literal["uniform", "covering"]
ACTION_SAMPLERS: tuple[str, ...] = literal_values(ActionSampler)
# Width draws tried before a covering draw settles for the widest reachable grasp.
_WIDTH_TRIES = 64


def sample_uniform(space: ActionSpace, bin_: BinConfig, seed: int) -> Action:
    """The paper's random action: width, then depth, uniform over their ranges; then x and y uniform
    over the range that keeps the finger circle inside the walls at that width."""
    rng = np.random.default_rng(seed)
    width = float(rng.uniform(space.width_min_mm, space.width_max_mm))
    depth = float(rng.uniform(space.depth_min_m, space.depth_max_m))
    return _place(rng, space, bin_, width, depth)


def _place(rng: np.random.Generator, space: ActionSpace, bin_: BinConfig, width_mm: float, depth_m: float) -> Action:
    hx, hy = space.xy_limits_m(bin_, width_mm)
    return Action(x_m=float(rng.uniform(-hx, hx)), y_m=float(rng.uniform(-hy, hy)), width_mm=width_mm, depth_m=depth_m)


@dataclass(frozen=True)
class CoveringFit:
    """Mean lifted mass (g) on a width x depth grid, from a pilot of uniform grasps.

    ``mean_lift_g[i][j]`` is the mean label of the pilot grasps with width in
    [width_edges_mm[i], width_edges_mm[i + 1]) and depth in [depth_edges_m[j], depth_edges_m[j + 1]),
    non-decreasing along both axes; the surface is interpolated bilinearly between cell centres.
    """

    width_edges_mm: tuple[float, ...]
    depth_edges_m: tuple[float, ...]
    mean_lift_g: tuple[tuple[float, ...], ...]
    target_range_g: tuple[float, float] = (0.0, 90.0)
    pilot_samples: int = 0
    pilot: str = ""  # where the pilot came from (a dataset's name and scene), for the record

    def __post_init__(self) -> None:
        w, d = np.asarray(self.width_edges_mm, float), np.asarray(self.depth_edges_m, float)
        grid = np.asarray(self.mean_lift_g, float)
        if w.ndim != 1 or len(w) < 2 or np.any(np.diff(w) <= 0):
            raise ConfigError(
                "covering.width_edges_mm", f"must be at least 2 increasing numbers, got {self.width_edges_mm!r}"
            )
        if d.ndim != 1 or len(d) < 2 or np.any(np.diff(d) <= 0):
            raise ConfigError(
                "covering.depth_edges_m", f"must be at least 2 increasing numbers, got {self.depth_edges_m!r}"
            )
        if grid.shape != (len(w) - 1, len(d) - 1) or not np.all(np.isfinite(grid)):
            raise ConfigError(
                "covering.mean_lift_g", f"must be a finite {len(w) - 1} x {len(d) - 1} grid, got shape {grid.shape}"
            )
        lo, hi = self.target_range_g
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
            raise ConfigError("covering.target_range_g", f"must be 0 <= low < high, got {self.target_range_g!r}")
        if grid.max() <= lo:
            raise ConfigError(
                "covering.mean_lift_g", f"the pilot never lifts more than {lo} g on average; nothing to cover"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, tagged ``"kind": "width-depth-grid"`` (what ``GenerationConfig.covering`` holds)."""
        return {
            "kind": "width-depth-grid",
            "width_edges_mm": list(self.width_edges_mm),
            "depth_edges_m": list(self.depth_edges_m),
            "mean_lift_g": [list(r) for r in self.mean_lift_g],
            "target_range_g": list(self.target_range_g),
            "pilot_samples": self.pilot_samples,
            "pilot": self.pilot,
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> CoveringFit:
        """The fit of a :meth:`to_dict` mapping; ConfigError naming ``covering`` if it is not one."""
        if not isinstance(values, Mapping) or values.get("kind") != "width-depth-grid":
            raise ConfigError("covering", f"expected a mapping of kind 'width-depth-grid', got {values!r:.80}")
        try:
            return cls(
                width_edges_mm=tuple(float(v) for v in values["width_edges_mm"]),
                depth_edges_m=tuple(float(v) for v in values["depth_edges_m"]),
                mean_lift_g=tuple(tuple(float(v) for v in row) for row in values["mean_lift_g"]),
                target_range_g=tuple(float(v) for v in values["target_range_g"]),  # type: ignore[arg-type]
                pilot_samples=int(values.get("pilot_samples", 0)),
                pilot=str(values.get("pilot", "")),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError("covering", f"malformed fit ({e})") from e

    def mean_lift_g_at(self, width_mm: np.ndarray | float, depth_m: np.ndarray | float) -> np.ndarray:
        """The fitted mean lift (g) at (width, depth), bilinear between cell centres, flat beyond."""
        w = np.asarray(self.width_edges_mm, float)
        d = np.asarray(self.depth_edges_m, float)
        grid = np.asarray(self.mean_lift_g, float)
        wc, dc = 0.5 * (w[1:] + w[:-1]), 0.5 * (d[1:] + d[:-1])
        width_mm, depth_m = np.broadcast_arrays(np.asarray(width_mm, float), np.asarray(depth_m, float))
        # interpolate along depth in every width row, then along width
        rows = np.stack([np.interp(depth_m, dc, grid[i]) for i in range(len(wc))], axis=-1)
        out = np.empty(width_mm.shape)
        for idx in np.ndindex(width_mm.shape):
            out[idx] = np.interp(width_mm[idx], wc, rows[idx])
        return out


def fit_covering(
    width_mm: np.ndarray,
    depth_m: np.ndarray,
    lifted_mass_g: np.ndarray,
    space: ActionSpace,
    width_bins: int = 5,
    depth_bins: int = 8,
    target_range_g: tuple[float, float] = (0.0, 90.0),
    pilot: str = "",
) -> CoveringFit:
    """Fits the mean-lift grid from pilot grasps (flagged ones, NaN labels, left out by the caller or here).

    The mean label per cell, made non-decreasing along depth by a weighted isotonic fit per width row
    (empty cells pooled with their neighbours), then along width by a running maximum.
    """
    width_mm, depth_m, lifted = (np.asarray(a, float) for a in (width_mm, depth_m, lifted_mass_g))
    ok = np.isfinite(lifted) & np.isfinite(width_mm) & np.isfinite(depth_m)
    width_mm, depth_m, lifted = width_mm[ok], depth_m[ok], lifted[ok]
    if len(lifted) < width_bins * depth_bins:
        raise ConfigError(
            "covering",
            f"a pilot of {len(lifted)} usable grasps is too small for a "
            f"{width_bins} x {depth_bins} grid (need at least {width_bins * depth_bins})",
        )
    w_edges = np.linspace(space.width_min_mm, space.width_max_mm, width_bins + 1)
    d_edges = np.linspace(space.depth_min_m, space.depth_max_m, depth_bins + 1)
    wi = np.clip(np.searchsorted(w_edges, width_mm, side="right") - 1, 0, width_bins - 1)
    di = np.clip(np.searchsorted(d_edges, depth_m, side="right") - 1, 0, depth_bins - 1)
    sums = np.zeros((width_bins, depth_bins))
    counts = np.zeros((width_bins, depth_bins))
    np.add.at(sums, (wi, di), lifted)
    np.add.at(counts, (wi, di), 1.0)
    means = np.where(counts > 0, sums / np.maximum(counts, 1.0), 0.0)
    # Monotone in depth: the weighted isotonic (least-squares) fit of each width row, pooling cells
    # that violate the order instead of taking running maxima (which would pick up the noise of small
    # cells). Monotone in width: then the running maximum over rows, already pooled.
    grid = np.stack([isotonic_fit(means[i], counts[i]) for i in range(width_bins)])
    grid = np.maximum.accumulate(grid, axis=0)
    return CoveringFit(
        tuple(map(float, w_edges)),
        tuple(map(float, d_edges)),
        tuple(tuple(map(float, r)) for r in grid),
        tuple(map(float, target_range_g)),  # type: ignore[arg-type]
        int(len(lifted)),
        pilot,
    )


def isotonic_fit(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The non-decreasing sequence closest to ``values`` in weighted least squares (pool adjacent
    violators). Cells of weight 0 take their neighbours' pooled value."""
    blocks: list[list[float]] = []  # [value, weight, length]
    for v, w in zip(values, weights):
        blocks.append([float(v), float(w), 1])
        while len(blocks) > 1 and (blocks[-1][1] == 0 or blocks[-2][0] > blocks[-1][0]):
            v2, w2, n2 = blocks.pop()
            v1, w1, n1 = blocks.pop()
            w12 = w1 + w2
            blocks.append([(v1 * w1 + v2 * w2) / w12 if w12 > 0 else v1, w12, n1 + n2])
    if len(blocks) > 1 and blocks[0][1] == 0:  # leading empty cells: the first measured value
        _, _, n0 = blocks.pop(0)
        blocks[0][2] += n0
    return np.concatenate([np.full(n, v) for v, _, n in blocks])


def sample_covering(space: ActionSpace, bin_: BinConfig, seed: int, fit: CoveringFit) -> Action:
    """A covering action (module docstring): target uniform in the fit's range, then a width that can
    reach it, then the depth where the fitted mean lift equals it; x and y uniform."""
    rng = np.random.default_rng(seed)
    lo, hi = fit.target_range_g
    return covering_action(space, bin_, fit, float(rng.uniform(lo, hi)), rng)


def covering_action(
    space: ActionSpace, bin_: BinConfig, fit: CoveringFit, target_g: float, rng: np.random.Generator
) -> Action:
    """An action whose fitted mean lift is ``target_g`` (g): a width drawn uniformly among those that can
    reach it (at most 64 draws), the first depth where the fit's mean reaches it, x and y uniform; above
    every width's reach, the grasp that lifts the most. ``rng`` is advanced."""
    target = float(target_g)
    depths = np.linspace(space.depth_min_m, space.depth_max_m, 256)
    best: tuple[float, float] | None = None
    for _ in range(_WIDTH_TRIES):
        width = float(rng.uniform(space.width_min_mm, space.width_max_mm))
        curve = fit.mean_lift_g_at(width, depths)
        if curve[-1] >= target:
            # the first depth where the (non-decreasing) mean reaches the target
            k = int(np.argmax(curve >= target))
            if k == 0:
                depth = float(depths[0])
            else:
                f = (target - curve[k - 1]) / max(curve[k] - curve[k - 1], 1e-12)
                depth = float(depths[k - 1] + f * (depths[k] - depths[k - 1]))
            return _place(rng, space, bin_, width, depth)
        if best is None or curve[-1] > best[1]:
            best = (width, float(curve[-1]))
    # the target is above every width's reach: the grasp that lifts the most
    assert best is not None
    return _place(rng, space, bin_, best[0], float(space.depth_max_m))
