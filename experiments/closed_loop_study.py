"""The closed loop beyond the paper (issue 17, part 5): paper, robust, portion and oracle on the same
held-out piles, Table 1 side by side with the published one, Figure 5 for all, the portioning metrics,
and the goals of robust and portion.

    python experiments/closed_loop_study.py --study RUNS/study --out RUNS/closed-loop --workers 2

``--study`` is an ``experiments/estimator_study.py`` directory: the ``paper`` policy scores with its
``paper`` variant (the paper's architecture), ``robust`` and ``portion`` with the ensemble of the variant
it chose (calibrated, when the study's cross-fit on validation piles chose the calibration:
``closed_loop_estimator`` in its ``study.json``). ``--paper-run`` and ``--ensemble`` give them
explicitly instead. Every policy runs the scene of the estimator's training data (``--strips`` changes only the strip count, for small runs), and all of
them share OUT/piles (settled once) and OUT/outcomes (a grasp one policy executed on a pile is not
simulated again). Each benchmark is ``noodlesim bench``'s (one file per trial), so rerunning the same
command completes an interrupted study; ``--report-only`` rewrites OUT/report.md from what is done.
``--backend ray --ray-address ADDR --workers N`` spreads the piles over a Ray cluster instead of local
processes (about 70 worker-hours for issue 17's final run).

The oracle needs no estimator: ``--policies oracle --scene 0.3`` runs it alone (for example on a
free core while the estimator study trains), and the later run with ``--study`` resumes it.

Goals (issue 17): robust |bias| <= 2 g at every target and SD within 1.5x the oracle's (10 simulated tries,
``--oracle-budget``) on the same piles;
portion >= 90% within +/-10% at every target of 20-80 g, >= 60% within +/-2 g, <= 3 grasps on average.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

from noodlesim.bench import BenchConfig, BenchError, parse_depths_mm, parse_targets, run_bench
from noodlesim.bench.config import run_scene
from noodlesim.bench.report import compare_figure5, comparison_sections, fmt, portioning_markdown
from noodlesim.cli import bench as bench_command
from noodlesim.config import SCENE_PRESETS, ConfigError, preset_name, scene_preset
from noodlesim.io import atomic_write_text
from noodlesim.ray_tasks import BACKENDS, DEFAULT_BACKEND

import numpy as np
import pandas as pd

import learn  # noqa: F401  (torch before any MuJoCo EGL context: the other order segfaults here)

POLICIES = ("paper", "robust", "portion", "oracle")
# The oracle that robust's SD goal refers to: issue 17 names "the oracle with 10 simulated tries" (the
# 0.2 benchmark's, docs/results/2026-12-16-closed-loop-benchmark.md). With 32 (noodlesim bench's
# default) the adaptive search is nearly exact on scene 0.3 (MAE 1.3 g on one pile's 8 targets, against
# 3.9 g with 10; docs/results/2026-12-17-closed-loop-pilot.md), a bound no single grasp of a learned
# estimator nears.
ISSUE_ORACLE_BUDGET = 10
OPTIONAL = ("tolerance", "random", "power-law")
# power-law: the learning-free example policy (examples/power_law_policy.py, `noodlesim bench --policy custom`)
POWER_LAW_FACTORY = Path(__file__).resolve().parents[1] / "examples" / "power_law_policy.py"
# The portion's options, as `noodlesim bench` has them (its --portion-inner is robust here).
PORTION_FIELDS = [
    f for f in dataclasses.fields(BenchConfig) if f.name.startswith("portion_") and f.name != "portion_inner"
]
ROBUST_BIAS_G = 2.0
ROBUST_SD_RATIO = 1.5
PORTION_WITHIN_10PCT = 0.90
PORTION_WITHIN_2G = 0.60
PORTION_GRASPS = 3.0
PORTION_TARGETS_G = (20.0, 80.0)


def estimators(args) -> tuple[Path | None, Path | None]:
    """(paper run, ensemble) from --study or from --paper-run / --ensemble."""
    paper, ens = args.paper_run, args.ensemble
    if args.study is not None:
        path = args.study / "study.json"
        if not path.is_file():
            raise SystemExit(f"--study {args.study}: no study.json (run experiments/estimator_study.py first)")
        study = json.loads(path.read_text())
        if paper is None:
            if "paper" not in study.get("val", {}):
                raise SystemExit(f"--study {args.study}: it trained no 'paper' variant; give --paper-run")
            paper = Path(study["val"]["paper"]["run"])
        if ens is None and study.get("closed_loop_estimator"):  # chosen by the study on validation piles
            ens = Path(study["closed_loop_estimator"])
        if ens is None:
            cand = args.study / f"ensemble-{study['chosen']}"
            ens = cand if (cand / "ensemble.json").is_file() else None
    return paper, ens


def configs(args, paper: Path | None, ens: Path | None) -> dict[str, BenchConfig]:
    """One BenchConfig per policy, all on the same scene, seed, targets and candidate grid."""
    source = paper or ens
    trained = run_scene(source) if source else None
    if source and trained is None:
        raise SystemExit("cannot read the scene of the estimator's training data (is its dataset here?)")
    if args.scene is not None:
        given = scene_preset(args.scene)
        if trained is not None and trained != given:
            raise SystemExit(
                f"--scene {args.scene}: the estimator was trained on scene {preset_name(trained) or 'custom'}; "
                "leave --scene out (a learned policy runs its training scene)"
            )
        trained = given
    if trained is None:
        raise SystemExit("no scene: give an estimator (--study, --paper-run, --ensemble) or --scene")
    scene = dataclasses.replace(trained, strips=args.strips) if args.strips else trained
    common = dict(
        targets_g=parse_targets(args.targets),
        seed=args.seed,
        scene=scene,
        fidelity=args.fidelity,
        depths_m=parse_depths_mm(args.depths) if args.depths else None,
    )
    out = {}
    for pol in args.policies:
        if pol in ("robust", "portion") and ens is None:
            raise SystemExit(f"--policies {pol}: needs an ensemble (--ensemble, or a --study that trained one)")
        if pol in ("paper", "tolerance") and paper is None:
            raise SystemExit(f"--policies {pol}: needs --paper-run (or a --study with a paper variant)")
        run = {"paper": paper, "tolerance": paper, "robust": ens, "portion": ens}.get(pol)
        extra: dict = {}
        if pol == "oracle":
            extra = dict(oracle_budget=args.oracle_budget, trials=args.oracle_trials or args.trials)
        if pol == "portion":
            extra = {"portion_inner": "robust", **{f.name: getattr(args, f.name) for f in PORTION_FIELDS}}
        if pol == "power-law":
            out[pol] = BenchConfig(
                policy="custom",
                # relative to the working directory: the final run restored into another checkout resumes
                policy_factory=f"{os.path.relpath(POWER_LAW_FACTORY)}:make_policy",
                trials=args.trials,
                **common,
            )
            continue
        out[pol] = BenchConfig(policy=pol, run=str(run) if run else None, **{"trials": args.trials, **common, **extra})
    return out


def _trials(d: Path) -> pd.DataFrame:
    df = pd.read_csv(d / "trials.csv")
    return df[~df["flagged"].astype(bool) & np.isfinite(df["lifted_mass_g"].astype(float))]


def _not_judged(per_target: dict) -> str:
    """``"; not judged at 40 g: every trial flagged"`` naming the targets of ``per_target`` without an
    unflagged trial, or "" when every target has one."""
    names = [f"{float(k):g} g" for k, v in per_target.items() if not v.get("n")]
    return f"; not judged at {', '.join(names)}: every trial flagged" if names else ""


def goals(summaries: dict[str, dict], dirs: dict[str, Path]) -> list[str]:
    """The goal lines of issue 17 for the policies that are done. A target without an unflagged trial (robust's
    at any target, portion's in its 20-80 g band) is named as not judged, never counted as met."""
    lines = []
    if "robust" in summaries:
        pt = summaries["robust"]["per_target"]
        judged = {k: abs(v["bias_g"]) for k, v in pt.items() if v.get("n")}
        unjudged = _not_judged(pt)
        if judged:
            worst_k = max(judged, key=lambda k: judged[k])
            ok = all(b <= ROBUST_BIAS_G for b in judged.values()) and not unjudged
            line = (
                f"- robust: |bias| <= {ROBUST_BIAS_G:g} g at every target: {'yes' if ok else 'no'} "
                f"(worst {judged[worst_k]:.2f} g at {float(worst_k):g} g" + unjudged + ")"
            )
        else:
            line = "- robust: not judged (no unflagged trial at any target)"
        if "oracle" in summaries and judged:
            rob, ora = _trials(dirs["robust"]), _trials(dirs["oracle"])
            ratios, piles = [], set()
            for t in sorted(set(ora["target_g"])):
                # the same piles at this target: those with an unflagged trial of both (the oracle may run
                # fewer trials, and either may have flagged one)
                both = set(rob[rob.target_g == t]["trial"]) & set(ora[ora.target_g == t]["trial"])
                piles |= both
                r = rob[(rob.target_g == t) & rob.trial.isin(both)]["lifted_mass_g"].to_numpy(float)
                o = ora[(ora.target_g == t) & ora.trial.isin(both)]["lifted_mass_g"].to_numpy(float)
                if len(r) > 1 and len(o) > 1 and o.std(ddof=1) > 0:
                    ratios.append((t, r.std(ddof=1) / o.std(ddof=1), len(both)))
            if ratios:
                ok = all(x <= ROBUST_SD_RATIO for _, x, _ in ratios)
                worst_t, worst_r, _ = max(ratios, key=lambda x: x[1])
                fewest, most = min(n for _, _, n in ratios), max(n for _, _, n in ratios)
                line += (
                    f"; SD within {ROBUST_SD_RATIO:g}x the oracle's on the same piles at every target "
                    f"({fewest if fewest == most else f'{fewest}-{most}'} piles a target): "
                    f"{'yes' if ok else 'no'} (worst {worst_r:.2f}x at {worst_t:g} g)"
                )
        lines.append(line)
    if "portion" in summaries:
        s = summaries["portion"]
        lo, hi = PORTION_TARGETS_G
        in_band = {k: v for k, v in s["per_target"].items() if lo <= float(k) <= hi}
        band = {k: v for k, v in in_band.items() if v.get("n")}
        unjudged = _not_judged(in_band)
        w10 = min((v["within_10pct"] for v in band.values()), default=math.nan)
        w2 = min((v["within_2g"] for v in band.values()), default=math.nan)
        grasps = s["overall"].get("grasps_per_portion", math.nan) if s["overall"] else math.nan
        if not band:
            why = f"every trial at {lo:g}-{hi:g} g flagged" if in_band else f"no target of {lo:g}-{hi:g} g was run"
            lines.append(f"- portion: not judged ({why}); {grasps:.2f} grasps on average")
            return lines
        ok10 = w10 >= PORTION_WITHIN_10PCT and not unjudged
        ok2 = w2 >= PORTION_WITHIN_2G and not unjudged
        lines.append(
            f"- portion: >= {PORTION_WITHIN_10PCT:.0%} within +/-10% at every target of {lo:g}-{hi:g} g: "
            f"{'yes' if ok10 else 'no'} (lowest {100 * w10:.0f}%{unjudged}); >= {PORTION_WITHIN_2G:.0%} "
            f"within +/-2 g: {'yes' if ok2 else 'no'} (lowest {100 * w2:.0f}%, overall "
            f"{100 * s['overall'].get('within_2g', math.nan):.0f}%); <= {PORTION_GRASPS:g} grasps on average: "
            f"{'yes' if grasps <= PORTION_GRASPS else 'no'} ({grasps:.2f})"
        )
    return lines


def curse_table(summaries: dict[str, dict]) -> list[str]:
    """Picked minus predicted per target: the optimiser's curse, paper beside robust."""
    names = [n for n in ("paper", "tolerance", "robust") if n in summaries]
    if not names:
        return []
    targets = list(next(iter(summaries[n] for n in names))["per_target"])
    lines = [
        "| picked - predicted (g) | " + " | ".join(f"{float(t):g} g" for t in targets) + " | all |",
        "|---" * (len(targets) + 2) + "|",
    ]
    for n in names:
        pt, o = summaries[n]["per_target"], summaries[n]["overall"]
        cells = [fmt(pt[t].get("picked_minus_predicted_g"), 2) for t in targets]
        lines.append(f"| {n} | " + " | ".join(cells) + f" | {fmt(o.get('picked_minus_predicted_g'), 2)} |")
    return lines


def _scene_words(cfg: BenchConfig, cfgs: dict[str, BenchConfig]) -> str:
    trained = next((run_scene(c.run) for c in cfgs.values() if c.run), None)
    name = cfg.scene_name
    if trained is None:
        return f"{name}, {cfg.scene.strips} strips (no estimator yet: --scene)"
    if trained == cfg.scene:
        return f"{name}, {cfg.scene.strips} strips: the estimator's training scene"
    base = preset_name(trained) or "custom"
    if dataclasses.replace(trained, strips=cfg.scene.strips) == cfg.scene:
        return f"{base} with {cfg.scene.strips} strips (the estimator was trained on {trained.strips})"
    return f"{name}, {cfg.scene.strips} strips (the estimator was trained on scene {base})"


def estimator_section(study_dir: Path, cfgs: dict[str, BenchConfig]) -> list[str]:
    """The estimators the policies drive, on the estimator study's held-out test piles, beside the
    constant, ridge and gradient-boosting baselines (fitted on its training piles): NLL, MAE and bias
    overall and per label range above 10 g, and whether each beats every baseline. An estimator the study
    did not evaluate (robust's, calibrated on its own tuning trials) is evaluated now, once
    (``learn.evaluate.evaluate_cached``); one that cannot be is named with the reason."""
    from learn.evaluate import (
        METRICS_TABLE_HEAD,
        baseline_rows,
        beats_every_baseline,
        beats_line,
        evaluate_cached,
        metrics_row,
    )

    path = study_dir / "study.json"
    if not path.is_file():
        return [f"No estimator figures: {path} is missing.", ""]
    study = json.loads(path.read_text())
    by_run = {str(Path(r["run"]).resolve()): (name, r) for name, r in study.get("test", {}).items() if "run" in r}
    rows: dict[str, tuple[str, list[str], dict]] = {}  # run -> (its name, the policies it drives, evaluation)
    notes = []
    for pol, c in cfgs.items():
        if not c.run:
            continue
        run = str(Path(c.run).resolve())
        if run in rows:
            rows[run][1].append(pol)
            continue
        if run in by_run:
            name, res = by_run[run]
        else:
            name = Path(run).name
            try:
                res = evaluate_cached(run, study["data"], "test")
            except Exception as e:  # noqa: BLE001  (the report is written whatever; the reason is in it)
                notes.append(f"- {pol}'s `{name}`: not evaluated on the test piles ({type(e).__name__}: {e})")
                continue
        rows[run] = (name, [pol], res)
    lines = [
        "## The estimators on the held-out test piles",
        "",
        f"From the estimator study (`{study_dir.name}/study.md`: every variant, the validation choice, the data "
        f"levers): {study.get('n_test', '?')} samples of test piles {study.get('test_piles', '?')}, which no "
        "choice has seen; the baselines are fitted on the same training piles.",
        "",
    ]
    if not rows:
        return [*lines, *notes, "- no learned estimator drives these policies", ""]
    named = [(f"{name} ({', '.join(pols)})", res) for name, pols, res in rows.values()]
    lines.append(METRICS_TABLE_HEAD)
    lines += [metrics_row(label, res) for label, res in named]
    lines += baseline_rows(named[0][1])
    lines.append("")
    lines += [beats_line(label, beats_every_baseline(res)) for label, res in named]
    return [*lines, *notes, ""]


def report(
    out: Path,
    dirs: dict[str, Path],
    cfgs: dict[str, BenchConfig],
    walls: dict,
    argv: list[str],
    study: Path | None = None,
) -> Path:
    """Writes OUT/report.md from the finished benchmarks (Table 1 side by side, ``figure5_all.png``, the
    optimiser's curse, the portioning metrics, the goals and, with ``study``, the estimators); returns its path."""
    done = {n: d for n, d in dirs.items() if (d / "summary.json").is_file()}
    if not done:
        raise SystemExit("no finished benchmark to report")
    summaries = {n: json.loads((d / "summary.json").read_text()) for n, d in done.items()}
    compare_figure5(done, out / "figure5_all.png")
    cfg = next(iter(cfgs.values()))
    lines = [
        f"# The closed loop beyond the paper ({time.strftime('%Y-%m-%d')})",
        "",
        f"Command: `python experiments/closed_loop_study.py {' '.join(argv)}`",
        "",
        f"- Scene {_scene_words(cfg, cfgs)}; held-out piles (seed {cfg.seed}), the same for every policy; "
        f"fidelity {cfg.fidelity}.",
        "- Estimators: "
        + ("; ".join(f"{n}: `{Path(c.run).name}`" for n, c in cfgs.items() if c.run) or "none (no learned policy)")
        + ".",
        "- Trials done: "
        + ", ".join(f"{n} {s['trials_done']}/{s['trials_expected']}" for n, s in summaries.items())
        + ".",
        "- Wall time: " + (", ".join(f"{k} {v / 3600:.2f} h" for k, v in walls.items()) or "not recorded") + ".",
        "",
        *comparison_sections(summaries),
    ]
    curse = curse_table(summaries)
    if curse:
        lines += ["## The optimiser's curse", "", *curse, ""]
    for n, s in summaries.items():
        lines += [f"## Portioning metrics: {n}", "", portioning_markdown(s), ""]
    lines += ["## Goals (issue 17)", "", *(goals(summaries, done) or ["- none of robust and portion is done yet"]), ""]
    if study is not None:
        lines += estimator_section(study, cfgs)
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): runs each policy's benchmark (unless ``--report-only``),
    then writes the report; returns 0."""
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--study", type=Path, default=None, help="an experiments/estimator_study.py directory")
    p.add_argument("--paper-run", type=Path, default=None, help="the paper policy's estimator run")
    p.add_argument("--ensemble", type=Path, default=None, help="robust's and portion's ensemble")
    p.add_argument("--policies", default=",".join(POLICIES), help=f"of {', '.join(POLICIES + OPTIONAL)}")
    p.add_argument("--targets", default="10,20,30,40,50,60,70,80")
    p.add_argument("--trials", type=int, default=100, help="trials per target (the paper: about 100)")
    p.add_argument("--oracle-trials", type=int, default=0, help="oracle trials per target (0: --trials)")
    p.add_argument(
        "--oracle-budget",
        type=int,
        default=ISSUE_ORACLE_BUDGET,
        help=f"simulated tries per oracle decision (default {ISSUE_ORACLE_BUDGET}: the oracle of issue 17's goal; "
        f"noodlesim bench's own default is {BenchConfig.oracle_budget})",
    )
    bench_help = {q.name: q.help for q in bench_command.params}
    for f in PORTION_FIELDS:  # every portion option of `noodlesim bench` but the inner policy (robust here)
        flag = "--" + f.name.replace("_", "-")
        help_ = (bench_help.get(f.name) or "").removeprefix("--policy portion")
        if isinstance(f.default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default, help=f"portion{help_}")
        else:
            p.add_argument(flag, type=type(f.default), default=f.default, help=f"portion{help_}")
    p.add_argument("--depths", default=None, help="candidate depths in mm (default: the policy grid's)")
    p.add_argument(
        "--scene",
        default=None,
        choices=sorted(SCENE_PRESETS),
        help="the scene preset, for a study of the oracle (or random) before any estimator exists: the same "
        "configs as a later run with the estimator, so that run resumes them (default: the estimator's "
        "training scene, which --scene must equal when both are given)",
    )
    p.add_argument("--strips", type=int, default=0, help="strips per pile (0: the training scene's)")
    p.add_argument("--fidelity", default="full", choices=("full", "local"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="worker processes, or Ray tasks in flight")
    p.add_argument(
        "--backend",
        default=DEFAULT_BACKEND,
        choices=BACKENDS,
        help="ray: a task per pile on a Ray cluster (noodlesim bench --backend ray; OUT and the estimators on "
        "storage every node reads at the same path); the trials do not depend on it",
    )
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: a local Ray instance)")
    p.add_argument("--report-only", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    args.policies = [x.strip() for x in args.policies.split(",") if x.strip()]
    for pol in args.policies:
        if pol not in POLICIES + OPTIONAL:
            p.error(f"--policies: {pol!r} is not one of {', '.join(POLICIES + OPTIONAL)}")
    if args.trials < 1 or args.oracle_trials < 0 or args.workers < 1:
        p.error("--trials and --workers: at least 1; --oracle-trials: 0 or more")
    paper, ens = estimators(args)
    try:
        cfgs = configs(args, paper, ens)
    except ConfigError as e:
        p.error(str(e))
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    dirs = {pol: out / f"bench-{pol}" for pol in cfgs}
    walls_path = out / "walls.json"

    def read_walls() -> dict:
        return json.loads(walls_path.read_text()) if walls_path.is_file() else {}

    if not args.report_only:
        for pol, cfg in cfgs.items():
            t0 = time.perf_counter()
            print(f"== {pol}: {cfg.trials} trials x {len(cfg.targets_g)} targets -> {dirs[pol]}", flush=True)
            try:
                run_bench(
                    dirs[pol],
                    cfg,
                    workers=args.workers,
                    resume=(dirs[pol] / "config.json").is_file(),
                    progress=not args.no_progress,
                    pile_cache=out / "piles",
                    outcome_cache=out / "outcomes",
                    backend=args.backend,
                    ray_address=args.ray_address,
                )
            except BenchError as e:
                raise SystemExit(f"{pol}: {e}") from None
            # read again now: another study process on the same OUT (the oracle's, say) may have added its own
            walls = read_walls()
            walls[pol] = walls.get(pol, 0.0) + time.perf_counter() - t0
            atomic_write_text(walls_path, json.dumps(walls, indent=2))
    path = report(out, dirs, cfgs, read_walls(), argv, study=args.study)
    print(f"report -> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
