"""Strip variants side by side: cost, pile, outcome statistics, tangling and chaos (scene 0.3 choice).

    python experiments/bench_fidelity.py --out runs/fidelity            # all four variants
    python experiments/bench_fidelity.py --out runs/fidelity --report-only

Variants are scene presets (``noodlesim.config.SCENE_PRESETS``): (a) ``0.2``, today's stiff 3 mm
strip; (b) ``drape``, the 3 mm strip with the thin band's bending length; (c) ``drape-curl``, (b) plus
the rest curl of a cut band; (d) ``thin-band``, the real 8 x 1.2 mm band (1.1 g, 375 strips for the
same pile mass), curled, the reference. (e) and (f) are (c) and (d) under elliptic friction cones with
impratio 10 (``--friction-cone elliptic --impratio 10``), whose piles creep a tenth as fast
(docs/results/2026-12-24-settle-sensitivity.md); not in the default run. Every variant gets the same
pile seeds and the same random actions (the dataset's own sampler,
``noodlesim.dataset.generate.sample_action``, seeded per grasp).

Per variant it prints the pile's settle time, grasp steps/s and seconds per grasp (CPU seconds of
the single-threaded worker, so that variants run beside other jobs compare fairly), pile depth (90th
percentile of the strips' highest points), flagged episodes per 100, the share of empty grasps and
of grasps in 10-80 g, dangling strips per grasp, the share of grasps that lift a strip with no vertex
under the finger circle (lifted by entanglement), and the chaos floor: the mean |label change| and
the share that changes by half a strip or more when the grasp moves 0.1 mm in x. Also the mean lift over a
3 x 3 width x depth grid, and for each variant the held bundle seen from the side at the end of the
hold (a free camera that follows the gripper). Results are kept per (variant, pile) in ``--out``, so
an interrupted run resumes where it stopped; ``--report-only`` rebuilds the table and figures, and
``--reference`` measures the distances to another variant than d (f: the thin band under elliptic cones).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from multiprocessing import get_context
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import noodlesim  # noqa: E402,F401
from noodlesim import snapshot  # noqa: E402
from noodlesim.action import Action  # noqa: E402
from noodlesim.config import PileConfig, SceneConfig, scene_preset  # noqa: E402
from noodlesim.dataset.generate import pile_seed, sample_action, sample_seed  # noqa: E402
from noodlesim.episode import Episode, EpisodeConfig, FinalState, classify_strips  # noqa: E402
from noodlesim.io import atomic_write_bytes  # noqa: E402
from noodlesim.pile import make_pile  # noqa: E402
from noodlesim.plotting import pyplot, save_figure  # noqa: E402
from noodlesim.sample import encode_rgb_png  # noqa: E402
from noodlesim.scene import GRIPPER_PREFIX  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

VARIANTS = {
    "a": "0.2",
    "b": "drape",
    "c": "drape-curl",
    "d": "thin-band",
    "e": "drape-curl+elliptic10",
    "f": "thin-band+elliptic10",
}
# A variant's name: a preset, or a preset + these physics changes.
PHYSICS_CHANGES: dict[str, dict[str, Any]] = {"elliptic10": {"cone": "elliptic", "impratio": 10.0}}


def variant_config(variant: str) -> SceneConfig:
    """The scene of ``variant`` (VARIANTS): its preset, with the physics changes its name adds."""
    preset, *changes = VARIANTS[variant].split("+")
    config = scene_preset(preset)
    for change in changes:
        config = dataclasses.replace(config, physics=dataclasses.replace(config.physics, **PHYSICS_CHANGES[change]))
    return config


SHIFT_M = 1e-4
# The held-bundle picture: this grasp on pile 0 of every variant.
PICTURE_ACTION = Action(x_m=0.0, y_m=0.0, width_mm=70.0, depth_m=0.035)


def _grasp_row(ep: Episode, action: Action, start_xyz: np.ndarray) -> dict:
    """Runs one grasp; its labels plus the tangle measure from the final and the start vertex positions."""
    held = FinalState()
    t0, c0 = time.perf_counter(), time.process_time()
    r = ep.run(action, keep_images=False, recorder=held)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    row = {k: v for k, v in r.labels().items() if k not in ("phase_wall_s",)}
    row["wall_s"], row["cpu_s"] = wall, cpu
    row["steps"] = int(round(r.sim_time_s / ep.scene.model.opt.timestep))
    row["flagged"] = bool(r.flagged)
    untouched = 0
    if not r.flagged:
        assert held.scene is not None and held.data is not None, "an unflagged episode ran its steps"
        clear, _ = classify_strips(held.scene.vertex_positions(held.data), ep.pile_top_z_m, ep.config.clear_margin_m)
        radius = action.width_mm / 2000.0
        inside = np.hypot(start_xyz[..., 0] - action.x_m, start_xyz[..., 1] - action.y_m) < radius
        untouched = int(np.sum(clear & ~inside.any(axis=1)))
    row["clear_outside_circle"] = untouched
    return row


def _picture(ep: Episode, path: Path) -> None:
    """The held bundle at the end of the hold, from the side, with a camera that follows the gripper."""
    final = FinalState()
    ep.run(PICTURE_ACTION, keep_images=False, recorder=final)
    assert final.scene is not None and final.data is not None, "the picture's grasp ran no step"
    m, d = final.scene.model, final.data
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    tcp = d.xpos[m.body(f"{GRIPPER_PREFIX}carriage_z").id]
    cam.lookat[:] = [tcp[0], tcp[1], 0.5 * tcp[2]]
    cam.distance, cam.azimuth, cam.elevation = 0.55, 90.0, -12.0
    with mujoco.Renderer(m, 480, 640) as renderer:
        renderer.update_scene(d, camera=cam)
        atomic_write_bytes(path, encode_rgb_png(renderer.render()))  # whole or not at all: _figures reads it


def run_task(args: tuple) -> str:
    """One (variant, pile): build the pile, run its grasps; a failure is written down, not raised."""
    variant, pile_index = args[:2]
    try:
        return _run_task(*args)
    except Exception as e:  # noqa: BLE001  (kept in the output folder; the other tasks go on)
        path = Path(args[-1]) / f"{variant}_pile{pile_index}.error"
        path.write_text(f"{type(e).__name__}: {e}\n")
        return str(path)


def _run_task(variant: str, pile_index: int, grasps: int, chaos: int, seed: int, out: str) -> str:
    path = Path(out) / f"{variant}_pile{pile_index}.json"
    if path.exists():
        return str(path)
    config = variant_config(variant)
    pile_cfg = PileConfig(seed=pile_seed(seed, pile_index))
    t0, c0 = time.perf_counter(), time.process_time()
    pile = make_pile(config, pile_cfg, progress=False)
    settle_wall, settle_cpu = time.perf_counter() - t0, time.process_time() - c0
    snap = snapshot.capture(pile.scene, pile.data, pile_cfg)
    top = pile.scene.vertex_positions(pile.data)[..., 2].max(axis=1)
    result: dict[str, Any] = {
        "variant": variant,
        "preset": VARIANTS[variant],
        "pile": pile_index,
        "settle_wall_s": settle_wall,
        "settle_cpu_s": settle_cpu,
        "settle": pile.report.to_dict(),
        "pile_top_p90_m": float(np.percentile(top, 90)),
        "strips": config.strips,
        "strip_mass_g": 1e3 * config.strip.mass_kg,
        "grasps": [],
        "chaos": [],
    }
    episode_cfg = EpisodeConfig()
    with Episode(snap, episode_cfg) as ep:
        start_xyz = ep.scene.vertex_positions(snapshot.restore(snap, ep.scene)[1])
        for j in range(grasps):
            k = pile_index * grasps + j
            action = sample_action(episode_cfg.action_space, config.bin, sample_seed(seed, k))
            row = _grasp_row(ep, action, start_xyz)
            result["grasps"].append(row)
            if j < chaos:
                moved = Action(
                    x_m=action.x_m + SHIFT_M, y_m=action.y_m, width_mm=action.width_mm, depth_m=action.depth_m
                )
                result["chaos"].append(
                    {"base": row["lifted_mass_g"], "shifted": _grasp_row(ep, moved, start_xyz)["lifted_mass_g"]}
                )
        if pile_index == 0:
            _picture(ep, Path(out) / f"bundle_{variant}.png")
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result))
    tmp.replace(path)
    return str(path)


def summarize(out: Path, variants: list[str]) -> list[dict]:
    """One table row per variant with results in ``out`` (in ``variants``' order); prints each failed task's note."""
    rows = []
    for v in variants:
        for err in sorted(out.glob(f"{v}_pile*.error")):
            print(f"note: {err.name}: {err.read_text().strip()}")
        files = sorted(out.glob(f"{v}_pile*.json"))
        if files:
            rows.append(_variant_row(v, [json.loads(f.read_text()) for f in files]))
    return rows


def split_half_distance(out: Path, variant: str) -> dict[str, float] | None:
    """The outcome distance (components) between the first and the second half of a variant's piles: how
    far two samples of the same physics lie apart at this many grasps (the floor for distance_to_reference)."""
    parts = [json.loads(f.read_text()) for f in sorted(out.glob(f"{variant}_pile*.json"))]
    if len(parts) < 2:
        return None
    half = len(parts) // 2
    return distance_components(_variant_row(variant, parts[:half]), _variant_row(variant, parts[half:]))


def _variant_row(v: str, parts: list[dict]) -> dict:
    """One variant's table row from its (variant, pile) results."""
    grasps = [g for p in parts for g in p["grasps"]]
    ok = [g for g in grasps if not g["flagged"]]
    body = np.array([g["lifted_mass_g"] for g in ok])
    strip_g = parts[0]["strip_mass_g"]
    chaos = np.array([[c["base"], c["shifted"]] for p in parts for c in p["chaos"]], dtype=float).reshape(-1, 2)
    chaos = chaos[np.all(np.isfinite(chaos), axis=1)]
    diff = np.abs(chaos[:, 0] - chaos[:, 1]) if len(chaos) else np.array([np.nan])
    width = np.array([g["action"]["width_mm"] for g in ok])
    depth = np.array([1e3 * g["action"]["depth_m"] for g in ok])
    grid = np.full((3, 3), np.nan)
    wi = np.clip(((width - 30.0) / 50.0 * 3).astype(int), 0, 2)
    di = np.clip(((depth - 2.5) / 52.5 * 3).astype(int), 0, 2)
    for a in range(3):
        for b in range(3):
            sel = (wi == a) & (di == b)
            if sel.any():
                grid[a, b] = body[sel].mean()
    return {
        "variant": v,
        "preset": parts[0]["preset"],
        "piles": len(parts),
        "grasps": len(grasps),
        "strips": parts[0]["strips"],
        "strip_mass_g": strip_g,
        # CPU seconds of the single-threaded worker: fair between variants run beside other jobs
        "settle_cpu_s": float(np.mean([p["settle_cpu_s"] for p in parts])),
        # piles of which a drop batch did not meet the rest criterion within max_settle_s (grasped all the same)
        "unsettled_piles": int(sum(not p["settle"]["settled"] for p in parts)),
        "steps_per_s": float(sum(g["steps"] for g in grasps) / sum(g["cpu_s"] for g in grasps)),
        "s_per_grasp": float(np.mean([g["cpu_s"] for g in grasps])),
        "wall_s_per_grasp": float(np.mean([g["wall_s"] for g in grasps])),
        "pile_top_p90_mm": 1e3 * float(np.mean([p["pile_top_p90_m"] for p in parts])),
        "flagged_per_100": 100.0 * (len(grasps) - len(ok)) / len(grasps),
        "share_empty": float(np.mean(body == 0.0)),
        "share_10_80_g": float(np.mean((body >= 10.0) & (body <= 80.0))),
        "mean_lift_g": float(body.mean()),
        "p90_lift_g": float(np.percentile(body, 90)),
        "dangling_per_grasp": float(np.mean([g["n_dangling"] for g in ok])),
        "share_lift_outside_circle": float(np.mean([g["clear_outside_circle"] > 0 for g in ok])),
        "chaos_grasps": int(len(chaos)),
        "chaos_mean_abs_g": float(diff.mean()),
        "chaos_share_ge_strip": float(np.mean(diff >= 0.5 * strip_g)) if len(chaos) else math.nan,
        "grid_mean_lift_g": grid.tolist(),
        "lifted_mass_g": body.tolist(),
    }


def in_strips(row: dict) -> dict:
    """The row with every lifted mass counted in strips (mass / strip mass): granularity taken out."""
    k = 1.0 / row["strip_mass_g"]
    return dict(
        row,
        lifted_mass_g=[k * m for m in row["lifted_mass_g"]],
        mean_lift_g=k * row["mean_lift_g"],
        grid_mean_lift_g=(k * np.array(row["grid_mean_lift_g"])).tolist(),
    )


def distance_components(row: dict, ref: dict) -> dict[str, float]:
    """How far a variant's outcomes lie from the reference's: the Kolmogorov-Smirnov distance between the
    lifted-mass distributions, the differences in empty share and in 10-80 g share, and the mean
    absolute difference of the width x depth mean-lift grid scaled by the reference's mean lift."""
    a, b = np.sort(row["lifted_mass_g"]), np.sort(ref["lifted_mass_g"])
    grid = np.concatenate([a, b])
    ks = float(
        np.max(
            np.abs(np.searchsorted(a, grid, side="right") / len(a) - np.searchsorted(b, grid, side="right") / len(b))
        )
    )
    g = np.nanmean(np.abs(np.array(row["grid_mean_lift_g"]) - np.array(ref["grid_mean_lift_g"]))) / max(
        ref["mean_lift_g"], 1e-9
    )
    return {
        "ks": ks,
        "empty": abs(row["share_empty"] - ref["share_empty"]),
        "10_80_g": abs(row["share_10_80_g"] - ref["share_10_80_g"]),
        "grid": float(g),
    }


def distance_to_reference(row: dict, ref: dict) -> float:
    """The sum of :func:`distance_components`."""
    return float(sum(distance_components(row, ref).values()))


# (elliptic variant, the same strip under pyramidal cones)
FRICTION_PAIRS = (("e", "c"), ("f", "d"))


def friction_lines(out: Path, rows: list[dict]) -> list[str]:
    """Each elliptic variant against its pyramidal twin (FRICTION_PAIRS, where both ran): the distance
    components, each variant's split-half floor, and the ratio of CPU seconds per grasp and per settle."""
    by = {r["variant"]: r for r in rows}
    pairs = [(x, y) for x, y in FRICTION_PAIRS if x in by and y in by]
    if not pairs:
        return []
    lines = [
        "",
        "The friction model: elliptic cones with impratio 10 against the same strip under pyramidal cones "
        "(distance components as above; each variant's split halves are the sampling floor):",
        "",
        "| variants | ks | empty | 10_80_g | grid | total | CPU s per grasp, ratio | settle CPU s, ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for x, y in pairs:
        comps = [(f"{x} against {y}", distance_components(by[x], by[y]))]
        comps += [(f"{v}, half vs half", f) for v in (y, x) if (f := split_half_distance(out, v)) is not None]
        for i, (name, c) in enumerate(comps):
            cost = ["-", "-"]
            if i == 0:
                cost = [
                    f"{by[x]['s_per_grasp'] / by[y]['s_per_grasp']:.2f}",
                    f"{by[x]['settle_cpu_s'] / by[y]['settle_cpu_s']:.2f}",
                ]
            cells = [f"{v:.3f}" for v in c.values()] + [f"{sum(c.values()):.3f}", *cost]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def report(out: Path, rows: list[dict], reference: str = "d") -> str:
    """The table, the figures, table.md and summary.json; distances are to variant ``reference``."""
    ref = next((r for r in rows if r["variant"] == reference), None)
    base = next((r for r in rows if r["variant"] == "a"), None)
    cols = [
        ("variant", "{}"),
        ("preset", "{}"),
        ("strips", "{}"),
        ("grasps", "{}"),
        ("settle_cpu_s", "{:.0f}"),
        ("unsettled_piles", "{}"),
        ("steps_per_s", "{:.0f}"),
        ("s_per_grasp", "{:.1f}"),
        ("pile_top_p90_mm", "{:.0f}"),
        ("flagged_per_100", "{:.1f}"),
        ("share_empty", "{:.2f}"),
        ("share_10_80_g", "{:.2f}"),
        ("mean_lift_g", "{:.1f}"),
        ("p90_lift_g", "{:.1f}"),
        ("dangling_per_grasp", "{:.1f}"),
        ("share_lift_outside_circle", "{:.2f}"),
        ("chaos_mean_abs_g", "{:.1f}"),
        ("chaos_share_ge_strip", "{:.2f}"),
    ]
    head = [c for c, _ in cols] + ["cost_vs_0.2", f"distance_to_{reference}"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f.format(r[c]) for c, f in cols]
        cells.append(f"{r['s_per_grasp'] / base['s_per_grasp']:.2f}" if base else "n/a")
        cells.append(f"{distance_to_reference(r, ref):.3f}" if ref else "n/a")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Mean lift (g) over width (rows: 30-47, 47-63, 63-80 mm) x depth (columns: 2.5-20, 20-38, 38-55 mm):",
        "",
    ]
    for r in rows:
        grid = np.array(r["grid_mean_lift_g"])
        lines.append(
            f"- {r['variant']} ({r['preset']}): " + " / ".join(", ".join(f"{x:.1f}" for x in row) for row in grid)
        )
    if ref:
        lines += [
            "",
            f"Distance to {reference} by component (KS of the lifted mass, |difference| of the empty and 10-80 g "
            f"shares, grid MAE / {reference}'s mean lift):",
            "",
            "| variant | ks | empty | 10_80_g | grid | total |",
            "|---|---|---|---|---|---|",
        ]
        comps = [(r["variant"], distance_components(r, ref)) for r in rows if r["variant"] != reference]
        floor = split_half_distance(out, reference)
        if floor is not None:
            comps.append((f"{reference}, half vs half (sampling floor)", floor))
        for name, c in comps:
            lines.append(f"| {name} | " + " | ".join(f"{v:.3f}" for v in c.values()) + f" | {sum(c.values()):.3f} |")
        lines += [
            "",
            "The same in strips lifted (each lift divided by the variant's strip mass; the 10-80 g share "
            "stays in grams):",
            "",
            "| variant | ks | empty | 10_80_g | grid | total |",
            "|---|---|---|---|---|---|",
        ]
        for r in rows:
            if r["variant"] != reference:
                c = distance_components(in_strips(r), in_strips(ref))
                lines.append(
                    f"| {r['variant']} | " + " | ".join(f"{v:.3f}" for v in c.values()) + f" | {sum(c.values()):.3f} |"
                )
    if ref:
        cands = [
            r for r in rows if r["variant"] != reference and base and r["s_per_grasp"] <= 2.0 * base["s_per_grasp"]
        ]
        if cands:
            best = min(cands, key=lambda r: distance_to_reference(r, ref))
            best_n = min(cands, key=lambda r: distance_to_reference(in_strips(r), in_strips(ref)))
            lines += [
                "",
                f"Closest to {reference} ({ref['preset']}) at <= 2x the 0.2 cost per grasp: "
                f"in grams {best['variant']} ({best['preset']}), in strips {best_n['variant']} ({best_n['preset']}).",
            ]
    lines += friction_lines(out, rows)
    text = "\n".join(lines)
    _figures(out, rows)
    (out / "table.md").write_text(text + "\n")
    (out / "summary.json").write_text(
        json.dumps([{k: v for k, v in r.items() if k != "lifted_mass_g"} for r in rows], indent=1)
    )
    return text


def _figures(out: Path, rows: list[dict]) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    bins = np.arange(0, 121, 5)
    for r in rows:
        axes[0].hist(
            r["lifted_mass_g"], bins=bins, histtype="step", linewidth=1.5, label=f"{r['variant']} {r['preset']}"
        )
        w = np.array(r["grid_mean_lift_g"])
        axes[1].plot(np.arange(9), w.reshape(-1), marker="o", label=f"{r['variant']} {r['preset']}")
    axes[0].set_xlabel("lifted mass (g)")
    axes[0].set_ylabel("grasps")
    axes[0].legend()
    axes[1].set_xticks(np.arange(9), [f"w{a}d{b}" for a in range(3) for b in range(3)], rotation=45)
    axes[1].set_ylabel("mean lifted mass (g)")
    axes[1].set_title("width (w0-2: 30-80 mm) x depth (d0-2: 2.5-55 mm)")
    fig.tight_layout()
    save_figure(fig, out / "outcomes.png", dpi=110)
    pictures = [(r, out / f"bundle_{r['variant']}.png") for r in rows if (out / f"bundle_{r['variant']}.png").exists()]
    if pictures:
        # Constrained layout keeps room for the titles above the 4:3 pictures (tight_layout clipped them).
        fig, axes = plt.subplots(1, len(pictures), figsize=(4 * len(pictures), 3.4), layout="constrained")
        for ax, (r, p) in zip(np.atleast_1d(axes), pictures):
            ax.imshow(plt.imread(p))
            ax.set_title(f"{r['variant']}: {r['preset']}")
            ax.axis("off")
        save_figure(fig, out / "bundles.png", dpi=110)


def main(argv: list[str] | None = None) -> None:
    """CLI entry point (see the module docstring): runs the (variant, pile) tasks not yet done, prints the report."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/fidelity"))
    ap.add_argument("--variants", default="abcd", help="letters of the variants to run (default: abcd)")
    ap.add_argument("--piles", type=int, default=4)
    ap.add_argument("--grasps-per-pile", type=int, default=25)
    ap.add_argument("--chaos-per-pile", type=int, default=4, help="grasps per pile rerun 0.1 mm away")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument(
        "--reference", default="d", choices=sorted(VARIANTS), help="the variant the others are measured against"
    )
    args = ap.parse_args(argv)
    variants = [v for v in args.variants if v in VARIANTS]
    if not variants or len(variants) != len(args.variants):
        ap.error(f"--variants: letters from {''.join(VARIANTS)}, got {args.variants!r}")
    for name, value, lo in (
        ("--piles", args.piles, 1),
        ("--grasps-per-pile", args.grasps_per_pile, 1),
        ("--workers", args.workers, 1),
    ):
        if value < lo:
            ap.error(f"{name}: must be >= {lo}, got {value}")
    if not 0 <= args.chaos_per_pile <= args.grasps_per_pile:
        ap.error(f"--chaos-per-pile: must be in [0, {args.grasps_per_pile}], got {args.chaos_per_pile}")
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        # the costliest variant first, so that two workers finish together
        tasks = [
            (v, p, args.grasps_per_pile, args.chaos_per_pile, args.seed, str(args.out))
            for v in sorted(variants, key=lambda v: v != "d")
            for p in range(args.piles)
        ]
        with get_context("spawn").Pool(args.workers, maxtasksperchild=1) as pool:
            for path in tqdm(pool.imap_unordered(run_task, tasks), total=len(tasks), desc="variant x pile"):
                if path.endswith(".error"):
                    tqdm.write(f"failed: {Path(path).name}: {Path(path).read_text().strip()}")
    print(report(args.out, summarize(args.out, variants), args.reference))


if __name__ == "__main__":
    main()
