"""Does an estimator trained on exact renders survive a real depth sensor, and does training through the
sensor model (noodlesim.sensor) recover what it loses? No simulation: the crops are cut again from the
dataset's own piles, rendered once and seen through each sensor preset.

    python experiments/sensor_robustness.py --data DATA/noodlesim-20k-0.3 --out RUNS/sensor --epochs 15

1. The dataset's complete shards are frozen first (``learn.data.frozen_view``: OUT/data, hard links), so a
   generation still running adds nothing to the study and a rerun reads the same rows. The rows of the
   non-test piles (learn's pile split: ``test_pile_mask`` at ``--test-fraction``), their
   validation piles drawn as ``examples/my_estimator.py`` draws them (``split_by_pile``, 20%, ``--seed``).
2. Each pile's top-down frame is rendered from its snapshot (``DATA/piles``) and seen through every preset
   of ``--sensors`` (seeded per pile: ``noodlesim.sensor.view_rng(seed, pile, 0)``, as ``noodlesim bench``
   does); each row's crop is cut at its (x, y) and stored as the dataset stores crops (8-bit RGB, depth in
   0.1 mm). The exact preset's crops are compared with the dataset's own, a check of the pipeline
   (the matches are counted and reported; a mismatch does not stop the run).
3. The CNN of ``examples/my_estimator.py`` is trained on the training rows' crops of each preset of
   ``--train-on`` for a fixed ``--epochs`` (no epoch is chosen on the validation piles, so their figures
   are not selected on), then scored on the validation rows' crops of every preset: NLL, MAE, bias, MAE per
   range of the true label, and how far its predicted means move from those on the exact crops. Two
   controls say how much it reads depth at all: the exact crops with each crop's depth set to its median
   (level kept, shape gone) and to one median (no depth).

Writes OUT/results.json, OUT/results.md and OUT/sensor-robustness.png (an example crop through each
sensor, and the validation MAE and NLL per training and scoring sensor).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import noodlesim  # noqa: F401  (first: CPU-kernel pins and MUJOCO_GL before numpy, torch and mujoco)
from noodlesim import plugins, sensor, snapshot
from noodlesim.plotting import pyplot, save_figure
from noodlesim.rendering import RgbdCamera, crop_rgbd
from noodlesim.sample import DEPTH_UNITS_PER_M, crop_to_uint8_rgb, depth_to_uint16

import numpy as np
import torch
from tqdm import tqdm

import learn  # noqa: F401  (torch before any MuJoCo EGL context)
from learn.data import NoodleDataset, Samples, frozen_view, load_samples, split_by_pile, test_pile_mask

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "my_estimator.py"
RANGES_G = ((10.0, 30.0), (30.0, 60.0), (60.0, math.inf))


def sensor_config(name: str) -> sensor.SensorNoiseConfig:
    """A preset, or ``PRESET*K``: the preset with its disparity noise K times larger (a sweep of how much
    noise the estimator tolerates; the correlation, units and shadows stay)."""
    base, _, scale = name.partition("*")
    cfg = sensor.sensor_preset(base, "--sensors")
    if not scale:
        return cfg
    try:
        k = float(scale)
    except ValueError:
        raise SystemExit(f"--sensors: {name!r}: the factor after * must be a number") from None
    return replace(cfg, disparity_rms_px=cfg.disparity_rms_px * k)


def sensor_crops(data: Path, samples: Samples, names: list[str], seed: int, progress: bool = True) -> dict:
    """{preset: (rgb (N, 50, 50, 3) uint8, depth_m (N, 50, 50) float32)} for the rows of ``samples``, cut
    from each pile's frame as the preset sees it, stored as a dataset stores them."""
    out = {n: (np.zeros_like(samples.rgb), np.zeros_like(samples.depth_m)) for n in names}
    configs = {n: sensor_config(n) for n in names}
    scene = camera = None
    piles = np.unique(samples.pile_index)
    try:
        for p in tqdm(piles, desc="piles", unit="pile", disable=not progress):
            snap = snapshot.load(data / "piles" / f"pile-{int(p):06d}.npz")
            scene, state = snapshot.restore(snap, scene)
            if camera is None:
                camera = RgbdCamera(scene.model, scene.config.camera)
            exact = camera.render(state)
            rows = np.flatnonzero(samples.pile_index == p)
            for n in names:
                frame = sensor.observe(exact, configs[n], sensor.view_rng(seed, int(p), 0))
                for r in rows:
                    width_mm, depth_m, x_m, y_m = samples.actions[r]
                    crop = crop_rgbd(frame, float(x_m), float(y_m), scene.config.camera)
                    out[n][0][r] = crop_to_uint8_rgb(crop)
                    out[n][1][r] = depth_to_uint16(crop[..., 3]).astype(np.float32) / DEPTH_UNITS_PER_M
    finally:
        if camera is not None:
            camera.close()
    return out


