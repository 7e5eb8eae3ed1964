"""Can any estimator beat the baselines on MAE *given the true label*? A semi-synthetic bound.

    python experiments/label_range_bound.py --data DATA/noodlesim-20k-0.3 --out RUNS/bound-gbm
    python experiments/label_range_bound.py --run RUNS/study-20k/ensemble-e2e-dihedral-depth --out RUNS/bound-run

Issue 17 asks the estimator to beat the constant, ridge (``linear``) and gradient-boosting baselines on
MAE in every range of the *true* label above 10 g (``learn.evaluate.by_label_range``). Selecting rows
by their outcome rewards shrinkage: a predictor that says "about 40 g" to every grasp is close to every
label in 30-60 g, while even the exact conditional median errs there by the label's own spread. This
script measures how much spread the middle range tolerates before the *best possible* predictor loses
that range to a baseline.

It builds a synthetic world on the dataset's real inputs (actions and crops) in which the answer is
known. A truth gives every row a conditional mean ``mu`` and spread ``sd`` (grams):

- ``--truth gbm`` (no run needed): ``mu`` is gradient boosting fitted to the real labels on the
  baselines' features (``learn.evaluate.features``: the action and the crop's depth statistics), ``sd``
  the square root of gradient boosting fitted to its squared out-of-fold residuals (group k-fold by
  pile). It is the spread the features alone leave, the estimator's own error included, so it
  overstates the noise a model that reads the whole crop faces;
- ``--run RUN`` (an estimator run or ensemble, calibrated or not): the run's predictive mixture, mean
  and std. The run's own picture of the world: "if this run's distribution were exactly right, would
  it win the range?"

Each of ``--reps`` repetitions at each ``--noise-scales`` k draws labels ``max(0, mu + k sd e)``,
e ~ N(0, 1), for every row, fits the baselines to the synthetic labels of the training piles
(``learn.evaluate.fit_baselines``, the study's own), and scores on the validation piles' synthetic
labels the baselines and the *Bayes* predictor ``max(0, mu)``. That is the conditional median of the
synthetic label, so no function of the inputs has a lower expected MAE on any row, yet it can lose a
range of the true label. k = 0 is a noiseless world, k = 1 the truth's own spread.

Rows: the run's training and validation piles (``split.json``) with ``--run``, of its own dataset;
without, those of ``--data`` as it is when the script first runs (``learn.data.frozen_view`` in
``--out/data``, reused by a rerun: a generation may still be adding shards), split as an estimator
run draws it (``--test-fraction`` test piles left out by
``learn.data.test_pile_mask``, then ``--val-fraction`` of the rest by ``split_by_pile`` with
``--seed``). **Test piles are never read**, so the figures can guide a choice.

Writes to ``--out``: ``label-range-bound.json`` (every repetition's MAE and NLL per range, the
crossovers, the real labels' figures), ``label-range-bound.md`` (also printed) and
``label-range-bound.png`` (MAE per range against k, Bayes and baselines, the real figures as lines).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import noodlesim  # noqa: F401  (before numpy: it pins numpy's CPU kernels)
from noodlesim.io import atomic_write_text
from noodlesim.plotting import pyplot, save_figure

import numpy as np

RANGES = ("overall", "10-30", "30-60", ">60")  # "overall": every validation row
BAYES = "bayes"
DEFAULT_SCALES = (0.0, 0.25, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.25)
STD_FLOOR_G = 0.05  # the estimator's own floor (learn.config.EstimatorConfig.std_floor_g)


def gbm_truth(x: np.ndarray, y: np.ndarray, groups: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The features-level truth: ``mu`` (N,) gradient boosting on ``x`` (N, F) -> ``y`` (N,) grams,
    clipped at 0; ``sd`` (N,) the square root of gradient boosting on the squared out-of-fold residuals
    (group k-fold by ``groups``, the piles), at least 0.5 g."""
    from learn.evaluate import baseline_regressor, out_of_fold

    oof = out_of_fold("gbm", x, y, groups, seed)
    if oof is None:
        raise SystemExit("--truth gbm: the rows span fewer than 2 piles; no out-of-fold residuals")
    mu = np.maximum(baseline_regressor("gbm", seed).fit(x, y).predict(x), 0.0)
    var = baseline_regressor("gbm", seed).fit(x, (y - oof) ** 2).predict(x)
    return mu, np.sqrt(np.maximum(var, 0.25))


