"""The benchmark's figures of merit, per target and pooled (grams and shares of trials)."""

from __future__ import annotations

import math

import noodlesim  # noqa: F401  (MUJOCO_GL before mujoco)
from noodlesim.bench.config import BenchConfig
from noodlesim.io import BENCH_PILE_STREAM
from noodlesim.paper import table1

import numpy as np

EMPTY_BELOW_G = 0.5  # a grasp that lifts less than this (no strip clear) is empty


def _metrics(target, lifted: np.ndarray, empty: np.ndarray, wall: np.ndarray) -> dict:
    n = len(lifted)
    if n == 0:
        return {"n": 0}
    err = lifted - target
    return {
        "n": int(n),
        "mean_g": float(lifted.mean()),
        "sd_g": float(lifted.std(ddof=1)) if n > 1 else math.nan,
        "bias_g": float(err.mean()),
        "mae_g": float(np.abs(err).mean()),
        "mae_pct": float((np.abs(err) / target * 100).mean()),
        "rmse_g": float(np.sqrt((err**2).mean())),
        "within_10pct": float((np.abs(err) <= 0.10 * target + 1e-12).mean()),
        "within_5g": float((np.abs(err) <= 5.0 + 1e-12).mean()),
        "empty_rate": float(empty.mean()),
        "decision_wall_s": float(np.nanmean(wall)) if np.isfinite(wall).any() else math.nan,
    }


def summarize(df, cfg: BenchConfig) -> dict:
    ok = df[(~df["flagged"].astype(bool)) & np.isfinite(df["lifted_mass_g"].astype(float))]
    per = {}
    for t in cfg.targets_g:
        d = ok[ok["target_g"] == float(t)]
        lifted = d["lifted_mass_g"].to_numpy(float)
        m = _metrics(float(t), lifted, lifted < EMPTY_BELOW_G, d["decision_wall_s"].to_numpy(float))
        m["flagged"] = int(((df["target_g"] == float(t)) & df["flagged"].astype(bool)).sum())
        m["predicted_mean_g"] = float(d["predicted_mean_g"].astype(float).mean()) if len(d) else math.nan
        paper = table1(t)
        if paper is not None:
            m["paper_mean_g"], m["paper_sd_g"] = paper
        per[f"{t:g}"] = m
    # pooled over targets: each trial's error against its own target
    tg = ok["target_g"].to_numpy(float)
    lifted = ok["lifted_mass_g"].to_numpy(float)
    overall = {}
    if len(ok):
        err = lifted - tg
        overall = {
            "n": int(len(ok)),
            "flagged": int(df["flagged"].astype(bool).sum()),
            "bias_g": float(err.mean()),
            "mae_g": float(np.abs(err).mean()),
            "mae_pct": float((np.abs(err) / tg * 100).mean()),
            "rmse_g": float(np.sqrt((err**2).mean())),
            "within_10pct": float((np.abs(err) <= 0.10 * tg + 1e-12).mean()),
            "within_5g": float((np.abs(err) <= 5.0 + 1e-12).mean()),
            "empty_rate": float((lifted < EMPTY_BELOW_G).mean()),
            "decision_wall_s": float(np.nanmean(ok["decision_wall_s"].to_numpy(float))),
            # grasps not simulated again: an earlier target on the pile or a shared --outcome-cache had them
            "outcomes_stored": int(ok["outcome_stored"].fillna(False).astype(bool).sum()),
        }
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
