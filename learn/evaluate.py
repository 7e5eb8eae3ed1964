"""Evaluate an estimator run on held-out piles against baselines computed in the same run.

    python -m learn.evaluate --run EST_RUN --data DIR [--out RUN/eval] [--all] [--split val|test]

EST_RUN is an estimator run or a deep ensemble of them (``learn.ensemble``: its members' mixture), or
either calibrated (``learn.calibrate``).

Held-out rows: when DIR is the run's own dataset, its validation piles (``split.json``); for another
dataset (or with ``--all``), every kept row. Reports, for the learned model and each baseline:
NLL (nats, density per gram), MAE and RMSE of the predicted mean (g), bias (mean of predicted - true),
and calibration (share of labels inside the predicted central 68% and 95% intervals).

Baselines, fitted on the run's training piles only:

- ``constant``: the training mean, with the training std as its Gaussian std;
- ``linear``: ridge regression on the action (width, depth, x, y) plus simple depth statistics of the
  crop (``learn.normalize.depth_stats``);
- ``gbm``: scikit-learn's ``HistGradientBoostingRegressor`` on the same features.

The linear and gbm baselines predict a mean only; their Gaussian std is the RMSE of their
out-of-fold residuals on the training piles (group k-fold by pile), one constant per model.

The same figures per range of the true label (``by_label_range``: empty grasps, 0-10, 10-30, 30-60 and
above 60 g), because a closed-loop policy needs the
estimator most where random grasps seldom go (the heavy tail); per range of the *predicted* mean
(``by_predicted_range``: what a policy that aims at a target reads, so its bias is the bias of the
picks before the optimiser's curse); and the coverage of central intervals from 10% to 95%
(``coverage_curve``).

Writes ``metrics.json``, ``predictions.csv``, ``scatter.png`` (predicted vs true) and
``calibration.png`` (a reliability diagram of the mean and the coverage curves) to the out folder
and prints a table and a verdict: a learned model that does not beat every baseline on both MAE and
NLL says so.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from noodlesim.io import atomic_write_text, linked_path, sha256_file
from noodlesim.plotting import pyplot, save_figure

import numpy as np
import torch

from learn.calibrate import CalibrationError, is_calibrated
from learn.calibrate import read as read_calibration
from learn.checkpoint import CheckpointError
from learn.data import DatasetError, Samples, crop_geometry, crop_text, load_samples
from learn.ensemble import is_ensemble, member_runs, mixture
from learn.models import depth_stats_tensor, estimator_input
from learn.normalize import depth_stats, normalize_depth, rgb_to_float
from learn.runs import RunError, checkpoint_path, load_estimator, read_run_config, read_split, run_crop
from learn.train import gaussian_metrics


def features(s: Samples) -> np.ndarray:
    """The baselines' features (N, 11) float64: the raw action (width_mm, depth_m, x_m, y_m), then the
    crop's 7 depth statistics (:func:`learn.normalize.depth_stats`)."""
    return np.concatenate([s.actions, depth_stats(s.depth_m)], axis=1)


