"""Paired what-if studies on stored grasps (the shared part of material_sensitivity.py and
settle_sensitivity.py): the same stored grasps re-run on their own piles, each pile prepared by an *arm*
(another material, settled again, settled longer, or the grasp moved by 0.1 mm: the chaos floor), and each
arm's outcomes set against the stored labels or another arm's, grasp by grasp.

- :func:`run_arms` takes the first ``per_pile`` unflagged stored grasps of each pile (whatever they
  lifted, so the selection does not lean on the outcome), checks that each pile's first grasp replays
  exactly under the stored pile, and runs every arm's grasps, one JSON per grasp in OUT/grasps (a rerun
  completes an interrupted run and simulates nothing twice).
- :func:`arm_stats` and :func:`table` are the paired statistics: mean difference with a 95% bootstrap
  interval, mean |difference|, the share changed by half a strip or more, for both labels.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import noodlesim  # noqa: F401  (first: CPU-kernel pins and MUJOCO_GL before numpy and mujoco)
from noodlesim import io, snapshot
from noodlesim.action import Action
from noodlesim.cli_options import comma_ints, int_in
from noodlesim.dataset import schema
from noodlesim.dataset.generate import config_from_info
from noodlesim.dataset.summarize import first_grasps, read_scalars
from noodlesim.episode import Episode
from noodlesim.scene import Scene

import numpy as np
from tqdm import tqdm


@dataclass(frozen=True)
class Arm:
    """One way of re-running the stored grasps: ``prepare(pile, stored snapshot)`` gives the scene and the
    pile state the grasps start from; each grasp moves ``dx_mm`` in x."""

    prepare: Callable[[int, snapshot.Snapshot], tuple[Scene | None, snapshot.Snapshot]]
    dx_mm: float = 0.0


def moved_mm(scene: Scene, before_m: np.ndarray, after_m: np.ndarray) -> dict[str, float]:
    """How far the strips moved between two sets of vertex positions (``scene.vertex_positions``, m), in mm:
    max and mass-weighted RMS over the vertices."""
    moved = np.linalg.norm(after_m - before_m, axis=-1)
    w = scene.vertex_mass_kg
    return {
        "moved_max_mm": float(1e3 * moved.max()),
        "moved_rms_mm": float(1e3 * np.sqrt((w * moved**2).sum() / w.sum())),
    }


def resettled_pile(out: Path, pile: int, arm: str, snap: snapshot.Snapshot, scene: Scene) -> snapshot.Snapshot:
    """The arm's pile settled again (``snapshot.resettled``: the drop's damping for at least 0.1 s, then
    the model's own physics to the rest criterion), kept in OUT/piles so a rerun reuses it; the settling's
    report and how far the strips moved (:func:`moved_mm`) in its JSON."""
    path = out / "piles" / f"pile-{pile:06d}-{arm.replace(' ', '-')}.npz"
    if path.is_file():
        return snapshot.load(path)
    settled = snapshot.resettled(snap, scene)
    before, after = (scene.vertex_positions(snapshot.restore(x, scene)[1]) for x in (snap, settled))
    report = settled.settle_report["resettle"] | moved_mm(scene, before, after)
    path.parent.mkdir(parents=True, exist_ok=True)
    io.atomic_write_json(path.with_suffix(".json"), report)
    snapshot.save(path, settled)
    return settled


def bootstrap_mean_ci(x: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float]:
    """The 95% bootstrap interval of ``x``'s mean: the 2.5% and 97.5% quantiles over ``reps`` resamples."""
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (reps, len(x)))].mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def label_of(row: dict, arm: str | None, label: str) -> float:
    """A row's label (``lifted`` or ``load``, g): the stored one (``arm`` None) or an arm's."""
    return row[f"stored_{label}_g"] if arm is None else row["arms"][arm][f"{label}_g"]


def ran(row: dict, arm: str | None) -> bool:
    """Whether ``arm`` (None: the stored grasp) has an unflagged outcome in ``row``."""
    return arm is None or (arm in row["arms"] and not row["arms"][arm]["flagged"])


