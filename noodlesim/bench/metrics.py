"""The benchmark's figures of merit, per target and pooled (grams, shares of trials, seconds): one
formula set (:func:`figures`) for both."""

from __future__ import annotations

import math

import noodlesim  # noqa: F401  (MUJOCO_GL before mujoco)
from noodlesim.bench.config import BenchConfig
from noodlesim.io import BENCH_PILE_STREAM
from noodlesim.paper import table1

import numpy as np

EMPTY_BELOW_G = 0.5  # a grasp that lifts less than this (no strip clear) is empty

# The shares of :func:`figures` that count picks within a tolerance: how reports name each, and its
# half-width (g) at a target (g).
TOLERANCES = {
    "within_2g": ("+/-2 g", lambda target_g: 2.0),
    "within_5g": ("+/-5 g", lambda target_g: 5.0),
    "within_5pct": ("+/-5%", lambda target_g: 0.05 * target_g),
    "within_10pct": ("+/-10%", lambda target_g: 0.10 * target_g),
}


def _mean(x: np.ndarray) -> float:
    return float(np.nanmean(x)) if np.isfinite(x).any() else math.nan


def figures(target_g: np.ndarray, picked_g: np.ndarray, trials) -> dict:
    """The figures of a set of trials (one target or pooled: each trial against its own target).

    ``target_g`` and ``picked_g``: (n,) grams; ``trials``: the rows (a DataFrame) for the timing columns
    (``decision_wall_s``, ``episode_wall_s``, optionally ``grasps`` and ``portion_wall_s`` of multi-grasp
    policies). Error figures as the paper's benchmark reads them (bias, MAE, RMSE, within +/-10%,
    within +/-5 g, empty) and as portioning lines report them: the share within +/-2 g and +/-5%, the
    mean giveaway (grams over the target, 0 for a portion under it) and its share of the target, the
    underweight rate (below the target), grasps per portion and seconds per decision and per portion."""
    n = len(picked_g)
    if n == 0:
        return {"n": 0}
    err = picked_g - target_g
    over = np.maximum(err, 0.0)
    decision_s = trials["decision_wall_s"].to_numpy(float)
    if "portion_wall_s" in trials and trials["portion_wall_s"].notna().any():
        portion_s = trials["portion_wall_s"].to_numpy(float)
    else:  # one grasp per portion: its decision and its execution
        portion_s = decision_s + trials["episode_wall_s"].to_numpy(float)
    grasps = trials["grasps"].to_numpy(float) if "grasps" in trials else np.ones(n)
    return {
        "n": int(n),
        "bias_g": float(err.mean()),
        "mae_g": float(np.abs(err).mean()),
        "mae_pct": float((np.abs(err) / target_g * 100).mean()),
        "rmse_g": float(np.sqrt((err**2).mean())),
        **{k: float((np.abs(err) <= w(target_g) + 1e-12).mean()) for k, (_, w) in TOLERANCES.items()},
        "giveaway_g": float(over.mean()),
        "giveaway_pct": float(100 * over.sum() / target_g.sum()),
        "underweight_rate": float((err < -1e-12).mean()),
        "empty_rate": float((picked_g < EMPTY_BELOW_G).mean()),
        "grasps_per_portion": _mean(grasps),
        "decision_wall_s": _mean(decision_s),
        "portion_wall_s": _mean(portion_s),
    }


def whole_strips(target_g: float, strip_mass_g: float) -> dict:
    """What a picker of whole strips can reach at ``target_g`` (grams): every strip weighs
    ``strip_mass_g``, so a pick weighs a whole number of strips.

    Returns the strip counts just below and above the target (``below`` / ``above``: count and
    grams), ``floor_abs_error_g``, the smallest error any pick can have (the MAE of a perfect picker),
    and ``attainable``: for each tolerance share of :func:`figures`, whether some count lands within
    it. Where none does, that share is 0 for every policy, the oracle's included."""
    if not strip_mass_g > 0:
        raise ValueError(f"strip_mass_g must be > 0, got {strip_mass_g}")
    if not target_g > 0:
        raise ValueError(f"target_g must be > 0, got {target_g}")
    below = math.floor(target_g / strip_mass_g + 1e-9)
    floor_g = min(target_g - below * strip_mass_g, (below + 1) * strip_mass_g - target_g)
    return {
        "strip_mass_g": float(strip_mass_g),
        "below": {"strips": int(below), "g": float(below * strip_mass_g)},
        "above": {"strips": int(below + 1), "g": float((below + 1) * strip_mass_g)},
        "floor_abs_error_g": float(abs(floor_g)),
        "attainable": {k: bool(abs(floor_g) <= w(target_g) + 1e-12) for k, (_, w) in TOLERANCES.items()},
    }