def with_crops(samples: Samples, crops: tuple[np.ndarray, np.ndarray]) -> Samples:
    """``samples`` with its crops replaced by ``crops`` (rgb, depth_m), as :func:`sensor_crops` gives them."""
    return replace(samples, rgb=crops[0], depth_m=crops[1])


def depth_controls(s: Samples) -> dict[str, np.ndarray]:
    """What the estimator takes from depth at all: each exact crop's depth replaced by its own median
    (its level kept, its shape gone), and by the median over all crops (depth gone)."""
    own = np.median(s.depth_m, axis=(1, 2), keepdims=True)
    return {
        "depth: each crop's median": np.broadcast_to(own, s.depth_m.shape).astype(np.float32),
        "depth: one median": np.full_like(s.depth_m, float(np.median(s.depth_m))),
    }


def train_cnn(train: Samples, epochs: int, seed: int, progress: bool = True) -> tuple[Any, float]:
    """The example's CNN trained on ``train`` for ``epochs`` epochs (the last one kept); (model, wall s)."""
    from torch.utils.data import DataLoader

    ex = sys.modules[plugins.resolve(f"{EXAMPLE}:CropCnn", "example").__module__]
    torch.manual_seed(seed)
    data = NoodleDataset(train)
    loader = DataLoader(data, batch_size=64, shuffle=True, generator=torch.Generator().manual_seed(seed))
    model = ex.CropCnn()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    t0 = time.perf_counter()
    for _ in tqdm(range(epochs), desc="epochs", unit="epoch", leave=False, disable=not progress):
        for rgb, depth, actions, y in loader:
            loss = ex.gaussian_nll(*model.head_of(model.encode(rgb, depth), actions), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
    model.eval()
    return model, time.perf_counter() - t0


@torch.no_grad()
def predict(model: Any, s: Samples) -> tuple[np.ndarray, np.ndarray]:
    """``model``'s predicted mean and std (g, (N,) each) for the rows of ``s``."""
    d = NoodleDataset(s)
    mean, log_std = model.head_of(model.encode(d.rgb, d.depth), d.actions)
    return mean.numpy().astype(np.float64), log_std.exp().numpy().astype(np.float64)


def scores(mean: np.ndarray, std: np.ndarray, y: np.ndarray, exact_mean: np.ndarray) -> dict:
    """Gaussian NLL, MAE, bias and mean std (g) of predictions against the labels ``y``, the mean |difference|
    from the means on the exact crops (``exact_mean``), and the MAE per range of RANGES_G ([lo, hi); NaN if empty)."""
    nll = np.log(std) + 0.5 * ((y - mean) / std) ** 2 + 0.5 * math.log(2 * math.pi)
    out = {
        "nll": float(nll.mean()),
        "mae_g": float(np.abs(mean - y).mean()),
        "bias_g": float((mean - y).mean()),
        "mean_std_g": float(std.mean()),
        "shift_from_exact_g": float(np.abs(mean - exact_mean).mean()),
    }
    for lo, hi in RANGES_G:
        m = (y >= lo) & (y < hi)
        out[f"mae_g_{lo:g}_{hi:g}"] = float(np.abs(mean[m] - y[m]).mean()) if m.any() else math.nan
    return out


def figure(path: Path, crops: dict, example_row: int, results: dict, names: list[str]) -> None:
    """Top: one validation crop's depth through every sensor. Bottom: each trained model's validation MAE
    and NLL on every sensor's crops, less its own on the exact crops."""
    plt = pyplot()

    fig = plt.figure(figsize=(max(8.0, 2.2 * len(names)), 6.6), constrained_layout=True)
    grid = fig.add_gridspec(2, len(names))
    depths = [crops[n][1][example_row] * 1e3 for n in names]
    lo, hi = float(min(d.min() for d in depths)), float(max(d.max() for d in depths))
    for i, n in enumerate(names):
        ax = fig.add_subplot(grid[0, i])
        im = ax.imshow(depths[i], cmap="turbo_r", vmin=lo, vmax=hi)
        ax.set_title(n, fontsize=9)
        ax.axis("off")
    fig.colorbar(im, ax=fig.axes[len(names) - 1], label="depth (mm)", shrink=0.8)
    half = len(names) // 2
    for j, (metric, label) in enumerate((("mae_g", "MAE minus on exact crops (g)"), ("nll", "NLL minus on exact"))):
        ax = fig.add_subplot(grid[1, : half or 1] if j == 0 else grid[1, half:])
        for t, r in results.items():
            sc = r["scored_on"]
            ax.plot(names, [sc[n][metric] - sc["none"][metric] for n in names], "o-", label=f"trained on {t}")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xlabel("validation crops seen through")
        ax.set_ylabel(label)
        ax.tick_params(axis="x", labelsize=8)
        if j == 0:
            ax.legend(fontsize=8)
    save_figure(fig, path, dpi=110)


def main(argv: list[str] | None = None) -> None:
    """CLI entry point (see the module docstring): writes the three files to ``--out``, prints the table."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True, help="a noodlesim generate dataset (its piles/ are rendered)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument(
        "--sensors",
        default="none,d435,d435-shadows",
        help="presets to score on, none first; PRESET*K: the preset with K times its disparity noise",
    )
    p.add_argument("--train-on", default="none,d435-shadows", help="presets whose training crops train a model")
    p.add_argument("--epochs", type=int, default=15)
    p.add_argument("--seed", type=int, default=0, help="the validation piles, the training and the sensor noise")
    p.add_argument("--test-fraction", type=float, default=0.2, help="learn's test piles, left out")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    names = [n.strip() for n in args.sensors.split(",") if n.strip()]
    train_on = [n.strip() for n in args.train_on.split(",") if n.strip()]
    for n in {*names, *train_on}:
        sensor_config(n)
    if names[0] != "none" or not set(train_on) <= set(names):
        raise SystemExit("--sensors must start with none and hold every --train-on preset")
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    view, frozen = frozen_view(args.data, args.out)
    samples = load_samples(view, verbose=False)
    keep = np.flatnonzero(~test_pile_mask(samples.pile_index, args.test_fraction))
    samples = samples.subset(keep)
    tr, va = split_by_pile(samples.pile_index, 0.2, args.seed)
    crops = sensor_crops(args.data, samples, names, args.seed, not args.no_progress)
    same_rgb = np.all(crops["none"][0] == samples.rgb, axis=(1, 2, 3))
    same_depth = np.all(np.abs(crops["none"][1] - samples.depth_m) <= 0.5 / DEPTH_UNITS_PER_M, axis=(1, 2))
    render_s = time.perf_counter() - t0
    y_val = samples.labels[va]
    results: dict = {}
    for t in train_on:
        model, wall_s = train_cnn(
            with_crops(samples, crops[t]).subset(tr), args.epochs, args.seed, not args.no_progress
        )
        preds = {n: predict(model, with_crops(samples, crops[n]).subset(va)) for n in names}
        exact_mean = preds["none"][0]
        val_exact = with_crops(samples, crops["none"]).subset(va)
        controls = {
            name: predict(model, replace(val_exact, depth_m=d)) for name, d in depth_controls(val_exact).items()
        }
        results[t] = {
            "train_wall_s": wall_s,
            "scored_on": {n: scores(m, s, y_val, exact_mean) for n, (m, s) in preds.items()},
            "controls": {n: scores(m, s, y_val, exact_mean) for n, (m, s) in controls.items()},
        }
    record = {
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "frozen": frozen,
        "rows": {"train": int(len(tr)), "val": int(len(va)), "piles": int(len(np.unique(samples.pile_index)))},
        "val_piles": int(len(np.unique(samples.pile_index[va]))),
        "exact_crops_equal_stored": {"rgb": int(same_rgb.sum()), "depth": int(same_depth.sum()), "of": len(samples)},
        "render_s": render_s,
        "sensors": {n: sensor_config(n).to_dict() for n in names},
        "results": results,
        "constant_mae_g": float(np.abs(samples.labels[tr].mean() - y_val).mean()),
    }
    (args.out / "results.json").write_text(json.dumps(record, indent=2) + "\n")
    cols = ["nll", "mae_g", "bias_g", "mae_g_10_30", "mae_g_30_60", "mae_g_60_inf", "mean_std_g", "shift_from_exact_g"]
    lines = [
        f"{len(tr)} training and {len(va)} validation rows ({record['val_piles']} validation piles); the exact "
        f"crops cut again equal the stored ones in {same_rgb.sum()}/{len(samples)} rows (RGB) and "
        f"{same_depth.sum()}/{len(samples)} (depth, to 0.05 mm); training mean's MAE {record['constant_mae_g']:.2f} g.",
        "",
        "| trained on | scored on | " + " | ".join(cols) + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    for t, r in results.items():
        for n, sc in [*r["scored_on"].items(), *(("control: " + k, v) for k, v in r["controls"].items())]:
            lines.append(f"| {t} | {n} | " + " | ".join(f"{sc[c]:.3f}" for c in cols) + " |")
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    val_rows = va[np.argsort(-y_val)]
    figure(args.out / "sensor-robustness.png", crops, int(val_rows[len(val_rows) // 4]), results, names)
    print("\n".join(lines))
    print(f"-> {args.out}/results.md, results.json, sensor-robustness.png ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