@torch.no_grad()
def predict_learned(est, ae, s: Samples, batch_size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """The estimator ``est`` on the codes of autoencoder ``ae`` (as :func:`learn.runs.load_estimator`
    returns them; their mode is left as it is) for every row of ``s``: mean (N,) and std (N,) float64 in g."""
    ms, ss = [], []
    for k in range(0, len(s), batch_size):
        depth_m = s.depth_m[k : k + batch_size]
        r = torch.from_numpy(rgb_to_float(s.rgb[k : k + batch_size]))
        d = torch.from_numpy(normalize_depth(depth_m))
        a = torch.from_numpy(s.actions[k : k + batch_size].astype(np.float32))
        stats = depth_stats_tensor(depth_m) if est.cfg.depth_token else None
        m, sd = est(estimator_input(ae, r, d, stats), a)
        ms.append(m.numpy())
        ss.append(sd.numpy())
    return np.concatenate(ms).astype(np.float64), np.concatenate(ss).astype(np.float64)


def predict_members(models: list, s: Samples) -> tuple[np.ndarray, np.ndarray]:
    """Each of the (estimator, autoencoder) ``models``' Gaussian of every row: means and standard
    deviations (M, N) in grams."""
    out = [predict_learned(est, ae, s) for est, ae in models]
    return np.stack([m for m, _ in out]), np.stack([sd for _, sd in out])


def predict_mixture(models: list, s: Samples, calibration=None) -> tuple[np.ndarray, np.ndarray]:
    """The equal-weight mixture of the (estimator, autoencoder) ``models`` (one: that model's own
    Gaussian): mean (N,) and standard deviation (N,) in grams, the members' variance plus the spread
    of their means, as :class:`learn.ensemble.EnsembleModel` scores; with a
    :class:`learn.calibrate.Calibration`, of the calibrated members, as
    :class:`learn.calibrate.CalibratedModel` scores."""
    means, stds = predict_members(models, s)
    if calibration is not None:
        means, stds = calibration.members(means, stds)
    return mixture(means, stds)


@dataclass(frozen=True)
class LearnedRun:
    """What :func:`evaluate` reads of an estimator run, a deep ensemble of them, or either calibrated:
    ``base`` the run under a calibration (``run`` itself otherwise), its member runs, the first
    member's ``config.json`` and the members' common ``split.json``."""

    run: Path
    base: Path
    members: list[Path]
    config: dict
    split: dict
    calibration: Any = None  # a learn.calibrate.Calibration, or None
    calibration_record: dict | None = None

    def data(self) -> Path:
        """The dataset the members were trained on (the first member's ``config.json``)."""
        own = linked_path(self.members[0], self.config, "data")
        if own is None:
            raise RunError(f"--run: {self.members[0]}/config.json names no dataset")
        return own

    def models(self, which: str = "best") -> list:
        """The members' (estimator, autoencoder) pairs at checkpoint ``which`` ("best" or "last")."""
        return [load_estimator(d, which) for d in self.members]


def learned_run(run: str | Path) -> LearnedRun:
    """Reads ``run`` (:class:`LearnedRun`); refuses a run that is no estimator and an ensemble whose
    members were trained on different splits, naming ``--run``."""
    run = Path(run)
    calibration, cal_record = None, None
    base_run = run
    if is_calibrated(run):
        base_run, calibration, cal_record = read_calibration(run)
    member_dirs = member_runs(base_run) if is_ensemble(base_run) else [base_run]
    cfg = read_run_config(member_dirs[0])
    if cfg.get("kind") != "estimator":
        raise RunError(f"--run: {member_dirs[0]} is a {cfg.get('kind')!r} run; evaluate an estimator run or ensemble")
    split = read_split(member_dirs[0])
    for member in member_dirs[1:]:
        if read_split(member) != split:
            raise RunError(f"--run: ensemble member {member} was trained on another split than {member_dirs[0]}")
    return LearnedRun(run, base_run, member_dirs, cfg, split, calibration, cal_record)


def models_fingerprint(lr: LearnedRun, which: str = "best") -> str:
    """sha256 over what a learned run predicts with: each member's ``which`` checkpoint, a frozen-code
    member's autoencoder checkpoint, and the calibration record, if any. An evaluation is reused only
    for the very same models (:func:`evaluate_cached`)."""
    h = hashlib.sha256()
    for member in lr.members:
        h.update(sha256_file(checkpoint_path(member, which)).encode())
        cfg = read_run_config(member)
        ae_run = None if cfg.get("end_to_end") else linked_path(member, cfg, "autoencoder_run")
        if ae_run is not None:
            h.update(sha256_file(checkpoint_path(ae_run, cfg.get("autoencoder_checkpoint", "best"))).encode())
    if lr.calibration_record is not None:
        h.update(json.dumps(lr.calibration_record, sort_keys=True).encode())
    return h.hexdigest()


def baseline_regressor(name: str, seed: int = 0):
    """A fresh, unfitted scikit-learn regressor of baseline ``name``: ``'linear'`` (standardised
    ridge, alpha 1) or ``'gbm'`` (histogram gradient boosting, 200 rounds at rate 0.05, on every
    training row: scikit-learn's default early stopping would hold a tenth out and stop early above
    10,000 rows, a weaker baseline on the 20k dataset than on smaller ones)."""
    from sklearn.ensemble import HistGradientBoostingRegressor
    from sklearn.linear_model import Ridge
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    if name == "linear":
        return make_pipeline(StandardScaler(), Ridge(alpha=1.0))
    if name == "gbm":
        return HistGradientBoostingRegressor(max_iter=200, learning_rate=0.05, early_stopping=False, random_state=seed)
    raise ValueError(f"baseline {name!r}: must be one of 'linear', 'gbm'")


def out_of_fold(name: str, x: np.ndarray, y: np.ndarray, groups: np.ndarray, seed: int = 0) -> np.ndarray | None:
    """Out-of-fold predictions (N,) of baseline ``name`` on ``x`` (N, F) -> ``y`` (N,), by group
    k-fold over ``groups`` (the piles) with k = min(5, piles); ``None`` where the rows span fewer
    than 2 piles."""
    from sklearn.model_selection import GroupKFold, cross_val_predict

    k = min(5, len(np.unique(groups)))
    if k < 2:
        return None
    return cross_val_predict(baseline_regressor(name, seed), x, y, groups=groups, cv=GroupKFold(n_splits=k))


def fit_baselines(train: Samples, seed: int = 0) -> dict:
    """{'constant'|'linear'|'gbm': predict(Samples) -> (mean, std)}, each (N,) in g."""
    y = train.labels
    mu, sd = float(y.mean()), float(max(y.std(), 1e-3))
    out = {"constant": lambda s: (np.full(len(s), mu), np.full(len(s), sd))}
    x = features(train)
    for name in ("linear", "gbm"):
        oof = out_of_fold(name, x, y, train.pile_index, seed)
        std = sd if oof is None else float(max(np.sqrt(np.mean((oof - y) ** 2)), 1e-3))
        model = baseline_regressor(name, seed).fit(x, y)
        out[name] = (lambda m, st: lambda s: (m.predict(features(s)), np.full(len(s), st)))(model, std)
    return out


def scatter(path: Path, y: np.ndarray, preds: dict, title: str) -> None:
    """Writes to ``path`` one panel per model of ``preds`` ({name: (mean, std)}, (N,) each in g): the
    predicted mean +- std against the true label ``y`` (N,) in g, with the diagonal and the MAE."""
    plt = pyplot()

    names = list(preds)
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4.2), squeeze=False)
    hi = float(max(y.max(), max(p[0].max() for p in preds.values()))) * 1.05 + 1e-6
    lo = float(min(0.0, y.min(), min(p[0].min() for p in preds.values())))
    for ax, name in zip(axes[0], names):
        m, s = preds[name]
        ax.errorbar(y, m, yerr=s, fmt="o", ms=3, alpha=0.5, elinewidth=0.5, capsize=0)
        ax.plot([lo, hi], [lo, hi], "k--", lw=1)
        mae = np.abs(m - y).mean()
        ax.set_title(f"{name}: MAE {mae:.2f} g", fontsize=10)
        ax.set_xlabel("true lifted mass (g)")
        ax.set_ylabel("predicted mean +- std (g)")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_aspect("equal")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


