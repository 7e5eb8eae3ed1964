"""When is a pile settled? The same stored grasps on piles left to settle longer than the rest criterion
let them, each set against the grasp moved by 0.1 mm (the chaos floor), and how the piles creep meanwhile.

    python experiments/settle_sensitivity.py --data DATA/noodlesim-20k-0.3 --piles 400,401,402,403,404,405 \\
        --per-pile 4 --out RUNS/settle-sensitivity

A pile is settled when the strips' RMS vertex speed stays under ``rest_speed_m_s`` (5 mm/s) for
``rest_window_s`` (0.2 s), with the model's own damping (``noodlesim.pile.settle``). The material study
found that settling a stored pile again moves its grasps by about +4.7 g, although the strips moved only
0.6 mm: the criterion may stop while the pile still creeps. This study asks how far, and whether the lift
converges.

1. The first ``--per-pile`` unflagged stored grasps of each pile (``paired_grasps.run_arms``; each pile's
   first grasp must replay exactly on the stored pile).
2. Each pile's stored state is **continued** under the model's own physics (no damping added: what
   ``settle`` does after the drop, had its criterion not stopped it) for the longest of ``--times``
   seconds, sampling every check (5 steps, as ``settle``) the RMS vertex speed and, every 0.1 s, how far
   the strips moved from the stored state (mass-weighted RMS and max). The state at each time is kept in
   OUT/piles and the series in OUT/piles/pile-N-continued.json (a rerun reuses them).
3. Arms: ``shift`` (the stored pile, the grasp moved 0.1 mm in x: the chaos floor), ``resettled`` (the
   stored pile settled again, the drop's damping included: ``snapshot.resettled``, the material study's
   control) and ``continued T s`` for each T of ``--times``.
4. Per arm, the paired differences from the stored labels (mean with a 95% bootstrap interval, mean
   |difference|, the share changed by half a strip); each continued arm also against the one before it, so
   a lift that has converged shows differences within the chaos floor. From the speed series: when a
   stricter criterion (``--stricter-mm-s``, over the same window) would have stopped each pile.

``--physics`` runs every arm with other solver, contact or rod options set on the compiled model
(PHYSICS: friction cones and impratio, the CG tolerance, the rods' damping): does a pile come to rest
when friction sticks better? One OUT holds one physics: a rerun with another is refused. ``--creep-only`` continues the piles and reports
their creep without any grasp (a minute or two a pile).

OUT/report.md, OUT/results.json, OUT/settle-sensitivity.png (speed and displacement against time; the
paired differences per arm).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # paired_grasps, beside this script
import noodlesim  # noqa: F401, E402  (first: CPU-kernel pins and MUJOCO_GL before numpy and mujoco)
from noodlesim import io, snapshot  # noqa: E402
from noodlesim.dataset import schema  # noqa: E402
from noodlesim.plotting import pyplot, save_figure  # noqa: E402
from noodlesim.scene import CONES, Scene, build_scene  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from paired_grasps import (  # noqa: E402
    Arm,
    NoGrasps,
    add_selection_arguments,
    arm_stats,
    moved_mm,
    resettled_pile,
    run_arms,
    strip_plot,
    table,
)
from tqdm import tqdm  # noqa: E402

CHECK_STEPS = 5  # as noodlesim.pile.settle: the speed is read every 5 steps
MOVED_EVERY_S = 0.1
# --physics: options set on the compiled scene at run time ({}: as built: pyramidal cones, impratio 1, CG
# tolerance 1e-4, rod damping 0.01 s). MuJoCo's regularised friction has no exact stick state: a
# persistent tangential load slips at a steady rate, which elliptic cones with a larger impratio reduce
# (MuJoCo's modeling guide, "Slow slippage"; noslip is unsupported with flex under the discrete
# integrator). An unconverged solver leaves residual forces (tolerance), and the rods' own damping
# (flex_damping, StripConfig.damping_s) takes energy out of their bending.
PHYSICS: dict[str, dict[str, float | mujoco.mjtCone]] = {
    "as-built": {},
    "elliptic": {"cone": CONES["elliptic"]},
    "elliptic-impratio10": {"cone": CONES["elliptic"], "impratio": 10.0},
    "elliptic-impratio100": {"cone": CONES["elliptic"], "impratio": 100.0},
    "tolerance1e-6": {"tolerance": 1e-6},
    "rod-damping0.1": {"flex_damping": 0.1},
}


def with_physics(scene: Scene, physics: str) -> Scene:
    """``scene`` with the options of ``physics`` (PHYSICS) set on its compiled model: mjOption fields, and
    ``flex_damping`` on every strip. The model hash is read first, so the stored piles (compiled as built)
    still restore into it: a study's variant, not a scene of its own (a scene preset would compile the
    options and get a hash of its own)."""
    scene.model_hash  # noqa: B018  (cached before the change: the snapshots' hash check passes)
    for name, value in PHYSICS[physics].items():
        if name == "flex_damping":
            scene.model.flex_damping[:] = value
        else:
            setattr(scene.model.opt, name, value)
    return scene


def continued_name(t_s: float) -> str:
    """The name of the arm on the pile continued for ``t_s`` seconds."""
    return f"continued {t_s:g} s"


def _pile_path(out: Path, pile: int, t_s: float) -> Path:
    return out / "piles" / f"pile-{pile:06d}-continued-{t_s:g}s.npz"


def continued_piles(out: Path, pile: int, snap: snapshot.Snapshot, scene: Scene, times_s: list[float]) -> dict:
    """Continues the stored pile under its own physics to ``max(times_s)``; saves the state at each time
    (OUT/piles/pile-N-continued-Ts.npz) and returns the series (also in OUT/piles/pile-N-continued.json):
    ``t_s``, ``rms_speed_mm_s`` every check, and ``moved_t_s``, ``moved_rms_mm``, ``moved_max_mm`` every
    0.1 s. A rerun reuses them when no longer a time is asked and each asked time's state is saved."""
    series_path = out / "piles" / f"pile-{pile:06d}-continued.json"
    if series_path.is_file():
        series = json.loads(series_path.read_text())
        if series["until_s"] >= max(times_s) and all(_pile_path(out, pile, t).is_file() for t in times_s):
            return series
    scene, data = snapshot.restore(snap, scene)
    m = scene.model
    start = scene.vertex_positions(data).copy()
    total_mass = float(scene.strip_mass_kg.sum())
    dt = m.opt.timestep
    until_s = max(times_s)
    n_checks = int(round(until_s / (CHECK_STEPS * dt)))
    save_at = {int(round(t / (CHECK_STEPS * dt))): t for t in times_s}
    moved_every = max(1, int(round(MOVED_EVERY_S / (CHECK_STEPS * dt))))
    t_s, speed, moved_t, moved_rms, moved_max = [], [], [], [], []
    for k in range(1, n_checks + 1):
        for _ in range(CHECK_STEPS):
            mujoco.mj_step(m, data)
        if not np.all(np.isfinite(data.qpos)):
            raise RuntimeError(f"pile {pile}: the continued simulation diverged at +{k * CHECK_STEPS * dt:.2f} s")
        t = k * CHECK_STEPS * dt
        t_s.append(t)
        speed.append(1e3 * math.sqrt(2 * scene.kinetic_energy_j(data) / total_mass))
        if k % moved_every == 0 or k in save_at:
            moved = moved_mm(scene, start, scene.vertex_positions(data))
            moved_t.append(t)
            moved_rms.append(moved["moved_rms_mm"])
            moved_max.append(moved["moved_max_mm"])
        if k in save_at:
            report = {**snap.settle_report, "continued_s": save_at[k]}
            path = _pile_path(out, pile, save_at[k])
            path.parent.mkdir(parents=True, exist_ok=True)
            snapshot.save(path, snapshot.capture(scene, data, snap.pile_config, report))
    series = {
        "pile": pile,
        "until_s": until_s,
        "check_s": CHECK_STEPS * dt,
        "stored_rms_speed_mm_s": 1e3 * float(snap.settle_report.get("rms_speed_m_s", float("nan"))),
        "stored_settle_time_s": float(snap.settle_report.get("settle_time_s", float("nan"))),
        "t_s": t_s,
        "rms_speed_mm_s": speed,
        "moved_t_s": moved_t,
        "moved_rms_mm": moved_rms,
        "moved_max_mm": moved_max,
    }
    io.atomic_write_json(series_path, series)
    return series


