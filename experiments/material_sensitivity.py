"""How much do a grasp's outcomes depend on the strips' material, against the chaos floor? The same stored
grasps on the same settled piles, with the strips' friction or stiffness changed, or made to differ from
strip to strip (StripConfig's spreads), each set against the grasp moved by 0.1 mm.

    python experiments/material_sensitivity.py --data DATA/noodlesim-20k-0.3 --piles 200,201,202,203,204,205 \\
        --per-pile 4 --out RUNS/material-sensitivity

1. The first ``--per-pile`` unflagged stored grasps of each pile of ``--piles`` (whatever they lifted, so
   the selection does not lean on the outcome). The nominal outcome is the stored one; each pile's first
   grasp is simulated again under the nominal materials and must reproduce it (the replay is exact).
2. Every arm re-runs those grasps (``noodlesim.episode.Episode``, the dataset's episode config):
   - ``shift``: the nominal strips, the grasp moved 0.1 mm in x (``ARMS``): the chaos floor;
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
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))  # paired_grasps, beside this script
import noodlesim  # noqa: F401, E402  (first: CPU-kernel pins and MUJOCO_GL before numpy and mujoco)
from noodlesim import io, snapshot  # noqa: E402
from noodlesim.config import SceneConfig  # noqa: E402
from noodlesim.plotting import pyplot, save_figure  # noqa: E402
from noodlesim.scene import Scene, build_scene  # noqa: E402

from paired_grasps import (  # noqa: E402
    Arm,
    NoGrasps,
    add_selection_arguments,
    arm_stats,
    resettled_pile,
    run_arms,
    strip_plot,
    table,
)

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


CONTROL = "resettled"  # the baseline of the resettled arms: the nominal pile settled again


def baseline_of(arm: str) -> str | None:
    """What an arm is paired with: the resettled control for a resettled material arm, else the stored label."""
    return CONTROL if arm.endswith(" resettled") else None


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
        *table(stats, "stored"),
        "",
        f"Resettled material arms against the resettled control ({CONTROL!r}):",
        "",
        *table(paired, "control"),
    ]
    return "\n".join(lines), {"against_stored": stats, "against_control": paired}


def figure(rows: list[dict], path: Path) -> None:
    """Left: the arms on the stored pile against the stored labels; right: the resettled arms against the
    resettled control (and the control against the stored labels). Grey: the 0.1 mm shift in both."""
    plt = pyplot()

    in_place = [a for a in ARMS if not ARMS[a][2]]
    settled = ["shift", CONTROL] + [a for a in ARMS if baseline_of(a) == CONTROL]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, arms, title in (
        (axes[0], in_place, "on the stored pile: arm - stored"),
        (axes[1], settled, "pile settled again: arm - resettled control"),
    ):
        strip_plot(ax, rows, arms, baseline_of)
        ax.axhline(0, color="0.7", lw=0.8)
        labels = [a.replace(" resettled", "") if a != CONTROL else "resettled\n- stored" for a in arms]
        ax.set_xticks(range(len(arms)), labels, fontsize=8, rotation=20)
        ax.set_title(title, fontsize=10)
    axes[0].set_ylabel("lifted mass difference (g), same grasp")
    grasps = len({(r["pile"], r["sample_index"]) for r in rows})
    piles = len({r["pile"] for r in rows})
    fig.suptitle(
        f"Material changes against a 0.1 mm shift of the grasp (grey): {grasps} grasps on {piles} piles", fontsize=11
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring); returns 1 where a pile's first grasp did not replay its
    stored labels, else 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_selection_arguments(p)
    p.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated, of: {', '.join(ARMS)}")
    args = p.parse_args(argv)
    piles = args.piles
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    unknown = [a for a in arms if a not in ARMS]
    if unknown:
        p.error(f"--arms: unknown {', '.join(unknown)}; known: {', '.join(ARMS)}")

    def prepare(arm: str):
        _, changes, settle_again = ARMS[arm]

        def pile_of(pile: int, snap: snapshot.Snapshot) -> tuple[Scene, snapshot.Snapshot]:
            scene_config = arm_scene(snap.scene_config, changes)
            scene = build_scene(scene_config)
            arm_snap = snapshot.with_materials(snap, scene_config, scene) if changes else snap
            if settle_again:
                arm_snap = resettled_pile(args.out, pile, arm, arm_snap, scene)
            return scene, arm_snap

        return pile_of

    args.out.mkdir(parents=True, exist_ok=True)
    io.atomic_write_json(
        args.out / "config.json",
        {"data": str(args.data), "piles": piles, "per_pile": args.per_pile, "arms": {a: ARMS[a] for a in arms}},
    )
    try:
        result = run_arms(
            args.data,
            args.out,
            piles,
            args.per_pile,
            {a: Arm(prepare(a), dx_mm=ARMS[a][0]) for a in arms},
            "material sensitivity",
        )
    except NoGrasps as e:
        p.error(str(e))
    rows, mismatches, half = result.rows, result.replay_mismatches, result.half_strip_g
    text, stats = report(rows, half, mismatches)
    io.atomic_write_json(args.out / "results.json", {"arms": stats, "replay_mismatches": mismatches})
    (args.out / "report.md").write_text(text + "\n")
    figure(rows, args.out / "material-sensitivity.png")
    print(text)
    return 1 if mismatches else 0


if __name__ == "__main__":
    sys.exit(main())
