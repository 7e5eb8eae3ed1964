"""The benchmark's reports: trials.csv, summary.json, table.md (the paper's Table 1 layout) and
figure5.png, rewritten from the trial files finished so far."""

from __future__ import annotations

import json
import math
from pathlib import Path

import noodlesim  # noqa: F401  (MUJOCO_GL before mujoco)
from noodlesim.bench.config import BenchConfig, BenchError, trial_path, upgrade_config
from noodlesim.bench.metrics import TOLERANCES, summarize
from noodlesim.io import atomic_write, atomic_write_text
from noodlesim.paper import TABLE1_MEAN_G as PAPER_MEAN_G
from noodlesim.paper import TABLE1_SD_G as PAPER_SD_G
from noodlesim.paper import TABLE1_TARGETS_G as PAPER_TARGETS_G
from noodlesim.plotting import pyplot, save_figure

import numpy as np

CSV_COLUMNS = [
    "target_g",
    "trial",
    "pile_seed",
    "policy",
    "x_m",
    "y_m",
    "width_mm",
    "depth_m",
    "predicted_mean_g",
    "predicted_std_g",
    "objective",
    "n_candidates",
    "decision_wall_s",
    "lifted_mass_g",
    "load_mass_g",
    "n_clear",
    "n_dangling",
    "flagged",
    "warnings",
    "episode_wall_s",
    "outcome_stored",
]


def load_trials(out: Path, cfg: BenchConfig):
    """The finished trials of the benchmark in ``out`` (its trial files for ``cfg``'s targets and trials) as a
    DataFrame, one row each; every :data:`CSV_COLUMNS` column is there (NaN where no trial has it)."""
    import pandas as pd

    rows = []
    for t in cfg.targets_g:
        for k in range(cfg.trials):
            p = trial_path(out, t, k)
            if p.is_file():
                rows.append(json.loads(p.read_text()))
    df = pd.DataFrame(rows)
    for c in CSV_COLUMNS:
        if c not in df:
            df[c] = np.nan
    return df


def _f(x, nd=1) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _scene_words(cfg: dict) -> str:
    """'scene 0.3, 150 strips' for a config dict (of any noodlesim version)."""
    from noodlesim.config import SceneConfig, preset_name

    scene = SceneConfig.from_dict(upgrade_config(cfg)["scene"])
    return f"scene {preset_name(scene) or 'custom'}, {scene.strips} strips"


def _sensor_words(cfg: dict) -> str:
    """', seen through sensor d435' where the policy saw a sensor's view (noodlesim.sensor), else ''."""
    name = upgrade_config(cfg).get("sensor_noise", "none")
    return "" if name == "none" else f", seen through sensor {name}"