def synthetic_labels(mu: np.ndarray, sd: np.ndarray, scale: float, rng: np.random.Generator) -> np.ndarray:
    """``max(0, mu + scale * sd * e)`` with e ~ N(0, 1) per row: (N,) grams."""
    return np.maximum(0.0, mu + scale * sd * rng.standard_normal(len(mu)))


def range_metrics(y: np.ndarray, mean: np.ndarray, std: np.ndarray) -> dict[str, dict[str, float]]:
    """MAE and NLL of a Gaussian prediction over every row (``overall``) and in each true-label range
    above 10 g (``learn.evaluate.by_label_range``'s ranges: (lo, hi]); a range without rows is absent."""
    from learn.evaluate import by_label_range
    from learn.train import gaussian_metrics

    out = {"overall": gaussian_metrics(y, mean, std)}
    for name, m in by_label_range(y, mean, std).items():
        if name in RANGES and m["n"]:
            out[name] = m
    return {r: {"mae_g": float(m["mae_g"]), "nll": float(m["nll"]), "n": int(m["n"])} for r, m in out.items()}


def simulate(samples, train_rows, val_rows, mu, sd, scales, reps: int, seed: int = 0, progress=None) -> dict:
    """``{str(k): {model: [range_metrics of each repetition]}}`` for the Bayes predictor and every
    baseline of ``learn.evaluate.fit_baselines``, fitted to the synthetic labels of ``train_rows``
    and scored on those of ``val_rows`` (row indices into ``samples``, a ``learn.data.Samples``)."""
    from learn.evaluate import fit_baselines

    train, val = samples.subset(train_rows), samples.subset(val_rows)
    out: dict[str, dict[str, list]] = {}
    for i, k in enumerate(scales):
        runs: dict[str, list] = {}
        for rep in range(reps):
            rng = np.random.default_rng([seed, i, rep])
            ys = synthetic_labels(mu, sd, k, rng)
            train.labels = ys[train_rows]
            preds = {BAYES: (mu[val_rows], np.maximum(k * sd[val_rows], STD_FLOOR_G))}
            for name, f in fit_baselines(train, seed=seed).items():
                preds[name] = f(val)
            for name, (m, s) in preds.items():
                runs.setdefault(name, []).append(range_metrics(ys[val_rows], np.asarray(m), np.asarray(s)))
            if progress:
                progress(k, rep)
        out[str(k)] = runs
    return out


def mean_mae(runs: list[dict], r: str) -> tuple[float, float]:
    """The mean and SD of the MAE over repetitions in range ``r`` (nan where no repetition had a row
    there)."""
    v = [m[r]["mae_g"] for m in runs if r in m]
    return (float(np.mean(v)), float(np.std(v))) if v else (float("nan"), float("nan"))


def crossover(scales, bayes: list[float], base: list[float]) -> float | None:
    """The noise scale at which the Bayes predictor's mean MAE first reaches ``base``'s, linearly
    interpolated between grid points (``scales`` ascending); ``None`` where it stays lower over the
    whole grid, and the first scale itself where it is not lower there already."""
    d = np.asarray(bayes) - np.asarray(base)
    for i, v in enumerate(d):
        if not np.isfinite(v):
            continue
        if v >= 0:
            if i == 0 or not np.isfinite(d[i - 1]):
                return float(scales[i])
            a, b = d[i - 1], v
            return float(scales[i - 1] + (scales[i] - scales[i - 1]) * (-a) / (b - a))
    return None


