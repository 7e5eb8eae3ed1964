"""How much do a grasp's outcomes depend on the strips' material, against the chaos floor? The same stored
grasps on the same settled piles, with the strips' friction or stiffness changed, or made to differ from
strip to strip (StripConfig's spreads), each set against the grasp moved by 0.1 mm.

    python experiments/material_sensitivity.py --data DATA/noodlesim-20k-0.3 --piles 200,201,202,203,204,205 \\
        --per-pile 4 --out RUNS/material-sensitivity

1. The first ``--per-pile`` unflagged stored grasps of each pile of ``--piles`` (whatever they lifted, so
   the selection does not lean on the outcome). The nominal outcome is the stored one; each pile's first
   grasp is simulated again under the nominal materials and must reproduce it (the replay is exact).
2. Every arm re-runs those grasps (``noodlesim.episode.Episode``, the dataset's episode config):
   - ``shift``: the nominal strips, the grasp moved ``--shift-mm`` in x: the chaos floor;
   - material arms: the pile's exact state carried into a scene whose strips differ only in material
     (``noodlesim.snapshot.with_materials``). The pile was settled under the nominal material, so a
     slipperier or softer pile may slump while the gripper descends;
   - ``... resettled``: the same, but the pile first settled again in the arm's materials
     (``noodlesim.snapshot.resettled``, kept in OUT/piles with how far the strips moved), so the grasp
     meets a pile at rest in them. ``resettled`` alone settles the nominal pile again: what settling
     again does by itself.
3. Per arm, over the grasps: the mean paired difference from the nominal label (g) with a 95% bootstrap
   interval, the mean |difference|, the share changed by half a strip or more, and the same for the load
   label; the resettled material arms also against the resettled control. An arm whose mean
   |difference| is within the chaos floor's changes grasps no more than a 0.1 mm shift does.

One JSON per grasp and arm in OUT/grasps (a rerun completes an interrupted run), then OUT/report.md,
OUT/results.json and OUT/material-sensitivity.png (each arm's paired differences beside the shift's).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import noodlesim  # noqa: F401  (first: CPU-kernel pins and MUJOCO_GL before numpy and mujoco)
from noodlesim import io, snapshot
from noodlesim.action import Action
from noodlesim.cli_options import comma_ints, int_in
from noodlesim.config import SceneConfig
from noodlesim.dataset import schema
from noodlesim.dataset.generate import config_from_info
from noodlesim.dataset.summarize import first_grasps, read_scalars
from noodlesim.episode import Episode
from noodlesim.scene import build_scene

import numpy as np
from tqdm import tqdm

# arm -> (x shift in mm, StripConfig changes as factors on the nominal value or spreads, settle the pile
# again in the arm's materials before the grasps)
ARMS: dict[str, tuple[float, dict[str, float], bool]] = {
    "shift": (0.1, {}, False),
    "friction x0.75": (0.0, {"friction": 0.75}, False),
    "friction x1.25": (0.0, {"friction": 1.25}, False),
    "stiffness x0.5": (0.0, {"young_pa": 0.5}, False),
    "stiffness x2": (0.0, {"young_pa": 2.0}, False),
    "strips differ": (0.0, {"mass_spread": 0.1, "friction_spread": 0.3, "young_spread": 0.3}, False),
    "resettled": (0.0, {}, True),
    "friction x0.75 resettled": (0.0, {"friction": 0.75}, True),
    "friction x1.25 resettled": (0.0, {"friction": 1.25}, True),
    "stiffness x0.5 resettled": (0.0, {"young_pa": 0.5}, True),
    "stiffness x2 resettled": (0.0, {"young_pa": 2.0}, True),
    "strips differ resettled": (0.0, {"mass_spread": 0.1, "friction_spread": 0.3, "young_spread": 0.3}, True),
}
SCALED = ("friction", "young_pa")  # arm values that multiply the nominal; the others are set as given


def arm_scene(nominal: SceneConfig, changes: dict[str, float]) -> SceneConfig:
    """The nominal scene with an arm's strip changes (factors on SCALED fields, the rest set)."""
    strip = nominal.strip
    values: dict[str, Any] = {k: getattr(strip, k) * v if k in SCALED else v for k, v in changes.items()}
    return dataclasses.replace(nominal, strip=dataclasses.replace(strip, **values))


