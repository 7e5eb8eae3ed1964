"""The GPU check of the Warp path (run it through experiments/device_check.sh, which sets up Python).

Prints, on the machine it runs on:
  1. versions and the Warp device;
  2. the C MuJoCo baseline: seconds per grasp of one process on the same machine and pile;
  3. Warp-vs-C label agreement on the fixture's stored grasps (one world per grasp, one batch per
     pile): bias and mean |difference| of the lifted mass, share within one strip, light and heavy;
  4. batched throughput at each --worlds (samples/s, the ratio to the C baseline, GPU memory);
  5. the heavy-grasp bias on new deep, wide grasps (--heavy-study per pile, 25 on a GPU): C's labels as
     given and moved by +-0.1 mm (in --c-workers processes), Warp's, and Warp against C's own spread,
     with bootstrap intervals: a selection on no outcome, so no regression to the mean.
Stops starting new batches once --max-s has passed, and says what it skipped.

    bash experiments/device_check.sh --dry-run --out DIR    # Warp's CPU device: 2 + 1 worlds, minutes
    bash experiments/device_check.sh --wheels .device/staged      # GPU: agreement on 100 grasps, 64/256/1024 worlds
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import noodlesim  # noqa: F401
from noodlesim import warp_check

FIXTURE = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "warp-c-labels"


def _versions() -> dict:
    import mujoco
    import mujoco_warp
    import warp as wp

    return {
        "mujoco": mujoco.__version__,
        "warp": wp.config.version,
        "mujoco_warp": getattr(mujoco_warp, "__version__", "?"),
        "noodlesim": noodlesim.__version__,
        "python": sys.version.split()[0],
    }


def _fmt_stats(name: str, s: dict) -> str:
    if not s.get("n"):
        return f"  {name:6s} n=0"
    return (
        f"  {name:6s} n={s['n']:3d}  C mean {s['c_mean_g']:6.2f} g  Warp mean {s['warp_mean_g']:6.2f} g  "
        f"bias {s['bias_g']:+6.2f} g ({s['bias_pct'] if s['bias_pct'] is not None else float('nan'):+5.1f}%)  "
        f"mean |diff| {s['mean_abs_diff_g']:5.2f} g  within one strip {100 * s['within_one_strip']:5.1f}%"
        + (
            f"  within one strip of C's outcomes {100 * s['within_c_envelope']:5.1f}%"
            if s.get("within_c_envelope") is not None
            else ""
        )
    )


def heavy_study(fixture, per_pile: int, device: str, workers: int) -> dict:
    """The heavy-grasp bias on grasps chosen by their action (warp_check.heavy_study_grasps): C's
    labels, C moved by +-0.1 mm, Warp's, and the like-for-like figures."""
    grasps = warp_check.heavy_study_grasps(fixture, per_pile)
    t = time.perf_counter()
    print(f"heavy study: {len(grasps)} deep, wide grasps; C x 3 offsets in {workers} processes", flush=True)
    c = warp_check.c_labels(fixture, grasps, (0.0, 0.1, -0.1), workers)
    c_s = time.perf_counter() - t
    t = time.perf_counter()
    w = warp_check.warp_labels(fixture, grasps, device)
    w_s = time.perf_counter() - t
    r = warp_check.like_for_like(c[0.0], [c[0.1], c[-0.1]], w, strip_mass_g=fixture.strip_mass_g)
    if r["n"]:
        wb, lo_hi = r["warp"], r["warp_minus_c_moved_95_g"]
        moved = ", ".join(f"{m['bias_pct']:+.1f}% / {m['mean_abs_diff_g']:.2f} g" for m in r["c_moved"])
        print(
            f"  n={r['n']} (C {c_s:.0f} s, Warp {w_s:.0f} s): C mean {r['c_mean_g']:.2f} g; Warp bias {wb['bias_pct']:+.1f}% "
            f"(95% {wb['bias_95_g'][0]:+.2f} to {wb['bias_95_g'][1]:+.2f} g), mean |diff| {wb['mean_abs_diff_g']:.2f} g; "
            f"C moved +0.1 / -0.1 mm: {moved}; Warp minus C moved {r['warp_minus_c_moved_pct']:+.1f}% "
            f"(95% {lo_hi[0]:+.2f} to {lo_hi[1]:+.2f} g)",
            flush=True,
        )
    return {
        **r,
        "grasps": [{"pile": p, **asdict(a)} for p, a in grasps],
        "c_g": {str(k): v.tolist() for k, v in c.items()},
        "warp_g": w.tolist(),
        "c_s": c_s,
        "warp_s": w_s,
        "workers": workers,
    }