def picked_minus_predicted(d) -> float:
    """Mean of picked minus predicted (g) over the trials with a prediction: the optimiser's curse of a
    learned policy (negative: the chosen grasps lift less than the estimator said). NaN without any."""
    if "predicted_mean_g" not in d or not len(d):
        return math.nan
    pred = d["predicted_mean_g"].to_numpy(float)
    has = np.isfinite(pred)
    return float((d["lifted_mass_g"].to_numpy(float)[has] - pred[has]).mean()) if has.any() else math.nan


def single_grasp_mean(d, cfg: BenchConfig, column: str) -> float:
    """The mean of ``column`` over the trials ``d``; NaN without any, and for a portion, whose first
    grasp's prediction is of a sub-target, not of the portion's weight."""
    if not len(d) or cfg.policy == "portion" or column not in d:
        return math.nan
    return float(d[column].astype(float).mean())


def summarize(df, cfg: BenchConfig) -> dict:
    """summary.json of the finished trials ``df`` (one row each) of ``cfg``: :func:`figures` per target and
    pooled, over the unflagged trials with a finite ``lifted_mass_g``; per target also the picked mean and SD
    (g) and CV, the flagged count, the prediction figures (single-grasp policies), the whole-strip floor
    (strips of one mass) and the paper's Table 1 mean and SD where it has the target. With the config, the
    trial counts and the depth grid (m)."""
    ok = df[(~df["flagged"].astype(bool)) & np.isfinite(df["lifted_mass_g"].astype(float))]
    per = {}
    strip_g = cfg.scene.strip.mass_kg * 1e3
    for t in cfg.targets_g:
        d = ok[ok["target_g"] == float(t)]
        lifted = d["lifted_mass_g"].to_numpy(float)
        m = figures(np.full(len(d), float(t)), lifted, d)
        if m["n"]:
            m["mean_g"] = float(lifted.mean())
            m["sd_g"] = float(lifted.std(ddof=1)) if len(lifted) > 1 else math.nan
            m["cv"] = m["sd_g"] / m["mean_g"] if m["mean_g"] > 0 else math.nan
        m["flagged"] = int(((df["target_g"] == float(t)) & df["flagged"].astype(bool)).sum())
        m["predicted_mean_g"] = single_grasp_mean(d, cfg, "predicted_mean_g")
        m["picked_minus_predicted_g"] = picked_minus_predicted(d) if cfg.policy != "portion" else math.nan
        if not cfg.scene.strip.varies:  # strips of their own masses reach any weight: no whole-strip floor
            m["whole_strips"] = whole_strips(float(t), strip_g)
        paper = table1(t)
        if paper is not None:
            m["paper_mean_g"], m["paper_sd_g"] = paper
        per[f"{t:g}"] = m
    # pooled over targets: each trial's error against its own target
    tg = ok["target_g"].to_numpy(float)
    lifted = ok["lifted_mass_g"].to_numpy(float)
    overall: dict = {}
    if len(ok):
        overall = figures(tg, lifted, ok)
        # over targets, the CV of the picked weight as a share of its own target (one target: its CV)
        rel = lifted / tg
        overall["cv"] = float(rel.std(ddof=1) / rel.mean()) if len(rel) > 1 and rel.mean() > 0 else math.nan
        overall["flagged"] = int(df["flagged"].astype(bool).sum())
        overall["picked_minus_predicted_g"] = picked_minus_predicted(ok) if cfg.policy != "portion" else math.nan
        # grasps not simulated again: an earlier target on the pile or a shared --outcome-cache had them
        overall["outcomes_stored"] = int(ok["outcome_stored"].fillna(False).astype(bool).sum())
    assert cfg.depths_m is not None  # resolved by BenchConfig.__post_init__
    depths = list(cfg.depths_m)
    return {
        "config": cfg.to_dict(),
        "trials_done": int(len(df)),
        "trials_expected": int(cfg.trials * len(cfg.targets_g)),
        "depths_m": depths,
        "pile_seed_namespace": f"SeedSequence(seed, spawn_key=({BENCH_PILE_STREAM}, k))",
        "empty_below_g": EMPTY_BELOW_G,
        "per_target": per,
        "overall": overall,
    }
