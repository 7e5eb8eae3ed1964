"""Physics throughput of settled piles: steps/s and real-time factor per pile size and rod model.

For each pile size and rod model the script builds the pile (seed 0), records how long it took to
settle (simulated and wall time), then times ``mj_step`` on the settled pile. Everything runs in this
one process on one core (figures from different runs or machines are not comparable); ratios are
against the first model of ``--models``, measured in the same run.

    python experiments/bench_physics.py                      # the README table (~10 min)
    python experiments/bench_physics.py --strips 50 100 --models box circle --steps 100

Prints a Markdown table and writes it, with the raw figures, to --out (JSON).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import noodlesim  # noqa: E402,F401
from noodlesim.config import PhysicsConfig, PileConfig, SceneConfig, StripConfig  # noqa: E402
from noodlesim.pile import make_pile  # noqa: E402
from noodlesim.scene import build_scene  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

MODELS = {
    # name: (strip config, physics config)
    "box": (StripConfig(section="box"), PhysicsConfig()),
    "circle": (StripConfig(section="circle"), PhysicsConfig()),
    "box-5seg": (StripConfig(section="box", segments=5), PhysicsConfig()),
    "box-tol1e-3": (StripConfig(section="box"), PhysicsConfig(tolerance=1e-3, iterations=50)),
}


def bench_one(strips: int, model_name: str, steps: int, max_step_wall_s: float) -> dict:
    """Builds and settles a pile (seed 0) of ``strips`` strips of ``model_name`` (MODELS), then times up to
    ``steps`` ``mj_step`` calls on it (for at most ``max_step_wall_s``): one row of the table."""
    strip, physics = MODELS[model_name]
    config = SceneConfig(strips=strips, strip=strip, physics=physics)
    t0 = time.perf_counter()
    scene = build_scene(config)
    compile_s = time.perf_counter() - t0
    pile = make_pile(scene=scene, pile=PileConfig(seed=0), progress=False)
    m, d = scene.model, pile.data
    n, iters, ncon = 0, 0, 0
    t0 = time.perf_counter()
    while n < steps and time.perf_counter() - t0 < max_step_wall_s:
        mujoco.mj_step(m, d)
        n += 1
        iters += int(d.solver_niter[0])
        ncon += d.ncon
    wall = time.perf_counter() - t0
    pos = scene.vertex_positions(d)
    return {
        "strips": strips,
        "model": model_name,
        "nv": int(m.nv),
        "compile_s": compile_s,
        "settled": pile.report.settled,
        "settle_sim_s": pile.report.settle_time_s,
        "settle_wall_s": pile.report.wall_time_s,
        "pile_top_p90_mm": float(1e3 * np.percentile(pos[..., 2], 90)),
        "steps_timed": n,
        "steps_per_s": n / wall,
        "realtime_factor": n / wall * m.opt.timestep,
        "mean_contacts": ncon / max(n, 1),
        "mean_solver_iterations": iters / max(n, 1),
        "warnings": pile.report.warnings,
    }


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table, writes ``--out`` (JSON); returns 0."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--strips", type=int, nargs="+", default=[50, 100, 200, 400])
    parser.add_argument("--models", nargs="+", default=["box", "circle"], choices=sorted(MODELS))
    parser.add_argument("--steps", type=int, default=250, help="steps timed on each settled pile (1 s at 4 ms)")
    parser.add_argument("--max-step-wall-s", type=float, default=20.0, help="stop timing a pile after this")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_physics.json"))
    args = parser.parse_args(argv)

    rows = []
    for strips in args.strips:
        for model_name in args.models:
            row = bench_one(strips, model_name, args.steps, args.max_step_wall_s)
            rows.append(row)
            print(
                f"  {strips:4d} strips {model_name:12s} {row['steps_per_s']:7.1f} steps/s  "
                f"RTF {row['realtime_factor']:.3f}  settle {row['settle_sim_s']:.2f} sim s / "
                f"{row['settle_wall_s']:.1f} s wall  settled={row['settled']}",
                file=sys.stderr,
                flush=True,
            )

    base = {r["strips"]: r["steps_per_s"] for r in rows if r["model"] == args.models[0]}
    lines = [
        f"| strips | rod model | steps/s | real-time factor | x vs {args.models[0]} | contacts | solver its | "
        "settle (sim s) | settle (wall s) | pile top p90 (mm) | settled |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['strips']} | {r['model']} | {r['steps_per_s']:.1f} | {r['realtime_factor']:.3f} | "
            f"{r['steps_per_s'] / base[r['strips']]:.2f} | {r['mean_contacts']:.0f} | "
            f"{r['mean_solver_iterations']:.1f} | {r['settle_sim_s']:.2f} | {r['settle_wall_s']:.1f} | "
            f"{r['pile_top_p90_mm']:.1f} | {'yes' if r['settled'] else 'NO'} |"
        )
    table = "\n".join(lines)
    print(table)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "rows": rows,
                "table_markdown": table,
                "mujoco": mujoco.__version__,
                "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform()},
                "physics_default": dataclasses.asdict(PhysicsConfig()),
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
