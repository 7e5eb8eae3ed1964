"""Where a portion's wall time goes: one portion (noodlesim.portion) of a fixed grasp on a stored pile,
under cProfile, with the share of MuJoCo's step (docs/results/2026-12-17-closed-loop-pilot.md).

    python experiments/profile_portion.py DATA/noodlesim-20k-0.3/piles/pile-000000.npz --target-g 30

The grasp is fixed (``--width-mm``, ``--depth-m`` at the bin's centre), so no estimator is needed and
the decision costs nothing: what is left is the episode, the scale's still readings, any shed, the
transfer to the tray and the resettle.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

import noodlesim  # noqa: F401  (first: MUJOCO_GL and the CPU-kernel pins before numpy and mujoco)
from noodlesim import snapshot
from noodlesim.action import Action
from noodlesim.policy import Decision
from noodlesim.portion import PortionConfig, run_portion


class FixedGrasp:
    """A policy that always chooses ``action``: no estimator, and a decision that costs nothing."""

    name = "fixed"

    def __init__(self, action: Action):
        self.action = action

    def choose(self, target_g, frame, context) -> Decision:
        """The fixed action, whatever the target and the frame (one candidate)."""
        return Decision(action=self.action, n_candidates=1)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the portion, its mj_step share and the profile;
    returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pile", type=Path, help="a pile snapshot (.npz), e.g. a dataset's piles/pile-000000.npz")
    ap.add_argument("--target-g", type=float, default=30.0)
    ap.add_argument("--width-mm", type=float, default=70.0)
    ap.add_argument("--depth-m", type=float, default=0.03)
    ap.add_argument("--max-grasps", type=int, default=1)
    ap.add_argument("--top", type=int, default=12, help="functions listed, by their own time")
    args = ap.parse_args(argv)
    if not args.pile.is_file():
        ap.error(f"pile: no file {args.pile}")
    snap = snapshot.load(args.pile)
    cfg = PortionConfig(target_g=args.target_g, max_grasps=args.max_grasps)
    grasp = FixedGrasp(Action(0.0, 0.0, args.width_mm, args.depth_m))
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    res = run_portion(snap, grasp, cfg, seed=0)
    prof.disable()
    wall = time.perf_counter() - t0
    stats = pstats.Stats(prof)
    step_s = sum(tt for (_, _, name), (_, _, tt, _, _) in stats.stats.items() if name.endswith("mj_step>"))  # type: ignore[attr-defined]
    print(
        f"portion of {args.target_g:g} g: {len(res.grasps)} grasp(s), tray {res.tray_mass_g:.2f} g, stop {res.stop}; "
        f"{wall:.2f} s wall, {step_s:.2f} s in mj_step ({100 * step_s / wall:.1f}%)"
    )
    for g in res.grasps:
        print(f"  grasp: episode {g.episode_wall_s:.2f} s, shed {g.shed_wall_s:.2f} s, scale {g.scale_reading_g:.2f} g")
    stats.sort_stats("tottime").print_stats(args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
