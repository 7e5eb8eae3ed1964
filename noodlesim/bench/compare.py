"""Benchmarks side by side: Table 1, the pooled metrics, Figure 5 and a paired test, on the trials they share.

Every policy's trial k of a target runs on the same held-out pile k (for the same seed and scene), so two
benchmarks are compared pile by pile. :func:`compare_benchmarks` keeps the (target, trial) cells that
every benchmark has finished, checks that they ran on the same piles (same scene, fidelity, label rule
and pile seeds), and reports each benchmark's figures on those cells. The paired table gives, for each
benchmark against the reference (the first), the mean difference of the absolute error |picked -
target| and of the share within +/-10%, with 95% bootstrap intervals over piles (a pile's targets are
resampled together: they share its pile).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import noodlesim  # noqa: F401  (MUJOCO_GL before mujoco)
from noodlesim.bench.config import BenchConfig, BenchError
from noodlesim.bench.metrics import summarize
from noodlesim.bench.report import compare_figure5, comparison_sections, factory_name, load_trials
from noodlesim.io import atomic_write_text

import numpy as np
import pandas as pd

FIGURE = "figure5_all.png"


@dataclasses.dataclass
class Benchmark:
    """A benchmark directory as compared: its display name, folder, config and finished trials."""

    name: str
    path: Path
    config: BenchConfig
    trials: pd.DataFrame  # its finished trials


def load_benchmark(path: str | Path, name: str | None = None) -> Benchmark:
    """The benchmark in ``path`` (its config.json and finished trials), called ``name`` or
    :func:`default_name`; BenchError if it holds no config.json or no finished trial yet."""
    path = Path(path)
    cfg_path = path / "config.json"
    if not cfg_path.is_file():
        raise BenchError(f"{path}: holds no benchmark (no config.json)")
    cfg = BenchConfig.from_dict(json.loads(cfg_path.read_text()))
    df = load_trials(path, cfg)
    if not len(df):
        raise BenchError(f"{path}: no finished trial yet")
    return Benchmark(name or default_name(cfg, path), path, cfg, df)


def default_name(cfg: BenchConfig, path: Path) -> str:
    """The policy's name; a custom policy's factory file (or module) without its folder."""
    if cfg.policy == "custom" and cfg.policy_factory:
        return factory_name(cfg.to_dict()).split(",")[0].split(":")[0].removesuffix(".py")
    if cfg.policy == "portion":
        return f"portion ({cfg.portion_inner})"
    return cfg.policy


def unique_names(names: list[str], paths: list[Path]) -> list[str]:
    """Names made unique with their folder's name where two are the same."""
    out = []
    for n, p in zip(names, paths):
        out.append(f"{n} [{p.name}]" if names.count(n) > 1 else n)
    if len(set(out)) < len(out):
        raise BenchError(f"--name: two benchmarks would be called the same: {out}; give --name for each")
    return out


def pairing_problems(benchmarks: list[Benchmark], cells: set) -> list[str]:
    """Why the shared cells would not compare like with like: another scene, fidelity or label rule, or
    another pile under the same trial."""
    ref = benchmarks[0]
    problems = []
    for b in benchmarks[1:]:
        for field in ("scene", "fidelity", "lifted_label"):
            if getattr(b.config, field) != getattr(ref.config, field):
                problems.append(f"{b.name}: another {field} than {ref.name}")
        seeds = {(float(r.target_g), int(r.trial)): int(r.pile_seed) for r in b.trials.itertuples()}
        ref_seeds = {(float(r.target_g), int(r.trial)): int(r.pile_seed) for r in ref.trials.itertuples()}
        other = sorted(k for k in cells if seeds[k] != ref_seeds[k])
        if other:
            problems.append(
                f"{b.name}: {len(other)} shared trials ran on other piles than {ref.name}'s (e.g. target "
                f"{other[0][0]:g} g, trial {other[0][1]}; benchmark seeds {b.config.seed} and {ref.config.seed})"
            )
    return problems


def paired(ref, other, rng: np.random.Generator, n_boot: int) -> dict:
    """Mean differences (other - ref) over the cells both picked without a flag, and bootstrap 95%
    intervals over piles: |picked - target| in g and within +/-10% in percentage points."""
    a = ref.set_index(["target_g", "trial"])
    b = other.set_index(["target_g", "trial"])
    ok = (
        a["lifted_mass_g"].notna()
        & b["lifted_mass_g"].notna()
        & ~a["flagged"].astype(bool)
        & ~b["flagged"].astype(bool)
    )
    keys = ok[ok].index
    if not len(keys):
        return {"n": 0}
    t = keys.get_level_values(0).to_numpy(float)
    err_a = np.abs(a.loc[keys, "lifted_mass_g"].to_numpy(float) - t)
    err_b = np.abs(b.loc[keys, "lifted_mass_g"].to_numpy(float) - t)
    in_a = err_a <= 0.1 * t
    in_b = err_b <= 0.1 * t
    piles = keys.get_level_values(1).to_numpy(int)
    unique = np.unique(piles)
    rows = [np.flatnonzero(piles == p) for p in unique]
    d_err, d_in = err_b - err_a, (in_b.astype(float) - in_a.astype(float)) * 100.0
    boots = np.empty((n_boot, 2))
    for i in range(n_boot):
        idx = np.concatenate([rows[j] for j in rng.integers(0, len(unique), len(unique))])
        boots[i] = d_err[idx].mean(), d_in[idx].mean()
    lo, hi = np.percentile(boots, [2.5, 97.5], axis=0)
    return {
        "n": int(len(keys)),
        "piles": int(len(unique)),
        "mae_diff_g": float(d_err.mean()),
        "mae_diff_ci_g": [float(lo[0]), float(hi[0])],
        "within_10pct_diff_pp": float(d_in.mean()),
        "within_10pct_diff_ci_pp": [float(lo[1]), float(hi[1])],
    }


