"""A learning curve: estimator runs trained on nested shares of the same training piles, scored on the
same validation piles, beside the baselines fitted on each run's own training rows.

    python experiments/learning_curve.py RUNS/study/frac0.25-e2e RUNS/study/frac0.5-e2e RUNS/study/e2e \\
        --split val --forecast-rows 12000 --out RUNS/learning-curve

Each run is a ``learn.train estimator`` run (or a ``learn.ensemble`` directory); ``--train-pile-fraction``
makes the nested shares. Its ``learn.evaluate`` result on ``--split`` of its own dataset is reused from
``RUN/eval-SPLIT/metrics.json`` (made there if missing). Each result's baselines (ridge: ``linear``, and
``gbm``) were fitted on that run's training rows, so every model is on the same footing at each size.
All runs must hold out the same rows (checked).

Per training size it tables NLL and MAE overall, and MAE, NLL and the mean predicted std (the model's
spread) in each range of the true label above 10 g. ``--forecast-rows N`` fits each quantity's change per
doubling of the training rows (least squares on log2 of the rows) and extrapolates it to N rows: a rough
guide to what more data would buy, no more (a curve flattens as the spread left is the labels' own).

Writes ``--out``/``learning-curve.md`` (also printed), ``.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import noodlesim  # noqa: F401  (before numpy: it pins numpy's and torch's CPU kernels)
from noodlesim.plotting import pyplot, save_figure

import numpy as np

MODELS = ("learned", "linear", "gbm")
NAMES = {"learned": "estimator", "linear": "ridge", "gbm": "gbm"}
RANGES = ("10-30", "30-60", ">60")


def result_of(run: Path, split: str) -> dict:
    """``learn.evaluate``'s result of ``run`` on ``split`` of its own dataset, reused when already made."""
    from learn.evaluate import evaluate_cached, learned_run

    return evaluate_cached(run, learned_run(run).data(), split)


def point(res: dict) -> dict:
    """One size's figures: {model: {"nll", "mae_g", and per range {"mae_g", "nll", "mean_std_g", "n"}}}."""
    out = {}
    for model in MODELS:
        m = res["metrics"][model]
        ranges = {
            r: {k: res["by_label_range"][model][r].get(k) for k in ("mae_g", "nll", "mean_std_g", "n")} for r in RANGES
        }
        out[model] = {"nll": m["nll"], "mae_g": m["mae_g"], "mean_std_g": m["mean_std_g"], "ranges": ranges}
    return out


def per_doubling(rows: list[int], values: list[float]) -> float:
    """Least-squares slope of ``values`` against log2(``rows``): the change per doubling of the data."""
    if len(rows) < 2:
        return float("nan")
    return float(np.polyfit(np.log2(np.asarray(rows, float)), np.asarray(values, float), 1)[0])


def forecast(rows: list[int], values: list[float], at_rows: int) -> float:
    """The log-linear fit of ``values`` against log2(``rows``) at ``at_rows``."""
    if len(rows) < 2:
        return float("nan")
    slope, intercept = np.polyfit(np.log2(np.asarray(rows, float)), np.asarray(values, float), 1)
    return float(slope * np.log2(at_rows) + intercept)


def series(points: list[dict], model: str, key: str, rng: str | None = None) -> list[float]:
    """``model``'s ``key`` at each point: overall, or in the label range ``rng``."""
    return [p[model][key] if rng is None else p[model]["ranges"][rng][key] for p in points]