def differences(rows: list[dict], arm: str, baseline: str | None = None, label: str = "lifted") -> np.ndarray:
    """``arm``'s label minus ``baseline``'s (None: the stored one), g, over the rows where both ran unflagged."""
    return np.array(
        [label_of(r, arm, label) - label_of(r, baseline, label) for r in rows if ran(r, arm) and ran(r, baseline)]
    )


def arm_stats(rows: list[dict], arm: str, half_strip_g: float, baseline: str | None = None) -> dict:
    """Paired differences of ``arm`` from ``baseline`` (None: the stored labels; else another arm) over the
    grasps where both ran unflagged."""
    ok = [r for r in rows if ran(r, arm) and ran(r, baseline)]
    out: dict = {
        "baseline": baseline or "stored",
        "grasps": len(ok),
        "flagged": sum(1 for r in rows if arm in r["arms"] and r["arms"][arm]["flagged"]),
    }
    for label in ("lifted", "load"):
        d = differences(ok, arm, baseline, label)
        if not len(d):
            continue
        lo, hi = bootstrap_mean_ci(d)
        lo_abs, hi_abs = bootstrap_mean_ci(np.abs(d))
        out[label] = {
            "mean_diff_g": float(d.mean()),
            "mean_diff_ci_g": [lo, hi],
            "mean_abs_diff_g": float(np.abs(d).mean()),
            "mean_abs_diff_ci_g": [lo_abs, hi_abs],
            "changed_share": float(np.mean(np.abs(d) >= half_strip_g)),
            "arm_mean_g": float(np.mean([label_of(r, arm, label) for r in ok])),
            "nominal_mean_g": float(np.mean([label_of(r, baseline, label) for r in ok])),
        }
    return out


