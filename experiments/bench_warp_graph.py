"""A captured Warp graph against stepping from Python: seconds per batched step, and the same state.

WarpEpisodes replays one captured ``mjw.step`` (``graph=True``, its default). This measures what that
buys on a device, in one run: for each batch size, ``--steps`` steps of a grasp's start (the fixture
pile's stored grasps, one per world) stepped by ``mjw.step`` from Python and by replaying the graph,
from the same start state. It prints seconds per step of each, the ratio, and whether the two end in
the same state bit for bit (they must: the same kernels on the same arrays in the same order).

    python experiments/bench_warp_graph.py                               # Warp's CPU device, 1 and 2 worlds
    python experiments/bench_warp_graph.py --device cuda:0 --worlds 1,64,1024

The first batch of a process compiles Warp's kernels; a one-step warm-up runs before any timing.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import noodlesim  # noqa: E402,F401
from noodlesim import warp_check  # noqa: E402
from noodlesim.warp_episodes import WarpEpisodes, flex_dedup  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

FIXTURE = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "warp-c-labels"
STATE = ("qpos", "qvel", "nefc", "solver_niter")


def _starts(batch: WarpEpisodes, actions) -> list[mujoco.MjData]:
    return batch.start_states([batch.episode.plan(a, keep_images=False) for a in actions])[0]


def time_steps(batch: WarpEpisodes, starts, steps: int, graph: bool) -> tuple[float, dict]:
    """Seconds per step of ``steps`` steps from ``starts`` (capture excluded), and the end state."""
    batch.graph = graph
    dw = batch.put_batch(starts)
    with flex_dedup(batch.mjw, batch.flex_dedup_m):
        step = batch.stepper(dw)
        batch.wp.synchronize()
        t = time.perf_counter()
        for _ in range(steps):
            step()
        batch.wp.synchronize()
        per_step = (time.perf_counter() - t) / steps
    return per_step, {k: getattr(dw, k).numpy().copy() for k in STATE}


def main(argv=None) -> int:
    """CLI entry point (see the module docstring); returns 0 when every batch size ended in the same state with
    the graph in use (no capture failure), else 1."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fixture", type=Path, default=FIXTURE, help="piles and stored grasps (tests/fixtures)")
    ap.add_argument("--pile", type=int, default=None, help="fixture pile (default: its first)")
    ap.add_argument("--device", default="cpu", help="Warp device (cpu, cuda:0)")
    ap.add_argument("--worlds", default="1,2", help="batch sizes, comma-separated")
    ap.add_argument("--steps", type=int, default=20, help="timed steps per batch and mode (4 ms each)")
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    args = ap.parse_args(argv)
    worlds = [int(w) for w in args.worlds.split(",")]
    if any(w < 1 for w in worlds) or args.steps < 1:
        ap.error("--worlds and --steps: every value must be >= 1")
    fixture = warp_check.load_fixture(args.fixture)
    p = args.pile if args.pile is not None else sorted(fixture.piles)[0]
    if p not in fixture.piles:
        ap.error(f"--pile: {p} is not a fixture pile; the fixture has {sorted(fixture.piles)}")
    grasps = fixture.of_pile(p)
    rows = []
    with WarpEpisodes(fixture.piles[p], fixture.episode_config, device=args.device) as batch:
        print(f"pile {p} of {args.fixture.name} on {batch.device}, {args.steps} steps per batch and mode", flush=True)
        t = time.perf_counter()
        time_steps(batch, _starts(batch, [grasps[0].action]), 1, graph=False)
        print(f"warm-up (kernel compile + 1 step): {time.perf_counter() - t:.1f} s", flush=True)
        for n in worlds:
            starts = _starts(batch, [grasps[i % len(grasps)].action for i in range(n)])
            plain_s, plain = time_steps(batch, starts, args.steps, graph=False)
            graph_s, replay = time_steps(batch, starts, args.steps, graph=True)
            same = all(np.array_equal(plain[k], replay[k]) for k in STATE)
            row = {
                "worlds": n,
                "plain_s_per_step": plain_s,
                "graph_s_per_step": graph_s,
                "speedup": plain_s / graph_s,
                "same_state": same,
                "graph_used": batch.graph,
            }
            rows.append(row)
            print(
                f"  {n:5d} worlds: mjw.step {plain_s * 1e3:8.1f} ms/step, graph {graph_s * 1e3:8.1f} ms/step "
                f"-> {row['speedup']:.2f}x; same state: {same}",
                flush=True,
            )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"device": args.device, "pile": p, "steps": args.steps, "rows": rows}, indent=2))
    return 0 if all(r["same_state"] and r["graph_used"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