def markdown(rows: list[int], points: list[dict], names: list[str], n_rows: int, where: str, at: int | None) -> str:
    """The report: a line per training size and model and, with two sizes or more, each quantity's change
    per doubling (with ``at``, also the fit's value at ``at`` rows)."""
    head = "| training rows | run | model | NLL | MAE g | " + " | ".join(f"{r} g: MAE / NLL / std" for r in RANGES)
    lines = [
        f"Learning curve on the {where} piles ({n_rows} rows); std: the mean predicted standard deviation (g).",
        "",
        head + " |",
        "|" + "---|" * (5 + len(RANGES)),
    ]
    for n, name, p in zip(rows, names, points, strict=True):
        for model in MODELS:
            cells = [f"{p[model]['nll']:.3f}", f"{p[model]['mae_g']:.2f}"]
            for r in RANGES:
                v = p[model]["ranges"][r]
                cells.append(f"{v['mae_g']:.2f} / {v['nll']:.3f} / {v['mean_std_g']:.2f}" if v["n"] else "-")
            lines.append(f"| {n:,} | {name} | {NAMES[model]} | " + " | ".join(cells) + " |")
    if len(rows) > 1:
        lines += [
            "",
            "Change per doubling of the training rows (least squares on log2 of the rows)"
            + (f", and the fit's value at {at:,} rows" if at else "")
            + ":",
            "",
        ]
        lines += [
            "| model | quantity | per doubling |" + (" forecast |" if at else ""),
            "|---|---|---|" + ("---|" if at else ""),
        ]
        quantities: list[tuple[str, str, str | None]] = [("NLL", "nll", None), ("MAE g", "mae_g", None)]
        for key, label in (("mae_g", "MAE"), ("nll", "NLL"), ("mean_std_g", "std")):
            quantities += [(f"{r} g {label}", key, r) for r in RANGES]
        for model in MODELS:
            for label, key, rng in quantities:
                v = series(points, model, key, rng)
                cell = f"| {NAMES[model]} | {label} | {per_doubling(rows, v):+.3f} |"
                lines.append(cell + (f" {forecast(rows, v, at):.3f} |" if at else ""))
    return "\n".join(lines)


def plot(path: Path, rows: list[int], points: list[dict], where: str) -> None:
    """The figure at ``path``: NLL and MAE overall, MAE per range and the 30-60 g predicted std against the
    training rows (log2 axis), a line per model."""
    plt = pyplot()

    panels: list[tuple[str, str, str | None]] = [("NLL overall", "nll", None), ("MAE overall (g)", "mae_g", None)]
    panels += [(f"MAE {r} g (g)", "mae_g", r) for r in RANGES] + [("predicted std, 30-60 g (g)", "mean_std_g", "30-60")]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, (title, key, rng) in zip(axes.flat, panels, strict=True):
        for model, style in zip(MODELS, ("o-", "s--", "^:"), strict=True):
            ax.plot(rows, series(points, model, key, rng), style, label=NAMES[model])
        ax.set_xscale("log", base=2)
        ax.set_xticks(rows, [f"{n:,}" for n in rows])
        ax.set(title=title, xlabel="training rows")
        ax.grid(alpha=0.3)
    axes.flat[0].legend()
    fig.suptitle(f"Learning curve on the {where} piles (baselines fitted on each run's training rows)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): writes the three files to ``--out``; returns 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="estimator runs (or ensembles) on nested training shares")
    p.add_argument("--split", default="val", choices=("val", "test"))
    p.add_argument("--forecast-rows", type=int, default=None, help="extrapolate each quantity to this many rows")
    p.add_argument("--out", type=Path, required=True, help="folder for learning-curve.md, .json and .png")
    args = p.parse_args(argv)
    if args.forecast_rows is not None and args.forecast_rows < 1:
        p.error(f"--forecast-rows: must be a positive number of rows, got {args.forecast_rows}")
    from learn.runs import RunError

    found = []
    try:
        for run in args.runs:
            res = result_of(run, args.split)
            found.append((int(res["n_train_baselines"]), run, res))
    except (RunError, ValueError, OSError) as e:
        p.error(str(e))
    if len({res["rows"] for _, _, res in found}) > 1:
        p.error(f"the runs hold out different {args.split} rows: {sorted({res['rows'] for _, _, res in found})}")
    found.sort(key=lambda f: f[0])
    rows = [n for n, _, _ in found]
    if len(set(rows)) < len(rows):
        p.error(f"two runs were trained on the same number of rows ({rows}): a curve needs one run per size")
    points = [point(res) for _, _, res in found]
    where = "validation" if args.split == "val" else "test"
    text = markdown(rows, points, [r.name for _, r, _ in found], found[0][2]["n_test"], where, args.forecast_rows)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "learning-curve.md").write_text(text + "\n")
    # runs, rows and points in one order (by training rows), whatever the order on the command line
    record = {"split": args.split, "rows": rows, "runs": [str(r) for _, r, _ in found], "points": points}
    (args.out / "learning-curve.json").write_text(json.dumps(record, indent=1) + "\n")
    plot(args.out / "learning-curve.png", rows, points, where)
    print(f"wrote {args.out}/learning-curve.md, .json, .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
