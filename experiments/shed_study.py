"""Where a shed lands, without an estimator: the same over-grasps shed under several portion settings.

A portion's accuracy rests on its shed (noodlesim.portion.shed_to): the grasp lifts more than the
remainder, and the fingers open until the scale reads the remainder. This study takes the estimator
out. On each pile and target it executes one grasp aimed ``--overshoot`` above the target by the mean
lift of a pilot of uniform grasps (the covering fit, noodlesim.dataset.actions.covering_action), then
sheds it toward the target under each variant: the same grasp in every variant, so the variants are
compared pair by pair as well as by their distributions. Each trial is one grasp of a portion
(``max_grasps=1``); its outcome is the tray's mass against the target.

    python experiments/shed_study.py --pilot DATA/pilot-0.3 --out RUNS/shed \\
        --variant shed_aim=1.0 --variant shed_aim=0.5 --piles 4 --targets 20,40,60,80

A variant is a comma list of PortionConfig fields (:data:`VARIANT_FIELDS`: shed_aim, shed_stage_g,
shed_regrip, shed_speed_mm_s, shed_max_s, still_g, transfer_still_windows, transfer_lift_m,
tolerance_g). Piles are settled from ``--pile-seed`` (default 1: tuning
piles, not the benchmark's seed-0 held-out piles). One JSON file per trial: rerunning the same command
completes an interrupted study, more piles or other variants extend it (a trial depends only on its
variant, pile and target), and other targets, overshoot, pilot, scene or pile seed on the same OUT
are refused. A variant is the PortionConfig defaults recorded in OUT/study.json when the study began,
with its fields set, so a default changed since does not change what a variant on disk means. The
report covers the variants of the command.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

from noodlesim import io
from noodlesim.bench import parse_targets
from noodlesim.bench.run import bench_pile_seed
from noodlesim.config import DEFAULT_SCENE, ConfigError, scene_preset
from noodlesim.dataset.actions import covering_action
from noodlesim.dataset.generate import GenerationError, fit_from_pilot
from noodlesim.episode import EpisodeConfig
from noodlesim.plotting import pyplot, save_figure
from noodlesim.portion import Portion, PortionConfig

import numpy as np
from tqdm import tqdm

VARIANT_FIELDS = (
    "shed_aim",
    "shed_stage_g",
    "shed_regrip",
    "shed_speed_mm_s",
    "shed_max_s",
    "still_g",
    "transfer_still_windows",
    "transfer_lift_m",
    "tolerance_g",
)
DEFAULT_VARIANTS = ("shed_aim=1.0", "shed_aim=0.5", "shed_aim=0.25")


def parse_variant(text: str) -> dict:
    """``"shed_aim=0.5,shed_regrip=false"`` -> {"shed_aim": 0.5, "shed_regrip": False}; a ConfigError
    names an unknown field or a bad value."""
    out: dict = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep or key not in VARIANT_FIELDS:
            raise ConfigError(
                "--variant", f"{part!r}: expected FIELD=VALUE with FIELD one of {', '.join(VARIANT_FIELDS)}"
            )
        if key == "shed_regrip":
            if value.lower() not in ("true", "false", "1", "0"):
                raise ConfigError("--variant", f"{part!r}: shed_regrip is true or false")
            out[key] = value.lower() in ("true", "1")
        else:
            try:
                out[key] = int(value) if key == "transfer_still_windows" else float(value)
            except ValueError:
                raise ConfigError("--variant", f"{part!r}: {key} must be a number") from None
    PortionConfig(**out)  # validates every field with its own range
    return out


def resolve(defaults: dict, variant: dict) -> dict:
    """A variant's PortionConfig fields: the study's recorded defaults with the variant's set; a recorded
    default of a field PortionConfig no longer has is an error."""
    unknown = set(defaults) - {f.name for f in dataclasses.fields(PortionConfig)}
    if unknown:
        raise ConfigError("study.json", f"portion_defaults name fields PortionConfig lacks: {sorted(unknown)}")
    return {**defaults, **variant}


def variant_config(defaults: dict, variant: dict, target_g: float, overshoot: float) -> PortionConfig:
    """The PortionConfig of a trial: the variant resolved (:func:`resolve`), one grasp toward ``target_g``."""
    return PortionConfig(
        **{**resolve(defaults, variant), "target_g": target_g, "max_grasps": 1, "overshoot": overshoot}
    )


def variant_dir(name: str) -> str:
    """A variant's folder under OUT/trials: ``=`` as ``-``, ``,`` as ``_``; ``defaults`` for the empty variant."""
    return name.replace("=", "-").replace(",", "_") or "defaults"


