"""Two datasets of the same seed and scene, sample by sample: what a change of the body-mass rule (or any
change that should move no physics) did to them.

Rows are matched by ``sample_index`` over the shards both datasets have. Rows whose actions differ (the
covering samplers of two datasets with different pilots draw other actions) are counted and left out.
On the rest, every column the physics makes must be identical: the load label, the dangling strips,
the heights, the flags, the simulated time (:data:`PHYSICS`). A difference there is reported per
column and makes the exit status 1. The body-mass label (:data:`LABELS`, with ``n_clear``, which is
left out of the identical columns) is compared: the share of rows that differ by half a strip or
more, the difference in strips (the mass difference over a strip's mass, rounded), and the same by
the first dataset's label range.

    python experiments/compare_datasets.py DATA/clear-rule/noodlesim-20k-0.3 DATA/noodlesim-20k-0.3

Reads only complete shards, so it runs beside a generation.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from noodlesim.dataset.generate import GenerationError, config_from_info
from noodlesim.dataset.replay import COMPARED
from noodlesim.dataset.summarize import read_scalars

import numpy as np

ACTION = ("x_m", "y_m", "width_mm", "depth_m")
LABELS = ("lifted_mass_g", "n_clear")
# What replay compares, but the labels and the crop images (not among the scalars read here), and the
# pile and seeds each row was drawn from.
PHYSICS = ("pile_index", "pile_seed", "sample_seed") + tuple(
    c for c in COMPARED if c not in LABELS and not c.startswith("crop_")
)
RANGES_G = ((0.0, 10.0), (10.0, 30.0), (30.0, 60.0), (60.0, np.inf))


def _equal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Elementwise equality that counts NaN == NaN (a failed simulation's labels)."""
    same = a == b
    if a.dtype.kind == "f" and b.dtype.kind == "f":
        same |= np.isnan(a) & np.isnan(b)
    return np.asarray(same, dtype=bool)


def compare(a_cols: dict, b_cols: dict, strip_g: float) -> tuple[list[str], bool]:
    """The report's lines, and whether every physics column agrees on the rows of equal actions."""
    ia = {int(k): i for i, k in enumerate(a_cols["sample_index"])}
    ib = {int(k): i for i, k in enumerate(b_cols["sample_index"])}
    common = sorted(set(ia) & set(ib))
    pa_ = np.array([ia[k] for k in common], dtype=np.int64)
    pb = np.array([ib[k] for k in common], dtype=np.int64)
    if not common:
        return ["no sample is in both datasets' complete shards"], True
    same_action = np.ones(len(common), dtype=bool)
    for c in ACTION:
        same_action &= _equal(a_cols[c][pa_], b_cols[c][pb])
    pa_, pb = pa_[same_action], pb[same_action]
    lines = [
        f"{len(common)} samples in both; {int((~same_action).sum())} with other actions left out; {len(pa_)} compared"
    ]
    physics_ok = True
    for c in PHYSICS:
        differ = ~_equal(a_cols[c][pa_], b_cols[c][pb])
        if differ.any():
            physics_ok = False
            first = int(a_cols["sample_index"][pa_][np.flatnonzero(differ)[0]])
            lines.append(f"PHYSICS DIFFERS: {c} on {int(differ.sum())} samples (first: sample {first})")
    if physics_ok:
        lines.append(f"every physics column identical ({', '.join(PHYSICS)})")
    la, lb = a_cols["lifted_mass_g"][pa_], b_cols["lifted_mass_g"][pb]
    ok = np.isfinite(la) & np.isfinite(lb)
    strips = np.rint((la[ok] - lb[ok]) / strip_g).astype(int)
    lines.append(
        f"lifted_mass_g differs on {np.mean(strips != 0):.1%} of {int(ok.sum())} samples; "
        f"mean first - second {np.mean(la[ok] - lb[ok]):+.3f} g"
    )
    values, counts = np.unique(strips, return_counts=True)
    lines.append("first - second, in strips: " + ", ".join(f"{v:+d}: {n}" for v, n in zip(values, counts)))
    lines += ["", "| first's label | samples | differ | mean first - second g |", "|---|---|---|---|"]
    for lo, hi in RANGES_G:
        sel = (la[ok] >= lo) & (la[ok] < hi)
        name = f">= {lo:g} g" if np.isinf(hi) else f"{lo:g}-{hi:g} g"
        if sel.any():
            d = (la[ok] - lb[ok])[sel]
            lines.append(f"| {name} | {int(sel.sum())} | {np.mean(strips[sel] != 0):.0%} | {np.mean(d):+.2f} |")
        else:
            lines.append(f"| {name} | 0 | - | - |")
    return lines, physics_ok


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring); returns 1 when a physics column differs, else 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("first", type=Path, help="a dataset")
    p.add_argument("second", type=Path, help="a dataset of the same seed and scene")
    args = p.parse_args(argv)
    try:
        info_a, a_cols, _ = read_scalars(args.first)
        info_b, b_cols, _ = read_scalars(args.second)
    except GenerationError as e:
        p.error(str(e))
    cfg_a, cfg_b = config_from_info(info_a), config_from_info(info_b)
    if cfg_a.seed != cfg_b.seed or cfg_a.scene != cfg_b.scene:
        p.error(f"{args.first} and {args.second} differ in seed or scene: their rows are not the same grasps")
    print(
        f"first: {args.first.name} (lifted_label {cfg_a.episode.lifted_label}); "
        f"second: {args.second.name} (lifted_label {cfg_b.episode.lifted_label})"
    )
    lines, physics_ok = compare(a_cols, b_cols, 1e3 * cfg_a.scene.strip.mass_kg)
    print("\n".join(lines))
    return 0 if physics_ok else 1


if __name__ == "__main__":
    sys.exit(main())