LABEL_RANGES_G = (
    ("empty", 0.0, 0.0),
    ("0-10", 0.0, 10.0),
    ("10-30", 10.0, 30.0),
    ("30-60", 30.0, 60.0),
    (">60", 60.0, np.inf),
)


def by_label_range(y: np.ndarray, mean: np.ndarray, std: np.ndarray) -> dict:
    """``gaussian_metrics`` of ``y``, ``mean``, ``std`` (N,) in g over each range of the true label
    (``{"n": 0}`` for an empty range); "empty" is y == 0 and the other ranges are (lo, hi], so every row
    is in exactly one range."""
    out = {}
    for name, lo, hi in LABEL_RANGES_G:
        sel = (y == 0.0) if name == "empty" else (y > lo) & (y <= hi)
        out[name] = gaussian_metrics(y[sel], mean[sel], std[sel]) if sel.any() else {"n": 0}
    return out


# the label ranges above 10 g, where issue 17's estimator must beat every baseline
RANGES_ABOVE_10G = ("10-30", "30-60", ">60")
BASELINES = ("constant", "linear", "gbm")  # the models of fit_baselines, in table order
METRICS_TABLE_HEAD = (
    "| model | NLL | MAE g | bias g | 10-30 g: MAE / NLL | 30-60 g: MAE / NLL | >60 g: MAE / NLL |\n"
    "|---|---|---|---|---|---|---|"
)