def run_trial(portion_cfg: PortionConfig, snap, scene, action) -> dict:
    """One grasp of a portion toward ``portion_cfg.target_g`` with ``action``: the row of its trial file."""
    p = Portion(snap, portion_cfg, EpisodeConfig(), scene)
    try:
        g = p.grasp(action)
        r = p.result()
    finally:
        p.close()
    return {
        "target_g": portion_cfg.target_g,
        "action": g.action,
        "hold_reading_g": g.hold_reading_g,
        "lifted_reading_g": g.lifted_reading_g,
        "scale_g": g.scale_reading_g,
        "tray_g": r.tray_mass_g,
        "shed_s": g.shed_s,
        "shed": g.shed_s > 0,
        "flagged": r.flagged,
        "warnings": sorted(g.warnings),
        "wall_s": r.wall_s,
    }


# Bins of a shed's excess (g) in the report: where sheds stop landing near the target.
EXCESS_BINS_G = ((0.0, 10.0), (10.0, 20.0), (20.0, 30.0), (30.0, math.inf))


def excess_g(row: dict) -> float:
    """What a trial's shed had to remove: the scale at the transfer height minus the target (g)."""
    return row["lifted_reading_g"] - row["target_g"]


def _bin_name(lo: float, hi: float) -> str:
    return f">{lo:g} g" if math.isinf(hi) else f"{lo:g}-{hi:g} g"


def _fmt(x: float, nd: int = 1) -> str:
    return "-" if not math.isfinite(x) else f"{x:+.{nd}f}"


def summary_rows(rows: list[dict], tolerance_g: float) -> dict:
    """The figures of one variant's trials (g and s); flagged trials are counted, not scored."""
    ok = [r for r in rows if not r["flagged"]]
    err = np.array([r["tray_g"] - r["target_g"] for r in ok])
    shed = [r for r in ok if r["shed"]]
    sh_err = np.array([r["tray_g"] - r["target_g"] for r in shed])
    gap = np.array([r["tray_g"] - r["scale_g"] for r in shed])

    def share(mask: np.ndarray) -> float:
        return float(mask.mean()) if mask.size else math.nan

    return {
        "trials": len(rows),
        "flagged": len(rows) - len(ok),
        "shed": len(shed),
        "within_tol": share(np.abs(sh_err) <= tolerance_g),
        "over": share(sh_err > tolerance_g),
        "under": share(sh_err < -tolerance_g),
        "bias_g": float(sh_err.mean()) if sh_err.size else math.nan,
        "sd_g": float(sh_err.std(ddof=1)) if sh_err.size > 1 else math.nan,
        "gap_mean_g": float(gap.mean()) if gap.size else math.nan,
        "gap_worst_g": float(gap[np.argmax(np.abs(gap))]) if gap.size else math.nan,
        "shed_s": float(np.mean([r["shed_s"] for r in shed])) if shed else math.nan,
        "all_within_tol": share(np.abs(err) <= tolerance_g),
    }


