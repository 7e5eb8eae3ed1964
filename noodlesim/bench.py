"""Closed-loop benchmark of a picking policy (paper section 3, Table 1 and Figure 5).

For each target T and trial k: the held-out pile k (built from its seed, see below), the policy's
decision on the pile's top-down RGB-D view, and the grasp executed from the pile's exact snapshot.
One row per trial: the executed action, the predicted mean/std, the lifted mass.

Held-out piles: pile k's PileConfig seed is ``SeedSequence(seed, spawn_key=(2, k))`` (63 bits,
:func:`noodlesim.io.stream_seed`). ``noodlesim generate`` uses spawn-key streams 0 (actions) and 1
(piles) only (:data:`noodlesim.io.SEED_STREAMS`), so no benchmark pile is a training pile whatever the
dataset's ``--seed`` (collisions of the 63-bit seeds aside). Paired design: trial k of every target uses the
same pile k (from the same snapshot), so differences between targets and between policies on the same
``--seed`` are not pile-to-pile noise. Random and oracle decisions draw from
``SeedSequence(seed, spawn_key=(3, k, T_index))``.

Files in OUT: ``config.json`` (the resolved config; ``--resume`` refuses another one), ``piles/pile-K.npz``
(snapshots, written atomically), ``trials/T{T}-K{k}.json`` (one per finished trial, written
atomically: the unit of resumption), then ``trials.csv``, ``summary.json``, ``table.md``, ``figure5.png``.
The unit of parallel work is a pile (all targets on it, in a spawn process pool of ``workers``).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import noodlesim  # noqa: F401  (MUJOCO_GL before mujoco)
from noodlesim import io, sample
from noodlesim.config import (
    ConfigError,
    Fidelity,
    SceneConfig,
    Section,
    StripConfig,
    check_choice,
    check_range,
)
from noodlesim.estimator import WeightEstimator, load_weight_estimator
from noodlesim.io import BENCH_DECISION_STREAM, BENCH_PILE_STREAM, atomic_write, atomic_write_text
from noodlesim.policy import OracleSearch, PolicyContext, PolicyName, default_depths_m, make_policy

import numpy as np

PAPER_TARGETS_G = (10, 20, 30, 40, 50, 60, 70, 80)
PAPER_MEAN_G = (12.3, 23.1, 31.9, 43.9, 52.6, 66.2, 73.8, 82.5)
PAPER_SD_G = (11.9, 14.7, 17.4, 18.2, 18.5, 18.1, 19.7, 18.0)
EMPTY_BELOW_G = 0.5  # a grasp that lifts less than this (no strip clear) is empty


class BenchError(RuntimeError):
    """The output directory or the config does not allow this run; the message names the option."""


@dataclass(frozen=True)
class BenchConfig:
    policy: PolicyName = "paper"
    run: str | None = None  # estimator run directory (paper, tolerance)
    targets_g: tuple = PAPER_TARGETS_G
    trials: int = 100
    seed: int = 0
    # The benchmark's scene: scene 0.2's strips (its estimators were trained on 0.2 data)
    strips: int = SceneConfig().strips
    section: Section = StripConfig().section
    segments: int = StripConfig().segments
    fidelity: Fidelity = "full"  # = EpisodeConfig().fidelity (episode is imported lazily, see _policy)
    oracle_budget: int = 32
    # None resolves to noodlesim.policy.default_depths_m() at construction, so config.json holds the
    # depths a run really used and a resume under another default action space is refused
    depths_m: tuple | None = None
    oracle_search: OracleSearch = "adaptive"

    def __post_init__(self) -> None:
        check_choice("policy", self.policy, PolicyName)
        if self.policy in ("paper", "tolerance") and not self.run:
            raise ConfigError("run", f"the {self.policy!r} policy needs an estimator run")
        if not self.targets_g:
            raise ConfigError("targets_g", "at least one target")
        for t in self.targets_g:
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0:
                raise ConfigError("targets_g", f"every target must be a number > 0 g, got {t!r}")
        if len(set(self.targets_g)) != len(self.targets_g):
            raise ConfigError("targets_g", f"duplicate targets in {list(self.targets_g)}")
        check_range("trials", self.trials, 1, 100_000, integer=True)
        check_range("seed", self.seed, 0, 2**63 - 1, integer=True)
        check_choice("fidelity", self.fidelity, Fidelity)
        check_range("oracle_budget", self.oracle_budget, 1, 100_000, integer=True)
        check_choice("oracle_search", self.oracle_search, OracleSearch)
        self.scene_config()  # checks strips/section/segments
        if self.depths_m is None:
            object.__setattr__(self, "depths_m", tuple(default_depths_m()))
        from noodlesim.action import ActionSpace

        space = ActionSpace()
        assert self.depths_m is not None  # resolved just above
        for d in self.depths_m:
            if not isinstance(d, (int, float)) or not (space.depth_min_m - 1e-12 <= d <= space.depth_max_m + 1e-12):
                raise ConfigError(
                    "depths_m",
                    f"every depth must be in [{1e3 * space.depth_min_m:g}, "
                    f"{1e3 * space.depth_max_m:g}] mm, got {1e3 * d:g} mm",
                    f"depths in [{1e3 * space.depth_min_m:g}, {1e3 * space.depth_max_m:g}] mm",
                )

    def scene_config(self) -> SceneConfig:
        return SceneConfig(strips=self.strips, strip=StripConfig(section=self.section, segments=self.segments))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["targets_g"] = list(self.targets_g)
        assert self.depths_m is not None  # resolved by __post_init__
        d["depths_m"] = list(self.depths_m)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> BenchConfig:
        d = _upgrade_config(d)
        d["targets_g"] = tuple(d["targets_g"])
        d["depths_m"] = tuple(d["depths_m"])
        return cls(**d)


def bench_pile_seed(seed: int, k: int) -> int:
    return io.stream_seed(seed, BENCH_PILE_STREAM, k)


def decision_seed(seed: int, k: int, target_index: int) -> int:
    return io.stream_seed(seed, BENCH_DECISION_STREAM, k, target_index)


def trial_path(out: Path, target_g: float, k: int) -> Path:
    return out / "trials" / f"T{target_g:g}-K{k:05d}.json"


# ----------------------------------------------------------------------------------------- worker
_WORKER: dict = {}


def _init_worker() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def _policy(cfg: BenchConfig, estimator: WeightEstimator | None = None):
    """The worker's policy (estimator loaded once). Called before any Episode is opened: importing torch
    in a process that already holds a MuJoCo EGL context segfaults (MuJoCo 4.0.1, torch 2.x, this machine)."""
    key = (cfg.policy, cfg.run, cfg.depths_m, cfg.oracle_budget, cfg.oracle_search, id(estimator))
    if _WORKER.get("policy_key") != key:
        if estimator is None and cfg.policy in ("paper", "tolerance"):
            # The default loader (learn.runs.load_weight_model) limits torch to one thread, as in the pool workers.
            assert cfg.run is not None  # BenchConfig requires a run for these policies
            estimator = load_weight_estimator(cfg.run)
        assert cfg.depths_m is not None  # resolved by BenchConfig.__post_init__
        _WORKER.update(
            policy_key=key,
            policy=make_policy(cfg.policy, estimator, list(cfg.depths_m), cfg.oracle_budget, cfg.oracle_search),
        )
    return _WORKER["policy"]


def _pile_snapshot(out: Path, cfg: BenchConfig, k: int, pile_cache: str | Path | None = None):
    """Pile k's snapshot: from OUT/piles, else from ``pile_cache`` (a directory of piles other
    benchmarks on the same seed and scene built: settling a pile costs ~30 s), else settled now."""
    store = io.PileStore(cfg.scene_config(), [out / "piles", pile_cache])
    return store.get(bench_pile_seed(cfg.seed, k), k)


def run_pile(
    out: str | Path, k: int, estimator=None, pile_cache: str | None = None, outcome_cache: str | None = None
) -> int:
    """Runs every unfinished trial on pile k; returns how many it ran. A grasp already simulated on this
    pile's snapshot with the same episode config (by an earlier target here, or by any benchmark sharing
    ``outcome_cache``, see :mod:`noodlesim.outcome_cache`) is not simulated again: its stored outcome is
    the one the simulation gives (episodes are deterministic), and the row says ``outcome_stored``."""
    from noodlesim.episode import Episode, EpisodeConfig
    from noodlesim.outcome_cache import OutcomeCache

    out = Path(out)
    cfg = BenchConfig.from_dict(json.loads((out / "config.json").read_text()))
    todo = [(i, t) for i, t in enumerate(cfg.targets_g) if not trial_path(out, t, k).is_file()]
    if not todo:
        return 0
    policy = _policy(cfg, estimator)
    snap = _pile_snapshot(out, cfg, k, pile_cache)
    ecfg = EpisodeConfig(fidelity=cfg.fidelity)
    scene = cfg.scene_config()
    with Episode(snap, ecfg) as ep:
        cache = OutcomeCache(outcome_cache)  # in memory only when no directory is shared
        for i, target in todo:
            ctx = PolicyContext(
                action_space=ecfg.action_space,
                bin=scene.bin,
                camera=scene.camera,
                seed=decision_seed(cfg.seed, k, i),
                episode=ep,
            )
            row = {"target_g": float(target), "trial": k, "pile_seed": snap.pile_config.seed, "policy": cfg.policy}
            try:
                d = policy.choose(float(target), ep.frame, ctx)
                t0 = time.perf_counter()
                r, stored = (d.result, False) if d.result is not None else cache.run(ep, d.action)
                row.update(
                    d.action.to_dict(),
                    predicted_mean_g=d.predicted_mean_g,
                    predicted_std_g=d.predicted_std_g,
                    objective=d.objective,
                    n_candidates=d.n_candidates,
                    decision_wall_s=d.wall_s,
                    lifted_mass_g=r.lifted_mass_g,
                    load_mass_g=r.load_mass_g,
                    n_clear=r.n_clear,
                    n_dangling=r.n_dangling,
                    flagged=bool(r.flagged),
                    warnings=sample.warnings_json(r.warnings),
                    outcome_stored=stored,
                    episode_wall_s=r.wall_time_s if (d.result is not None or stored) else time.perf_counter() - t0,
                )
                if d.tried:
                    row["oracle_tried"] = [[a.x_m, a.y_m, a.width_mm, a.depth_m, m, f] for a, m, f in d.tried]
            except Exception as e:  # noqa: BLE001  (kept as a flagged row, never dropped)
                row.update(
                    lifted_mass_g=math.nan,
                    load_mass_g=math.nan,
                    flagged=True,
                    warnings=sample.exception_json(e),
                )
            atomic_write_text(trial_path(out, target, k), json.dumps(row, default=float))
    return len(todo)


# ----------------------------------------------------------------------------------------- driver
def _upgrade_config(d: dict) -> dict:
    """A config.json of noodlesim 0.1: its null ``depths_m`` meant 0.1's default grid (2.5-45 mm), and without
    ``oracle_search`` its oracle searched at random (the other policies never read the field, so they
    resume under the current default)."""
    d = dict(d)
    if d.get("depths_m") is None:
        # written by noodlesim 0.1, whose default depths were 2.5-45 mm every 2.5 mm
        d["depths_m"] = [round(0.0025 * i, 6) for i in range(1, 19)]
    if "oracle_search" not in d:
        d["oracle_search"] = "random" if d.get("policy") == "oracle" else BenchConfig.oracle_search
    return d


def prepare(out: Path, cfg: BenchConfig, resume: bool) -> None:
    """Starts the benchmark in ``out`` (no file there yet) or, with ``resume``, checks it holds this config."""

    def differences(stored: dict, requested: dict) -> list[str]:
        return io.config_differences(_upgrade_config(stored), requested)

    try:
        io.RunDir(out, "config.json", noun="benchmark").open(
            cfg.to_dict(), resume, differences=differences, text=json.dumps(cfg.to_dict(), indent=2)
        )
    except io.RunDirError as e:
        raise BenchError(str(e)) from None


def report_bench(out: str | Path) -> dict:
    """Rewrites the reports of the benchmark in ``out`` from the trials finished so far (an interrupted
    run reports what it has; ``--resume`` completes it)."""
    out = Path(out)
    cfg_path = out / "config.json"
    if not cfg_path.is_file():
        raise BenchError(f"--out: {out} holds no benchmark (no config.json)")
    cfg = BenchConfig.from_dict(json.loads(cfg_path.read_text()))
    return write_reports(out, cfg)


def run_bench(
    out: str | Path,
    cfg: BenchConfig,
    workers: int = 1,
    resume: bool = False,
    estimator: WeightEstimator | None = None,
    progress: bool = False,
    pile_cache: str | Path | None = None,
    outcome_cache: str | Path | None = None,
) -> dict:
    """Runs (or completes) the benchmark in ``out`` and writes its reports. ``estimator``: an in-memory
    :class:`~noodlesim.estimator.WeightEstimator` instead of ``cfg.run`` (``workers == 1`` only). ``pile_cache``:
    a directory where settled piles are looked up and stored, shared between benchmarks (results do
    not depend on it: a cached pile is used only if its seed and scene config match). ``outcome_cache``: a
    directory of episode outcomes shared between benchmarks on the same piles (results do not depend on it
    either: an outcome is keyed by snapshot, episode config, action and versions)."""
    cache = str(pile_cache) if pile_cache else None
    outcomes = str(outcome_cache) if outcome_cache else None
    out = Path(out)
    prepare(out, cfg, resume)
    piles = [k for k in range(cfg.trials) if any(not trial_path(out, t, k).is_file() for t in cfg.targets_g)]
    t0 = time.perf_counter()
    from tqdm import tqdm

    bar = tqdm(
        total=cfg.trials,
        initial=cfg.trials - len(piles),
        unit="pile",
        disable=not progress,
        desc=f"bench {cfg.policy} ({len(cfg.targets_g)} targets per pile)",
    )
    if workers <= 1 or len(piles) <= 1:
        for k in piles:
            run_pile(str(out), k, estimator, cache, outcomes)
            bar.update(1)
    else:
        if estimator is not None:
            raise BenchError("--workers: an in-memory estimator needs workers=1")
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker) as pool:
            futs = {pool.submit(run_pile, str(out), k, None, cache, outcomes): k for k in piles}
            for f in as_completed(futs):
                f.result()
                bar.update(1)
    bar.close()
    summary = write_reports(out, cfg)
    summary["wall_s"] = time.perf_counter() - t0
    summary["piles_run_now"] = len(piles)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    return summary


# ----------------------------------------------------------------------------------------- reports
CSV_COLUMNS = [
    "target_g",
    "trial",
    "pile_seed",
    "policy",
    "x_m",
    "y_m",
    "width_mm",
    "depth_m",
    "predicted_mean_g",
    "predicted_std_g",
    "objective",
    "n_candidates",
    "decision_wall_s",
    "lifted_mass_g",
    "load_mass_g",
    "n_clear",
    "n_dangling",
    "flagged",
    "warnings",
    "episode_wall_s",
    "outcome_stored",
]


def load_trials(out: Path, cfg: BenchConfig):
    import pandas as pd

    rows = []
    for t in cfg.targets_g:
        for k in range(cfg.trials):
            p = trial_path(out, t, k)
            if p.is_file():
                rows.append(json.loads(p.read_text()))
    df = pd.DataFrame(rows)
    for c in CSV_COLUMNS:
        if c not in df:
            df[c] = np.nan
    return df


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
        if float(t) in PAPER_TARGETS_G:
            i = PAPER_TARGETS_G.index(float(t))
            m["paper_mean_g"], m["paper_sd_g"] = PAPER_MEAN_G[i], PAPER_SD_G[i]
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


def _f(x, nd=1) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def table_markdown(summary: dict) -> str:
    cfg = summary["config"]
    per = summary["per_target"]
    keys = list(per)
    search = cfg.get("oracle_search", "random")
    budget = (
        (
            f", oracle budget {cfg['oracle_budget']} simulated candidates per decision ({search} search"
            + (
                ": half a width x depth stratified design shared by a pile's targets, half directed at the target"
                if search == "adaptive"
                else ": a random subset of the grid, shared by a pile's targets"
            )
            + ")"
        )
        if cfg["policy"] == "oracle"
        else ""
    )
    lines = [
        f"Policy `{cfg['policy']}`{budget}; {cfg['trials']} trials per target on held-out piles "
        f"({cfg['strips']} strips, fidelity {cfg['fidelity']}, seed {cfg['seed']}); "
        f"{summary['trials_done']}/{summary['trials_expected']} trials done.",
        "",
        "Table 1 layout (picked weight, g; flagged episodes left out):",
        "",
        "| | " + " | ".join(f"{k} g" for k in keys) + " |",
        "|---|" + "---|" * len(keys),
        "| Mean (ours) | " + " | ".join(_f(per[k].get("mean_g")) for k in keys) + " |",
        "| S.D. (ours) | " + " | ".join(_f(per[k].get("sd_g")) for k in keys) + " |",
        "| Mean (paper) | " + " | ".join(_f(per[k].get("paper_mean_g")) for k in keys) + " |",
        "| S.D. (paper) | " + " | ".join(_f(per[k].get("paper_sd_g")) for k in keys) + " |",
        "",
        "Our metrics:",
        "",
        "| target (g) | n | flagged | bias (g) | MAE (g) | MAE (%) | RMSE (g) | within +/-10% | within +/-5 g | empty | mean predicted (g) | s per decision |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k in keys:
        m = per[k]
        if not m.get("n"):
            lines.append(f"| {k} | 0 | {m.get('flagged', 0)} |" + " - |" * 10)
            continue
        lines.append(
            f"| {k} | {m['n']} | {m['flagged']} | {_f(m['bias_g'])} | {_f(m['mae_g'])} | {_f(m['mae_pct'])} | "
            f"{_f(m['rmse_g'])} | {_f(100 * m['within_10pct'], 0)}% | {_f(100 * m['within_5g'], 0)}% | "
            f"{_f(100 * m['empty_rate'], 0)}% | {_f(m['predicted_mean_g'])} | {_f(m['decision_wall_s'], 2)} |"
        )
    o = summary["overall"]
    if o:
        lines.append(
            f"| all | {o['n']} | {o['flagged']} | {_f(o['bias_g'])} | {_f(o['mae_g'])} | {_f(o['mae_pct'])} | "
            f"{_f(o['rmse_g'])} | {_f(100 * o['within_10pct'], 0)}% | {_f(100 * o['within_5g'], 0)}% | "
            f"{_f(100 * o['empty_rate'], 0)}% | - | {_f(o['decision_wall_s'], 2)} |"
        )
    lines += [
        "",
        f"Empty: lifted < {summary['empty_below_g']} g. Piles: {summary['pile_seed_namespace']} "
        "(never a `noodlesim generate` pile); trial k of every target uses pile k.",
    ]
    return "\n".join(lines) + "\n"


def figure5(df, summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = summary["config"]
    targets = [float(t) for t in cfg["targets_g"]]
    ok = df[(~df["flagged"].astype(bool)) & np.isfinite(df["lifted_mass_g"].astype(float))]
    data = [ok[ok["target_g"] == t]["lifted_mass_g"].to_numpy(float) for t in targets]
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    spacing = min(np.diff(sorted(targets))) if len(targets) > 1 else 10.0
    width = 0.4 * spacing
    nonempty = [i for i, d in enumerate(data) if len(d)]
    if nonempty:
        ax.boxplot(
            [data[i] for i in nonempty],
            positions=[targets[i] for i in nonempty],
            widths=width,
            manage_ticks=False,
            showfliers=True,
        )
        rng = np.random.default_rng(0)
        for i in nonempty:
            ax.scatter(
                targets[i] + rng.uniform(-width / 4, width / 4, len(data[i])), data[i], s=6, alpha=0.4, color="tab:blue"
            )
    lo, hi = min(targets) - width, max(targets) + width
    ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="y = target")
    pt = [t for t in targets if t in PAPER_TARGETS_G]
    if pt:
        idx = [PAPER_TARGETS_G.index(t) for t in pt]
        ax.errorbar(
            np.array(pt) + 0.35 * spacing,
            [PAPER_MEAN_G[i] for i in idx],
            yerr=[PAPER_SD_G[i] for i in idx],
            fmt="o",
            color="tab:red",
            ms=4,
            capsize=3,
            label="paper mean +/- SD",
        )
    ax.set_xlim(lo, hi + 0.2 * spacing)
    ax.set_xticks(targets)
    ax.set_xlabel("target weight (g)")
    ax.set_ylabel("picked weight (g)")
    ax.set_title(f"Picked weight per target: policy {cfg['policy']}, {cfg['trials']} trials/target")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_reports(out: Path, cfg: BenchConfig) -> dict:
    df = load_trials(out, cfg)
    cols = CSV_COLUMNS + [c for c in df.columns if c not in CSV_COLUMNS and c != "oracle_tried"]
    table = df.sort_values(["target_g", "trial"])[cols]
    atomic_write(out / "trials.csv", lambda tmp: table.to_csv(tmp, index=False))
    summary = summarize(df, cfg)
    atomic_write_text(out / "table.md", table_markdown(summary))
    figure5(df, summary, out / "figure5.png")
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    return summary


def parse_targets(text: str) -> tuple:
    """'10,20,...,80' style lists: numbers > 0 separated by commas."""
    vals = []
    for part in str(text).split(","):
        part = part.strip()
        try:
            v = float(part)
        except ValueError:
            raise ConfigError("targets_g", f"{part!r} is not a number (expected e.g. 10,20,30)") from None
        if not math.isfinite(v) or v <= 0:
            raise ConfigError("targets_g", f"every target must be > 0 g, got {part!r}")
        vals.append(int(v) if v.is_integer() else v)
    if len(set(vals)) != len(vals):
        raise ConfigError("targets_g", f"duplicate targets in {text!r}")
    return tuple(vals)


def parse_depths_mm(text: str | None) -> tuple | None:
    """'2.5,5,10' in mm -> metres; None/'' -> None (the default grid)."""
    if text is None or str(text).strip() == "":
        return None
    out = []
    for part in str(text).split(","):
        try:
            out.append(round(float(part) / 1000.0, 7))
        except ValueError:
            raise ConfigError("depths_m", f"{part.strip()!r} is not a number of mm") from None
    return tuple(out)
