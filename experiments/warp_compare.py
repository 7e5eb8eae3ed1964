"""Warp against C MuJoCo on fixture grasps, from device_check outputs: the tables of the Warp results page.

``experiments/device_check.py`` writes one ``device_check.json`` per run: Warp's labels of stored grasps
(``agreement_rows``) or C's labels of them moved in x (``--c-shift-mm``: ``c_shift_rows``). This script
joins any number of such outputs by (pile, sample) and reports, on one selection of the fixture's grasps:

  1. each run (Warp, C moved by each offset) against the stored C label: mean, bias (g, %) with a 95%
     bootstrap interval, mean |diff|, share within one strip, share lighter;
  2. like for like: Warp minus the mean of C's moved runs (the bias left once C's own spread and the
     regression to the mean of a selection by label are taken out), and the mean |diff| between re-draws
     (Warp vs each moved C run, moved C runs against each other).

Selections: ``heavy`` (stored C label >= 25 g: what the issue's goal names) or ``deep-wide`` (at least
35 mm deep and 55 mm wide: chosen by the action alone, so no regression to the mean). Grasps of the
selection with no Warp label are an error, or, with ``--run-missing``, are run in Warp here (one batch
per pile) and kept in the output, which can be passed back as ``--warp``.

    python experiments/warp_compare.py --warp W/device_check.json \\
        --c-moved C/device_check.json --select heavy --out DIR
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from noodlesim import warp_check

import numpy as np

FIXTURE = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "warp-c-labels"
SELECTIONS = ("heavy", "deep-wide")


def select(fixture: warp_check.Fixture, how: str) -> list[warp_check.StoredGrasp]:
    """The fixture's grasps of one selection, in (pile, sample) order."""
    if how == "heavy":
        keep = [g for g in fixture.grasps if g.lifted_mass_g >= warp_check.HEAVY_G]
    elif how == "deep-wide":
        (w0, w1), (d0, d1) = warp_check.HEAVY_WIDTH_MM, warp_check.HEAVY_DEPTH_M
        keep = [g for g in fixture.grasps if w0 <= g.action.width_mm <= w1 and d0 <= g.action.depth_m <= d1]
    else:
        raise ValueError(f"select: one of {SELECTIONS}, got {how!r}")
    return sorted(keep, key=lambda g: (g.pile_index, g.sample_index))


def _load(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"{path}: not a readable device_check.json ({e})") from e


def warp_rows(paths: list[Path]) -> dict[tuple[int, int], float]:
    """(pile, sample) -> Warp's lifted mass (g; NaN if flagged), from ``agreement_rows`` of each file.
    A grasp in two files must have the same label in both (one Warp build, one device)."""
    out: dict[tuple[int, int], float] = {}
    for path in paths:
        rows = _load(path).get("agreement_rows")
        if rows is None:
            raise SystemExit(f"{path}: no agreement_rows (a device_check run without --no-warp makes them)")
        for r in rows:
            key = (int(r["pile"]), int(r["sample_index"]))
            v = float("nan") if r["warp_flagged"] else float(r["warp_lifted_mass_g"])
            if key in out and not (np.isnan(out[key]) and np.isnan(v)) and out[key] != v:
                raise SystemExit(
                    f"{path}: pile {key[0]} sample {key[1]}: Warp {v} g here, {out[key]} g in an earlier file"
                )
            out[key] = v
    return out


def c_moved_rows(paths: list[Path]) -> dict[tuple[int, int, float], float]:
    """(pile, sample, dx_mm) -> C's lifted mass of the grasp moved by dx (g; NaN if flagged), from
    ``c_shift_rows``. C is deterministic: a grasp and offset in two files must agree exactly."""
    out: dict[tuple[int, int, float], float] = {}
    for path in paths:
        rows = _load(path).get("c_shift_rows")
        if rows is None:
            raise SystemExit(f"{path}: no c_shift_rows (device_check --c-shift-mm makes them)")
        for r in rows:
            key = (int(r["pile"]), int(r["sample_index"]), float(r["dx_mm"]))
            v = float("nan") if r["moved_flagged"] else float(r["moved_lifted_mass_g"])
            if key in out and not (np.isnan(out[key]) and np.isnan(v)) and out[key] != v:
                raise SystemExit(f"{path}: {key}: C {v} g here, {out[key]} g in an earlier file (C is deterministic)")
            out[key] = v
    return out


