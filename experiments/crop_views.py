"""The same grasps' crops in several views of one dataset (``learn.recrop``), side by side.

    python experiments/crop_views.py RUNS/crop-70mm DATA RUNS/crop-150mm --rows 4 --out crops.png

Each column is a view (its crop side in the title), each pair of rows one grasp: RGB above, depth below
(height above the crop's median surface, the estimator's normalisation, on one colour scale), with the
gripper's opening at that grasp's width drawn as two ticks. The grasps are drawn at random (``--seed``)
from the rows every view holds, with at least one in each label range above 10 g where there is one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import noodlesim  # noqa: F401  (before numpy: it pins numpy's and torch's CPU kernels)
from noodlesim.plotting import pyplot, save_figure

import numpy as np


def draw(views: list[Path], rows: int, seed: int, out: Path) -> list[int]:
    """Draws the figure to ``out``; returns the sample indices shown."""
    plt = pyplot()

    from learn.data import crop_geometry, load_samples

    loaded = [load_samples(v, verbose=False) for v in views]
    common = set(loaded[0].sample_index.tolist())
    for s in loaded[1:]:
        common &= set(s.sample_index.tolist())
    if not common:
        raise SystemExit("error: the views hold no sample in common (views of one dataset?)")
    first = loaded[0]
    keep = np.isin(first.sample_index, sorted(common))
    rng = np.random.default_rng(seed)
    picks: list[int] = []
    for lo, hi in ((10, 30), (30, 60), (60, np.inf)):
        idx = np.flatnonzero(keep & (first.labels >= lo) & (first.labels < hi))
        if len(idx) and len(picks) < rows:
            picks.append(int(first.sample_index[rng.choice(idx)]))
    rest = [i for i in sorted(common) if i not in picks]
    picks += [int(i) for i in rng.choice(rest, size=max(0, rows - len(picks)), replace=False)]
    fig, axes = plt.subplots(2 * len(picks), len(views), figsize=(2.2 * len(views), 2.2 * 2 * len(picks)))
    axes = np.asarray(axes).reshape(2 * len(picks), len(views))
    for c, (view, s) in enumerate(zip(views, loaded, strict=True)):
        geo = crop_geometry(view)
        side_mm = geo["crop_side_m"] * 1000
        for r, k in enumerate(picks):
            i = int(np.flatnonzero(s.sample_index == k)[0])
            depth = s.depth_m[i].astype(np.float64)
            height_mm = (np.median(depth) - depth) * 1000  # above the median surface
            width_mm = s.actions[i, 0]
            ax_rgb, ax_d = axes[2 * r, c], axes[2 * r + 1, c]
            ax_rgb.imshow(s.rgb[i], interpolation="nearest")
            ax_d.imshow(height_mm, cmap="viridis", vmin=-20, vmax=20, interpolation="nearest")
            px_per_mm = geo["crop_px"] / side_mm
            centre = (geo["crop_px"] - 1) / 2
            for ax in (ax_rgb, ax_d):
                for sign in (-1, 1):  # the fingers' opening along image x
                    u = centre + sign * width_mm / 2 * px_per_mm
                    ax.plot([u, u], [centre - 3, centre + 3], color="w", lw=1.5)
                ax.set_xlim(-0.5, geo["crop_px"] - 0.5)  # ticks beyond the crop stay off the image
                ax.set_ylim(geo["crop_px"] - 0.5, -0.5)
                ax.set_xticks([])
                ax.set_yticks([])
            if r == 0:
                ax_rgb.set_title(f"{side_mm:g} mm, {geo['crop_px']} px", fontsize=9)
            if c == 0:
                ax_rgb.set_ylabel(f"#{k}: {s.labels[i]:.1f} g", fontsize=8)
                ax_d.set_ylabel(f"width {width_mm:.0f} mm", fontsize=8)
    fig.suptitle("the same grasps in each view (depth: height above the median surface, -20..20 mm)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.985))  # room for the title above the column heads
    save_figure(fig, out, dpi=100)
    return picks


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): draws the figure to ``--out``; returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("views", type=Path, nargs="+", help="a dataset and learn.recrop views of it")
    ap.add_argument("--rows", type=int, default=4, help="grasps to show (1-12)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = ap.parse_args(argv)
    if not 1 <= args.rows <= 12:
        ap.error(f"--rows: must be an integer in [1, 12], got {args.rows}")
    missing = [str(v) for v in args.views if not (v / "meta" / "info.json").is_file()]
    if missing:
        ap.error(f"views: not a dataset (no meta/info.json): {', '.join(missing)}")
    picks = draw(args.views, args.rows, args.seed, args.out)
    print(f"wrote {args.out}: samples {', '.join(map(str, picks))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
