"""Your own policy in the closed-loop benchmark: a learning-free power law of the action.

The lifted mass of a random grasp grows as a power of its width and depth, ``m = c (w / 60 mm)^p
(d / 30 mm)^q``. This policy inverts that law for the target: for every width of the paper's grid it
takes the candidate depth whose predicted mass is closest to the target, keeps the best of those,
and grasps where the pile's surface is highest among the positions where the fingers fit. It reads
nothing but the top-down depth image, and it needs no estimator.

Benchmark it like any built-in policy (same held-out piles, same reports)::

    noodlesim bench --policy custom --policy-factory examples/power_law_policy.py:make_policy \
        --trials 25 --out runs/bench-power-law --pile-cache runs/bench-piles

``make_policy`` is the factory: ``noodlesim bench`` calls it as ``make_policy(estimator=...,
depths_m=...)`` (``estimator`` is ``--run``'s, or None) and runs the object it returns; see
``noodlesim.policy.Policy``. The benchmark stores this file's sha256 and refuses a ``--resume`` after
it has changed.

The constants below were fitted on the uniform grasps of the 20k dataset's first 8,175 samples
(4,200 uniform, scene 0.3; in-sample MAE 3.8 g, R^2 0.87) by::

    python examples/power_law_policy.py --fit DATA/noodlesim-20k-0.3

which prints them for any dataset.
"""

from __future__ import annotations

import argparse
import glob
import math
import time
from pathlib import Path

import noodlesim  # noqa: F401  (first: CPU-kernel pins and MUJOCO_GL before numpy and mujoco)
from noodlesim.action import Action, ActionSpace
from noodlesim.policy import Decision, PolicyContext, default_depths_m
from noodlesim.rendering import crop_rgbd

import numpy as np

# m = C_G * (width / WIDTH_REF_MM)^P_WIDTH * (depth / DEPTH_REF_M)^Q_DEPTH, in grams (see the docstring)
C_G, P_WIDTH, Q_DEPTH = 10.81, 3.50, 1.89
WIDTH_REF_MM, DEPTH_REF_M = 60.0, 0.03


def power_law_g(width_mm: np.ndarray, depth_m: np.ndarray, c_g: float = C_G, p: float = P_WIDTH, q: float = Q_DEPTH):
    """The law's lifted mass (g) for widths in mm and depths in m (arrays of one shape)."""
    return c_g * (np.asarray(width_mm) / WIDTH_REF_MM) ** p * (np.asarray(depth_m) / DEPTH_REF_M) ** q


class PowerLawPolicy:
    """A ``noodlesim.policy.Policy`` that inverts :func:`power_law_g` for the target (see the module docstring)."""

    name = "power-law"

    def __init__(self, depths_m: list[float] | None = None, width_step_mm: float = 2.5) -> None:
        self.depths_m = np.asarray(default_depths_m() if depths_m is None else depths_m, dtype=np.float64)
        self.width_step_mm = width_step_mm

    def choose(self, target_g: float, frame, context: PolicyContext) -> Decision:
        """The grid action (widths every ``width_step_mm`` from the space's minimum, ``depths_m``) whose law mass
        is closest to ``target_g`` (ties: the wider), at the highest position where its fingers fit."""
        t0 = time.perf_counter()
        space: ActionSpace = context.action_space
        n = int(round((space.width_max_mm - space.width_min_mm) / self.width_step_mm)) + 1
        widths = np.round(space.width_min_mm + self.width_step_mm * np.arange(n), 6)
        w, d = np.meshgrid(widths, self.depths_m, indexing="ij")
        predicted = power_law_g(w, d)
        error = np.abs(predicted - target_g)
        # the best depth at each width, then the best width; ties go to the wider grasp (argmin's last)
        i, j = np.unravel_index(np.argmin(error[::-1], axis=None), error.shape)
        i = len(widths) - 1 - i
        width_mm, depth_m = float(widths[i]), float(self.depths_m[j])
        x_m, y_m = self._highest_position(frame, context, width_mm)
        return Decision(
            action=Action(x_m=x_m, y_m=y_m, width_mm=width_mm, depth_m=depth_m),
            predicted_mean_g=float(predicted[i, j]),
            n_candidates=int(predicted.size),
            wall_s=time.perf_counter() - t0,
            objective=-float(error[i, j]),
        )

    @staticmethod
    def _highest_position(frame, context: PolicyContext, width_mm: float, step_m: float = 0.01) -> tuple[float, float]:
        """The grid position (every ``step_m``, fingers inside the walls) whose crop has the smallest
        median camera depth: the highest part of the pile."""
        hx, hy = context.action_space.xy_limits_m(context.bin, width_mm)
        kx, ky = math.floor(hx / step_m + 1e-9), math.floor(hy / step_m + 1e-9)
        best, best_depth = (0.0, 0.0), math.inf
        for a in range(-kx, kx + 1):
            for b in range(-ky, ky + 1):
                x_m, y_m = round(a * step_m, 6), round(b * step_m, 6)
                depth = float(np.nanmedian(crop_rgbd(frame, x_m, y_m, context.camera)[..., 3]))
                if depth < best_depth:
                    best, best_depth = (x_m, y_m), depth
        return best


