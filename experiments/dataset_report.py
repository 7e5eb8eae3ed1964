"""The figures of a dataset's results page in one command: summary per sampler, the covering goal, the
generation cost, validation, and exact replays of random samples.

    python experiments/dataset_report.py DATA/noodlesim-20k-0.3 --replays 5 --out DIR

Prints a markdown block (and writes DIR/report.md, DIR/report.json and DIR/summary.png):

  - samples, piles, flagged, size on disk (file sizes and allocated), worker-hours, samples/s per
    worker (wall clock: lower where the cores were shared) and, where the shards record their CPU
    seconds, per core;
  - per action sampler: samples, flagged per 100, shares empty / in 10-80 g / in 60-80 g, label stats;
  - the goal of the 20k dataset (issue 15): >= 50% of covering samples in 10-80 g, >= 10% in 60-80 g,
    and no more flagged per 100 than the uniform half (``pending`` while a sampler has no rows yet);
  - ``noodlesim validate``, strict: a missing shard or a temporary file left behind fails the report
    (``--partial``, for a dataset still generating: the missing shards are counted, not failed), and
    its notes (temporary files, another MuJoCo version) are listed;
  - with ``--forecast``, what the covering samples still to come should lift (their actions, drawn
    exactly as the generator will, labelled by their nearest uniform grasps so far: not a measurement);
  - ``--replays`` samples drawn with ``--seed`` from the rows written so far, re-simulated from their
    pile snapshots and compared column by column (``noodlesim replay``).

Safe to run with ``--partial`` while a generation writes into the dataset: it only reads complete shards.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import noodlesim  # noqa: F401,E402  (before numpy: it pins numpy's CPU kernels, which replays need)

import numpy as np  # noqa: E402

GOAL_10_80 = 0.50
GOAL_60_80 = 0.10


def goal(by_sampler: dict) -> dict:
    """Issue 15's goal on the per-sampler summary: each part ``met``, ``missed`` or ``pending``."""
    cov, uni = by_sampler.get("covering"), by_sampler.get("uniform")
    if not cov or not cov.get("samples"):
        return {"share_10_80_g": "pending", "share_60_80_g": "pending", "flagged": "pending"}
    out = {
        "share_10_80_g": "met" if cov["share_10_80_g"] >= GOAL_10_80 else "missed",
        "share_60_80_g": "met" if cov["share_60_80_g"] >= GOAL_60_80 else "missed",
    }
    if uni and uni.get("samples"):
        out["flagged"] = "met" if cov["flagged_per_100"] <= uni["flagged_per_100"] else "missed"
    else:
        out["flagged"] = "pending"
    return out


def forecast_covering(root: Path, cols: dict, k: int = 15, seed: int = 0) -> dict | None:
    """What the covering rows not yet written will lift, forecast from the uniform rows written so far:
    each covering action (drawn exactly as the generator will, no physics) takes the label of one of
    its ``k`` nearest uniform grasps in (width, depth), scaled to the action space, at random. A
    forecast, not a measurement: x and y and the pile are ignored. None without covering samples to
    come or with fewer than ``k`` unflagged uniform rows."""
    from noodlesim.dataset.generate import config_from_info, dataset_action, read_info

    cfg = config_from_info(read_info(root))
    done = set(np.asarray(cols["sample_index"]).tolist())
    todo = [i for i in range(cfg.samples) if cfg.sampler_of(i) == "covering" and i not in done]
    uni = (cols["action_sampler"] == "uniform") & ~cols["flagged"].astype(bool)
    if not todo or uni.sum() < k:
        return None
    space = cfg.episode.action_space
    lo = np.array([space.width_min_mm, 1e3 * space.depth_min_m])
    span = np.array([space.width_max_mm, 1e3 * space.depth_max_m]) - lo
    x = (np.c_[cols["width_mm"][uni].astype(float), 1e3 * cols["depth_m"][uni].astype(float)] - lo) / span
    y = cols["lifted_mass_g"][uni].astype(float)
    acts = [dataset_action(cfg, i)[1] for i in todo]
    q = (np.array([[a.width_mm, 1e3 * a.depth_m] for a in acts]) - lo) / span
    rng = np.random.default_rng(seed)
    labels = np.empty(len(q))
    for s in range(0, len(q), 2000):  # (2000, n_uniform) distances at a time
        d = ((q[s : s + 2000, None, :] - x[None, :, :]) ** 2).sum(-1)
        near = np.argpartition(d, k - 1, axis=1)[:, :k]
        labels[s : s + 2000] = y[near[np.arange(len(near)), rng.integers(0, k, len(near))]]
    return {
        "covering_samples_to_come": len(todo),
        "uniform_rows_used": int(uni.sum()),
        "k": k,
        "empty_share": float(np.mean(labels == 0)),
        "share_10_80_g": float(np.mean((labels >= 10) & (labels <= 80))),
        "share_60_80_g": float(np.mean((labels >= 60) & (labels <= 80))),
        "mean_width_mm": float(np.mean([a.width_mm for a in acts])),
        "mean_depth_mm": float(np.mean([1e3 * a.depth_m for a in acts])),
    }


