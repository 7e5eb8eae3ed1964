"""Piles continued under several physics variants, side by side: do they come to rest?

    python experiments/settle_compare.py RUNS/settle-creep-as-built RUNS/settle-creep-elliptic ... \\
        --out RUNS/settle-creep-compare.png

Each folder is an ``experiments/settle_sensitivity.py --creep-only`` run (its config.json names the
physics; the same piles in each). Per variant, the median over the piles of: the RMS vertex speed over
the last second of each interval, how far the strips moved from the stored state (mass-weighted RMS), and
the creep rate (moved RMS per second) over the last interval. A pile at rest has a creep rate near zero;
the stored piles met the rest criterion (RMS speed under 5 mm/s for 0.2 s) at t = 0.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import noodlesim  # noqa: F401  (first: CPU-kernel pins before numpy)
from noodlesim.plotting import pyplot, save_figure

import numpy as np


def load_run(folder: Path) -> tuple[str, list[dict]]:
    """(physics name, the piles' continued series, by pile) of a --creep-only run."""
    config = json.loads((folder / "config.json").read_text())
    series = [json.loads(f.read_text()) for f in sorted((folder / "piles").glob("pile-*-continued.json"))]
    if not series:
        raise SystemExit(f"{folder}: no continued piles (piles/pile-*-continued.json)")
    return str(config.get("physics", "as-built")), sorted(series, key=lambda s: s["pile"])


def _at(t: list[float], y: list[float], when: float) -> float:
    return float(y[int(np.argmin(np.abs(np.array(t) - when)))])


def mean_speed(s: dict, start: float, end: float) -> float:
    """Mean RMS vertex speed (mm/s) of one pile over (start, end] s."""
    t, v = np.array(s["t_s"]), np.array(s["rms_speed_mm_s"])
    keep = (t > start) & (t <= end + 1e-9)
    return float(v[keep].mean())


def summary(series: list[dict], times_s: list[float]) -> dict:
    """Medians over the piles at each time: speed over the last second before it, moved RMS, and the creep
    rate over the last interval (mm/s)."""
    out: dict = {"piles": [s["pile"] for s in series], "at": {}}
    for k, t in enumerate(times_s):
        start = times_s[k - 1] if k else 0.0
        moved = [_at(s["moved_t_s"], s["moved_rms_mm"], t) for s in series]
        moved_before = [_at(s["moved_t_s"], s["moved_rms_mm"], start) if k else 0.0 for s in series]
        out["at"][f"{t:g}"] = {
            "speed_mm_s": float(np.median([mean_speed(s, max(0.0, t - 1.0), t) for s in series])),
            "moved_rms_mm": float(np.median(moved)),
            "creep_mm_s": float(np.median([(a - b) / (t - start) for a, b in zip(moved, moved_before)])),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table, writes the figure and its .json; returns 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", type=Path, nargs="+", help="settle_sensitivity.py --creep-only folders")
    p.add_argument("--out", type=Path, required=True, help="the figure (.png); its .json beside it")
    args = p.parse_args(argv)
    runs = [load_run(f) for f in args.runs]
    piles = {tuple(s["pile"] for s in series) for _, series in runs}
    if len(piles) != 1:
        p.error(f"the runs continued other piles: {sorted(piles)}")
    times_s = sorted({float(t) for t in json.loads((args.runs[0] / "config.json").read_text())["times_s"]})
    until = min(min(s["until_s"] for s in series) for _, series in runs)
    times_s = [t for t in times_s if t <= until + 1e-9]
    table = {name: summary(series, times_s) for name, series in runs}
    head = " | ".join(f"{t:g} s" for t in times_s)
    print(f"{len(runs[0][1])} piles; cells: RMS speed over the last second mm/s / moved RMS mm / creep mm/s")
    print(f"| physics | {head} |")
    print("|---|" + "---|" * len(times_s))
    for name, s in table.items():
        cells = [
            f"{c['speed_mm_s']:.2f} / {c['moved_rms_mm']:.2f} / {c['creep_mm_s']:.2f}"
            for c in (s["at"][f"{t:g}"] for t in times_s)
        ]
        print(f"| {name} | " + " | ".join(cells) + " |")

    plt = pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, (name, series) in enumerate(runs):
        grid = np.array(series[0]["moved_t_s"])
        moved = np.median([np.interp(grid, s["moved_t_s"], s["moved_rms_mm"]) for s in series], axis=0)
        axes[1].plot(grid, moved, color=f"C{k}", label=name)
        t = np.array(series[0]["t_s"])
        speed = np.median([np.interp(t, s["t_s"], s["rms_speed_mm_s"]) for s in series], axis=0)
        width = max(1, int(round(0.2 / (t[1] - t[0]))))  # a 0.2 s running mean: the rest window
        smooth = np.convolve(speed, np.ones(width) / width, mode="valid")
        axes[0].plot(t[width - 1 :], smooth, color=f"C{k}", label=name)
    axes[0].axhline(5.0, color="k", ls="--", lw=0.8, label="rest criterion (5 mm/s)")
    axes[0].set(yscale="log", xlabel="continued (s)", ylabel="RMS vertex speed, median, 0.2 s mean (mm/s)")
    axes[1].set(xlabel="continued (s)", ylabel="moved from the stored state, RMS, median (mm)")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    fig.suptitle(f"Stored piles continued under each physics variant ({len(runs[0][1])} piles)", fontsize=11)
    fig.tight_layout()
    save_figure(fig, args.out, dpi=120)
    args.out.with_suffix(".json").write_text(json.dumps(table, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