def equivalent_scale(scales, bayes_overall: list[float], mae_g: float) -> float | None:
    """The noise scale at which the Bayes predictor's overall MAE equals ``mae_g`` (a real model's):
    the world in which the best possible predictor errs as much as that model does. ``None`` outside
    the grid."""
    b = np.asarray(bayes_overall)
    for i in range(1, len(b)):
        if b[i - 1] <= mae_g <= b[i]:
            return float(scales[i - 1] + (scales[i] - scales[i - 1]) * (mae_g - b[i - 1]) / (b[i] - b[i - 1]))
    return None


def summarize(sim: dict, scales) -> dict:
    """Mean and SD over repetitions of every model's MAE per range, and the crossover of the Bayes
    predictor against each baseline in each range."""
    models = list(next(iter(sim.values())))
    table = {m: {r: [mean_mae(sim[str(k)][m], r) for k in scales] for r in RANGES} for m in models}
    cross = {
        b: {r: crossover(scales, [v[0] for v in table[BAYES][r]], [v[0] for v in table[b][r]]) for r in RANGES}
        for b in models
        if b != BAYES
    }
    return {"mae": table, "crossover": cross}


def markdown(result: dict) -> str:
    """The report (``label-range-bound.md``): the mean MAE per range of the Bayes predictor and the baselines at
    each noise scale, the crossovers, and the real labels' MAE of the same validation rows."""
    scales, tab, cross = result["noise_scales"], result["summary"]["mae"], result["summary"]["crossover"]
    baselines = [m for m in tab if m != BAYES]
    lines = [
        f"truth: {result['truth']}; {result['rows']}",
        f"{result['reps']} repetitions per noise scale; cells: mean MAE g of "
        + " / ".join([BAYES, *baselines])
        + "; **bold**: a baseline beats the Bayes predictor there",
        "",
        "| noise scale | truth sd g (30-60 g rows) | " + " | ".join(f"{r}" for r in RANGES) + " |",
        "|---|---|" + "---|" * len(RANGES),
    ]
    for i, k in enumerate(scales):
        cells = []
        for r in RANGES:
            b = tab[BAYES][r][i][0]
            vals = [f"{b:.2f}"] + [
                (f"**{tab[m][r][i][0]:.2f}**" if tab[m][r][i][0] < b else f"{tab[m][r][i][0]:.2f}") for m in baselines
            ]
            cells.append(" / ".join(vals))
        lines.append(f"| {k:g} | {k * result['truth_sd_30_60_g']:.2f} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Noise scale above which a baseline beats the Bayes predictor (interpolated; '-': not on this grid):",
        "",
        "| baseline | " + " | ".join(RANGES) + " |",
        "|---|" + "---|" * len(RANGES),
    ]
    for b in baselines:
        cells = ["-" if cross[b][r] is None else f"{cross[b][r]:.2f}" for r in RANGES]
        lines.append(f"| {b} | " + " | ".join(cells) + " |")
    real = result["real"]
    lines += ["", "The real labels of the same validation rows (MAE g):", ""]
    lines += ["| model | " + " | ".join(RANGES) + " |", "|---|" + "---|" * len(RANGES)]
    for m, rs in real["metrics"].items():
        lines.append(f"| {m} | " + " | ".join(f"{rs[r]['mae_g']:.2f}" if r in rs else "-" for r in RANGES) + " |")
    if real.get("equivalent_scale") is not None:
        lines += [
            "",
            f"The run's real overall MAE ({real['metrics']['run']['overall']['mae_g']:.2f} g) is the Bayes "
            f"predictor's at noise scale {real['equivalent_scale']:.2f}.",
        ]
    return "\n".join(lines) + "\n"