def report(out: Path, variants: dict[str, dict], rows: dict[str, list[dict]], argv: list[str]) -> Path:
    """Writes OUT/report.md (per variant, per target and per excess) and OUT/shed_errors.png from each
    variant's trial rows; ``variants`` holds the resolved PortionConfig fields. Returns the report's path."""
    tol = {name: PortionConfig(**v).tolerance_g for name, v in variants.items()}  # resolved variants
    lines = [
        "# Shed study",
        "",
        "```bash",
        "python experiments/shed_study.py " + " ".join(argv),
        "```",
        "",
        "Trials whose grasp lifted more than the shed limit shed; the figures below are over those (tray",
        "minus target, g). over: the tray holds more than target + tolerance (a portion cannot give it",
        "back); under: less than target - tolerance (a portion grasps again). The last column counts every",
        "unflagged trial, those that did not shed included.",
        "",
        "| variant | trials | flagged | shed | within tol | over | under | bias g | SD g | tray - scale mean / worst g | shed s | all trials within tol |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in variants:
        s = summary_rows(rows[name], tol[name])
        lines.append(
            f"| {name} | {s['trials']} | {s['flagged']} | {s['shed']} | {s['within_tol']:.0%} | {s['over']:.0%} | "
            f"{s['under']:.0%} | {_fmt(s['bias_g'])} | {s['sd_g']:.1f} | {_fmt(s['gap_mean_g'])} / "
            f"{_fmt(s['gap_worst_g'])} | {s['shed_s']:.2f} | {s['all_within_tol']:.0%} |"
        )
    names = list(variants)
    if len(names) > 1:
        lines += ["", "Per target (shed trials): within tolerance / bias g.", ""]
        targets = sorted({r["target_g"] for r in rows[names[0]]})
        lines += ["| variant | " + " | ".join(f"{t:g} g" for t in targets) + " |", "|---|" + "---|" * len(targets)]
        for name in names:
            cells = []
            for t in targets:
                s = summary_rows([r for r in rows[name] if r["target_g"] == t], tol[name])
                cells.append("-" if not s["shed"] else f"{s['within_tol']:.0%} / {_fmt(s['bias_g'])}")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "By excess (the scale at the transfer height minus the target, g; shed trials): trials: within",
        "tolerance / bias g.",
        "",
        "| variant | " + " | ".join(_bin_name(lo, hi) for lo, hi in EXCESS_BINS_G) + " |",
        "|---|" + "---|" * len(EXCESS_BINS_G),
    ]
    for name in names:
        cells = []
        for lo, hi in EXCESS_BINS_G:
            s = summary_rows([r for r in rows[name] if lo <= excess_g(r) < hi], tol[name])
            cells.append("-" if not s["shed"] else f"{s['shed']}: {s['within_tol']:.0%} / {_fmt(s['bias_g'])}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    _figure(out, variants, rows)
    return out / "report.md"


def _figure(out: Path, variants: dict[str, dict], rows: dict[str, list[dict]]) -> None:
    plt = pyplot()

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 3.8), gridspec_kw={"width_ratios": [1, 1.2]})
    tol = PortionConfig(**next(iter(variants.values()))).tolerance_g
    for i, name in enumerate(variants):
        shed = [r for r in rows[name] if r["shed"] and not r["flagged"]]
        err = np.array([r["tray_g"] - r["target_g"] for r in shed])
        jitter = np.random.default_rng(i).uniform(-0.15, 0.15, len(err))
        ax.scatter(np.full(len(err), i) + jitter, err, s=12, alpha=0.7)
        bx.scatter([excess_g(r) for r in shed], err, s=14, alpha=0.7, label=name)
    for a in (ax, bx):
        a.axhspan(-tol, tol, color="0.9", zorder=0)
        a.axhline(0, color="0.5", lw=0.8)
        a.set_ylabel("tray - target (g)")
    ax.set_xticks(range(len(variants)), list(variants), rotation=15, fontsize=8)
    ax.set_title("per variant (band: tolerance)", fontsize=10)
    bx.set_xlabel("excess to shed: scale at the transfer height - target (g)")
    bx.set_title("against the excess", fontsize=10)
    bx.legend(fontsize=7)
    fig.suptitle("one over-grasp shed toward the target", fontsize=11)
    fig.tight_layout()
    save_figure(fig, out / "shed_errors.png", dpi=120)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): runs the trials not yet done, prints the report; returns 0."""
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pilot", type=Path, required=True, help="a dataset of uniform grasps on the scene (the fit)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--variant", action="append", default=None, help="FIELD=VALUE[,...] (repeatable)")
    p.add_argument("--piles", type=int, default=4)
    p.add_argument("--targets", default="20,40,60,80")
    p.add_argument("--overshoot", type=float, default=PortionConfig.overshoot, help="the grasp aims this far above")
    p.add_argument("--pile-seed", type=int, default=1)
    p.add_argument("--scene", default=DEFAULT_SCENE)
    p.add_argument("--pile-cache", type=Path, default=None, help="settled piles shared with other studies")
    p.add_argument("--report-only", action="store_true")
    args = p.parse_args(argv)
    try:
        variants = {v: parse_variant(v) for v in (args.variant or DEFAULT_VARIANTS)}
        targets = parse_targets(args.targets)
        if not 0 < args.piles <= 10_000:
            raise ConfigError("--piles", f"must be 1..10000, got {args.piles}")
        if not 0 <= args.overshoot <= 3:
            raise ConfigError("--overshoot", f"must be 0..3, got {args.overshoot}")
        scene_cfg = dataclasses.replace(scene_preset(args.scene), with_gripper=True)
    except ConfigError as e:
        p.error(str(e))
    out: Path = args.out
    study = {
        "pilot": Path(args.pilot).name,
        "scene": args.scene,
        "piles": args.piles,
        "targets_g": list(targets),
        "overshoot": args.overshoot,
        "pile_seed": args.pile_seed,
        "variants": variants,
        "portion_defaults": {
            k: v
            for k, v in dataclasses.asdict(PortionConfig()).items()
            if k not in ("target_g", "max_grasps", "overshoot")
        },
    }
    stored = out / "study.json"
    if stored.is_file():  # more piles or other variants extend a study; anything else is another study
        old = json.loads(stored.read_text())
        # A variant is the study's PortionConfig defaults with its fields set: trials on disk keep their
        # meaning when a default changes later. (A study.json from before this record takes today's.)
        old.setdefault("portion_defaults", study["portion_defaults"])
        changed = [
            f"{k}={old['portion_defaults'][k]!r} (today {v!r})"
            for k, v in study["portion_defaults"].items()
            if k in old["portion_defaults"] and old["portion_defaults"][k] != v
        ]
        if changed:
            print(f"note: variants resolve against this study's PortionConfig defaults: {', '.join(changed)}")
        study["portion_defaults"] = {**study["portion_defaults"], **old["portion_defaults"]}
        free = ("piles", "variants")
        if {k: v for k, v in old.items() if k not in free} != {k: v for k, v in study.items() if k not in free}:
            p.error(f"--out {out} holds another study ({stored}); use a new --out or the same options")
        study["variants"] = old["variants"] | variants
        study["piles"] = max(old["piles"], args.piles)
    try:  # checked before anything is written or simulated; the report takes the same resolution
        resolved = {name: resolve(study["portion_defaults"], v) for name, v in variants.items()}
    except ConfigError as e:
        p.error(str(e))
    out.mkdir(parents=True, exist_ok=True)
    io.atomic_write_json(stored, study)
    todo = [
        (k, i, name)
        for k in range(args.piles)
        for i in range(len(targets))
        for name in variants
        if not (out / "trials" / variant_dir(name) / f"p{k:03d}-t{targets[i]:g}.json").is_file()
    ]
    if todo and not args.report_only:
        space = EpisodeConfig().action_space
        try:
            fit = fit_from_pilot(args.pilot, scene_cfg, space)
        except GenerationError as e:
            p.error(str(e))
        store = io.PileStore(scene_cfg, [out / "piles", args.pile_cache])
        t0 = time.perf_counter()
        for k, i, name in tqdm(todo, desc="shed study", unit="trial"):
            snap = store.get(bench_pile_seed(args.pile_seed, k), k)
            rng = np.random.default_rng(io.stream_seed(args.pile_seed, io.SHED_STUDY_ACTION_STREAM, k, i))
            action = covering_action(space, scene_cfg.bin, fit, targets[i] * (1 + args.overshoot), rng)
            cfg = variant_config(study["portion_defaults"], variants[name], targets[i], args.overshoot)
            row = run_trial(cfg, snap, store.scene, action) | {"pile": k, "variant": name}
            io.atomic_write_json(out / "trials" / variant_dir(name) / f"p{k:03d}-t{targets[i]:g}.json", row)
        print(f"{len(todo)} trials in {(time.perf_counter() - t0) / 60:.1f} min")
    rows = {
        name: [json.loads(f.read_text()) for f in sorted((out / "trials" / variant_dir(name)).glob("*.json"))]
        for name in variants
    }
    print(report(out, resolved, rows, argv).read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