def beats_every_baseline(res: dict) -> dict:
    """Whether the learned row beats each baseline on MAE and NLL, overall and per range above 10 g
    (ranges without test rows are skipped and listed)."""
    m = res["metrics"]
    overall = all(m["learned"]["mae_g"] < m[b]["mae_g"] and m["learned"]["nll"] < m[b]["nll"] for b in BASELINES)
    ranges, empty = {}, []
    for r in RANGES_ABOVE_10G:
        lr = res["by_label_range"]["learned"][r]
        if not lr["n"]:
            empty.append(r)
            continue
        ranges[r] = all(
            lr["mae_g"] < res["by_label_range"][b][r]["mae_g"] and lr["nll"] < res["by_label_range"][b][r]["nll"]
            for b in BASELINES
        )
    return {"overall": overall, "ranges": ranges, "empty_ranges": empty, "all": overall and all(ranges.values())}


def metrics_row(name: str, res: dict, model: str = "learned") -> str:
    """One markdown row under :data:`METRICS_TABLE_HEAD` of ``model`` ("learned" or a baseline) in an
    :func:`evaluate` result: NLL, MAE and bias overall, then MAE / NLL in each range above 10 g."""
    m = res["metrics"][model]
    cells = [f"{m['nll']:.3f}", f"{m['mae_g']:.2f}", f"{m['bias_g']:+.2f}"]
    for r in RANGES_ABOVE_10G:
        v = res["by_label_range"][model][r]
        cells.append(f"{v['mae_g']:.2f} / {v['nll']:.2f}" if v["n"] else "-")
    return f"| {name} | " + " | ".join(cells) + " |"


# Ranges of the *predicted* mean (lo, hi]: what a policy that aims at a target sees. A policy picks the
# candidates predicted near the target, so the bias given the prediction, not given the true label, is
# the bias of its picks (before the optimiser's curse adds its own).
PREDICTED_RANGES_G = (
    ("<=10", -np.inf, 10.0),
    ("10-30", 10.0, 30.0),
    ("30-60", 30.0, 60.0),
    (">60", 60.0, np.inf),
)
COVERAGE_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)


def baseline_rows(res: dict) -> list[str]:
    """The rows under :data:`METRICS_TABLE_HEAD` of every baseline in an :func:`evaluate` result."""
    return [metrics_row(f"baseline: {b}", res, b) for b in BASELINES]


def beats_line(name: str, beats: dict) -> str:
    """One markdown bullet of a :func:`beats_every_baseline` result for the model ``name``."""
    ranges = ", ".join(f"{r}: {'yes' if ok else 'no'}" for r, ok in beats["ranges"].items())
    empty = f" (no test rows in {', '.join(beats['empty_ranges'])})" if beats["empty_ranges"] else ""
    return (
        f"- {name}: beats every baseline on MAE and NLL overall: {'yes' if beats['overall'] else 'no'}; "
        f"per range above 10 g: {ranges}{empty}"
    )