def stop_time_s(t_s: list[float], speed_mm_s: list[float], threshold_mm_s: float, window_s: float) -> float | None:
    """When a rest criterion "RMS speed under ``threshold_mm_s`` for ``window_s``" would have stopped the
    continued pile (s after the stored state: the end of the first such window), or None within the series.
    At t = 0 the stored pile has just met the stored criterion, so the window counts from the first check."""
    if not t_s:
        return None
    check_s = t_s[0]
    need = max(1, int(round(window_s / check_s)))
    calm = 0
    for t, v in zip(t_s, speed_mm_s):
        calm = calm + 1 if v < threshold_mm_s else 0
        if calm >= need:
            return t
    return None


def _median_range(values: list[float]) -> str:
    if not values:
        return "-"
    return f"{np.median(values):.2f} ({min(values):.2f}-{max(values):.2f})"


def creep_lines(
    series: list[dict], times_s: list[float], stricter_mm_s: list[float], window_s: float
) -> tuple[list[str], dict]:
    """The creep table (speed and displacement at each time, median and range over piles) and the stricter
    criteria's stop times."""
    creep: dict = {"at": {}, "stricter": {}}
    lines = [
        "| continued | RMS speed mm/s | moved RMS mm | moved max mm |",
        "|---|---|---|---|",
        f"| 0 s (stored) | {_median_range([s['stored_rms_speed_mm_s'] for s in series])} | 0 | 0 |",
    ]
    for t in times_s:
        v, rms, mx = [], [], []
        for s in series:
            k = int(np.argmin(np.abs(np.array(s["t_s"]) - t)))
            j = int(np.argmin(np.abs(np.array(s["moved_t_s"]) - t)))
            v.append(s["rms_speed_mm_s"][k])
            rms.append(s["moved_rms_mm"][j])
            mx.append(s["moved_max_mm"][j])
        creep["at"][f"{t:g}"] = {"rms_speed_mm_s": v, "moved_rms_mm": rms, "moved_max_mm": mx}
        lines.append(f"| {t:g} s | {_median_range(v)} | {_median_range(rms)} | {_median_range(mx)} |")
    lines += [
        "",
        f"A stricter criterion (RMS speed under the threshold for {window_s:g} s) would have stopped each pile this "
        "long after the stored state (s; median over the piles that met it within the series):",
        "",
        "| threshold mm/s | piles that met it | median extra s | range s |",
        "|---|---|---|---|",
    ]
    for thr in stricter_mm_s:
        stops = [stop_time_s(s["t_s"], s["rms_speed_mm_s"], thr, window_s) for s in series]
        met = [x for x in stops if x is not None]
        creep["stricter"][f"{thr:g}"] = stops
        rng = f"{min(met):.2f}-{max(met):.2f}" if met else "-"
        med = f"{np.median(met):.2f}" if met else "-"
        lines.append(f"| {thr:g} | {len(met)} of {len(series)} | {med} | {rng} |")
    return lines, creep


