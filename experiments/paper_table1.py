"""The paper's Table 1 / Figure 5 experiment, end to end: generate -> train autoencoder -> train
estimator -> evaluate -> closed-loop benchmark of the policies -> one Markdown report.

    python experiments/paper_table1.py --out runs/paper_table1                      # the paper's scale
    python experiments/paper_table1.py --out runs/t1 --data DATA/noodlesim-5k \\
        --trials 25 --oracle-trials 10 --oracle-budget 16                             # this machine's scale

Every step is skipped when its output is already there and resumed when it is incomplete (generation
and the benchmarks with ``--resume``, training from ``last.safetensors``), so the same command
continues an interrupted experiment. ``--data`` uses an existing dataset as it is (its own
``noodlesim generate --resume`` completes it); without it, ``--samples`` are generated into OUT/data.
The benchmark piles are held out (spawn-key stream 2, see ``noodlesim.bench``) and shared between the
policies through OUT/bench-piles, so every policy is scored on the same piles (paired design).

Writes OUT/report.md: the dataset, the estimator against its baselines on held-out piles, Table 1 for
every policy beside the paper's numbers, our metrics, the goal check, and OUT/figure5_all.png.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from noodlesim.bench.report import compare_figure5, comparison_sections, fmt

ROOT = Path(__file__).resolve().parent.parent
POLICIES = ("paper", "tolerance", "random", "oracle")


def _noodlesim() -> list[str]:
    return [sys.executable, "-m", "noodlesim.cli"]


def step(name: str, cmd: list[str], log: Path) -> float:
    """Runs one step, its output teed to log; returns its wall time. Fails loudly."""
    print(f"== {name}: {' '.join(cmd)}", flush=True)
    t0 = time.perf_counter()
    with open(log, "a") as f:
        f.write(f"\n== {name}: {' '.join(cmd)}\n")
        f.flush()
        proc = subprocess.run(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{name} failed (exit {proc.returncode}); see {log}. The same command resumes.")
    print(f"   {name}: {wall / 60:.1f} min", flush=True)
    return wall


def dataset_scene(data: Path) -> list[str]:
    """The bench options of the dataset's scene (every policy runs the estimator's training scene, so
    that all of them share the same held-out piles): ``--scene PRESET``, plus ``--strips`` where the
    dataset changed only the strip count of a preset."""
    import dataclasses

    from noodlesim.config import SCENE_PRESETS, SceneConfig, preset_name

    scene = SceneConfig.from_dict(json.loads((data / "meta" / "info.json").read_text())["generation"]["scene"])
    name = preset_name(scene)
    if name is not None:
        return ["--scene", name]
    for name in sorted(SCENE_PRESETS, key=lambda n: not n[0].isdigit()):  # versioned names before aliases
        if dataclasses.replace(SCENE_PRESETS[name], strips=scene.strips) == scene:
            return ["--scene", name, "--strips", str(scene.strips)]
    raise SystemExit(f"{data}: its scene is no preset (nor a preset with another strip count); benchmark it by hand")


def _run_cfg(run: Path) -> dict:
    """A learn.train run's resolved config ({} if the run is missing)."""
    p = run / "config.json"
    return json.loads(p.read_text()) if p.is_file() else {}