def by_predicted_range(y: np.ndarray, mean: np.ndarray, std: np.ndarray) -> dict:
    """``gaussian_metrics`` of ``y``, ``mean``, ``std`` (N,) in g over each range of the predicted mean
    (``{"n": 0}`` for an empty range), plus ``mean_pred_g`` and ``mean_true_g``; the ranges are (lo, hi],
    so every row is in exactly one. A positive ``bias_g`` (predicted - true) in a range means that grasps
    predicted there lift less."""
    out: dict[str, dict[str, float]] = {}
    for name, lo, hi in PREDICTED_RANGES_G:
        sel = (mean > lo) & (mean <= hi)
        if not sel.any():
            out[name] = {"n": 0}
            continue
        out[name] = gaussian_metrics(y[sel], mean[sel], std[sel])
        out[name]["mean_pred_g"] = float(mean[sel].mean())
        out[name]["mean_true_g"] = float(y[sel].mean())
    return out


def coverage_curve(y: np.ndarray, mean: np.ndarray, std: np.ndarray, levels=COVERAGE_LEVELS) -> dict:
    """{nominal level p: share of labels ``y`` (N,) inside the central p interval of the predicted
    ``mean``, ``std`` (N,)}: p for a calibrated Gaussian, above p where the std is too wide, below where
    it is too narrow."""
    from statistics import NormalDist

    z = np.abs(mean - y) / std
    return {f"{p:g}": float((z <= NormalDist().inv_cdf(0.5 + p / 2)).mean()) for p in levels}


