"""MuJoCo Warp against C MuJoCo on a dataset's own grasps: label agreement and throughput.

For each of --piles of a dataset, its first --per-pile stored grasps (labelled by C MuJoCo, the
reference) run again as one batch in MuJoCo Warp, one world per grasp (``--replicate R`` runs each
grasp in R worlds, to measure throughput at larger batches and, on a GPU, run-to-run spread). One
grasp per pile also runs again in C MuJoCo in the same process: the baseline of the speed ratio.

Prints, per pile and overall: Warp samples/s (batch wall time, put_data and labels included) and C
samples/s on the same machine in the same run, the ratio, and the label agreement with the stored C
labels: mean and 90th percentile of |difference| in lifted mass, the share of grasps off by more
than 2 g, the mean |difference| of the load label, and the worlds flagged (overflow, non-finite).
Writes the rows and the summary as JSON with --out.

    python experiments/bench_warp.py --data DATA/noodlesim-5k-v2 --piles 1 --per-pile 16   # CPU check
    python experiments/bench_warp.py --data DATA/noodlesim-5k-v2 --piles 0 --per-pile 4 \
        --select heaviest --c-offsets-mm 0.1,-0.1,0.5                                          # heavy grasps
    python experiments/bench_warp.py --data DIR --piles 0,1,2,3 --per-pile 25 --replicate 4 --device cuda:0

Needs the optional extra: pip install -e '.[warp]'. Warp's first call compiles its kernels (minutes
on a CPU, cached in ~/.cache/warp afterwards); that compile is timed separately (``warmup_s``) by a
one-step batch that is not counted.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import noodlesim  # noqa: E402,F401
from noodlesim import snapshot  # noqa: E402
from noodlesim.action import Action  # noqa: E402
from noodlesim.dataset import schema  # noqa: E402
from noodlesim.dataset.summarize import read_scalars  # noqa: E402
from noodlesim.episode import Episode  # noqa: E402

import numpy as np  # noqa: E402


def stored_grasps(root: Path, pile: int, n: int, select: str = "first") -> list[dict]:
    """The pile's first (or heaviest) ``n`` unflagged stored grasps, as row dicts of the scalar columns."""
    _, cols, _ = read_scalars(root)
    rows = np.flatnonzero((cols["pile_index"] == pile) & ~cols["flagged"].astype(bool))
    if not rows.size:
        raise SystemExit(f"--piles: pile {pile} has no stored unflagged grasps in {root}")
    if select == "heaviest":
        rows = rows[np.argsort(-cols["lifted_mass_g"][rows], kind="stable")]
    keep = ("sample_index", "x_m", "y_m", "width_mm", "depth_m", "lifted_mass_g", "load_mass_g", "n_clear")
    return [{k: cols[k][i].item() for k in keep} for i in rows[:n]]


def _action(r: dict) -> Action:
    return Action(x_m=r["x_m"], y_m=r["y_m"], width_mm=r["width_mm"], depth_m=r["depth_m"])


