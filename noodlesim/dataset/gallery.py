"""A gallery of a dataset's grasps: what the estimator sees, row by row of the label.

``noodlesim summarize`` writes it beside the summary figure (``DIR/meta/crops.png``) and the dataset
card shows it. For each range of the body-mass label (empty, 0-10, 10-30, 30-60 and above 60 g) it draws
up to ``per_range`` unflagged samples, chosen at random with a fixed seed and shown lightest first: the
RGB crop with the finger circle (the commanded width, around the grasp centre at the crop's centre),
and under it the depth crop as the height above the crop's median surface. Each tile names the label
and the action. Only the shards that hold a chosen sample are read for their crops.
"""

from __future__ import annotations

from pathlib import Path

from noodlesim.dataset import schema
from noodlesim.dataset.generate import GenerationError, config_from_info, read_info
from noodlesim.plotting import pyplot, save_figure
from noodlesim.sample import decode_depth_png, decode_rgb_png

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

#: (name, low, high) of the body-mass label in g: "empty" is exactly 0, the others are (low, high]
LABEL_RANGES_G = (
    ("empty", 0.0, 0.0),
    ("0-10 g", 0.0, 10.0),
    ("10-30 g", 10.0, 30.0),
    ("30-60 g", 30.0, 60.0),
    ("> 60 g", 60.0, float("inf")),
)
GALLERY_FILE = "crops.png"


def choose(
    sample_index: np.ndarray, lifted_mass_g: np.ndarray, ok: np.ndarray, per_range: int, seed: int = 0
) -> dict[str, list[int]]:
    """Up to ``per_range`` sample indices per label range among the ``ok`` rows (seeded, lightest first)."""
    rng = np.random.default_rng(seed)
    lifted = np.asarray(lifted_mass_g, dtype=float)
    out = {}
    for name, lo, hi in LABEL_RANGES_G:
        sel = ok & np.isfinite(lifted) & ((lifted == 0.0) if hi == 0.0 else (lifted > lo) & (lifted <= hi))
        rows = np.flatnonzero(sel)
        if len(rows) > per_range:
            rows = rng.choice(rows, per_range, replace=False)
        rows = rows[np.argsort(lifted[rows], kind="stable")]
        out[name] = [int(sample_index[r]) for r in rows]
    return out


def read_crops(root: str | Path, wanted: set[int], info: dict | None = None) -> dict[int, dict]:
    """The rows of ``wanted`` sample indices: their action, label and decoded crops (``crop_rgb`` (H, W, 3)
    uint8, ``crop_depth_m`` (H, W) float32, m along the optical axis). Only the shards holding them are
    read for the image columns. ``info``: the dataset's ``meta/info.json``, if already read."""
    info = read_info(root) if info is None else info
    cfg = config_from_info(info)
    lay = schema.Layout(root)
    columns = ["sample_index", "x_m", "y_m", "width_mm", "depth_m", "lifted_mass_g", "crop_rgb_png", "crop_depth_png"]
    out: dict[int, dict] = {}
    for i in range(cfg.n_shards):
        path = lay.shard(i)
        if len(out) == len(wanted) or not path.exists():
            continue
        try:
            index = pq.read_table(path, columns=["sample_index"]).column(0).to_pylist()
            if not wanted.intersection(index):
                continue
            for row in pq.read_table(path, columns=columns).to_pylist():
                if row["sample_index"] in wanted:
                    row["crop_rgb"] = decode_rgb_png(row.pop("crop_rgb_png"))
                    row["crop_depth_m"] = decode_depth_png(row.pop("crop_depth_png"))
                    out[row["sample_index"]] = row
        except (OSError, pa.ArrowException, ValueError) as e:
            raise GenerationError(
                f"{path}: unreadable shard ({type(e).__name__}: {e}); run `noodlesim validate`"
            ) from e
    return out


def crop_gallery(
    root: str | Path,
    path: str | Path,
    sample_index: np.ndarray,
    lifted_mass_g: np.ndarray,
    ok: np.ndarray,
    per_range: int = 6,
    seed: int = 0,
) -> Path | None:
    """Writes the gallery PNG to ``path`` from the dataset's scalar columns (as
    :func:`noodlesim.dataset.summarize.read_scalars` gives them); None (nothing written) when no row is
    unflagged."""
    chosen = choose(sample_index, lifted_mass_g, ok, per_range, seed)
    if not any(chosen.values()):
        return None
    info = read_info(root)
    rows = read_crops(root, {k for ks in chosen.values() for k in ks}, info)
    camera = info.get("camera", {})
    side_mm = 1e3 * float(camera.get("crop_side_m", 0.1))

    plt = pyplot()
    from matplotlib.patches import Circle

    ranges = [name for name, ks in chosen.items() if ks]
    cols = max(len(chosen[n]) for n in ranges)
    fig, axes = plt.subplots(
        2 * len(ranges), cols, figsize=(1.9 * max(cols, 4), 2.05 * 2 * len(ranges) + 0.5), squeeze=False
    )
    for ax in axes.flat:
        ax.set_axis_off()
    relief_mm = 20.0  # the colour scale of the depth tiles: +/- this height about the median surface
    for r, name in enumerate(ranges):
        for c, k in enumerate(chosen[name]):
            row = rows[k]
            rgb, depth = row["crop_rgb"], row["crop_depth_m"]
            px_per_mm = rgb.shape[1] / side_mm
            centre = ((rgb.shape[1] - 1) / 2, (rgb.shape[0] - 1) / 2)
            top, bottom = axes[2 * r, c], axes[2 * r + 1, c]
            top.imshow(rgb, interpolation="nearest")
            top.add_patch(Circle(centre, row["width_mm"] / 2 * px_per_mm, fill=False, color="yellow", lw=1.2, ls="--"))
            top.set_title(
                f"#{k}: {row['lifted_mass_g']:.1f} g\nw {row['width_mm']:.0f} mm, d {1e3 * row['depth_m']:.1f} mm",
                fontsize=7,
            )
            height_mm = 1e3 * (np.median(depth) - depth)
            bottom.imshow(height_mm, cmap="viridis", vmin=-relief_mm, vmax=relief_mm, interpolation="nearest")
            bottom.add_patch(
                Circle(centre, row["width_mm"] / 2 * px_per_mm, fill=False, color="white", lw=0.8, ls="--")
            )
        axes[2 * r, 0].text(
            -0.12, 0.0, name, transform=axes[2 * r, 0].transAxes, rotation=90, ha="right", va="center", fontsize=10
        )
    fig.suptitle(
        f"{Path(root).name}: grasps by lifted mass, crops {side_mm:.0f} mm wide\n"
        f"RGB with the finger circle; below it, the height above the crop's median (+/-{relief_mm:.0f} mm)",
        fontsize=9,
    )
    fig.tight_layout(rect=(0.03, 0, 1, 1 - 0.5 / fig.get_figheight()))
    return save_figure(fig, path, dpi=90)