def resettled_pile(out: Path, pile: int, arm: str, snap: snapshot.Snapshot, scene) -> snapshot.Snapshot:
    """The arm's pile settled again (``snapshot.resettled``), kept in OUT/piles so a rerun reuses it; the
    settling's report and how far the strips moved (mm: max and mass-weighted RMS) in its JSON."""
    path = out / "piles" / f"pile-{pile:06d}-{arm.replace(' ', '-')}.npz"
    if path.is_file():
        return snapshot.load(path)
    before = scene.vertex_positions(snapshot.restore(snap, scene)[1])
    settled = snapshot.resettled(snap, scene)
    after = scene.vertex_positions(snapshot.restore(settled, scene)[1])
    moved = np.linalg.norm(after - before, axis=-1)
    w = scene.vertex_mass_kg
    report = settled.settle_report["resettle"] | {
        "moved_max_mm": float(1e3 * moved.max()),
        "moved_rms_mm": float(1e3 * np.sqrt((w * moved**2).sum() / w.sum())),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    io.atomic_write_json(path.with_suffix(".json"), report)
    snapshot.save(path, settled)
    return settled


def bootstrap_mean_ci(x: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (reps, len(x)))].mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


CONTROL = "resettled"  # the baseline of the resettled arms: the nominal pile settled again


def _label(row: dict, arm: str | None, label: str) -> float:
    """A row's label (``lifted`` or ``load``, g): the stored one (``arm`` None) or an arm's."""
    return row[f"stored_{label}_g"] if arm is None else row["arms"][arm][f"{label}_g"]


def _ran(row: dict, arm: str | None) -> bool:
    return arm is None or (arm in row["arms"] and not row["arms"][arm]["flagged"])


def baseline_of(arm: str) -> str | None:
    """What an arm is paired with: the resettled control for a resettled material arm, else the stored label."""
    return CONTROL if arm.endswith(" resettled") else None


def arm_stats(rows: list[dict], arm: str, half_strip_g: float, baseline: str | None = None) -> dict:
    """Paired differences of ``arm`` from ``baseline`` (None: the stored labels; else another arm) over the
    grasps where both ran unflagged."""
    ok = [r for r in rows if _ran(r, arm) and _ran(r, baseline)]
    out: dict = {
        "baseline": baseline or "stored",
        "grasps": len(ok),
        "flagged": sum(1 for r in rows if arm in r["arms"] and r["arms"][arm]["flagged"]),
    }
    for label in ("lifted", "load"):
        d = np.array([_label(r, arm, label) - _label(r, baseline, label) for r in ok])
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
            "arm_mean_g": float(np.mean([_label(r, arm, label) for r in ok])),
            "nominal_mean_g": float(np.mean([_label(r, baseline, label) for r in ok])),
        }
    return out


def _table(stats: dict[str, dict], baseline_name: str) -> list[str]:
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


def report(rows: list[dict], half_strip_g: float, replay_mismatches: int) -> tuple[str, dict]:
    """Two tables: every arm against the stored labels, then each resettled material arm against the
    resettled control (the same grasps on the nominal pile settled again)."""
    stats = {arm: arm_stats(rows, arm, half_strip_g) for arm in ARMS}
    paired = {arm: arm_stats(rows, arm, half_strip_g, CONTROL) for arm in ARMS if baseline_of(arm) == CONTROL}
    lines = [
        f"{len(rows)} grasps on {len({r['pile'] for r in rows})} piles; nominal replays not reproduced: "
        f"{replay_mismatches}; half a strip = {half_strip_g:.2f} g",
        "",
        "Against the stored labels:",
        "",
        *_table(stats, "stored"),
        "",
        f"Resettled material arms against the resettled control ({CONTROL!r}):",
        "",
        *_table(paired, "control"),
    ]
    return "\n".join(lines), {"against_stored": stats, "against_control": paired}