def report(out: Path, data: Path, bench_dirs: dict[str, Path], walls: dict[str, float], args) -> Path:
    """Writes OUT/report.md and OUT/figure5_all.png from the finished benchmarks ``bench_dirs``: the dataset,
    the estimator's evaluation (where there is one), the comparison sections and issue 6's goal check;
    returns the report's path."""
    summaries = {n: json.loads((d / "summary.json").read_text()) for n, d in bench_dirs.items()}
    compare_figure5(bench_dirs, out / "figure5_all.png")
    info = json.loads((data / "meta" / "info.json").read_text())
    import pyarrow.parquet as pq

    shards = sorted((data / "data").glob("shard-*.parquet"))
    n_rows = sum(pq.ParquetFile(s).metadata.num_rows for s in shards)
    ev_path = out / "est" / "eval" / "metrics.json"
    ev = json.loads(ev_path.read_text()) if ev_path.is_file() else None
    ae, est = _run_cfg(out / "ae"), _run_cfg(out / "est")
    lines = [
        f"# Table 1 / Figure 5 in simulation ({time.strftime('%Y-%m-%d')})",
        "",
        f"Command: `python experiments/paper_table1.py {' '.join(args.command)}`",
        "",
        f"- Dataset: `{data}`: {n_rows} of {info.get('n_samples', '?')} samples finished "
        f"({len(shards)} shards), {info.get('generation', {}).get('scene', {}).get('strips', '?')} strips per "
        f"pile, {info.get('samples_per_pile', '?')} samples per pile, seed {info.get('seed', '?')}.",
        f"- Autoencoder `{ae.get('model', {}).get('preset', 'fast')}`, "
        f"{ae.get('train', {}).get('epochs', args.ae_epochs)} epochs; estimator on frozen codes, "
        f"{est.get('train', {}).get('epochs', args.est_epochs)} epochs "
        f"({est.get('data_report', {}).get('kept', '?')} samples: "
        f"{est.get('split', {}).get('n_train', '?')} train, {est.get('split', {}).get('n_val', '?')} validation).",
        f"- Benchmark: held-out piles (never in the dataset), the same piles for every policy; fidelity "
        f"{next(iter(summaries.values())).get('config', {}).get('fidelity', 'full')}.",
        "- Wall time of each step (this run): "
        + (
            ", ".join(f"{k} {v / 60:.1f} min" for k, v in walls.items())
            or "not recorded (the steps ran outside this script)"
        ),
        "",
    ]
    if ev is not None:
        lines += [
            "## Estimator on held-out piles",
            "",
            "| model | NLL | MAE (g) | RMSE (g) | bias (g) | in 68% | in 95% |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, m in ev["metrics"].items():
            lines.append(
                f"| {name} | {fmt(m['nll'], 2)} | {fmt(m['mae_g'], 2)} | {fmt(m['rmse_g'], 2)} | "
                f"{fmt(m['bias_g'], 2)} | {fmt(m['coverage_68'], 2)} | {fmt(m['coverage_95'], 2)} |"
            )
        lines += ["", f"{ev['n_test']} held-out samples ({ev['rows']}); {ev['verdict']}.", ""]
        ranges = ev.get("by_label_range")  # evaluations from before it was reported have none
        if ranges:
            names = list(next(iter(ranges.values())))
            counts = ", ".join(f"{r} {ranges['learned'][r]['n']}" for r in names)
            lines += [
                f"MAE (bias) in g by true label (held-out rows: {counts}):",
                "",
                "| model | " + " | ".join(names) + " |",
                "|---|" + "---|" * len(names),
            ]
            for name, rs in ranges.items():
                lines.append(
                    f"| {name} | "
                    + " | ".join(f"{fmt(v['mae_g'], 2)} ({v['bias_g']:+.2f})" if v["n"] else "-" for v in rs.values())
                    + " |"
                )
            lines.append("")
    lines += comparison_sections(summaries)
    # the goal of issue 6
    goal = []
    for name, s in summaries.items():
        pt = s["per_target"]
        ok_bias = all(abs(v["bias_g"]) < 2 for v in pt.values())
        ok_sd = all(v["sd_g"] < 5 for v in pt.values())
        goal.append(
            f"- {name}: |bias| < 2 g at every target: {'yes' if ok_bias else 'no'}; SD < 5 g at every "
            f"target: {'yes' if ok_sd else 'no'}; within +/-10%: {100 * s['overall']['within_10pct']:.0f}% "
            f"(goal >= 60%)"
        )
    if {"paper", "tolerance", "oracle"} <= set(summaries):
        mae = {n: summaries[n]["overall"]["mae_g"] for n in ("paper", "tolerance", "oracle")}
        closer = abs(mae["tolerance"] - mae["oracle"]) < abs(mae["tolerance"] - mae["paper"])
        goal.append(
            f"- tolerance closer to oracle than to paper (overall MAE {mae['tolerance']:.1f} g vs oracle "
            f"{mae['oracle']:.1f} g, paper {mae['paper']:.1f} g): {'yes' if closer else 'no'}"
        )
    lines += ["## Goal check (issue 6)", "", *goal, ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): runs the steps not yet done, then writes the report;
    returns 0."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data", type=Path, default=None, help="an existing dataset (default: generate into OUT/data)")
    p.add_argument("--samples", type=int, default=20000, help="samples to generate when --data is not given")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--ae-epochs", type=int, default=30)
    p.add_argument("--est-epochs", type=int, default=60)
    p.add_argument(
        "--train-threads",
        type=int,
        default=1,
        help="torch threads for training (learn.train --num-threads); more when nothing else runs",
    )
    p.add_argument("--targets", default="10,20,30,40,50,60,70,80")
    p.add_argument("--trials", type=int, default=100, help="trials per target (paper: ~100)")
    p.add_argument("--oracle-trials", type=int, default=10)
    p.add_argument("--oracle-budget", type=int, default=16)
    p.add_argument("--policies", default=",".join(POLICIES))
    p.add_argument("--report-only", action="store_true", help="only rewrite report.md from the finished steps")
    args = p.parse_args(argv)
    args.command = sys.argv[1:] if argv is None else list(argv)  # the report's Command line
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    log = out / "log.txt"
    policies = [x.strip() for x in args.policies.split(",") if x.strip()]
    for pol in policies:
        if pol not in POLICIES:
            p.error(f"--policies: {pol!r} is not one of {', '.join(POLICIES)}")
    data = args.data.resolve() if args.data else out / "data"
    walls: dict[str, float] = {}
    walls_path = out / "walls.json"
    if walls_path.is_file():
        walls = json.loads(walls_path.read_text())
    bench_dirs = {pol: out / f"bench-{pol}" for pol in policies}

    def save_walls() -> None:
        walls_path.write_text(json.dumps(walls, indent=2))

    if not args.report_only:
        if args.data is None:
            cmd = [
                *_noodlesim(),
                "generate",
                "--samples",
                str(args.samples),
                "--out",
                str(data),
                "--workers",
                str(args.workers),
            ]
            if (data / "meta" / "info.json").is_file():
                cmd.append("--resume")
            walls["generate"] = walls.get("generate", 0) + step("generate", cmd, log)
            save_walls()
        for kind, epochs, extra in (
            ("autoencoder", args.ae_epochs, []),
            ("estimator", args.est_epochs, ["--autoencoder", str(out / "ae")]),
        ):
            run = out / ("ae" if kind == "autoencoder" else "est")
            if (
                (run / "best.safetensors").is_file()
                and (run / "log.csv").is_file()
                and sum(1 for _ in open(run / "log.csv")) - 1 >= epochs
            ):
                continue
            cmd = [
                sys.executable,
                "-m",
                "learn.train",
                kind,
                "--data",
                str(data),
                "--preset",
                "fast",
                "--out",
                str(run),
                "--epochs",
                str(epochs),
                "--num-threads",
                str(args.train_threads),
                *extra,
            ]
            if (run / "last.safetensors").is_file():
                cmd.append("--resume")
            walls[kind] = walls.get(kind, 0) + step(f"train {kind}", cmd, log)
            save_walls()
        if not (out / "est" / "eval" / "metrics.json").is_file():
            walls["evaluate"] = step(
                "evaluate",
                [sys.executable, "-m", "learn.evaluate", "--run", str(out / "est"), "--data", str(data)],
                log,
            )
            save_walls()
        scene = dataset_scene(data)
        for pol, d in bench_dirs.items():
            trials = args.oracle_trials if pol == "oracle" else args.trials
            cmd = [
                *_noodlesim(),
                "bench",
                "--policy",
                pol,
                "--targets",
                args.targets,
                "--trials",
                str(trials),
                "--out",
                str(d),
                "--workers",
                str(args.workers),
                "--pile-cache",
                str(out / "bench-piles"),
                "--outcome-cache",
                str(out / "bench-outcomes"),
                *scene,
            ]
            if pol in ("paper", "tolerance"):
                cmd += ["--run", str(out / "est")]
            if pol == "oracle":
                cmd += ["--oracle-budget", str(args.oracle_budget)]
            if (d / "config.json").is_file():
                cmd.append("--resume")
            walls[f"bench {pol}"] = walls.get(f"bench {pol}", 0) + step(f"bench {pol}", cmd, log)
            save_walls()
    done = {pol: d for pol, d in bench_dirs.items() if (d / "summary.json").is_file()}
    if not done:
        raise SystemExit("no finished benchmark to report")
    path = report(out, data, done, walls, args)
    print(f"report -> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