def run_missing(fixture, grasps, device: str | None) -> dict[tuple[int, int], float]:
    """Warp's labels of ``grasps`` (one batch per pile), keyed like :func:`warp_rows`."""
    labels = warp_check.warp_labels(fixture, [(g.pile_index, g.action) for g in grasps], device)
    return {(g.pile_index, g.sample_index): float(v) for g, v in zip(grasps, labels)}


def compare(fixture, grasps, warp: dict, moved: dict, boot: int = 10_000) -> dict:
    """The figures of one selection: per run against the stored label, and like for like."""
    c = np.array([g.lifted_mass_g for g in grasps])
    w = np.array([warp[(g.pile_index, g.sample_index)] for g in grasps])
    offsets = sorted({dx for (_, _, dx) in moved}, reverse=True)
    offsets = [dx for dx in offsets if all((g.pile_index, g.sample_index, dx) in moved for g in grasps)]
    m = [np.array([moved[(g.pile_index, g.sample_index, dx)] for g in grasps]) for dx in offsets]
    strip = fixture.strip_mass_g
    lfl = warp_check.like_for_like(c, m, w, boot=boot, strip_mass_g=strip)
    ok = np.isfinite(w) & np.all([np.isfinite(x) for x in m], axis=0) if m else np.isfinite(w)
    cc = c[ok]

    def row(name: str, st: dict) -> dict:
        pct = [100 * v / lfl["c_mean_g"] for v in st["bias_95_g"]]
        return {"run": name, "n": lfl["n"], **{k: v for k, v in st.items() if k != "bias_95_g"}, "bias_95_pct": pct}

    runs = [row("Warp", lfl["warp"])]
    runs += [row(f"C moved by x {dx:+.1f} mm", st) for dx, st in zip(offsets, lfl["c_moved"])]
    if len(m) > 1:
        pooled = np.concatenate([x[ok] for x in m])
        st = warp_check.run_stats(pooled, np.tile(cc, len(m)), strip)
        runs.append({"run": "C moved, offsets pooled", "n": int(pooled.size), **st})
    return {
        "n_selected": len(grasps),
        "n": int(ok.sum()),
        "flagged": int((~ok).sum()),
        "c_stored_mean_g": float(cc.mean()),
        "c_stored_range_g": [float(cc.min()), float(cc.max())],
        "offsets_mm": offsets,
        "runs": runs,
        "like_for_like": lfl if m else None,
    }


