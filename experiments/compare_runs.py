"""Estimator runs and ensembles side by side on one split of their dataset, as a markdown table.

    python experiments/compare_runs.py --data RUNS/study/data RUNS/study/e2e RUNS/study/ens3-e2e \\
        --split val --members --out RUNS/levers-val.md --plot RUNS/levers-val.png

Each run (a ``learn.train estimator`` run, a ``learn.ensemble`` directory or a ``learn.calibrate``
one) is scored by ``learn.evaluate`` on ``--split``: ``val`` to choose between levers, ``test`` only for
figures no choice will read. A result already in ``RUN/eval-SPLIT/metrics.json`` for the same data is
reused; otherwise it is made there. ``--members`` adds a row per ensemble member and the members' mean
+/- sample SD: one seed's difference between two levers is often within that spread. Every run must
hold out the same piles; the baselines are those of the first run (fitted on its training piles).

``--own-data`` scores each run on the dataset it was trained on (its ``config.json``'s) instead of
``--data``: runs trained on ``learn.recrop`` views of one dataset hold the same rows with other crops,
and each must be shown its own. The rows must still be the same (checked), and the baselines are still
the first run's, on its data (list the run on ``--data``'s own crops first).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import noodlesim  # noqa: F401  (before numpy: it pins numpy's and torch's CPU kernels)
from noodlesim.plotting import pyplot, save_figure

import numpy as np


def result_of(run: Path, data: Path, split: str) -> dict:
    """``learn.evaluate``'s result of ``run`` on ``split`` of ``data``, reused from ``RUN/eval-SPLIT``
    when it was made on the same data and split."""
    from learn.evaluate import evaluate_cached

    return evaluate_cached(run, data, split)


def own_data(run: Path) -> Path:
    """The dataset ``run`` (a run, an ensemble or a calibrated run) was trained on."""
    from learn.evaluate import learned_run

    return learned_run(run).data()


def run_names(runs: list[Path]) -> dict[Path, str]:
    """Each run's row name: its folder's name, or ``parent/name`` where two runs share a folder name
    (the same variant in two studies)."""
    leaf = [r.name for r in runs]
    return {r: (f"{r.parent.name}/{r.name}" if leaf.count(r.name) > 1 else r.name) for r in runs}


def spread_row(name: str, results: list[dict]) -> str:
    """A markdown row of the mean +/- sample SD of several results' learned figures."""
    from learn.evaluate import RANGES_ABOVE_10G

    def ms(values: list[float], digits: int, sign: str = "") -> str:
        v = np.asarray(values, float)
        sd = v.std(ddof=1) if len(v) > 1 else 0.0
        return f"{v.mean():{sign}.{digits}f} ± {sd:.{digits}f}"

    learned = [r["metrics"]["learned"] for r in results]
    cells = [
        ms([m["nll"] for m in learned], 3),
        ms([m["mae_g"] for m in learned], 2),
        ms([m["bias_g"] for m in learned], 2, "+"),
    ]
    for rng in RANGES_ABOVE_10G:
        per = [r["by_label_range"]["learned"][rng] for r in results]
        if not all(p["n"] for p in per):
            cells.append("-")
            continue
        cells.append(f"{ms([p['mae_g'] for p in per], 2)} / {ms([p['nll'] for p in per], 2)}")
    return f"| {name} | " + " | ".join(cells) + " |"