def calibration_figure(path: Path, y: np.ndarray, preds: dict, coverage: dict, title: str, bins: int = 8) -> None:
    """Writes to ``path`` two panels of labels ``y`` (N,) and ``preds`` ({name: (mean, std)}, (N,) each,
    in g): the mean true label against the mean predicted one in bins of equal count of the
    prediction (a reliability diagram: on the diagonal the prediction is unbiased where a policy reads
    it), and each model's coverage curve (``coverage``: :func:`coverage_curve` per model)."""
    plt = pyplot()

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.6, 4.4))
    hi = float(max(y.max(), max(m.max() for m, _ in preds.values()))) * 1.05 + 1e-6
    for name, (m, _) in preds.items():
        edges = np.unique(np.quantile(m, np.linspace(0, 1, bins + 1)))
        idx = np.clip(np.searchsorted(edges, m, side="right") - 1, 0, max(len(edges) - 2, 0))
        pm = [m[idx == k].mean() for k in range(len(edges) - 1) if (idx == k).any()]
        pt = [y[idx == k].mean() for k in range(len(edges) - 1) if (idx == k).any()]
        ax.plot(pm, pt, "o-", ms=4, label=name)
        cov = coverage[name]
        bx.plot([float(p) for p in cov], list(cov.values()), "o-", ms=4, label=name)
    ax.plot([0, hi], [0, hi], "k--", lw=1)
    ax.set_xlabel(f"mean predicted mass in {bins} bins of equal count (g)")
    ax.set_ylabel("mean true lifted mass (g)")
    ax.set_title("reliability of the mean", fontsize=10)
    ax.legend(fontsize=8)
    bx.plot([0, 1], [0, 1], "k--", lw=1)
    bx.set_xlabel("nominal central interval")
    bx.set_ylabel("share of labels inside")
    bx.set_title("coverage", fontsize=10)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def evaluate(
    run: str | Path,
    data: str | Path,
    out: str | Path | None = None,
    all_rows: bool = False,
    which: str = "best",
    split_name: str = "val",
) -> dict:
    """Evaluates ``run`` (:func:`learned_run`) at checkpoint ``which`` and the baselines on ``data``'s
    held-out rows (module docstring), writes ``out`` (default ``RUN/eval``) and returns the
    ``metrics.json`` record.

    ``split_name``: the held-out rows of the run's own dataset to report on: ``val`` (its validation
    piles, which model selection has seen) or ``test`` (its test piles, ``--test-fraction``, which no
    choice has seen: the figures to publish)."""
    if split_name not in ("val", "test"):
        raise RunError(f"--split: 'val' or 'test', got {split_name!r}")
    run = Path(run)
    lr = learned_run(run)
    base_run, calibration, cal_record = lr.base, lr.calibration, lr.calibration_record
    member_dirs, cfg, split = lr.members, lr.config, lr.split
    out = Path(out) if out else run / "eval"
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    trained, crop = run_crop(cfg), crop_geometry(data)
    if crop != trained:
        raise RunError(
            f"--data: its crops are {crop_text(crop)}, the run was trained on {crop_text(trained)} (a learn.recrop view?)"
        )
    samples = load_samples(data)
    own = lr.data()
    same = Path(data).resolve() == own.resolve()
    train_src = samples if same else load_samples(own)
    train = train_src.subset(np.flatnonzero(np.isin(train_src.pile_index, split["train_piles"])))
    if same and not all_rows:
        key = f"{split_name}_piles"
        if not split.get(key):
            raise RunError(
                f"--split {split_name}: the run holds out no {split_name} piles"
                + (" (train it with --test-fraction)" if split_name == "test" else "")
            )
        test = samples.subset(np.flatnonzero(np.isin(samples.pile_index, split[key])))
        which_rows = f"{'test' if split_name == 'test' else 'validation'} piles {split[key]} of the run's dataset"
    else:
        test = samples
        which_rows = "every kept row of --data"
    if len(test) == 0:
        raise DatasetError("--data: no held-out rows to evaluate (validation split empty?)")
    y = test.labels
    preds = {"learned": predict_mixture(lr.models(which), test, calibration)}
    for name, f in fit_baselines(train, seed=int(cfg["train"]["seed"])).items():
        m, s = f(test)
        preds[name] = (np.asarray(m, np.float64), np.asarray(s, np.float64))
    metrics = {name: gaussian_metrics(y, m, s) for name, (m, s) in preds.items()}
    ranges = {name: by_label_range(y, m, s) for name, (m, s) in preds.items()}
    predicted = {name: by_predicted_range(y, m, s) for name, (m, s) in preds.items()}
    coverage = {name: coverage_curve(y, m, s) for name, (m, s) in preds.items()}
    base = [k for k in metrics if k != "learned"]
    beats = {
        b: {
            "mae": metrics["learned"]["mae_g"] < metrics[b]["mae_g"],
            "nll": metrics["learned"]["nll"] < metrics[b]["nll"],
        }
        for b in base
    }
    all_beaten = all(v["mae"] and v["nll"] for v in beats.values())
    if all_beaten:
        verdict = "the learned model beats every baseline on both MAE and NLL"
    else:
        lost = [
            f"{b} ({', '.join(k.upper() for k, w in v.items() if not w)})"
            for b, v in beats.items()
            if not (v["mae"] and v["nll"])
        ]
        verdict = "the learned model does NOT beat every baseline: not better than " + "; ".join(lost)
    cal_info = (
        None
        if cal_record is None
        else {
            "base": str(base_run),
            "fitted_on": cal_record["fitted_on"],
            "scored_on_its_fit_rows": bool(same and not all_rows and split_name == "val"),
        }
    )
    result = {
        "run": str(run.resolve()),
        "members": len(member_dirs),
        # a calibrated run's --split val rows are the rows its calibration was fitted on
        "calibration": cal_info,
        "data": str(Path(data).resolve()),
        "checkpoint": which,
        "models_sha256": models_fingerprint(lr, which),
        "rows": which_rows,
        "split": split_name if same and not all_rows else "all",
        "n_test": int(len(test)),
        "n_train_baselines": int(len(train)),
        "test_label_mean_g": float(y.mean()),
        "metrics": metrics,
        "by_label_range": ranges,
        "by_predicted_range": predicted,
        "coverage_curve": coverage,
        "beats": beats,
        "verdict": verdict,
        "data_report": samples.report,
    }
    with (out / "predictions.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "sample_index",
                "pile_index",
                "width_mm",
                "depth_m",
                "x_m",
                "y_m",
                "true_g",
                *[f"{n}_{q}" for n in preds for q in ("mean_g", "std_g")],
            ]
        )
        for i in range(len(test)):
            w.writerow(
                [
                    int(test.sample_index[i]),
                    int(test.pile_index[i]),
                    *test.actions[i],
                    y[i],
                    *[v for n in preds for v in (preds[n][0][i], preds[n][1][i])],
                ]
            )
    scatter(
        out / "scatter.png",
        y,
        {k: preds[k] for k in ("learned", "gbm", "constant")},
        f"{run.name}: {len(test)} held-out samples",
    )
    calibration_figure(out / "calibration.png", y, preds, coverage, f"{run.name}: {len(test)} held-out samples")
    # last and atomic: evaluate_cached takes it for a finished evaluation
    atomic_write_text(out / "metrics.json", json.dumps(result, indent=2))
    print(f"evaluated on {len(test)} samples ({which_rows}); baselines fitted on {len(train)} training samples")
    if cal_info and cal_info["scored_on_its_fit_rows"]:
        print("note: the calibration was fitted on these validation rows; its figures here are in-sample")
    print(f"{'model':<10}{'NLL':>8}{'MAE g':>8}{'RMSE g':>8}{'bias g':>8}{'in 68%':>8}{'in 95%':>8}")
    for name, m in metrics.items():
        print(
            f"{name:<10}{m['nll']:>8.3f}{m['mae_g']:>8.3f}{m['rmse_g']:>8.3f}{m['bias_g']:>8.3f}"
            f"{m['coverage_68']:>8.2f}{m['coverage_95']:>8.2f}"
        )
    print(
        "MAE g (bias g) by true label: " + ", ".join(f"{r} n={ranges['learned'][r]['n']}" for r, _, _ in LABEL_RANGES_G)
    )
    for name, rs in ranges.items():
        cells = [f"{v['mae_g']:.2f} ({v['bias_g']:+.2f})" if v["n"] else "-" for v in rs.values()]
        print(f"{name:<10}" + "".join(f"{c:>16}" for c in cells))
    print(
        "bias g (predicted - true) by predicted mean: "
        + ", ".join(f"{r} n={predicted['learned'][r]['n']}" for r, _, _ in PREDICTED_RANGES_G)
    )
    for name, rs in predicted.items():
        print(f"{name:<10}" + "".join(f"{v['bias_g']:>+16.2f}" if v["n"] else f"{'-':>16}" for v in rs.values()))
    print(f"verdict: {verdict}")
    print(f"wrote {out}/metrics.json, predictions.csv, scatter.png, calibration.png")
    return result


