"""What the rest of issues 15 and 17 costs in worker-hours, forecast from runs already made.

    python experiments/final_run_cost.py --data DATA/noodlesim-20k-0.3 --study RUNS/study-1k \
        --bench RUNS/pilot/bench-paper RUNS/pilot/bench-robust RUNS/pilot/bench-portion RUNS/pilot/bench-oracle

Each step of ``generate_20k.sh`` and ``closed_loop_20k.sh`` still to run is priced at a unit cost
measured in an earlier run, times the units the final run needs:

  - the dataset's rest: ``noodlesim.dataset.summarize.generation_cost`` (each sampler's working rate);
  - the estimator study: the training seconds of a smaller study (every ``log.csv`` under ``--study``,
    autoencoders, variants, ensemble members and data levers alike), scaled by the training rows (the
    final study trains on the same fractions of ``--samples`` rows; its evaluations are left out);
  - the benchmark piles: the median build time of the dataset's piles (same scene), for the final run's
    held-out piles and the tuning piles;
  - per policy, the mean cost of a trial at each target in a ``--bench`` run (a single grasp: decision
    plus episode; portion: the whole portion; oracle: its distinct simulations per pile, each at the
    mean wall time of its simulations, shared by the pile's targets as in the benchmark, scaled up to
    the run's own wall time per trial in ``summary.json`` where that is larger), times ``--trials``
    per target; robust again for ``--tuning-trials`` per target.

Prints a markdown table and the total in worker-hours (one busy core each). A forecast from pilot
runs, not a measurement of the final run: a trial's cost depends on what it lifts, and pilots that
shared their cores ran slower than a free core.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import noodlesim  # noqa: F401  (before numpy: it pins numpy's CPU kernels)

import numpy as np

POLICIES = ("paper", "robust", "portion", "oracle")


def study_training(study: Path) -> dict:
    """Training seconds and runs under a study directory, and its training rows (``study.json``)."""
    import pandas as pd

    runs = sorted(study.rglob("log.csv"))
    if not runs:
        raise SystemExit(f"--study: no log.csv under {study} (an estimator_study.py output directory)")
    train_s = sum(float(pd.read_csv(p)["train_wall_s"].sum()) for p in runs)
    meta = json.loads((study / "study.json").read_text())
    args = meta.get("args", {})
    return {
        "runs": len(runs),
        "train_s": train_s,
        "n_train": int(meta["n_train"]),
        "train_fraction": 1.0 - float(args.get("test_fraction", 0.2)) - float(args.get("val_fraction", 0.2)),
    }


def pile_build_s(data: Path) -> float:
    """Median build wall time (s) of the dataset's pile snapshots (``piles/pile-*.json``)."""
    walls = []
    for p in sorted((data / "piles").glob("pile-*.json")):
        try:
            walls.append(float(json.loads(p.read_text())["build_wall_s"]))
        except (OSError, ValueError, KeyError):
            continue
    if not walls:
        raise SystemExit(f"--data: no pile sidecar with build_wall_s under {data / 'piles'}")
    return float(np.median(walls))  # the median: piles built while a worker was starved ran far longer


def trial_cost_by_target(bench: Path) -> tuple[str, dict[float, float], int]:
    """(policy, {target g: mean worker-seconds of one trial}, trials read) of a benchmark directory."""
    cfg = json.loads((bench / "config.json").read_text())
    policy = cfg["policy"]
    rows = [json.loads(p.read_text()) for p in sorted((bench / "trials").glob("*.json"))]
    if not rows:
        raise SystemExit(f"--bench: no trials in {bench / 'trials'}")
    by_target: dict[float, list[float]] = {}
    if policy == "oracle":
        # a pile's targets share the design's simulations: its cost is its distinct simulations
        piles: dict[int, list[dict]] = {}
        for r in rows:
            piles.setdefault(int(r["trial"]), []).append(r)
        for trials in piles.values():
            tried = [tuple(a[:4]) for r in trials for a in r.get("oracle_tried", [])]
            decided = sum(float(r.get("decision_wall_s", 0.0)) for r in trials)
            per_sim = decided / max(len(tried), 1)  # each decision's wall counts the simulations it used
            pile_s = per_sim * len(set(tried))
            for r in trials:
                by_target.setdefault(float(r["target_g"]), []).append(pile_s / len(trials))
    else:
        for r in rows:
            if policy == "portion":
                s = float(r["portion_wall_s"])
            else:
                s = float(r.get("decision_wall_s", 0.0)) + float(r.get("episode_wall_s", 0.0))
            by_target.setdefault(float(r["target_g"]), []).append(s)
    means = {t: float(np.mean(v)) for t, v in sorted(by_target.items())}
    if policy != "oracle":
        return policy, means, len(rows)
    # An oracle's rows hold each decision's simulations at their mean cost, and its directed tries
    # lift more (and cost more) than its shared design: the run's own wall time per trial, where it is
    # the larger, is the better measure. (A single-grasp or portion run's rows hold its whole cost; its
    # own wall time may also hold the builds of the piles it shared, priced in their own row.)
    try:
        summary = json.loads((bench / "summary.json").read_text())
        run_per_trial = float(summary["wall_s"]) / int(summary["trials_done"])
    except (OSError, ValueError, KeyError, ZeroDivisionError):
        run_per_trial = math.nan
    parts_per_trial = float(np.mean([c for v in by_target.values() for c in v]))
    if run_per_trial > parts_per_trial:
        means = {t: c * run_per_trial / parts_per_trial for t, c in means.items()}
    return policy, means, len(rows)