def main(argv=None) -> int:
    """CLI entry point (see the module docstring); returns 1 where a Warp world of the agreement was flagged or,
    in a dry run with the Warp agreement, a light grasp fell outside one strip of C's outcomes, else 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dry-run", action="store_true", help="Warp's CPU device: 2 light grasps, then 1 world (minutes)")
    ap.add_argument("--fixture", type=Path, default=FIXTURE, help="piles and C labels (experiments/warp_fixture.py)")
    ap.add_argument("--device", default=None, help="Warp device (default cuda:0; cpu with --dry-run)")
    ap.add_argument("--worlds", default=None, help="batch sizes, comma-separated (default 64,256,1024; 1 dry)")
    ap.add_argument(
        "--select",
        choices=["first", "light", "heavy"],
        default=None,
        help="which stored grasps the agreement runs: all (first, default), 2 light ones per pile (dry run), "
        "or every heavy one (C >= 25 g: the heavy-grasp bias study)",
    )
    ap.add_argument("--no-throughput", action="store_true", help="agreement only (no batches of --worlds)")
    ap.add_argument(
        "--c-shift-mm",
        default=None,
        help="also rerun the selected grasps in C MuJoCo moved in x by these offsets (mm, comma-separated, "
        "e.g. 0.1,-0.1): C's own spread, the floor of Warp's mean |diff|",
    )
    ap.add_argument("--no-warp", action="store_true", help="skip the Warp agreement (with --c-shift-mm: C only)")
    ap.add_argument(
        "--heavy-study",
        type=int,
        default=None,
        help="new deep, wide grasps per fixture pile, run in C (as given and moved by +-0.1 mm) and in Warp: "
        "the heavy-grasp bias with no selection on outcomes (default 25 on a GPU, 0 in a dry run)",
    )
    ap.add_argument(
        "--c-workers", type=int, default=None, help="processes for the heavy study's C runs (default: all cores)"
    )
    ap.add_argument(
        "--no-graph",
        action="store_true",
        help="step the throughput batches from Python (mjw.step) instead of replaying a captured Warp graph",
    )
    ap.add_argument("--max-s", type=float, default=420.0, help="start no new batch after this many seconds")
    ap.add_argument("--out", type=Path, default=None, help="directory for device_check.json")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    device = args.device or ("cpu" if args.dry_run else "cuda:0")
    worlds = [int(w) for w in (args.worlds or ("1" if args.dry_run else "64,256,1024")).split(",")]
    if any(w < 1 for w in worlds):
        ap.error("--worlds: every batch size must be >= 1")
    fixture = warp_check.load_fixture(args.fixture)
    report: dict = {"versions": _versions(), "device": device, "dry_run": args.dry_run, "fixture": fixture.source}
    print(json.dumps(report["versions"]), f"device {device}", flush=True)

    def elapsed() -> float:
        return time.perf_counter() - t0

    # Kernels compile on the first batch of a process: a one-world warm-up, timed apart (not in a
    # dry run, whose timings are not figures: the CPU kernels are cached after the first run anyway).
    report["warmup_s"] = None
    if not args.dry_run and not args.no_throughput:
        t = time.perf_counter()
        warm = warp_check.throughput(fixture, worlds=1, device=device, graph=not args.no_graph)
        report["warmup_s"] = time.perf_counter() - t
        print(f"warm-up (compile + 1 world): {report['warmup_s']:.1f} s on {warm['device']}", flush=True)

    report["c_baseline"] = warp_check.c_baseline(fixture)
    c_rate = report["c_baseline"]["samples_per_s"]
    print(f"C MuJoCo: {report['c_baseline']['s_per_sample']:.2f} s per grasp (one process)", flush=True)

    select = args.select or ("light" if args.dry_run else "first")
    piles = [sorted(fixture.piles)[0]] if args.dry_run and select == "light" else None
    per_pile = 2 if select == "light" else None
    if args.c_shift_mm:
        offsets = tuple(float(v) for v in args.c_shift_mm.split(",") if v.strip())
        shift = warp_check.c_shift_rows(
            fixture,
            offsets,
            select,
            per_pile=per_pile,
            progress=lambda p, n, s: print(f"  C shifted: pile {p}, {n} grasps in {s:.1f} s", flush=True),
        )
        spread = warp_check.shift_spread(shift, fixture.strip_mass_g)
        report["c_shift"], report["c_shift_rows"] = spread, shift
        a = spread["all"]
        print(
            f"C MuJoCo moved by {args.c_shift_mm} mm ({select} grasps, n={a.get('n', 0)}, {spread['flagged']} flagged): "
            f"mean |diff| {a.get('mean_abs_diff_g', float('nan')):.2f} g, bias {a.get('bias_g', float('nan')):+.2f} g, "
            f"within one strip {100 * a.get('within_one_strip', float('nan')):.0f}%",
            flush=True,
        )
    agree: dict[str, Any] = {"flagged": 0, "light": {}}
    if not args.no_warp:
        rows = warp_check.agreement_rows(
            fixture,
            device=device,
            piles=piles,
            per_pile=per_pile,
            select=select,
            progress=lambda p, n, s: print(f"  agreement: pile {p}, {n} worlds in {s:.1f} s", flush=True),
        )
        agree = warp_check.agreement(rows, fixture.strip_mass_g)
        report["agreement"], report["agreement_rows"] = agree, rows
        print(f"Warp vs C on {agree['grasps']} stored grasps ({agree['flagged']} flagged):", flush=True)
        for name in ("all", "light", "heavy"):
            print(_fmt_stats(name, agree[name]), flush=True)

    report["throughput"], report["skipped_worlds"] = [], []
    for n in [] if args.no_throughput else worlds:
        if elapsed() > args.max_s:
            report["skipped_worlds"].append(n)
            print(f"  {n} worlds: skipped (past --max-s {args.max_s:.0f} s)", flush=True)
            continue
        r = warp_check.throughput(fixture, worlds=n, device=device, graph=not args.no_graph)
        r["ratio_vs_c_core"] = r["samples_per_s"] / c_rate
        report["throughput"].append(r)
        mem = r["memory"]
        mem_txt = (
            f", GPU memory {(mem['total_bytes'] - mem['free_bytes']) / 2**30:.1f} of {mem['total_bytes'] / 2**30:.1f} GiB in use"
            if mem["total_bytes"]
            else ""
        )
        print(
            f"  {n:5d} worlds: {r['run_s']:7.1f} s -> {r['samples_per_s']:8.2f} samples/s "
            f"({r['ratio_vs_c_core']:.1f}x one C core), {'graph' if r['graph'] else 'no graph'}, "
            f"{r['flagged']} flagged{mem_txt}",
            flush=True,
        )
    heavy_per_pile = args.heavy_study if args.heavy_study is not None else (0 if args.dry_run else 25)
    report["heavy_study"] = None
    if heavy_per_pile > 0 and elapsed() > args.max_s:
        print(f"heavy study: skipped (past --max-s {args.max_s:.0f} s)", flush=True)
    elif heavy_per_pile > 0:
        report["heavy_study"] = heavy_study(fixture, heavy_per_pile, device, args.c_workers or os.cpu_count() or 1)
    report["wall_s"] = elapsed()
    print(f"done in {report['wall_s']:.0f} s", flush=True)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "device_check.json").write_text(json.dumps(report, indent=2, default=str))
    # the dry run's light grasps: each within one strip of C's outcomes of it (stored and moved labels)
    light_ok = agree["light"].get("within_c_envelope") == 1.0
    ok = agree["flagged"] == 0 and (not args.dry_run or args.no_warp or light_ok)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