def make_policy(estimator=None, depths_m: list[float] | None = None, **_) -> PowerLawPolicy:
    """The factory ``noodlesim bench --policy custom --policy-factory`` calls (the estimator is unused)."""
    return PowerLawPolicy(depths_m)


def fit(width_mm: np.ndarray, depth_m: np.ndarray, lifted_mass_g: np.ndarray) -> dict:
    """Least-squares (c, p, q) of the law on these grasps, with its in-sample MAE and R^2."""
    from scipy.optimize import curve_fit

    x = np.vstack([width_mm, depth_m]).astype(np.float64)
    y = np.asarray(lifted_mass_g, dtype=np.float64)
    (c, p, q), _ = curve_fit(lambda x, c, p, q: power_law_g(x[0], x[1], c, p, q), x, y, p0=(C_G, P_WIDTH, Q_DEPTH))
    r = y - power_law_g(x[0], x[1], c, p, q)
    return {
        "c_g": float(c),
        "p_width": float(p),
        "q_depth": float(q),
        "mae_g": float(np.abs(r).mean()),
        "r2": float(1 - (r**2).sum() / ((y - y.mean()) ** 2).sum()),
        "rows": int(y.size),
    }


def fit_dataset(data: str | Path, sampler: str = "uniform") -> dict:
    """:func:`fit` on a ``noodlesim generate`` dataset's unflagged rows of one sampler."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = ["width_mm", "depth_m", "lifted_mass_g", "flagged", "action_sampler"]
    shards = sorted(glob.glob(str(Path(data) / "data" / "shard-*.parquet")))
    if not shards:
        raise SystemExit(f"--fit: no data/shard-*.parquet in {data}")
    t = pa.concat_tables([pq.read_table(s, columns=columns) for s in shards]).to_pandas()
    t = t[~t["flagged"] & np.isfinite(t["lifted_mass_g"]) & (t["action_sampler"] == sampler)]
    if len(t) < 3:
        raise SystemExit(f"--fit: {len(t)} usable {sampler} rows in {data}; at least 3 are needed")
    return fit(t["width_mm"].to_numpy(), t["depth_m"].to_numpy(), t["lifted_mass_g"].to_numpy())


def main(argv: list[str] | None = None) -> None:
    """CLI entry point (see the module docstring): fits the law on ``--fit``'s rows and prints the constants."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--fit", metavar="DATA", required=True, help="a noodlesim generate dataset to fit the law on")
    p.add_argument("--sampler", default="uniform", help="the rows of this action_sampler (default: uniform)")
    args = p.parse_args(argv)
    f = fit_dataset(args.fit, args.sampler)
    print(
        f"C_G, P_WIDTH, Q_DEPTH = {f['c_g']:.2f}, {f['p_width']:.2f}, {f['q_depth']:.2f}"
        f"  # {f['rows']} {args.sampler} rows, in-sample MAE {f['mae_g']:.2f} g, R^2 {f['r2']:.3f}"
    )


if __name__ == "__main__":
    main()