def plot(path: Path, results: dict[str, dict], members: dict[str, list[dict]], split: str) -> None:
    """MAE and NLL overall and per label range above 10 g: a bar per run and per baseline but the
    constant one (off the scale), a dot per member."""
    plt = pyplot()

    from learn.evaluate import BASELINES, RANGES_ABOVE_10G

    first = next(iter(results.values()))
    groups = ["all", *RANGES_ABOVE_10G]

    def value(res: dict, model: str, group: str, key: str) -> float:
        return res["metrics"][model][key] if group == "all" else res["by_label_range"][model][group].get(key, np.nan)

    bars = [(name, res, "learned") for name, res in results.items()]
    bars += [(f"baseline {b}", first, b) for b in BASELINES if b != "constant"]  # (its 25-55 g MAE: in the table)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    width = 0.8 / len(bars)
    x = np.arange(len(groups))
    for k, (name, res, model) in enumerate(bars):
        for ax, key in zip(axes, ("mae_g", "nll"), strict=True):
            ax.bar(x + k * width, [value(res, model, g, key) for g in groups], width, label=name)
            for m in members.get(name, []):
                ax.plot(x + k * width, [value(m, "learned", g, key) for g in groups], "k.", ms=4)
    n = {g: first["n_test"] if g == "all" else first["by_label_range"]["learned"][g]["n"] for g in groups}
    where = "validation" if split == "val" else "test"
    for ax, title in zip(axes, ("MAE (g)", "NLL (nats)"), strict=True):
        ax.set_xticks(x + 0.4 - width / 2, [f"{g}{'' if g == 'all' else ' g'}\nn={n[g]}" for g in groups])
        ax.set_title(f"{title} on the {where} piles (dots: ensemble members)")
    handles, labels = axes[0].get_legend_handles_labels()
    rows = -(-len(labels) // 3)  # the legend below both panels, 3 columns, off the bars
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.035 * rows + 0.01, 1, 1))
    save_figure(fig, path, dpi=110)


def compare(
    runs: list[Path], data: Path, split: str, members: bool, plot_to: Path | None = None, own: bool = False
) -> str:
    """The markdown table (see the module's docstring); with ``plot_to``, also :func:`plot` there; with
    ``own``, each run scored on its own dataset (``--own-data``)."""
    from learn.ensemble import is_ensemble, member_runs
    from learn.evaluate import BASELINES, METRICS_TABLE_HEAD, metrics_row
    from learn.runs import RunError

    rows, first = [], None
    names = run_names(runs)
    results: dict[str, dict] = {}
    each_of: dict[str, list[dict]] = {}
    for run in runs:
        run_data = own_data(run) if own else data
        res = result_of(run, run_data, split)
        piles = res["rows"]
        if first is None:
            first = res
        elif piles != first["rows"]:
            raise RunError(f"{run}: holds out other rows ({piles}) than {runs[0]} ({first['rows']})")
        name = names[run]
        rows.append(metrics_row(name, res))
        results[name] = res
        if members and is_ensemble(run):
            dirs = member_runs(run)
            each = each_of[name] = [result_of(m, run_data, split) for m in dirs]
            rows += [metrics_row(f"{name} / {m.name}", r) for m, r in zip(dirs, each, strict=True)]
            rows.append(spread_row(f"{name}: {len(each)} members, mean ± SD", each))
    assert first is not None
    rows += [metrics_row(f"baseline: {b}", first, b) for b in BASELINES]
    n = first["by_label_range"]["learned"]
    counts = ", ".join(f"{k} {v['n']}" for k, v in n.items())
    head = f"{first['rows']}: {first['n_test']} rows ({counts}); baselines fitted on {first['n_train_baselines']}"
    if plot_to is not None:
        plot_to.parent.mkdir(parents=True, exist_ok=True)
        plot(plot_to, results, each_of, split)
    return "\n".join([head, "", METRICS_TABLE_HEAD, *rows]) + "\n"


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table; returns 2 on a ``RunError``, else 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+", help="estimator runs, ensembles or calibrated runs")
    ap.add_argument("--data", type=Path, required=True, help="the dataset the runs were trained on")
    ap.add_argument("--split", choices=("val", "test"), default="val", help="the held-out piles to score on")
    ap.add_argument("--members", action="store_true", help="also each ensemble member, and their mean ± SD")
    ap.add_argument(
        "--own-data", action="store_true", help="score each run on the dataset it was trained on (recropped views)"
    )
    ap.add_argument("--out", type=Path, default=None, help="also write the table here")
    ap.add_argument("--plot", type=Path, default=None, help="also draw MAE and NLL per range here (PNG)")
    args = ap.parse_args(argv)
    from learn.runs import RunError

    missing = [str(r) for r in args.runs if not r.is_dir()]
    if missing:
        ap.error(f"runs: not a directory: {', '.join(missing)}")
    try:
        table = compare(args.runs, args.data, args.split, args.members, args.plot, args.own_data)
    except RunError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(table)
    print(table, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