def replays(root: Path, n: int, seed: int, rows: np.ndarray) -> list[dict]:
    """Replay ``n`` samples drawn without replacement from ``rows`` (sample indices present)."""
    from noodlesim.dataset.replay import ReplayError, replay

    rng = np.random.default_rng(seed)
    picks = sorted(int(k) for k in rng.choice(rows, size=min(n, len(rows)), replace=False))
    out = []
    for k in picks:
        t = time.perf_counter()
        try:
            r = replay(root, k)
        except ReplayError as e:
            out.append({"sample": k, "reproduced": False, "error": str(e)})
            continue
        out.append(
            {
                "sample": k,
                "pile": int(r.stored["pile_index"]),
                "sampler": r.stored.action_sampler,
                "lifted_mass_g": float(r.stored["lifted_mass_g"]),
                "reproduced": r.reproduced,
                "differences": r.differences,
                "notes": r.notes,
                "seconds": time.perf_counter() - t,
            }
        )
        print(
            f"  replay {k}: {'reproduced exactly' if r.reproduced else 'DIFFERS: ' + ', '.join(r.differences)}",
            flush=True,
        )
    return out


def markdown(root: Path, s: dict, v: dict, g: dict, reps: list[dict], fc: dict | None = None) -> str:
    """The report's markdown block: the summary ``s``, the validation ``v``, the goal ``g`` (:func:`goal`), the
    replays ``reps`` (:func:`replays`) and, where given, the forecast ``fc`` (:func:`forecast_covering`)."""
    from noodlesim.dataset.summarize import cost_lines

    gen, disk = s["generation"], s["disk_bytes"]
    mib = 1 / 2**20
    lines = [
        f"`{root.name}`: {s['samples']} of {s['expected_samples']} samples, {s['piles']} piles, {s['flagged']} flagged"
        + (f" ({len(s['missing_shards'])} shards not yet written)" if s["missing_shards"] else ""),
        f"- on disk: {disk['total'] * mib:.1f} MiB of files ("
        + ", ".join(f"{k} {v * mib:.1f}" for k, v in disk.items() if not k.startswith(("total", ".")))
        + f"), {disk.get('total_allocated', disk['total']) * mib:.1f} MiB allocated",
        *[("- cost: " if k == 0 else "  - ") + line.strip() for k, line in enumerate(cost_lines(gen))],
        f"- validate{' (partial)' if v.get('partial') else ''}: {v['verdict']}",
        *[f"  - note: {n}" for n in v.get("notes", [])],
        "",
        "| sampler | samples | flagged per 100 | empty | 10-80 g | 60-80 g | mean | median | p90 | max "
        "| samples/s per working worker |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, b in s["by_sampler"].items():
        m = b["lifted_mass_g"]
        rate = gen.get("by_sampler", {}).get(name, {}).get("samples_per_active_worker_s", float("nan"))
        lines.append(
            f"| {name} | {b['samples']} | {b['flagged_per_100']:.2f} | {100 * b['empty_share']:.1f}% | "
            f"{100 * b['share_10_80_g']:.1f}% | {100 * b['share_60_80_g']:.1f}% | {m.get('mean', float('nan')):.2f} g | "
            f"{m.get('median', float('nan')):.2f} g | {m.get('p90', float('nan')):.2f} g | {m.get('max', float('nan')):.2f} g "
            f"| {rate:.3f} |"
        )
    lines += [
        "",
        f"Goal (covering): >= {GOAL_10_80:.0%} in 10-80 g: **{g['share_10_80_g']}**; >= {GOAL_60_80:.0%} in 60-80 g: "
        f"**{g['share_60_80_g']}**; flagged per 100 no more than uniform: **{g['flagged']}**.",
    ]
    if fc:
        lines += [
            "",
            f"Forecast of the {fc['covering_samples_to_come']} covering samples still to come (their actions as the "
            f"generator draws them, mean width {fc['mean_width_mm']:.1f} mm and depth {fc['mean_depth_mm']:.1f} mm, each "
            f"given the label of one of its {fc['k']} nearest of the {fc['uniform_rows_used']} uniform grasps in width "
            f"and depth; not a measurement): {100 * fc['empty_share']:.1f}% empty, {100 * fc['share_10_80_g']:.1f}% in "
            f"10-80 g, {100 * fc['share_60_80_g']:.1f}% in 60-80 g.",
        ]
    if reps:
        ok = sum(r["reproduced"] for r in reps)
        lines += [
            "",
            f"Replays: {ok} of {len(reps)} reproduced exactly (every compared column, crop PNG bytes included).",
        ]
        lines += ["", "| sample | pile | sampler | lifted mass | reproduced |", "|---|---|---|---|---|"]
        for r in reps:
            lines.append(
                f"| {r['sample']} | {r.get('pile', '-')} | {r.get('sampler', '-')} | "
                f"{r.get('lifted_mass_g', float('nan')):.2f} g | {'yes' if r['reproduced'] else 'no: ' + (r.get('error') or ', '.join(r['differences']))} |"
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """CLI entry point (see the module docstring); returns 1 where the dataset cannot be summarised, fails
    validation or a replay differs, else 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--replays", type=int, default=5, help="random samples to replay (default 5; 0: none)")
    ap.add_argument("--seed", type=int, default=0, help="which samples are replayed (default 0)")
    ap.add_argument("--out", type=Path, default=None, help="directory for report.md/json and summary.png")
    ap.add_argument(
        "--forecast",
        action="store_true",
        help="forecast the covering samples still to come from the uniform rows so far (nearest grasps in "
        "width and depth)",
    )
    ap.add_argument(
        "--partial",
        action="store_true",
        help="a dataset still generating: missing shards and piles, and temporary files, are counted, not failed",
    )
    a = ap.parse_args(argv)
    if a.replays < 0:
        ap.error(f"--replays: 0 or more, got {a.replays}")
    if not (a.dataset / "meta" / "info.json").is_file():
        ap.error(f"{a.dataset}: not a dataset (no meta/info.json)")

    from noodlesim.dataset.generate import GenerationError
    from noodlesim.dataset.summarize import read_scalars, summarize
    from noodlesim.dataset.validate import validate
    from noodlesim.io import atomic_write_text

    figure = a.out / "summary.png" if a.out else None
    try:
        s = summarize(a.dataset, figure=figure)
    except GenerationError as e:  # an unreadable shard: no figures, and validate says what else is wrong
        print(f"cannot summarize: {e}")
        for p in validate(a.dataset, partial=a.partial).problems[:20]:
            print(f"  - {p}")
        return 1
    # after summarize: a shard written in between is then checked, never missing unexplained
    rep = validate(a.dataset, partial=a.partial)
    if rep.ok:
        verdict = rep.verdict(a.dataset.name)
    else:
        verdict = f"{len(rep.problems)} problem(s): " + "; ".join(rep.problems[:5])
    v = {
        "ok": rep.ok,
        "complete": rep.complete,
        "verdict": verdict,
        "problems": rep.problems,
        "missing_shards": len(rep.missing_shards),
        "missing_piles": len(rep.missing_piles),
        "notes": rep.notes,
        "partial": a.partial,
    }
    _, cols, _ = read_scalars(a.dataset)
    reps = replays(a.dataset, a.replays, a.seed, np.asarray(cols["sample_index"])) if a.replays else []
    g = goal(s["by_sampler"])
    fc = forecast_covering(a.dataset, cols) if a.forecast else None
    md = markdown(a.dataset, s, v, g, reps, fc)
    if a.out:  # written before the report is printed: a closed terminal or pipe loses no replay's minutes
        a.out.mkdir(parents=True, exist_ok=True)
        payload = {"summary": s, "validate": v, "goal": g, "replays": reps, "covering_forecast": fc}
        atomic_write_text(a.out / "report.json", json.dumps(payload, indent=1, default=str))
        atomic_write_text(a.out / "report.md", md)
    print(md)
    if a.out:
        print(f"wrote {a.out / 'report.md'}")
    bad = not rep.ok or any(not r["reproduced"] for r in reps)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