def markdown(sel: str, r: dict) -> str:
    """The report of selection ``sel`` from :func:`compare`'s figures ``r``: each run against the stored C
    label, then the like-for-like figures where there are C moved runs."""
    lines = [
        f"Selection `{sel}`: {r['n']} grasps ({r['flagged']} flagged left out), stored C labels "
        f"{r['c_stored_range_g'][0]:.1f}-{r['c_stored_range_g'][1]:.1f} g, mean {r['c_stored_mean_g']:.2f} g.",
        "",
        "| run | mean | bias vs the stored C label | 95% interval | mean abs diff | within one strip | lighter |",
        "|---|---|---|---|---|---|---|",
    ]
    for x in r["runs"]:
        ci = f"{x['bias_95_pct'][0]:+.1f}% to {x['bias_95_pct'][1]:+.1f}%" if "bias_95_pct" in x else "-"
        lines.append(
            f"| {x['run']} | {x['mean_g']:.2f} g | {x['bias_g']:+.2f} g ({x['bias_pct']:+.1f}%) | {ci} | "
            f"{x['mean_abs_diff_g']:.2f} g | {100 * x['within_one_strip']:.0f}% | {100 * x['lighter_share']:.0f}% |"
        )
    lfl = r["like_for_like"]
    if lfl and lfl.get("n"):
        lo, hi = lfl["warp_minus_c_moved_95_g"]
        names = ", ".join(f"{dx:+.1f} mm" for dx in r["offsets_mm"])
        lines += [
            "",
            "| like for like (re-draw against re-draw) | |",
            "|---|---|",
            f"| Warp minus the mean of C's moved runs ({names}) | {lfl['warp_minus_c_moved_g']:+.2f} g "
            f"({lfl['warp_minus_c_moved_pct']:+.1f}% of C's mean); 95% bootstrap interval {lo:+.2f} to {hi:+.2f} g |",
        ]
        pw, offs = lfl["pairwise_mean_abs_diff_g"], r["offsets_mm"]
        for i, dx in enumerate(offs):
            lines.append(f"| mean abs diff, Warp vs C {dx:+.1f} mm | {pw[f'warp-c_moved[{i}]']:.2f} g |")
        for i in range(len(offs)):
            for j in range(i + 1, len(offs)):
                v = pw[f"c_moved[{i}]-c_moved[{j}]"]
                lines.append(f"| mean abs diff, C {offs[i]:+.1f} mm vs C {offs[j]:+.1f} mm | {v:.2f} g |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """CLI entry point (see the module docstring): prints the report (and writes it to ``--out``); returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--warp", type=Path, action="append", default=[], help="device_check.json with Warp rows (repeatable)"
    )
    ap.add_argument(
        "--c-moved",
        type=Path,
        action="append",
        default=[],
        help="device_check.json with --c-shift-mm rows (repeatable)",
    )
    ap.add_argument("--fixture", type=Path, default=FIXTURE, help="piles and C labels (experiments/warp_fixture.py)")
    ap.add_argument("--select", choices=SELECTIONS, default="heavy", help="which fixture grasps (default heavy)")
    ap.add_argument("--run-missing", action="store_true", help="run selected grasps with no Warp label in Warp here")
    ap.add_argument("--device", default="cpu", help="Warp device for --run-missing (default cpu)")
    ap.add_argument("--boot", type=int, default=10_000, help="bootstrap resamples (default 10,000)")
    ap.add_argument("--out", type=Path, default=None, help="directory for compare-<select>.json and .md")
    a = ap.parse_args(argv)
    if a.boot < 100:
        ap.error(f"--boot: at least 100, got {a.boot}")

    fixture = warp_check.load_fixture(a.fixture)
    grasps = select(fixture, a.select)
    if not grasps:
        raise SystemExit(f"--select {a.select}: no fixture grasp in this selection")
    warp = warp_rows(a.warp)
    moved = c_moved_rows(a.c_moved)
    missing = [g for g in grasps if (g.pile_index, g.sample_index) not in warp]
    ran: dict[tuple[int, int], float] = {}
    if missing:
        names = ", ".join(f"{g.pile_index}/{g.sample_index}" for g in missing)
        if not a.run_missing:
            raise SystemExit(
                f"no Warp label for {len(missing)} selected grasps (pile/sample: {names}); pass --run-missing"
            )
        print(f"running {len(missing)} grasps in Warp on {a.device} (pile/sample: {names})", flush=True)
        ran = run_missing(fixture, missing, a.device)
        warp.update(ran)
    r = compare(fixture, grasps, warp, moved, a.boot)
    md = markdown(a.select, r)
    print(md)
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        rows = [
            {
                "pile": p,
                "sample_index": s,
                "warp_lifted_mass_g": v,
                "warp_flagged": bool(np.isnan(v)),
                "c_lifted_mass_g": next(g.lifted_mass_g for g in grasps if (g.pile_index, g.sample_index) == (p, s)),
            }
            for (p, s), v in sorted(ran.items())
        ]
        payload = {
            **r,
            "select": a.select,
            "inputs": {"warp": [str(p) for p in a.warp], "c_moved": [str(p) for p in a.c_moved]},
            "agreement_rows": rows,
        }
        (a.out / f"compare-{a.select}.json").write_text(json.dumps(payload, indent=1, allow_nan=True))
        (a.out / f"compare-{a.select}.md").write_text(md)
        print(f"wrote {a.out / f'compare-{a.select}.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