def figure(rows: list[dict], path: Path) -> None:
    """Left: the arms on the stored pile against the stored labels; right: the resettled arms against the
    resettled control (and the control against the stored labels). Grey: the 0.1 mm shift in both."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    in_place = [a for a in ARMS if not ARMS[a][2]]
    settled = ["shift", CONTROL] + [a for a in ARMS if baseline_of(a) == CONTROL]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, arms, title in (
        (axes[0], in_place, "on the stored pile: arm - stored"),
        (axes[1], settled, "pile settled again: arm - resettled control"),
    ):
        for k, arm in enumerate(arms):
            base = baseline_of(arm)
            d = np.array(
                [_label(r, arm, "lifted") - _label(r, base, "lifted") for r in rows if _ran(r, arm) and _ran(r, base)]
            )
            if not len(d):
                continue
            jitter = np.random.default_rng(k).uniform(-0.18, 0.18, len(d))
            ax.scatter(k + jitter, d, s=14, alpha=0.7, color="0.45" if arm == "shift" else f"C{k % 10}")
            ax.plot([k - 0.3, k + 0.3], [d.mean()] * 2, color="k", lw=1.5)
        ax.axhline(0, color="0.7", lw=0.8)
        labels = [a.replace(" resettled", "") if a != CONTROL else "resettled\n- stored" for a in arms]
        ax.set_xticks(range(len(arms)), labels, fontsize=8, rotation=20)
        ax.set_title(title, fontsize=10)
    axes[0].set_ylabel("lifted mass difference (g), same grasp")
    fig.suptitle("Material changes against a 0.1 mm shift of the grasp (grey): 24 grasps on 6 piles", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--piles", type=comma_ints, required=True, help="pile indices, comma-separated")
    p.add_argument("--per-pile", type=int_in(1, 1000), default=4)
    p.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated, of: {', '.join(ARMS)}")
    args = p.parse_args(argv)
    piles = args.piles
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    unknown = [a for a in arms if a not in ARMS]
    if unknown:
        p.error(f"--arms: unknown {', '.join(unknown)}; known: {', '.join(ARMS)}")
    info, cols, _ = read_scalars(args.data)
    cfg = config_from_info(info)
    lay = schema.Layout(args.data)
    by_pile = first_grasps(cols, piles, args.per_pile)
    if not by_pile:
        p.error(
            f"--piles {','.join(map(str, piles))}: no unflagged stored grasps on these piles in {args.data} (complete shards)"
        )
    out_dir = args.out / "grasps"
    out_dir.mkdir(parents=True, exist_ok=True)
    io.atomic_write_json(
        args.out / "config.json",
        {"data": str(args.data), "piles": piles, "per_pile": args.per_pile, "arms": {a: ARMS[a] for a in arms}},
    )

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
    bar = tqdm(total=total, initial=done, desc="material sensitivity", unit="grasp")
    for pile, indices in by_pile.items():
        snap = snapshot.load(lay.pile_npz(pile))
        check_path = args.out / f"replay-pile-{pile:06d}.json"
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
        for arm in arms:
            todo = [i for i in indices if arm not in load_row(i, pile)["arms"]]
            if not todo:
                continue
            dx_mm, changes, settle_again = ARMS[arm]
            scene_config = arm_scene(snap.scene_config, changes)
            scene = build_scene(scene_config)
            arm_snap = snapshot.with_materials(snap, scene_config, scene) if changes else snap
            if settle_again:
                arm_snap = resettled_pile(args.out, pile, arm, arm_snap, scene)
            with Episode(arm_snap, cfg.episode, scene=scene) as ep:
                for i in todo:
                    r = ep.run(action_of(i, dx_mm), keep_images=False)
                    row = load_row(i, pile)
                    row["arms"][arm] = {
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
    half = 0.5e3 * cfg.scene.strip.mass_kg
    text, stats = report(rows, half, mismatches)
    io.atomic_write_json(args.out / "results.json", {"arms": stats, "replay_mismatches": mismatches})
    (args.out / "report.md").write_text(text + "\n")
    figure(rows, args.out / "material-sensitivity.png")
    print(text)
    return 1 if mismatches else 0


if __name__ == "__main__":
    sys.exit(main())