def figure(rows: list[dict], series: list[dict], arms: list[str], path: Path, stored_mm_s: float) -> None:
    """The figure at ``path``: each pile's RMS speed (the rest criterion ``stored_mm_s`` dashed) and moved RMS
    against the time continued, and each arm's paired differences from the stored labels."""
    plt = pyplot()

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for k, s in enumerate(series):
        axes[0].plot(s["t_s"], s["rms_speed_mm_s"], lw=0.8, color=f"C{k % 10}", label=f"pile {s['pile']}")
        axes[1].plot(s["moved_t_s"], s["moved_rms_mm"], lw=1.0, color=f"C{k % 10}")
    axes[0].axhline(stored_mm_s, color="k", ls="--", lw=0.8, label="rest criterion")
    axes[0].set(yscale="log", xlabel="continued (s)", ylabel="RMS vertex speed (mm/s)", title="speed")
    axes[0].legend(fontsize=7)
    axes[1].set(xlabel="continued (s)", ylabel="moved from the stored state, RMS (mm)", title="creep")
    strip_plot(axes[2], rows, arms, lambda arm: None)
    axes[2].axhline(0, color="0.7", lw=0.8)
    axes[2].set_xticks(range(len(arms)), [a.replace("continued ", "cont.\n") for a in arms], fontsize=8)
    axes[2].set(ylabel="lifted mass - stored (g), same grasp", title="the same grasps")
    fig.suptitle(f"Piles settled longer: {len(rows)} grasps on {len(series)} piles", fontsize=11)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring); returns 1 where a pile's first grasp did not replay its
    stored labels, else 0 (``--creep-only``: 0)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_selection_arguments(p)
    p.add_argument("--times", default="0.5,2,5", help="continued settling times (s), comma-separated, 0.02-60")
    p.add_argument(
        "--stricter-mm-s", default="2.5,1.25,0.6", help="stricter rest speeds (mm/s) to time, comma-separated"
    )
    p.add_argument("--no-resettled", action="store_true", help="leave out the resettled arm")
    p.add_argument(
        "--physics",
        choices=list(PHYSICS),
        default="as-built",
        help="solver, contact or rod options of every arm (PHYSICS); one per --out",
    )
    p.add_argument("--creep-only", action="store_true", help="only the continued piles' creep series, no grasps")
    args = p.parse_args(argv)
    try:
        times_s = sorted({float(t) for t in args.times.split(",") if t.strip()})
        stricter = [float(v) for v in args.stricter_mm_s.split(",") if v.strip()]
    except ValueError:
        p.error("--times, --stricter-mm-s: comma-separated numbers")
    if not times_s or not all(0.02 <= t <= 60.0 for t in times_s):
        p.error(f"--times: each in [0.02, 60] s, got {args.times!r}")
    if not all(v > 0 for v in stricter):
        p.error(f"--stricter-mm-s: positive speeds, got {args.stricter_mm_s!r}")

    made = args.out / "config.json"
    if made.is_file():  # its continued and resettled piles and its grasps are reused: they must be this physics'
        made_with = json.loads(made.read_text()).get("physics", "as-built")
        if made_with != args.physics:
            p.error(
                f"--physics: {args.out} was made with --physics {made_with}, not {args.physics}: give another --out"
            )

    series: dict[int, dict] = {}
    scenes: dict[int, Scene] = {}

    def scene_of(pile: int, snap: snapshot.Snapshot) -> Scene:
        if pile not in scenes:
            scenes[pile] = with_physics(build_scene(snap.scene_config), args.physics)
        return scenes[pile]

    def stored(pile: int, snap: snapshot.Snapshot) -> tuple[Scene | None, snapshot.Snapshot]:
        return (None if args.physics == "as-built" else scene_of(pile, snap)), snap

    def resettled(pile: int, snap: snapshot.Snapshot) -> tuple[Scene, snapshot.Snapshot]:
        scene = scene_of(pile, snap)
        return scene, resettled_pile(args.out, pile, "resettled", snap, scene)

    def continued(t_s: float):
        def prepare(pile: int, snap: snapshot.Snapshot) -> tuple[Scene, snapshot.Snapshot]:
            scene = scene_of(pile, snap)
            series[pile] = continued_piles(args.out, pile, snap, scene, times_s)
            return scene, snapshot.load(_pile_path(args.out, pile, t_s))

        return prepare

    arms: dict[str, Arm] = {"shift": Arm(stored, dx_mm=0.1)}
    if not args.no_resettled:
        arms["resettled"] = Arm(resettled)
    arms |= {continued_name(t): Arm(continued(t)) for t in times_s}
    args.out.mkdir(parents=True, exist_ok=True)
    io.atomic_write_json(
        args.out / "config.json",
        {
            "data": str(args.data),
            "piles": args.piles,
            "per_pile": args.per_pile,
            "times_s": times_s,
            "arms": list(arms),
            "physics": args.physics,
            "creep_only": args.creep_only,
        },
    )
    if args.creep_only:
        lay = schema.Layout(args.data)
        for pile in tqdm(args.piles, desc="continued piles", unit="pile"):
            snap = snapshot.load(lay.pile_npz(pile))
            series[pile] = continued_piles(args.out, pile, snap, scene_of(pile, snap), times_s)
        ordered = [series[k] for k in sorted(series)]
        rest = snapshot.load(lay.pile_npz(args.piles[0])).pile_config
        creep, creep_stats = creep_lines(ordered, times_s, stricter, rest.rest_window_s)
        text = "\n".join(
            [f"{len(ordered)} piles continued, physics {args.physics}; no grasps (--creep-only)", "", *creep]
        )
        io.atomic_write_json(args.out / "results.json", {"creep": creep_stats, "physics": args.physics})
        (args.out / "report.md").write_text(text + "\n")
        figure([], ordered, [], args.out / "settle-sensitivity.png", 1e3 * rest.rest_speed_m_s)
        print(text)
        return 0
    try:
        result = run_arms(args.data, args.out, args.piles, args.per_pile, arms, "settle sensitivity")
    except NoGrasps as e:
        p.error(str(e))
    rows = [r for r in result.rows if r["pile"] in args.piles]
    for pile in sorted({r["pile"] for r in rows} - set(series)):  # every arm's rows were there: read the series
        path = args.out / "piles" / f"pile-{pile:06d}-continued.json"
        series[pile] = json.loads(path.read_text())
    ordered = [series[k] for k in sorted(series)]
    stats = {a: arm_stats(rows, a, result.half_strip_g) for a in arms}
    steps: dict[str, dict] = {}
    before: str | None = None
    for t in times_s:
        steps[f"{continued_name(t)} - {before or 'stored'}"] = arm_stats(
            rows, continued_name(t), result.half_strip_g, before
        )
        before = continued_name(t)
    rest = snapshot.load(args.data / "piles" / f"pile-{ordered[0]['pile']:06d}.npz").pile_config
    creep, creep_stats = creep_lines(ordered, times_s, stricter, rest.rest_window_s)
    lines = [
        f"{len(rows)} grasps on {len(ordered)} piles; nominal replays not reproduced: {result.replay_mismatches}; "
        f"half a strip = {result.half_strip_g:.2f} g; rest criterion of the stored piles: RMS speed under "
        f"{1e3 * rest.rest_speed_m_s:g} mm/s for {rest.rest_window_s:g} s; physics {args.physics}",
        "",
        "Against the stored labels:",
        "",
        *table(stats, "stored"),
        "",
        "Each continued arm against the one before it (converged: within the shift's changes):",
        "",
        *table(steps, "before"),
        "",
        "How the piles creep after the stored state (median and range over the piles):",
        "",
        *creep,
    ]
    text = "\n".join(lines)
    io.atomic_write_json(
        args.out / "results.json",
        {"arms": stats, "steps": steps, "creep": creep_stats, "replay_mismatches": result.replay_mismatches},
    )
    (args.out / "report.md").write_text(text + "\n")
    figure(rows, ordered, list(arms), args.out / "settle-sensitivity.png", 1e3 * rest.rest_speed_m_s)
    print(text)
    return 1 if result.replay_mismatches else 0


if __name__ == "__main__":
    sys.exit(main())