def forecast(args) -> tuple[list[dict], float]:
    """The priced steps (dicts of ``step``, ``basis``, ``units`` and ``worker_h``) and their total in
    worker-hours; a policy without a ``--bench`` run is a NaN step, left out of the total."""
    from noodlesim.dataset.summarize import generation_cost

    steps: list[dict] = []
    gen = generation_cost(args.data, *_wall_times(args.data))
    steps.append(
        dict(
            step="dataset: the rest",
            basis=f"{gen['samples']} samples so far, {gen['samples_per_active_worker_s']:.3f} samples/s per working worker",
            units=f"{gen['remaining_samples']} samples",
            worker_h=gen["remaining_worker_s"] / 3600,
        )
    )
    if args.study is not None:
        st = study_training(args.study)
        final_train = st["train_fraction"] * args.samples
        scale = final_train / st["n_train"]
        steps.append(
            dict(
                step="estimator study",
                basis=f"{st['runs']} trainings, {st['train_s'] / 3600:.2f} h on {st['n_train']} training rows",
                units=f"x {scale:.1f} ({final_train:.0f} training rows)",
                worker_h=st["train_s"] * scale / 3600,
            )
        )
    build = pile_build_s(args.data)
    n_piles = args.trials + args.tuning_trials
    steps.append(
        dict(
            step="benchmark piles",
            basis=f"{build:.1f} s per pile (median of the dataset's)",
            units=f"{n_piles} piles",
            worker_h=build * n_piles / 3600,
        )
    )
    costs = {}
    for b in args.bench:
        policy, by_target, n = trial_cost_by_target(b)
        costs[policy] = (by_target, n)
    for policy in POLICIES:
        if policy not in costs:
            steps.append(dict(step=policy, basis="no --bench run given", units="-", worker_h=math.nan))
            continue
        by_target, n = costs[policy]
        per_trial = float(np.mean(list(by_target.values())))
        for label, trials in ((policy, args.trials), (f"{policy}: tuning", args.tuning_trials)):
            if label.endswith("tuning") and policy != "robust":
                continue
            steps.append(
                dict(
                    step=label,
                    basis=f"{per_trial:.0f} s per trial ({n} trials, {len(by_target)} targets)",
                    units=f"{trials} x {len(by_target)} trials",
                    worker_h=per_trial * trials * len(by_target) / 3600,
                )
            )
    total = float(np.nansum([s["worker_h"] for s in steps]))
    return steps, total


def _wall_times(data: Path):
    """The rows' wall times and samplers (for the stopped-time correction, per sampler), or (None, None)
    if no shard is readable."""
    from noodlesim.dataset.generate import GenerationError
    from noodlesim.dataset.summarize import read_scalars

    try:
        _, cols, _ = read_scalars(data)
    except (OSError, ValueError, KeyError, GenerationError):
        return None, None
    if not len(cols["sample_index"]):
        return None, None
    return cols["wall_time_s"].astype(float), cols["action_sampler"]


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table and the total; returns 0."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, help="the 20k dataset as far as it is generated")
    p.add_argument("--study", type=Path, help="an estimator_study.py output directory (a smaller study)")
    p.add_argument("--bench", type=Path, nargs="*", default=[], help="benchmark directories of pilot runs")
    p.add_argument("--samples", type=int, default=20_000, help="the final dataset's samples")
    p.add_argument("--trials", type=int, default=100, help="final trials per target")
    p.add_argument("--tuning-trials", type=int, default=20, help="robust's tuning trials per target")
    p.add_argument("--json", type=Path, help="also write the steps here")
    args = p.parse_args(argv)
    if args.samples < 1 or args.trials < 0 or args.tuning_trials < 0:
        p.error("--samples: at least 1; --trials and --tuning-trials: 0 or more")
    steps, total = forecast(args)
    print("| step | measured | units | worker-hours |")
    print("|---|---|---|---|")
    for s in steps:
        print(f"| {s['step']} | {s['basis']} | {s['units']} | {s['worker_h']:.1f} |")
    print(f"| **total** | | | **{total:.1f}** |")
    print(f"\n{total:.0f} worker-hours: about {total / 2:.0f} hours of both cores of a 2-core machine.")
    if args.json:
        args.json.write_text(json.dumps({"steps": steps, "total_worker_h": total}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
