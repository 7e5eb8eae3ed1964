"""Episode option sweep: CPU time and label change of EpisodeConfig variants on the same grasps.

Takes the piles and actions of an existing dataset (so the grasps are real ones of the default
configuration), re-runs each action under every variant, and prints per variant: mean CPU time per
grasp (the worker's process time: parallel workers sharing cores do not inflate it), the speed-up against the `default` variant measured in the same run, and how far its labels
move from the default's (mean and 90th percentile of |difference| in lifted mass, the share of
grasps off by more than 2 g, and the same for the load measure). Variants run in parallel worker
processes, one core each; each variant sees every grasp.

    python experiments/sweep_episode.py --data DATA/noodlesim-5k --piles 0,1 --per-pile 4 \\
        --variant short:hold_time_s=0.15,measure_time_s=0.1 --variant fast_lift:lift_speed_m_s=1.0

A variant is `name:field=value,...` over EpisodeConfig's fields (see noodlesim/episode/config.py), plus two
kinds of pseudo-field: `opt.NAME=value` sets MuJoCo's model option NAME (e.g. `opt.cone=elliptic`,
`opt.ls_iterations=10`) for the variant's episodes, `action_space.FIELD=value` widens the allowed
actions (e.g. `action_space.depth_max_m=0.065` with `--set-action depth_m=0.06`), and `action_dx_m=value` shifts every grasp along x
(a 0.1 mm shift, below a robot's repeatability, measures how chaotic the labels themselves are: a
variant that moves labels no more than that is within the labels' own noise). Times are the worker
process's CPU time per grasp, so variants compare fairly while other jobs share the cores.
Results go to --out as JSON (one row per grasp and variant) next to the printed table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import noodlesim  # noqa: E402,F401
from noodlesim import snapshot  # noqa: E402
from noodlesim.action import Action, ActionSpace  # noqa: E402
from noodlesim.episode import Episode, EpisodeConfig  # noqa: E402

import numpy as np  # noqa: E402


def parse_variant(text: str) -> tuple[str, dict]:
    """'name:field=value,...' -> (name, {field: value}) with values typed by EpisodeConfig's fields."""
    if ":" not in text:
        raise SystemExit(f"--variant: expected name:field=value,..., got {text!r}")
    name, body = text.split(":", 1)
    fields = {f.name: f for f in dataclasses.fields(EpisodeConfig)}
    overrides: dict[str, Any] = {}
    for item in filter(None, body.split(",")):
        key, _, value = item.partition("=")
        if key.startswith("action_space."):
            overrides.setdefault("action_space", {})[key.split(".", 1)[1]] = float(value)
            continue
        if key.startswith("opt.") or key == "action_dx_m":
            overrides[key] = _opt_value(key, value)
            continue
        if key not in fields:
            raise SystemExit(
                f"--variant {name}: unknown EpisodeConfig field {key!r} "
                f"(allowed: {', '.join(sorted(k for k in fields if k != 'action_space'))})"
            )
        if value in ("None", "none"):
            overrides[key] = None
        elif isinstance(getattr(EpisodeConfig(), key), str):
            overrides[key] = value
        else:
            overrides[key] = float(value)
    cfg = EpisodeConfig(**_episode_fields(overrides))  # validates: a bad value is named here, before any simulation
    if cfg.fidelity != "full" and any(k.startswith("opt.") for k in overrides):
        raise SystemExit(f"--variant {name}: opt.* needs fidelity full (local scenes are rebuilt per grasp)")
    return name, overrides


_CONES = {"pyramidal": 0, "elliptic": 1}


def _opt_value(key: str, value: str):
    if key == "opt.cone":
        if value not in _CONES:
            raise SystemExit(f"--variant: opt.cone must be one of {sorted(_CONES)}, got {value!r}")
        return _CONES[value]
    return float(value)


def _episode_fields(overrides: dict) -> dict:
    fields = {k: v for k, v in overrides.items() if not k.startswith("opt.") and k != "action_dx_m"}
    if "action_space" in fields:
        fields["action_space"] = ActionSpace(**fields["action_space"])
    return fields


def _run_variant(job: tuple) -> list[dict]:
    import time

    name, overrides, grasps = job
    cfg = EpisodeConfig(**_episode_fields(overrides))
    dx = float(overrides.get("action_dx_m", 0.0))
    rows = []
    by_pile: dict[str, list] = {}
    for g in grasps:
        by_pile.setdefault(g["pile_path"], []).append(g)
    for pile_path, items in by_pile.items():
        with Episode(snapshot.load(pile_path), cfg) as episode:
            for key, value in overrides.items():
                if key.startswith("opt."):
                    field = key[4:]
                    setattr(episode.scene.model.opt, field, type(getattr(episode.scene.model.opt, field))(value))
            for g in items:
                cpu0 = time.process_time()
                r = episode.run(Action(g["x_m"] + dx, g["y_m"], g["width_mm"], g["depth_m"]), keep_images=False)
                cpu_s = time.process_time() - cpu0
                rows.append(
                    {
                        "variant": name,
                        "sample_index": g["sample_index"],
                        "lifted_mass_g": r.lifted_mass_g,
                        "load_mass_g": r.load_mass_g,
                        "flagged": r.flagged,
                        "wall_time_s": r.wall_time_s,
                        "cpu_time_s": cpu_s,
                        "sim_time_s": r.sim_time_s,
                        "phase_wall_s": r.phase_wall_s,
                    }
                )
                print(
                    f"  {name:>14s} sample {g['sample_index']:5d}: {r.lifted_mass_g:6.2f} g "
                    f"(load {r.load_mass_g:6.2f} g) {cpu_s:5.1f} s CPU",
                    flush=True,
                )
    return rows