def table_markdown(summary: dict) -> str:
    """table.md of a :func:`~noodlesim.bench.metrics.summarize` summary: the paper's Table 1 layout (our
    picked mean and SD per target beside the paper's), our metrics per target and pooled, the portioning
    metrics (:func:`portioning_markdown`) and notes on the piles and whole strips."""
    cfg = summary["config"]
    per = summary["per_target"]
    keys = list(per)
    search = cfg.get("oracle_search", "random")
    budget = (
        (
            f", oracle budget {cfg['oracle_budget']} simulated candidates per decision ({search} search"
            + (
                ": half a width x depth stratified design shared by a pile's targets, half directed at the target"
                if search == "adaptive"
                else ": a random subset of the grid, shared by a pile's targets"
            )
            + ")"
        )
        if cfg["policy"] == "oracle"
        else f" (`{factory_name(cfg)}`)"
        if cfg.get("policy_factory") and cfg.get("policy") == "custom"
        else ""
    )
    lines = [
        f"Policy `{cfg['policy']}`{budget}; {cfg['trials']} trials per target on held-out piles "
        f"({_scene_words(cfg)}, fidelity {cfg['fidelity']}, seed {cfg['seed']}{_sensor_words(cfg)}); "
        f"{summary['trials_done']}/{summary['trials_expected']} trials done.",
        "",
        "Table 1 layout (picked weight, g; flagged episodes left out):",
        "",
        "| | " + " | ".join(f"{k} g" for k in keys) + " |",
        "|---|" + "---|" * len(keys),
        "| Mean (ours) | " + " | ".join(_f(per[k].get("mean_g")) for k in keys) + " |",
        "| S.D. (ours) | " + " | ".join(_f(per[k].get("sd_g")) for k in keys) + " |",
        "| Mean (paper) | " + " | ".join(_f(per[k].get("paper_mean_g")) for k in keys) + " |",
        "| S.D. (paper) | " + " | ".join(_f(per[k].get("paper_sd_g")) for k in keys) + " |",
        "",
        "Our metrics:",
        "",
        "| target (g) | n | flagged | bias (g) | MAE (g) | MAE (%) | RMSE (g) | within +/-10% | within +/-5 g | empty | mean predicted (g) | picked - predicted (g) | s per decision |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k in keys:
        m = per[k]
        if not m.get("n"):
            lines.append(f"| {k} | 0 | {m.get('flagged', 0)} |" + " - |" * 10)
            continue
        lines.append(
            f"| {k} | {m['n']} | {m['flagged']} | {_f(m['bias_g'])} | {_f(m['mae_g'])} | {_f(m['mae_pct'])} | "
            f"{_f(m['rmse_g'])} | {_f(100 * m['within_10pct'], 0)}% | {_f(100 * m['within_5g'], 0)}% | "
            f"{_f(100 * m['empty_rate'], 0)}% | {_f(m['predicted_mean_g'])} | "
            f"{_f(m['picked_minus_predicted_g'])} | {_f(m['decision_wall_s'], 2)} |"
        )
    o = summary["overall"]
    if o:
        lines.append(
            f"| all | {o['n']} | {o['flagged']} | {_f(o['bias_g'])} | {_f(o['mae_g'])} | {_f(o['mae_pct'])} | "
            f"{_f(o['rmse_g'])} | {_f(100 * o['within_10pct'], 0)}% | {_f(100 * o['within_5g'], 0)}% | "
            f"{_f(100 * o['empty_rate'], 0)}% | - | {_f(o.get('picked_minus_predicted_g'))} | "
            f"{_f(o['decision_wall_s'], 2)} |"
        )
    lines += ["", portioning_markdown(summary)]
    lines += [
        "",
        f"Empty: lifted < {summary['empty_below_g']} g. Piles: {summary['pile_seed_namespace']} "
        "(never a `noodlesim generate` pile); trial k of every target uses pile k.",
    ]
    note = whole_strips_markdown(summary)
    if note:
        lines += ["", note]
    return "\n".join(lines) + "\n"


def whole_strips_markdown(summary: dict) -> str:
    """A paragraph on what whole strips allow (``metrics.whole_strips`` per target): the smallest error
    a pick can have at each target, and every tolerance share that no pick can reach ("" for a summary
    written before these figures)."""
    per = {k: m["whole_strips"] for k, m in summary["per_target"].items() if "whole_strips" in m}
    if not per:
        return ""
    strip_g = next(iter(per.values()))["strip_mass_g"]
    floor = ", ".join(f"{k} g: {w['floor_abs_error_g']:.2f}" for k, w in per.items())
    text = (
        f"Whole strips: every strip weighs {strip_g:.2f} g, so a pick weighs a whole number of them. "
        f"The smallest error a pick can have (g): {floor}."
    )
    for k, w in per.items():
        missed = [TOLERANCES[t][0] for t, ok in w["attainable"].items() if not ok]
        if missed:
            text += (
                f" At {k} g no count lands within {' or '.join(missed)} (the nearest are "
                f"{w['below']['g']:.2f} and {w['above']['g']:.2f} g): there that share is 0% for any policy."
            )
    return text


def portioning_markdown(summary: dict) -> str:
    """The figures portioning lines report, per target and over all: shares within +/-2 g, +/-5% and
    +/-10%, mean giveaway (g over target), underweight rate, CV, grasps, seconds per decision / portion."""
    per = summary["per_target"]
    lines = [
        "Portioning metrics (giveaway: grams over the target, 0 for a portion under it; CV = SD / mean, "
        "over all targets of the picked weight as a share of its target):",
        "",
        "| target (g) | n | within +/-2 g | within +/-5% | within +/-10% | giveaway (g) | underweight | CV | grasps | s per decision | s per portion |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows = [(k, per[k]) for k in per] + ([("all", summary["overall"])] if summary["overall"] else [])
    for k, m in rows:
        if not m.get("n"):
            lines.append(f"| {k} | 0 |" + " - |" * 9)
            continue
        lines.append(
            f"| {k} | {m['n']} | {_f(100 * m['within_2g'], 0)}% | {_f(100 * m['within_5pct'], 0)}% | "
            f"{_f(100 * m['within_10pct'], 0)}% | {_f(m['giveaway_g'])} | {_f(100 * m['underweight_rate'], 0)}% | "
            f"{_f(m.get('cv'), 2)} | {_f(m['grasps_per_portion'], 1)} | {_f(m['decision_wall_s'], 2)} | "
            f"{_f(m['portion_wall_s'], 1)} |"
        )
    return "\n".join(lines)


def figure5(df, summary: dict, path: Path) -> None:
    """Figure 5 as a PNG at ``path``: the unflagged picked weights (g) per target as box plots with the trials
    scattered over them, the line picked = target, and the paper's mean +/- SD at the paper's targets."""
    plt = pyplot()

    cfg = summary["config"]
    targets = [float(t) for t in cfg["targets_g"]]
    ok = df[(~df["flagged"].astype(bool)) & np.isfinite(df["lifted_mass_g"].astype(float))]
    data = [ok[ok["target_g"] == t]["lifted_mass_g"].to_numpy(float) for t in targets]
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    spacing = min(np.diff(sorted(targets))) if len(targets) > 1 else 10.0
    width = 0.4 * spacing
    nonempty = [i for i, d in enumerate(data) if len(d)]
    if nonempty:
        ax.boxplot(
            [data[i] for i in nonempty],
            positions=[targets[i] for i in nonempty],
            widths=width,
            manage_ticks=False,
            showfliers=True,
        )
        rng = np.random.default_rng(0)
        for i in nonempty:
            ax.scatter(
                targets[i] + rng.uniform(-width / 4, width / 4, len(data[i])), data[i], s=6, alpha=0.4, color="tab:blue"
            )
    lo, hi = min(targets) - width, max(targets) + width
    ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="y = target")
    pt = [t for t in targets if t in PAPER_TARGETS_G]
    if pt:
        idx = [PAPER_TARGETS_G.index(t) for t in pt]
        ax.errorbar(
            np.array(pt) + 0.35 * spacing,
            [PAPER_MEAN_G[i] for i in idx],
            yerr=[PAPER_SD_G[i] for i in idx],
            fmt="o",
            color="tab:red",
            ms=4,
            capsize=3,
            label="paper mean +/- SD",
        )
    ax.set_xlim(lo, hi + 0.2 * spacing)
    ax.set_xticks(targets)
    ax.set_xlabel("target weight (g)")
    ax.set_ylabel("picked weight (g)")
    ax.set_title(f"Picked weight per target: policy {cfg['policy']}, {cfg['trials']} trials/target")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def write_reports(out: Path, cfg: BenchConfig) -> dict:
    """Rewrites trials.csv, table.md, figure5.png and summary.json in ``out`` from the trials finished so far
    (each written atomically); returns the summary (:func:`~noodlesim.bench.metrics.summarize`)."""
    df = load_trials(out, cfg)
    cols = CSV_COLUMNS + [c for c in df.columns if c not in CSV_COLUMNS and c not in ("oracle_tried", "portion")]
    table = df.sort_values(["target_g", "trial"])[cols]
    atomic_write(out / "trials.csv", lambda tmp: table.to_csv(tmp, index=False))
    summary = summarize(df, cfg)
    atomic_write_text(out / "table.md", table_markdown(summary))
    figure5(df, summary, out / "figure5.png")
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    return summary


def fmt(v, nd=1) -> str:
    """A number for a Markdown table: "-" for None or not finite, integers as they are."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def _mean_or_nan(values: list[float]) -> float:
    return float(sum(values) / len(values)) if values else math.nan


def compare_table1(summaries: dict[str, dict]) -> str:
    """Table 1 layout for several benchmarks (``{name: summary.json}``, e.g. one per policy on the same
    piles): one column per target, mean and SD rows per benchmark, the published ones first."""
    targets = sorted(next(iter(summaries.values()))["per_target"], key=float)
    head = "| | " + " | ".join(f"{float(t):g} g" for t in targets) + " |"
    lines = [head, "|---" * (len(targets) + 1) + "|"]
    paper = {f"{float(t):g}": (m, sd) for t, m, sd in zip(PAPER_TARGETS_G, PAPER_MEAN_G, PAPER_SD_G)}
    lines.append(
        "| Mean (published) | " + " | ".join(fmt(paper.get(f"{float(t):g}", (None, None))[0]) for t in targets) + " |"
    )
    lines.append(
        "| S.D. (published) | " + " | ".join(fmt(paper.get(f"{float(t):g}", (None, None))[1]) for t in targets) + " |"
    )
    for name, s in summaries.items():
        pt = s["per_target"]
        # a target whose trials were all flagged has no mean: "-"
        lines.append(f"| Mean (ours, {name}) | " + " | ".join(fmt(pt[t].get("mean_g")) for t in targets) + " |")
        lines.append(f"| S.D. (ours, {name}) | " + " | ".join(fmt(pt[t].get("sd_g")) for t in targets) + " |")
    return "\n".join(lines)


def compare_metrics(summaries: dict[str, dict], budgets: dict[str, str]) -> str:
    """One row of pooled metrics per benchmark; ``budgets`` adds a note to a benchmark's name."""
    lines = [
        "| policy | trials | mean abs bias (g) | max abs bias (g) | mean SD (g) | max SD (g) | MAE (g) | MAE (% of target) "
        "| RMSE (g) | within +/-10% | within +/-5 g | empty | s per decision |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in summaries.items():
        pt, o = s["per_target"], s["overall"]
        if not o:
            lines.append(f"| {name}{budgets.get(name, '')} | {s['trials_done']} |" + " - |" * 11)
            continue
        # over the targets that have the figure (a target of flagged trials only has none, of one trial no SD)
        bias = [abs(v["bias_g"]) for v in pt.values() if v.get("n")]
        sd = [v["sd_g"] for v in pt.values() if v.get("n") and math.isfinite(v.get("sd_g", math.nan))]
        lines.append(
            f"| {name}{budgets.get(name, '')} | {s['trials_done']} | {fmt(_mean_or_nan(bias))} | "
            f"{fmt(float(max(bias)) if bias else math.nan)} | {fmt(_mean_or_nan(sd))} | "
            f"{fmt(float(max(sd)) if sd else math.nan)} | "
            f"{fmt(o['mae_g'])} | {fmt(o['mae_pct'], 0)}% | "
            f"{fmt(o['rmse_g'])} | {100 * o['within_10pct']:.0f}% | {100 * o['within_5g']:.0f}% | "
            f"{100 * o['empty_rate']:.0f}% | {fmt(o['decision_wall_s'], 2)} |"
        )
    return "\n".join(lines)


def factory_name(cfg: dict) -> str:
    """A custom policy's factory as a report names it: the file's name (not its folder) and the attribute,
    or the module path, with the first 12 hex digits of the source's sha256."""
    spec = str(cfg.get("policy_factory"))
    source, _, attribute = spec.rpartition(":")
    name = f"{Path(source).name}:{attribute}" if source.endswith(".py") else spec
    sha = cfg.get("policy_factory_sha256")
    return f"{name}, sha256 {sha[:12]}" if sha else name


def policy_notes(summaries: dict[str, dict]) -> dict[str, str]:
    """A note per benchmark on how its policy ran, from its own config (not a caller's defaults): the
    oracle's search and budget; a portion's inner policy, grasp budget, aim, shedding, transfer lift,
    regrip and still readings; the sensor it saw through, where not the exact render."""
    notes = {}
    for name, s in summaries.items():
        c = upgrade_config(s.get("config", {})) if s.get("config") else {}
        sensor = c.get("sensor_noise", "none")
        if c.get("policy") == "oracle":  # it decides by simulating, never from a view
            notes[name] = f" ({c.get('oracle_search')} search, budget {c.get('oracle_budget')})"
        elif c.get("policy") == "custom" and c.get("policy_factory"):
            notes[name] = f" ({factory_name(c)}" + (f"; sensor {sensor})" if sensor != "none" else ")")
        elif c.get("policy") == "portion":
            shed = c.get("portion_shed_speed_mm_s", 0.0)
            cap = c.get("portion_overshoot_max_g", 0.0)
            stage = c.get("portion_shed_stage_g", 0.0)
            aim = (
                f"{c.get('portion_overshoot', 0.0):.0%} over"
                + (f" (at most {cap:g} g)" if cap > 0 else "")
                + f", shed at {shed:g} mm/s for at most {c.get('portion_shed_max_s', 4.0):g} s"
                + (f" in stages of {stage:g} g" if stage > 0 else "")
                + f" to the remainder + {c.get('portion_shed_aim', 1.0):g} x tolerance"
                if shed > 0
                else f"{c.get('portion_undershoot', 0.0):.0%} under, no shedding"
            )
            notes[name] = (
                f" (inner {c.get('portion_inner')}"
                + (f" = {factory_name(c)}" if c.get("portion_inner") == "custom" and c.get("policy_factory") else "")
                + f", at most {c.get('portion_max_grasps')} grasps, {aim}, "
                f"scale read {1e3 * c.get('portion_transfer_lift_m', 0.0):g} mm above the hold"
                + (", regrip after a shed" if shed > 0 and c.get("portion_shed_regrip") else "")
                + (
                    f", still within {c['portion_still_g']:g} g ({c.get('portion_transfer_still_windows', 2)} "
                    "windows at the transfer height)"
                    if c.get("portion_still_g")
                    else ", one window"
                )
                + (f", sensor {sensor}" if sensor != "none" else "")
                + ")"
            )
        elif sensor != "none":
            notes[name] = f" (sensor {sensor})"
    return notes


def comparison_sections(summaries: dict[str, dict], figure: str = "figure5_all.png") -> list[str]:
    """Markdown lines: Table 1 for every benchmark beside the published one, the pooled metrics with
    each policy's note (:func:`policy_notes`), what whole strips allow (:func:`whole_strips_markdown`),
    and the Figure 5 image (made by :func:`compare_figure5`)."""
    note = whole_strips_markdown(next(iter(summaries.values())))
    return [
        "## Table 1 (picked weight per target, g)",
        "",
        compare_table1(summaries),
        "",
        "## Our metrics (all targets together)",
        "",
        compare_metrics(summaries, policy_notes(summaries)),
        "",
        *([note, ""] if note else []),
        f"![Figure 5 for every policy]({figure})",
        "",
    ]


def compare_figure5(bench_dirs: dict, out: Path) -> None:
    """Figure 5 of several benchmarks side by side (one panel each), the paper's points in each:
    ``{name: directory}`` (its trials.csv) or ``{name: DataFrame}`` of trial rows."""
    plt = pyplot()
    import pandas as pd

    fig, axes = plt.subplots(1, len(bench_dirs), figsize=(4.2 * len(bench_dirs), 4.2), sharey=True, squeeze=False)
    for ax, (name, d) in zip(axes[0], bench_dirs.items()):
        df = d if isinstance(d, pd.DataFrame) else pd.read_csv(Path(d) / "trials.csv")
        df = df[~df["flagged"].astype(bool)]  # as Table 1 and each benchmark's own Figure 5
        targets = sorted(df["target_g"].unique())
        data = [df[df.target_g == t]["lifted_mass_g"].dropna().to_numpy() for t in targets]
        ax.boxplot(data, positions=targets, widths=5, showfliers=True, manage_ticks=False)
        ax.plot([0, 90], [0, 90], "k:", lw=0.8, label="picked = target")
        pm = [m for t, m in zip(PAPER_TARGETS_G, PAPER_MEAN_G) if t in targets]
        ps = [s for t, s in zip(PAPER_TARGETS_G, PAPER_SD_G) if t in targets]
        pt = [t for t in PAPER_TARGETS_G if t in targets]
        ax.errorbar(
            [t + 2.5 for t in pt], pm, yerr=ps, fmt="o", color="tab:red", ms=3, capsize=2, label="paper mean +/- SD"
        )
        ax.set(title=f"{name} ({df.trial.nunique()} trials/target)", xlabel="target (g)", xlim=(0, 90))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("picked weight (g)")
    axes[0][0].legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    save_figure(fig, out, dpi=110)


def report_bench(out: str | Path) -> dict:
    """Rewrites the reports of the benchmark in ``out`` from the trials finished so far (an interrupted
    run reports what it has; ``--resume`` completes it)."""
    out = Path(out)
    cfg_path = out / "config.json"
    if not cfg_path.is_file():
        raise BenchError(f"--out: {out} holds no benchmark (no config.json)")
    cfg = BenchConfig.from_dict(json.loads(cfg_path.read_text()))
    return write_reports(out, cfg)