def main(argv=None) -> dict:
    """CLI entry point (see the module docstring): prints the summary and returns it (a dict)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a noodlesim dataset (C MuJoCo labels)")
    ap.add_argument("--piles", default="0", help="pile indices, comma-separated")
    ap.add_argument("--per-pile", type=int, default=4, help="stored grasps per pile (one batch per pile)")
    ap.add_argument(
        "--select",
        choices=["first", "heaviest"],
        default="first",
        help="which stored grasps of a pile: its first --per-pile, or its heaviest",
    )
    ap.add_argument(
        "--c-offsets-mm",
        default="",
        help="also rerun each grasp in C MuJoCo moved by these x offsets (mm, comma-separated): "
        "C's own sensitivity on the same grasps, the noise floor to read Warp's differences against",
    )
    ap.add_argument("--replicate", type=int, default=1, help="worlds per grasp")
    ap.add_argument("--device", default=None, help="Warp device (default: Warp's, cuda:0 when there is a GPU)")
    ap.add_argument("--no-c-baseline", action="store_true", help="skip the C MuJoCo timing")
    ap.add_argument("--out", type=Path, default=None, help="JSON with rows and summary")
    args = ap.parse_args(argv)
    if args.per_pile < 1 or args.replicate < 1:
        ap.error("--per-pile and --replicate: must be >= 1")
    from noodlesim.warp_episodes import WarpEpisodes

    lay = schema.Layout(args.data)
    piles = [int(p) for p in args.piles.split(",") if p.strip()]
    rows: list[dict[str, Any]] = []
    per_pile: list[dict[str, Any]] = []
    c_offset_rows: list[dict[str, Any]] = []
    offsets_mm = [float(v) for v in args.c_offsets_mm.split(",") if v.strip()]
    warmup_s = None
    for pile in piles:
        grasps = stored_grasps(args.data, pile, args.per_pile, args.select)
        snap = snapshot.load(lay.pile_npz(pile))
        c_s = None
        if not args.no_c_baseline or offsets_mm:
            with Episode(snap) as ep:
                if not args.no_c_baseline:  # the offsets alone need the episode, not the timing
                    t = time.perf_counter()
                    ep.run(_action(grasps[0]), keep_images=False)
                    c_s = time.perf_counter() - t
                for dx in offsets_mm:
                    for g in grasps:
                        moved = dict(g, x_m=g["x_m"] + dx * 1e-3)
                        r = ep.run(_action(moved), keep_images=False)
                        c_offset_rows.append(
                            {
                                "pile": pile,
                                "sample_index": g["sample_index"],
                                "dx_mm": dx,
                                "c_lifted_mass_g": g["lifted_mass_g"],
                                "moved_lifted_mass_g": r.lifted_mass_g,
                            }
                        )
                        print(
                            f"  C MuJoCo, sample {g['sample_index']} moved {dx:+.2f} mm: {g['lifted_mass_g']:6.2f} -> "
                            f"{r.lifted_mass_g:6.2f} g",
                            flush=True,
                        )
        with WarpEpisodes(snap, device=args.device) as batch:
            if warmup_s is None:  # kernel compilation, once per process
                t = time.perf_counter()
                batch.run([_action(grasps[0])])
                warmup_s = time.perf_counter() - t
            replicated = [g for g in grasps for _ in range(args.replicate)]
            actions = [_action(g) for g in replicated]
            t = time.perf_counter()
            results = batch.run(actions)
            warp_s = time.perf_counter() - t
            device = batch.device
        for k, (g, r) in enumerate(zip(replicated, results)):
            rows.append(
                {
                    "pile": pile,
                    "sample_index": g["sample_index"],
                    "replica": k % args.replicate,
                    "c_lifted_mass_g": g["lifted_mass_g"],
                    "warp_lifted_mass_g": r.lifted_mass_g,
                    "c_load_mass_g": g["load_mass_g"],
                    "warp_load_mass_g": r.load_mass_g,
                    "c_n_clear": g["n_clear"],
                    "warp_n_clear": r.n_clear,
                    "warp_flagged": r.flagged,
                    "warp_warnings": r.warnings,
                }
            )
        per_pile.append(
            {
                "pile": pile,
                "worlds": len(actions),
                "warp_s": warp_s,
                "warp_samples_per_s": len(actions) / warp_s,
                "c_s_per_sample": c_s,
                "c_samples_per_s": 1.0 / c_s if c_s else None,
            }
        )
        p = per_pile[-1]
        print(
            f"pile {pile}: {len(actions)} worlds in {warp_s:.1f} s -> {p['warp_samples_per_s']:.3f} samples/s "
            f"(Warp, {device}); C MuJoCo {p['c_samples_per_s'] or float('nan'):.3f} samples/s",
            flush=True,
        )
        for row in rows[-len(actions) :]:
            print(
                f"  sample {row['sample_index']:6d}  lifted C {row['c_lifted_mass_g']:6.2f}  Warp {row['warp_lifted_mass_g']:6.2f} g"
                f"   load C {row['c_load_mass_g']:6.2f}  Warp {row['warp_load_mass_g']:6.2f} g"
                + (f"   flagged {row['warp_warnings']}" if row["warp_flagged"] else ""),
                flush=True,
            )

    ok = [r for r in rows if not r["warp_flagged"]]
    diff = np.array([abs(r["warp_lifted_mass_g"] - r["c_lifted_mass_g"]) for r in ok])
    load = np.array([abs(r["warp_load_mass_g"] - r["c_load_mass_g"]) for r in ok])
    worlds = sum(p["worlds"] for p in per_pile)
    warp_total = sum(p["warp_s"] for p in per_pile)
    c_times = [p["c_s_per_sample"] for p in per_pile if p["c_s_per_sample"]]
    summary = {
        "device": device,
        "worlds": worlds,
        "piles": piles,
        "replicate": args.replicate,
        "warmup_s": warmup_s,
        "warp_samples_per_s": worlds / warp_total,
        "c_samples_per_s": (len(c_times) / sum(c_times)) if c_times else None,
        "flagged": len(rows) - len(ok),
        "lifted_abs_diff_mean_g": float(diff.mean()) if diff.size else None,
        "lifted_abs_diff_p90_g": float(np.quantile(diff, 0.9)) if diff.size else None,
        "lifted_share_over_2g": float(np.mean(diff > 2.0)) if diff.size else None,
        "load_abs_diff_mean_g": float(load.mean()) if load.size else None,
        "c_lifted_mean_g": float(np.mean([r["c_lifted_mass_g"] for r in ok])) if ok else None,
        "warp_lifted_mean_g": float(np.mean([r["warp_lifted_mass_g"] for r in ok])) if ok else None,
    }
    for dx in offsets_mm:
        d = np.array([abs(r["moved_lifted_mass_g"] - r["c_lifted_mass_g"]) for r in c_offset_rows if r["dx_mm"] == dx])
        summary[f"c_moved_{dx:+.2f}mm_abs_diff_mean_g"] = float(d.mean())
        summary[f"c_moved_{dx:+.2f}mm_share_over_2g"] = float(np.mean(d > 2.0))
    if summary["c_samples_per_s"]:
        summary["speedup_warp_vs_c"] = summary["warp_samples_per_s"] / summary["c_samples_per_s"]
    print(json.dumps(summary, indent=2))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps(
                {"summary": summary, "per_pile": per_pile, "rows": rows, "c_offset_rows": c_offset_rows}, indent=2
            )
        )
    return summary


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