def table(stats: dict[str, dict], baseline_name: str) -> list[str]:
    """Markdown rows of :func:`arm_stats` results, one per arm."""
    lines = [
        f"| arm | grasps (flagged) | {baseline_name} mean g | arm mean g | mean diff g [95% CI] | mean abs diff g "
        "[95% CI] | changed by >= half a strip | load: mean diff g | load: mean abs diff g |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for arm, s in stats.items():
        if "lifted" not in s:
            lines.append(f"| {arm} | 0 ({s['flagged']}) | | | | | | | |")
            continue
        a, b = s["lifted"], s["load"]
        lines.append(
            f"| {arm} | {s['grasps']} ({s['flagged']}) | {a['nominal_mean_g']:.1f} | {a['arm_mean_g']:.1f} | "
            f"{a['mean_diff_g']:+.2f} [{a['mean_diff_ci_g'][0]:+.2f}, {a['mean_diff_ci_g'][1]:+.2f}] | "
            f"{a['mean_abs_diff_g']:.2f} [{a['mean_abs_diff_ci_g'][0]:.2f}, {a['mean_abs_diff_ci_g'][1]:.2f}] | "
            f"{a['changed_share']:.0%} | {b['mean_diff_g']:+.2f} | {b['mean_abs_diff_g']:.2f} |"
        )
    return lines


def strip_plot(ax: Any, rows: list[dict], arms: list[str], baseline_of: Callable[[str], str | None]) -> None:
    """Each arm's paired differences of the lifted mass from its baseline (g) as jittered points at x = its
    position, with their mean as a black bar; the shift arm (the chaos floor) in grey."""
    for k, arm in enumerate(arms):
        d = differences(rows, arm, baseline_of(arm))
        if not len(d):
            continue
        jitter = np.random.default_rng(k).uniform(-0.18, 0.18, len(d))
        ax.scatter(k + jitter, d, s=14, alpha=0.7, color="0.45" if arm == "shift" else f"C{k % 10}")
        ax.plot([k - 0.3, k + 0.3], [d.mean()] * 2, color="k", lw=1.5)


def add_selection_arguments(p: argparse.ArgumentParser) -> None:
    """--data, --out, --piles, --per-pile: which stored grasps a study re-runs, and where its rows go."""
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--piles", type=comma_ints, required=True, help="pile indices, comma-separated")
    p.add_argument("--per-pile", type=int_in(1, 1000), default=4)


class NoGrasps(ValueError):
    """None of the piles asked for has an unflagged stored grasp in the dataset's complete shards."""


@dataclass
class Rows:
    """What :func:`run_arms` returns: one dict per grasp (``stored_*_g`` and ``arms``), how many piles'
    first grasps did not replay to their stored labels, and half a strip's mass (g)."""

    rows: list[dict]
    replay_mismatches: int
    half_strip_g: float


def run_arms(data: Path, out: Path, piles: list[int], per_pile: int, arms: dict[str, Arm], desc: str) -> Rows:
    """Runs every arm's grasps on ``piles`` of the dataset ``data`` (see the module docstring); rows in
    OUT/grasps, each pile's replay check in OUT/replay-pile-N.json. Raises :class:`NoGrasps`."""
    info, cols, _ = read_scalars(data)
    cfg = config_from_info(info)
    lay = schema.Layout(data)
    by_pile = first_grasps(cols, piles, per_pile)
    if not by_pile:
        raise NoGrasps(
            f"--piles {','.join(map(str, piles))}: no unflagged stored grasps on these piles in {data} (complete shards)"
        )
    out_dir = out / "grasps"
    out_dir.mkdir(parents=True, exist_ok=True)

    def row_path(k: int) -> Path:
        return out_dir / f"s{k:06d}.json"

    def action_of(i: int, dx_mm: float = 0.0) -> Action:
        return Action(
            float(cols["x_m"][i]) + 1e-3 * dx_mm,
            float(cols["y_m"][i]),
            float(cols["width_mm"][i]),
            float(cols["depth_m"][i]),
        )

    def load_row(i: int, pile: int) -> dict:
        k = int(cols["sample_index"][i])
        if row_path(k).is_file():
            return json.loads(row_path(k).read_text())
        return {
            "sample_index": k,
            "pile": pile,
            "action_sampler": str(cols["action_sampler"][i]) if "action_sampler" in cols else "uniform",
            "stored_lifted_g": float(cols["lifted_mass_g"][i]),
            "stored_load_g": float(cols["load_mass_g"][i]),
            "arms": {},
        }

    mismatches = 0
    total = sum(len(v) for v in by_pile.values()) * len(arms)
    done = sum(1 for idx in by_pile.values() for i in idx for a in arms if a in load_row(i, -1)["arms"])
    bar = tqdm(total=total, initial=done, desc=desc, unit="grasp")
    for pile, indices in by_pile.items():
        snap = snapshot.load(lay.pile_npz(pile))
        check_path = out / f"replay-pile-{pile:06d}.json"
        if not check_path.is_file():  # the nominal replay of the pile's first grasp must be exact
            with Episode(snap, cfg.episode) as ep:
                r = ep.run(action_of(indices[0]), keep_images=False)
            first = load_row(indices[0], pile)
            same = r.lifted_mass_g == first["stored_lifted_g"] and r.load_mass_g == first["stored_load_g"]
            io.atomic_write_json(
                check_path,
                {
                    "sample_index": first["sample_index"],
                    "lifted_g": r.lifted_mass_g,
                    "load_g": r.load_mass_g,
                    "same": same,
                },
            )
        mismatches += 0 if json.loads(check_path.read_text())["same"] else 1
        for name, arm in arms.items():
            todo = [i for i in indices if name not in load_row(i, pile)["arms"]]
            if not todo:
                continue
            scene, arm_snap = arm.prepare(pile, snap)
            with Episode(arm_snap, cfg.episode, scene=scene) as ep:
                for i in todo:
                    r = ep.run(action_of(i, arm.dx_mm), keep_images=False)
                    row = load_row(i, pile)
                    row["arms"][name] = {
                        "lifted_g": float(r.lifted_mass_g),
                        "load_g": float(r.load_mass_g),
                        "n_clear": int(r.n_clear),
                        "flagged": bool(r.flagged),
                        "wall_s": float(r.wall_time_s),
                    }
                    io.atomic_write_json(row_path(row["sample_index"]), row)
                    bar.update()
    bar.close()
    rows = [json.loads(f.read_text()) for f in sorted(out_dir.glob("*.json"))]
    return Rows(rows, mismatches, 0.5e3 * cfg.scene.strip.mass_kg)