def plot(result: dict, path: Path) -> None:
    """The figure at ``path``: a panel per range, mean MAE +/- SD over repetitions against the noise scale (the
    Bayes predictor and the baselines), the real labels' MAE as dotted lines."""
    plt = pyplot()

    scales = np.asarray(result["noise_scales"])
    tab = result["summary"]["mae"]
    fig, axes = plt.subplots(1, len(RANGES), figsize=(4.2 * len(RANGES), 3.6), sharex=True)
    colours = {BAYES: "black", "constant": "tab:gray", "linear": "tab:blue", "gbm": "tab:orange"}
    for ax, r in zip(axes, RANGES):
        for m, rs in tab.items():
            mean = np.array([v[0] for v in rs[r]])
            sd = np.array([v[1] for v in rs[r]])
            if m == "constant" and r in ("overall", ">60"):
                continue  # 3-5 times the others' there; it would flatten the panel
            ax.plot(scales, mean, "-" if m == BAYES else "--", color=colours.get(m), label=m)
            ax.fill_between(scales, mean - sd, mean + sd, color=colours.get(m), alpha=0.15)
        for m, rs in result["real"]["metrics"].items():
            if r in rs and m != "constant":
                ax.axhline(rs[r]["mae_g"], color=colours.get(m, "tab:green"), ls=":", lw=1)
        eq = result["real"].get("equivalent_scale")
        if eq is not None:
            ax.axvline(eq, color="tab:green", ls=":", lw=1)
        ax.set_title(f"{r} g" if r != "overall" else "every row")
        ax.set_xlabel("noise scale k")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("MAE g (synthetic labels)")
    axes[-1].legend(fontsize=8)
    fig.suptitle("Bayes predictor against the baselines, by true-label range (dotted: real labels)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def parse_scales(text: str) -> tuple[float, ...]:
    """``--noise-scales`` (comma-separated) as ascending, distinct numbers >= 0; raises SystemExit otherwise."""
    try:
        scales = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"--noise-scales: comma-separated numbers >= 0, got {text!r}") from None
    if not scales or any(not (k >= 0) for k in scales) or list(scales) != sorted(set(scales)):
        raise SystemExit(f"--noise-scales: ascending, distinct numbers >= 0, got {text!r}")
    return scales


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): writes the three files to ``--out``; returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, help="dataset directory (with --run: the run's own, the default)")
    ap.add_argument("--run", type=Path, help="truth from this estimator run or ensemble (default: --truth gbm)")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--noise-scales", default=",".join(f"{k:g}" for k in DEFAULT_SCALES))
    ap.add_argument("--reps", type=int, default=10, help="synthetic draws per noise scale (>= 1)")
    ap.add_argument("--seed", type=int, default=0, help="the draws' seed, and the split's without --run")
    ap.add_argument("--val-fraction", type=float, default=0.2, help="without --run: as learn.train's")
    ap.add_argument("--test-fraction", type=float, default=0.2, help="without --run: as learn.train's")
    ap.add_argument("--threads", type=int, default=1, help="threads for gradient boosting and torch")
    args = ap.parse_args(argv)
    scales = parse_scales(args.noise_scales)
    if args.reps < 1:
        raise SystemExit(f"--reps: at least 1, got {args.reps}")
    if args.run is None and args.data is None:
        raise SystemExit("--data is required without --run")
    import torch
    from threadpoolctl import threadpool_limits

    from learn.data import DatasetError, frozen_view, load_samples, split_by_pile, test_pile_mask
    from learn.evaluate import features, fit_baselines, learned_run, predict_mixture
    from learn.runs import RunError

    torch.set_num_threads(args.threads)
    threadpool_limits(args.threads)
    lr = learned_run(args.run) if args.run is not None else None
    view = None
    if lr is not None:
        try:
            data = lr.data()
        except RunError as e:
            raise SystemExit(str(e)) from None
        if args.data is not None and args.data.resolve() != data.resolve():
            raise SystemExit(f"--data: a run is bounded on its own dataset ({data}), got {args.data}")
        samples = load_samples(data, verbose=False)
        tr = np.flatnonzero(np.isin(samples.pile_index, lr.split["train_piles"]))
        va = np.flatnonzero(np.isin(samples.pile_index, lr.split["val_piles"]))
        rows = f"{args.run.name}'s split of {data.name}"
    else:  # the dataset as it is now, kept for reruns (a generation may still add shards)
        args.out.mkdir(parents=True, exist_ok=True)
        try:
            data, view = frozen_view(args.data, args.out)
        except DatasetError as e:
            raise SystemExit(str(e)) from None
        samples = load_samples(data, verbose=False)
        rest = np.flatnonzero(~test_pile_mask(samples.pile_index, args.test_fraction))
        t, v = split_by_pile(samples.pile_index[rest], args.val_fraction, args.seed)
        tr, va = rest[t], rest[v]
        rows = f"{view['shards']} shards of {Path(view['source']).name} (frozen {view['frozen_at']}), test piles"
        rows += f" (--test-fraction {args.test_fraction}) left out"
    if len(tr) == 0 or len(va) == 0:
        raise SystemExit(f"--data: {len(tr)} training and {len(va)} validation rows; both must be non-empty")
    rows += f": {len(tr)} training rows ({len(np.unique(samples.pile_index[tr]))} piles), "
    rows += f"{len(va)} validation rows ({len(np.unique(samples.pile_index[va]))} piles)"
    both = np.concatenate([tr, va])
    mu, sd = np.zeros(len(samples)), np.ones(len(samples))
    if lr is not None:
        truth = f"the predictive mixture of {args.run.name} ({len(lr.members)} member(s))"
        mu[both], sd[both] = predict_mixture(lr.models(), samples.subset(both), lr.calibration)
        run_mean = mu.copy()  # the run's own predicted means, for its real figures
        mu = np.maximum(mu, 0.0)
    else:
        truth = "gbm on the features (mean) and on its squared out-of-fold residuals (spread)"
        x = features(samples.subset(both))
        mu[both], sd[both] = gbm_truth(x, samples.labels[both], samples.pile_index[both], args.seed)
    print(f"{rows}\ntruth: {truth}", flush=True)

    from tqdm import tqdm

    bar = tqdm(total=len(scales) * args.reps, desc="synthetic worlds", file=sys.stdout, mininterval=5.0)
    sim = simulate(samples, tr, va, mu, sd, scales, args.reps, args.seed, progress=lambda k, rep: bar.update())
    bar.close()

    # the real labels of the same rows, for scale
    val = samples.subset(va)
    real = {}
    if lr is not None:
        real["run"] = range_metrics(val.labels, run_mean[va], sd[va])
    for name, f in fit_baselines(samples.subset(tr), seed=args.seed).items():
        m, s = f(val)
        real[name] = range_metrics(val.labels, np.asarray(m), np.asarray(s))
    summary = summarize(sim, scales)
    y = samples.labels[va]
    mid = (y > 30) & (y <= 60)
    result = {
        "truth": truth,
        "rows": rows,
        "data": str(Path(data).resolve()),
        "frozen_view": view,
        "run": str(args.run.resolve()) if args.run is not None else None,
        "noise_scales": list(scales),
        "reps": args.reps,
        "seed": args.seed,
        "train_piles": sorted(int(p) for p in np.unique(samples.pile_index[tr])),
        "val_piles": sorted(int(p) for p in np.unique(samples.pile_index[va])),
        "truth_sd_30_60_g": float(sd[va][mid].mean()) if mid.any() else float("nan"),
        "truth_sd_mean_g": float(sd[va].mean()),
        "summary": summary,
        "real": {
            "metrics": real,
            "equivalent_scale": (
                equivalent_scale(
                    scales, [v[0] for v in summary["mae"][BAYES]["overall"]], real["run"]["overall"]["mae_g"]
                )
                if "run" in real
                else None
            ),
        },
        "runs": sim,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    md = markdown(result)
    (args.out / "label-range-bound.md").write_text(md)
    plot(result, args.out / "label-range-bound.png")
    # last and atomic: closed_loop_20k.sh takes the json for a finished bound and skips it
    atomic_write_text(args.out / "label-range-bound.json", json.dumps(result, indent=1))
    print(md)
    print(f"wrote {args.out}/label-range-bound.json, .md, .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