def compare_benchmarks(
    dirs: list[str | Path],
    out: str | Path,
    names: list[str] | None = None,
    unpaired: bool = False,
    n_boot: int = 2000,
    seed: int = 0,
) -> dict:
    """Writes ``out/compare.md``, ``out/compare.json`` and ``out/figure5_all.png`` for the benchmark
    directories ``dirs`` (the first is the reference of the paired table); returns compare.json's dict.
    A BenchError when fewer than two are given, when they share no finished trial, or when the shared
    trials ran on other piles (``unpaired`` reports them anyway, without the paired table)."""
    if len(dirs) < 2:
        raise BenchError("DIRS: give at least two benchmark directories")
    if names is not None and len(names) not in (0, len(dirs)):
        raise BenchError(f"--name: give one per benchmark ({len(dirs)}), got {len(names)}")
    loaded = [load_benchmark(d) for d in dirs]
    if names and len(set(names)) < len(names):
        raise BenchError(f"--name: two benchmarks would be called the same: {list(names)}")
    final = list(names) if names else unique_names([b.name for b in loaded], [b.path for b in loaded])
    for b, n in zip(loaded, final):
        b.name = n
    cell_sets = [{(float(r.target_g), int(r.trial)) for r in b.trials.itertuples()} for b in loaded]
    cells = set.intersection(*cell_sets)
    if not cells:
        raise BenchError("DIRS: the benchmarks share no finished (target, trial); nothing to compare")
    problems = pairing_problems(loaded, cells)
    if problems and not unpaired:
        raise BenchError(
            "the benchmarks did not run on the same piles: " + "; ".join(problems) + " (--unpaired reports them anyway)"
        )
    targets = sorted({t for t, _ in cells})
    summaries, frames = {}, {}
    for b in loaded:
        keep = [(float(t), int(k)) in cells for t, k in zip(b.trials["target_g"], b.trials["trial"])]
        df = b.trials[keep].sort_values(["target_g", "trial"]).reset_index(drop=True)
        cfg = dataclasses.replace(b.config, targets_g=tuple(t for t in b.config.targets_g if float(t) in targets))
        s = summarize(df, cfg)
        s["trials_expected"] = len(cells)
        summaries[b.name], frames[b.name] = s, df
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    compare_figure5(frames, out / FIGURE)
    rng = np.random.default_rng(seed)
    ref = loaded[0].name
    pairs = {} if problems else {n: paired(frames[ref], frames[n], rng, n_boot) for n in final[1:]}
    piles = sorted({k for _, k in cells})
    lines = [
        f"# {len(loaded)} benchmarks compared",
        "",
        f"{len(cells)} shared trials: targets {', '.join(f'{t:g}' for t in targets)} g on {len(piles)} piles "
        "(each benchmark's figures below are on these trials only).",
        "",
        "| name | benchmark | policy | trials done there |",
        "|---|---|---|---|",
        *(f"| {b.name} | `{b.path.name}` | {b.config.policy} | {len(b.trials)} |" for b in loaded),
        "",
    ]
    if problems:
        lines += ["**Not paired:** " + "; ".join(problems) + ". The paired table is left out.", ""]
    lines += comparison_sections(summaries, FIGURE)
    if pairs:
        lines += [
            f"## Paired against {ref} (same piles; 95% bootstrap intervals over piles, {n_boot} resamples)",
            "",
            "| policy | trials | MAE minus the reference's (g) | within +/-10% minus the reference's (points) |",
            "|---|---|---|---|",
        ]
        for n, p in pairs.items():
            if not p["n"]:
                lines.append(f"| {n} | 0 | - | - |")
                continue
            lo, hi = p["mae_diff_ci_g"]
            wlo, whi = p["within_10pct_diff_ci_pp"]
            lines.append(
                f"| {n} | {p['n']} | {p['mae_diff_g']:+.2f} [{lo:+.2f}, {hi:+.2f}] | "
                f"{p['within_10pct_diff_pp']:+.1f} [{wlo:+.1f}, {whi:+.1f}] |"
            )
        lines += [
            "",
            "A negative MAE difference and a positive share difference favour the policy over the reference.",
            "",
        ]
    record = {
        "benchmarks": {b.name: str(b.path) for b in loaded},
        "reference": ref,
        "cells": len(cells),
        "targets_g": targets,
        "piles": len(piles),
        "unpaired": problems,
        "overall": {n: s["overall"] for n, s in summaries.items()},
        "paired": pairs,
        "bootstrap": {"resamples": n_boot, "seed": seed},
    }
    atomic_write_text(out / "compare.md", "\n".join(lines))
    atomic_write_text(out / "compare.json", json.dumps(record, indent=2, default=float))
    return record