def evaluate_cached(run: str | Path, data: str | Path, split_name: str = "val") -> dict:
    """:func:`evaluate`'s result of ``run`` on ``split_name`` of ``data``, written to ``RUN/eval-SPLIT`` and
    reused from there when it was made on the same data and split at the best checkpoint of the very
    same models (:func:`models_fingerprint`; an evaluation written before the fingerprint is made again)."""
    run, data = Path(run), Path(data)
    cached = run / f"eval-{split_name}" / "metrics.json"
    if cached.is_file():
        try:
            res = json.loads(cached.read_text())
        except json.JSONDecodeError:  # cut short before it was written atomically: evaluated again
            res = {}
        same = res.get("data") == str(data.resolve()) and res.get("checkpoint") == "best"
        if same and res.get("split") == split_name and res.get("models_sha256") == models_fingerprint(learned_run(run)):
            return res
    return evaluate(run, data, run / f"eval-{split_name}", split_name=split_name)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: ``python -m learn.evaluate``; returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m learn.evaluate", description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="estimator run directory")
    ap.add_argument("--data", required=True, help="dataset directory")
    ap.add_argument("--out", help="output folder (default RUN/eval)")
    ap.add_argument("--all", action="store_true", help="evaluate every kept row, not only held-out piles")
    ap.add_argument(
        "--split",
        default="val",
        choices=("val", "test"),
        help="held-out piles of the run's dataset: val (model selection has seen them) or test (no choice has)",
    )
    ap.add_argument("--checkpoint", default="best", choices=("best", "last"))
    a = ap.parse_args(argv)
    try:
        evaluate(a.run, a.data, a.out, a.all, a.checkpoint, a.split)
    except (RunError, DatasetError, CalibrationError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
