"""A monotone correction of an estimator's mean and a scale of its std, fitted on validation piles.

    python -m learn.calibrate --run RUN --data DIR --out RUN-cal          # on validation piles
    python -m learn.calibrate --trials BENCH [BENCH ...] --out RUN-cal   # on closed-loop trials

RUN is an estimator run or a deep ensemble (``learn.ensemble``). A policy aiming at a target picks the
candidates *predicted* near it, so what it lifts is E[true | predicted], and an estimator that is
biased given its prediction makes every pick there light or heavy (``learn.evaluate``'s
``by_predicted_range``). This fits, on the run's **validation** piles only (never its test piles):

- ``f``, the isotonic regression of the true label on the predicted mean (scikit-learn), kept as the
  piecewise-linear curve through its average over runs of consecutive predictions (``max(1, len // 20)``
  runs, ``ROWS_PER_KNOT``: 20-39 rows each, or all of them below 40; one knot per run: mean predicted,
  mean fitted), with slope 1 beyond the first and the last knot (a prediction beyond them moves by the
  end knot's offset, never flattens, so the heaviest candidates stay ordered);
- ``std_scale``, one factor on every member's std, the one of the lowest validation NLL of the
  calibrated mixture.

Each member's mean m becomes f(m) and its std std_scale x std, so an ensemble's mixture keeps its
members' disagreement. Before the final fit, a 2-fold cross-fit by pile on the validation piles (fit on
one half of the piles, score the other) says whether the correction helps rows it was not fitted on:
``crossfit`` in ``calibration.json`` holds NLL and MAE with and without it on the same rows, so the
choice to use it is made on validation piles without scoring the rows it was fitted on.

With ``--trials`` it is fitted instead on the grasps a policy chose in ``noodlesim bench`` runs on
tuning piles (:func:`calibrate_from_trials`): where the policy picks, the optimiser's curse included.

Writes ``OUT/calibration.json`` (``{"kind": "calibrated", "base": RUN, ...}``). ``OUT`` is a run like
the others: ``noodlesim bench --run OUT``, ``learn.evaluate --run OUT`` (its ``--split val`` rows are
those it was fitted on, and the figures say so) and :func:`learn.runs.load_weight_model` load it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from learn.ensemble import mixture

CALIBRATION_FILE = "calibration.json"
STD_SCALES = np.exp(np.linspace(np.log(0.5), np.log(2.0), 57))  # the searched factors, 0.5-2x
ROWS_PER_KNOT = 20  # rows averaged into one knot of the curve
MIN_ROWS = 10  # fewer rows than this cannot fit a curve at all (the cross-fit says whether one is worth it)


class CalibrationError(ValueError):
    """A calibration file is missing or malformed, or too few rows to fit one."""


CalibrationLevel = Literal["members", "mixture"]
LEVELS: tuple[str, ...] = get_args(CalibrationLevel)


@dataclass(frozen=True)
class Calibration:
    """``knots_pred_g`` (K,) increasing and ``knots_true_g`` (K,) non-decreasing: the curve f of the
    predicted mean (g); ``std_scale`` the factor on every std.

    ``level``: where f applies to an ensemble. ``members`` (a fit on the members' predictions, as on
    validation piles): f of each member's mean. ``mixture`` (a fit on the pooled prediction alone, as
    closed-loop trials record it): each member moves with the pool, ``f(pooled) + std_scale * (m_i -
    pooled)``, so the calibrated mixture is exactly ``(f(pooled), std_scale * pooled std)``, the model
    the fit's cross-fit scored, and the members keep their order."""

    knots_pred_g: tuple[float, ...]
    knots_true_g: tuple[float, ...]
    std_scale: float
    level: CalibrationLevel = "members"

    def __post_init__(self):
        x, y = np.asarray(self.knots_pred_g), np.asarray(self.knots_true_g)
        if len(x) < 1 or len(x) != len(y):
            raise CalibrationError(f"knots: need as many true as predicted values, at least one ({len(x)}, {len(y)})")
        if np.any(np.diff(x) <= 0) or np.any(np.diff(y) < 0) or not np.all(np.isfinite([*x, *y])):
            raise CalibrationError("knots: predicted values must increase and true values not decrease, all finite")
        if not (np.isfinite(self.std_scale) and self.std_scale > 0):
            raise CalibrationError(f"std_scale: must be > 0, got {self.std_scale!r}")
        if self.level not in LEVELS:
            raise CalibrationError(f"level: one of {', '.join(LEVELS)}, got {self.level!r}")

    def mean(self, mean_g: np.ndarray) -> np.ndarray:
        """f(mean_g), any shape: interpolated between the knots, offset by the end knot beyond them."""
        m = np.asarray(mean_g, dtype=np.float64)
        x, y = np.asarray(self.knots_pred_g), np.asarray(self.knots_true_g)
        out = np.interp(m, x, y)
        out = np.where(m < x[0], y[0] + (m - x[0]), out)
        return np.where(m > x[-1], y[-1] + (m - x[-1]), out)

    def members(self, means: np.ndarray, stds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Members' (M, N) means and stds (g), calibrated (see ``level``)."""
        stds = self.std_scale * np.asarray(stds, dtype=np.float64)
        if self.level == "members":
            return self.mean(means), stds
        means = np.asarray(means, dtype=np.float64)
        pooled = means.mean(axis=0)
        return self.mean(pooled) + self.std_scale * (means - pooled), stds


def _nll(y: np.ndarray, mean: np.ndarray, std: np.ndarray) -> float:
    return float(np.mean(0.5 * np.log(2 * np.pi * std**2) + (y - mean) ** 2 / (2 * std**2)))


def fit(y: np.ndarray, means: np.ndarray, stds: np.ndarray) -> Calibration:
    """The calibration of members' predictions ``means``, ``stds`` (M, N) (one member: (1, N)) of the
    labels ``y`` (N,), all in grams: f on the mixture's mean, then the std factor of the lowest NLL."""
    from sklearn.isotonic import IsotonicRegression

    y = np.asarray(y, dtype=np.float64)
    means, stds = np.atleast_2d(means).astype(np.float64), np.atleast_2d(stds).astype(np.float64)
    if len(y) < MIN_ROWS:
        raise CalibrationError(f"rows: a calibration needs at least {MIN_ROWS} rows, got {len(y)}")
    pooled, _ = mixture(means, stds)
    fitted = IsotonicRegression(increasing=True).fit(pooled, y).predict(pooled)
    # Knots: the isotonic fit averaged over runs of ROWS_PER_KNOT consecutive predictions (monotone, as
    # the fit is). An isotonic fit's own blocks follow single rows where the data are few, and a curve
    # that follows them makes the in-sample residuals, and so the std factor, too small.
    order = np.argsort(pooled, kind="stable")
    runs = np.array_split(order, max(1, len(y) // ROWS_PER_KNOT))
    xs = np.array([pooled[r].mean() for r in runs])
    ys = np.maximum.accumulate(np.array([fitted[r].mean() for r in runs]))
    keep = np.concatenate([[True], np.diff(xs) > 1e-9])
    curve = Calibration(tuple(xs[keep].tolist()), tuple(ys[keep].tolist()), 1.0)
    cm, cs = curve.members(means, stds)
    nlls = [_nll(y, *mixture(cm, s * cs)) for s in STD_SCALES]
    return Calibration(curve.knots_pred_g, curve.knots_true_g, float(STD_SCALES[int(np.argmin(nlls))]))


def crossfit(y: np.ndarray, means: np.ndarray, stds: np.ndarray, piles: np.ndarray, seed: int = 0) -> dict:
    """2-fold cross-fit by pile of labels ``y`` (N,), members' ``means``, ``stds`` (M, N) in g and
    ``piles`` (N,): the piles split in two seeded halves, each half scored by the calibration fitted on
    the other. NLL and MAE of the mixture with and without it, on every row."""
    y = np.asarray(y, dtype=np.float64)
    means, stds = np.atleast_2d(means).astype(np.float64), np.atleast_2d(stds).astype(np.float64)
    unique = np.unique(piles)
    if len(unique) < 2:
        raise CalibrationError(f"piles: a cross-fit needs at least 2 piles, got {len(unique)}")
    half = set(np.random.default_rng(seed).permutation(unique)[: len(unique) // 2].tolist())
    fold = np.array([p in half for p in piles])
    cal_mean, cal_std = np.empty_like(y), np.empty_like(y)
    for part in (fold, ~fold):
        c = fit(y[~part], means[:, ~part], stds[:, ~part])
        cal_mean[part], cal_std[part] = mixture(*c.members(means[:, part], stds[:, part]))
    raw_mean, raw_std = mixture(means, stds)
    return {
        "rows": int(len(y)),
        "piles": int(len(unique)),
        "uncalibrated": {"nll": _nll(y, raw_mean, raw_std), "mae_g": float(np.abs(raw_mean - y).mean())},
        "calibrated": {"nll": _nll(y, cal_mean, cal_std), "mae_g": float(np.abs(cal_mean - y).mean())},
    }


def is_calibrated(path: str | Path) -> bool:
    """Whether ``path`` holds a ``calibration.json``."""
    return (Path(path) / CALIBRATION_FILE).is_file()


def read(path: str | Path) -> tuple[Path, Calibration, dict]:
    """(base run, calibration, the whole record) of a calibrated run directory."""
    file = Path(path) / CALIBRATION_FILE
    try:
        rec = json.loads(file.read_text())
        if rec.get("kind") != "calibrated":
            raise CalibrationError(f"--run: {file} is not a calibration (kind {rec.get('kind')!r})")
        # records from before "level" were all fitted on the members' predictions
        cal = Calibration(
            tuple(rec["knots_pred_g"]), tuple(rec["knots_true_g"]), float(rec["std_scale"]), rec.get("level", "members")
        )
        base = Path(rec["base"])
    except CalibrationError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CalibrationError(f"--run: {file} is not readable ({type(e).__name__}: {e})") from e
    return (base if base.is_absolute() else (Path(path) / base)), cal, rec


class CalibratedModel:
    """A :class:`noodlesim.estimator.EnsembleEstimator` that applies a :class:`Calibration` to every
    member of ``base`` (a :class:`learn.runs.WeightModel` counts as one member)."""

    def __init__(self, base, calibration: Calibration):
        self.base, self.calibration = base, calibration
        # the crops the base reads (None: the scene camera's, as noodlesim.estimator.crop_camera reads it)
        self.crop_px = getattr(base, "crop_px", None)
        self.crop_side_m = getattr(base, "crop_side_m", None)

    def encode(self, rgb: np.ndarray, depth_m: np.ndarray):
        """The base's code of the crop(s) (its ``encode``; the calibration does not change it)."""
        return self.base.encode(rgb, depth_m)

    def score_members(self, code, actions) -> tuple[np.ndarray, np.ndarray]:
        """The base's members' means and stds (M, N) in g (M = 1 for a base without ``score_members``),
        calibrated (:meth:`Calibration.members`)."""
        if hasattr(self.base, "score_members"):
            m, s = self.base.score_members(code, actions)
        else:
            m, s = self.base.score(code, actions)
            m, s = np.asarray(m)[None], np.asarray(s)[None]
        return self.calibration.members(m, s)

    def score(self, code, actions) -> tuple[np.ndarray, np.ndarray]:
        """The equal-weight mixture of the calibrated members: mean (N,) and std (N,) in g."""
        return mixture(*self.score_members(code, actions))


def calibrate(run: str | Path, data: str | Path, out: str | Path, seed: int = 0) -> dict:
    """Fit on ``run``'s validation piles of ``data`` (its own dataset), write ``out/calibration.json``."""
    from noodlesim.io import linked_path

    import torch

    from learn.data import load_samples
    from learn.ensemble import is_ensemble, member_runs
    from learn.evaluate import by_predicted_range, predict_members
    from learn.runs import RunError, load_estimator, read_run_config, read_split

    run, out = Path(run), Path(out)
    if is_calibrated(run):
        raise RunError(f"--run: {run} is already calibrated; calibrate its base run ({read(run)[0]})")
    members = member_runs(run) if is_ensemble(run) else [run]
    cfg = read_run_config(members[0])
    if cfg.get("kind") != "estimator":
        raise RunError(f"--run: {members[0]} is a {cfg.get('kind')!r} run; calibrate an estimator run or ensemble")
    own = linked_path(members[0], cfg, "data")
    if own is None or Path(data).resolve() != own.resolve():
        raise RunError(f"--data: {data} is not the run's dataset ({own}): its validation piles are there")
    split = read_split(members[0])
    torch.set_num_threads(1)
    samples = load_samples(data)
    val = samples.subset(np.flatnonzero(np.isin(samples.pile_index, split["val_piles"])))
    if not len(val):
        raise CalibrationError(
            f"--run: {members[0]} holds out no validation rows in {data} (trained with --val-fraction 0?): "
            "a calibration is fitted on validation piles"
        )
    means, stds = predict_members([load_estimator(m) for m in members], val)
    cross = crossfit(val.labels, means, stds, val.pile_index, seed)
    cal = fit(val.labels, means, stds)
    before = by_predicted_range(val.labels, *mixture(means, stds))
    rec = {
        "kind": "calibrated",
        "base": os.path.relpath(run.resolve(), out.resolve()),  # relative: the study directory can move
        "method": "isotonic mean, one std factor",
        **asdict(cal),
        "fitted_on": {"split": "val", "piles": sorted(int(p) for p in split["val_piles"]), "rows": int(len(val))},
        "crossfit": cross,
        "helps_on_crossfit": cross["calibrated"]["nll"] < cross["uncalibrated"]["nll"],
        "val_bias_by_predicted_range_before": before,
    }
    _write(out, rec)
    return rec


SINGLE_GRASP_POLICIES = ("paper", "tolerance", "robust")  # their trials.csv rows are one chosen grasp each


def calibrate_from_trials(benches: list[str | Path], out: str | Path, seed: int = 0) -> dict:
    """Fit on closed-loop trials: ``benches`` are ``noodlesim bench`` directories of one single-grasp
    learned policy and one estimator run, on tuning piles; each trial's chosen grasp gives (its
    predicted mean and std, what it lifted). This is E[lifted | predicted] *where the policy picks*, the
    optimiser's curse included, which a fit on random validation grasps does not see. The curve is fitted
    on the pooled prediction (members' means are not in ``trials.csv``) and applied to the pool
    (``level`` "mixture": each member moves with it), so the deployed ensemble is the model scored.
    The piles of the benchmark that reports a calibrated run must be others: ``fitted_on.bench_seeds``
    is recorded, and ``noodlesim bench`` refuses a run calibrated on its own seed."""
    from noodlesim.bench.config import stored_run

    import pandas as pd

    from learn.runs import RunError

    dirs = [Path(b) for b in benches]
    if not dirs:
        raise CalibrationError("--trials: give at least one noodlesim bench directory")
    runs, seeds, policies, frames = set(), set(), set(), []
    for b in dirs:
        try:
            cfg = json.loads((b / "config.json").read_text())
            trials = pd.read_csv(b / "trials.csv")
        except (OSError, ValueError) as e:
            raise CalibrationError(f"--trials: {b} is not a finished noodlesim bench directory ({e})") from e
        if cfg.get("policy") not in SINGLE_GRASP_POLICIES or not cfg.get("run"):
            raise CalibrationError(
                f"--trials: {b} is a {cfg.get('policy')!r} benchmark; give one of {', '.join(SINGLE_GRASP_POLICIES)} "
                "(one chosen grasp per trial, scored by an estimator run)"
            )
        run = stored_run(b, cfg)  # a bench folder moved together with its run still finds it
        assert run is not None  # cfg["run"] was checked just above
        runs.add(str(run.resolve()))
        seeds.add(int(cfg["seed"]))
        policies.add(cfg["policy"])
        frames.append(trials.assign(pile=[(int(cfg["seed"]), int(k)) for k in trials["trial"]]))
    if len(runs) != 1:
        raise CalibrationError(f"--trials: the benchmarks scored with different runs ({sorted(runs)}); give one run's")
    base = Path(runs.pop())
    if is_calibrated(base):
        raise RunError(f"--trials: they were scored with the calibrated run {base}; use trials of its base run")
    rows = pd.concat(frames, ignore_index=True)
    rows = rows[
        ~rows["flagged"].astype(bool) & np.isfinite(rows["lifted_mass_g"]) & np.isfinite(rows["predicted_mean_g"])
    ]
    y = rows["lifted_mass_g"].to_numpy(np.float64)
    means = rows["predicted_mean_g"].to_numpy(np.float64)[None]
    stds = rows["predicted_std_g"].to_numpy(np.float64)[None]
    piles = pd.factorize(rows["pile"])[0]
    cross = crossfit(y, means, stds, piles, seed)
    # fitted and cross-fitted on the pooled prediction, so applied to the pool (level "mixture")
    cal = replace(fit(y, means, stds), level="mixture")
    out = Path(out)
    rec = {
        "kind": "calibrated",
        "base": os.path.relpath(base, out.resolve()),
        "method": "isotonic mean, one std factor, on closed-loop trials",
        **asdict(cal),
        "fitted_on": {
            "split": "closed-loop trials",
            "benches": [str(b.resolve()) for b in dirs],
            "policies": sorted(policies),
            "bench_seeds": sorted(seeds),
            "rows": int(len(y)),
            "piles": int(len(np.unique(piles))),
        },
        "crossfit": cross,
        "helps_on_crossfit": cross["calibrated"]["nll"] < cross["uncalibrated"]["nll"],
    }
    _write(out, rec)
    return rec


def _write(out: Path, rec: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / (CALIBRATION_FILE + ".tmp")
    tmp.write_text(json.dumps(rec, indent=2) + "\n")
    tmp.replace(out / CALIBRATION_FILE)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: ``python -m learn.calibrate``; returns the exit status."""
    from noodlesim.cli_options import int_in

    from learn.checkpoint import CheckpointError
    from learn.data import DatasetError
    from learn.runs import RunError

    ap = argparse.ArgumentParser(prog="python -m learn.calibrate", description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, help="estimator run or ensemble directory (with --data)")
    ap.add_argument("--data", type=Path, help="the run's dataset (its validation piles)")
    ap.add_argument(
        "--trials",
        type=Path,
        nargs="+",
        help="instead of --run/--data: noodlesim bench directories of one single-grasp policy on tuning piles",
    )
    ap.add_argument("--out", required=True, type=Path, help="the calibrated run's directory")
    ap.add_argument("--seed", type=int_in(0), default=0, help="the cross-fit's split of the piles (>= 0)")
    a = ap.parse_args(argv)
    if (a.trials and (a.run or a.data)) or (not a.trials and not (a.run and a.data)):
        ap.error("give either --run and --data (validation piles) or --trials (closed-loop trials)")
    try:
        rec = calibrate_from_trials(a.trials, a.out, a.seed) if a.trials else calibrate(a.run, a.data, a.out, a.seed)
    except (RunError, DatasetError, CalibrationError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    c = rec["crossfit"]
    f = rec["fitted_on"]
    n_piles = f["piles"] if isinstance(f["piles"], int) else len(f["piles"])
    print(
        f"fitted on {f['rows']} rows of {n_piles} piles ({f['split']}): "
        f"{len(rec['knots_pred_g'])} knots, std x {rec['std_scale']:.3f}"
    )
    print(
        f"2-fold cross-fit by pile ({c['rows']} rows): NLL {c['uncalibrated']['nll']:.3f} -> {c['calibrated']['nll']:.3f}, "
        f"MAE {c['uncalibrated']['mae_g']:.2f} -> {c['calibrated']['mae_g']:.2f} g: "
        + (
            "it helps rows it was not fitted on"
            if rec["helps_on_crossfit"]
            else "it does NOT help rows it was not fitted on"
        )
    )
    print(f"wrote {a.out / CALIBRATION_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