def _diff_stats(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    d = np.abs(a - b)
    d = d[np.isfinite(d)]
    if not len(d):
        return (float("nan"),) * 3
    return float(d.mean()), float(np.percentile(d, 90)), float((d > 2.0).mean())


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table, writes ``--out`` (JSON); returns 0."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="a noodlesim generate dataset")
    parser.add_argument("--piles", default="0", help="comma-separated pile indices of the dataset")
    parser.add_argument(
        "--per-pile",
        type=int,
        default=4,
        help="grasps per pile (the largest stored labels "
        "first, half of them, then the pile's first others: empty grasps cost as much)",
    )
    parser.add_argument("--variant", action="append", default=[], help="name:field=value,... (repeatable)")
    parser.add_argument(
        "--base",
        default="",
        help="field=value,... applied under every variant, the default "
        "one included (e.g. action_space.depth_max_m=0.065)",
    )
    parser.add_argument(
        "--set-action",
        default="",
        help="field=value,... replacing those action fields of "
        "every stored grasp (e.g. depth_m=0.055 to probe deeper grasps than the dataset's)",
    )
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--out", type=Path, default=Path("runs/sweep_episode.json"))
    args = parser.parse_args(argv)

    import pandas as pd

    base = parse_variant("base:" + args.base)[1] if args.base else {}

    def merged(ov: dict) -> dict:
        out = {**base, **ov}
        if "action_space" in base or "action_space" in ov:
            out["action_space"] = {**base.get("action_space", {}), **ov.get("action_space", {})}
        return out

    variants = [("default", merged({}))] + [(n, merged(ov)) for n, ov in map(parse_variant, args.variant)]
    shards = sorted((args.data / "data").glob("*.parquet"))
    if not shards:
        raise SystemExit(f"--data: no shards under {args.data / 'data'}")
    cols = ["sample_index", "pile_index", "x_m", "y_m", "width_mm", "depth_m", "lifted_mass_g", "load_mass_g"]
    df = pd.concat([pd.read_parquet(s, columns=cols) for s in shards]).sort_values("sample_index")
    grasps = []
    for pile in (int(p) for p in args.piles.split(",")):
        rows = df[df.pile_index == pile]
        if rows.empty:
            raise SystemExit(f"--piles: pile {pile} is not in {args.data}")
        big = rows.sort_values("lifted_mass_g", ascending=False).head((args.per_pile + 1) // 2)
        rest = rows.drop(big.index).head(args.per_pile - len(big))
        for _, r in pd.concat([big, rest]).iterrows():
            g: dict[str, Any] = {
                k: float(r[k]) for k in ("x_m", "y_m", "width_mm", "depth_m", "lifted_mass_g", "load_mass_g")
            }
            g["sample_index"] = int(r["sample_index"])
            for item in filter(None, args.set_action.split(",")):
                key, _, value = item.partition("=")
                if key not in ("x_m", "y_m", "width_mm", "depth_m"):
                    raise SystemExit(f"--set-action: {key!r} is not an action field (x_m, y_m, width_mm, depth_m)")
                g[key] = float(value)
            g["pile_path"] = str(args.data / "piles" / f"pile-{pile:06d}.npz")
            grasps.append(g)
    print(f"{len(grasps)} grasps x {len(variants)} variants on {args.workers} worker(s)", flush=True)

    jobs = [(name, ov, grasps) for name, ov in variants]
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers, maxtasksperchild=1) as pool:
        results = pool.map(_run_variant, jobs, chunksize=1)
    rows = [r for rs in results for r in rs]

    base = {r["sample_index"]: r for r in rows if r["variant"] == "default"}
    print(
        "\nvariant         overrides                                   CPU s/grasp  speed-up  "
        "|dm| mean  p90   >2 g   |dload| mean  p90  flagged"
    )
    table = []
    for name, ov in variants:
        vr = sorted((r for r in rows if r["variant"] == name), key=lambda r: r["sample_index"])
        ref = [base[r["sample_index"]] for r in vr]
        wall = float(np.mean([r["cpu_time_s"] for r in vr]))
        speed = float(np.mean([r["cpu_time_s"] for r in ref])) / wall
        dm = _diff_stats(np.array([r["lifted_mass_g"] for r in vr]), np.array([r["lifted_mass_g"] for r in ref]))
        dl = _diff_stats(np.array([r["load_mass_g"] for r in vr]), np.array([r["load_mass_g"] for r in ref]))
        flagged = sum(r["flagged"] for r in vr)
        ov_text = ",".join(f"{k}={v}" for k, v in ov.items()) or "-"
        print(
            f"{name:15s} {ov_text[:43]:43s} {wall:11.2f}  {speed:7.2f}x  {dm[0]:8.2f} {dm[1]:5.2f} {dm[2]:5.0%}"
            f"   {dl[0]:10.2f} {dl[1]:5.2f}  {flagged}"
        )
        table.append(
            {
                "variant": name,
                "overrides": ov,
                "cpu_s_per_grasp": wall,
                "speedup": speed,
                "mass_diff_mean_g": dm[0],
                "mass_diff_p90_g": dm[1],
                "mass_share_over_2g": dm[2],
                "load_diff_mean_g": dl[0],
                "load_diff_p90_g": dl[1],
                "flagged": flagged,
            }
        )
    stored = np.array([g["lifted_mass_g"] for g in sorted(grasps, key=lambda g: g["sample_index"])])
    rerun = np.array(
        [base[g["sample_index"]]["lifted_mass_g"] for g in sorted(grasps, key=lambda g: g["sample_index"])]
    )
    if not args.set_action:
        print(
            f"default vs the dataset's stored labels: max |diff| {np.nanmax(np.abs(stored - rerun)):.3g} g "
            "(0 unless the code or version changed since the dataset was made)"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"table": table, "rows": rows, "grasps": grasps}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
