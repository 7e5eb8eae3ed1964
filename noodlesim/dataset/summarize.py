"""``noodlesim summarize DIR``: counts, label statistics and a figure (histogram, label vs width and depth)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from noodlesim.dataset import schema
from noodlesim.dataset.generate import GenerationError, config_from_info, read_info
from noodlesim.plotting import pyplot, save_figure

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


def read_scalars(root: str | Path) -> tuple[dict, dict[str, np.ndarray], list[int]]:
    """(info, {column: array} over the present shards, missing shard indices). No images are read.

    A shard that is there but cannot be read raises :class:`GenerationError` naming it (nothing is
    written or removed; ``noodlesim validate`` lists every problem)."""
    info = read_info(root)
    cfg = config_from_info(info)
    lay = schema.Layout(root)
    names = schema.scalar_columns(info.get("schema_version", schema.SCHEMA_VERSION))
    tables, missing = [], []
    for i in range(cfg.n_shards):
        if lay.shard(i).exists():
            try:
                tables.append(pq.read_table(lay.shard(i), columns=list(names)))
            except (OSError, pa.ArrowException) as e:
                raise GenerationError(
                    f"{lay.shard(i)}: unreadable shard ({type(e).__name__}: {e}); run `noodlesim validate` for "
                    "every problem, and `noodlesim generate --resume` after removing it to make it again"
                ) from e
        else:
            missing.append(i)
    if tables:
        table = pa.concat_tables(tables)
        cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in names}
    else:
        cols = {name: np.zeros(0) for name in names}
    if "action_sampler" not in cols:  # schema v1: every action was uniform
        cols["action_sampler"] = np.full(len(cols["sample_index"]), "uniform", dtype=object)
    return info, cols, missing


def first_grasps(cols: dict[str, np.ndarray], piles: list[int], per_pile: int) -> dict[int, list[int]]:
    """Row indices (into ``cols``, :func:`read_scalars`' columns) of the first ``per_pile`` unflagged stored
    grasps of each pile of ``piles``, by sample index: {pile: rows}, piles without such a grasp left out.
    The first ones, whatever they lifted, so that a study's selection does not lean on the outcome."""
    pile, flagged, k = cols["pile_index"].astype(int), cols["flagged"].astype(bool), cols["sample_index"]
    out = {}
    for p in piles:
        rows = np.flatnonzero((pile == p) & ~flagged)
        if len(rows):
            out[p] = [int(i) for i in rows[np.argsort(k[rows], kind="stable")][:per_pile]]
    return out


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if not x.size:
        return {"n": 0}
    return {
        "n": int(x.size),
        "mean": float(x.mean()),
        "std": float(x.std()),
        "min": float(x.min()),
        "median": float(np.median(x)),
        "p90": float(np.quantile(x, 0.9)),
        "max": float(x.max()),
    }


# A row whose wall time exceeds both of these was mostly not running: its worker was stopped (a SIGSTOP,
# a suspended machine) or starved of its core by jobs at a higher priority. The slowest other rows of the
# 0.3 pilot and of the 20k dataset's first 1,250 samples took 7.1x and 2.9x their median (86.7 s and 58 s).
# Milder slowdowns are not caught, so the stopped time is a lower bound.
PAUSE_FACTOR = 10.0
PAUSE_MIN_S = 300.0


def paused_each(wall_time_s: np.ndarray) -> np.ndarray:
    """Per value of ``wall_time_s`` (one per row, or per pile build), the seconds spent stopped or
    starved: beyond the median where it is above both ``PAUSE_FACTOR`` times the median and
    ``PAUSE_MIN_S``, else 0 (NaN counts 0)."""
    w = np.asarray(wall_time_s, dtype=float)
    finite = w[np.isfinite(w)]
    if not finite.size:
        return np.zeros(w.shape)
    med = float(np.median(finite))
    stopped = np.isfinite(w) & (w > PAUSE_FACTOR * med) & (w > PAUSE_MIN_S)
    return np.where(stopped, w - med, 0.0)


def paused_seconds(wall_time_s: np.ndarray) -> tuple[int, float]:
    """(rows, seconds) of ``wall_time_s`` (one value per row) spent stopped or starved: the rows above both
    ``PAUSE_FACTOR`` times the median and ``PAUSE_MIN_S``, each counted beyond the median."""
    each = paused_each(wall_time_s)
    return int((each > 0).sum()), float(each.sum())


def pile_builds(lay: schema.Layout) -> dict[int, float]:
    """``{pile index: build_wall_s}`` of the dataset's saved piles (their JSON sidecars); a sidecar that
    cannot be read counts a build of 0 s (``validate`` reports it)."""
    out: dict[int, float] = {}
    for path in sorted(lay.piles.glob("pile-*.json")):
        try:
            side = json.loads(path.read_text())
            out[int(side["pile_index"])] = float(side.get("build_wall_s", 0.0))
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return out


def generation_cost(root: str | Path, wall_time_s: np.ndarray | None = None, sampler: np.ndarray | None = None) -> dict:
    """What the present shards cost to make, from their sidecars (``meta/shards/*.json``).

    ``worker_s`` sums each shard's wall time inside its worker process (pile builds included), plus the
    builds of piles whose shard was lost and made again (a pile is saved before its shards and reused:
    ``piles_built_elsewhere`` and ``elsewhere_build_s``, from the piles' own ``build_wall_s``); ``piles``
    counts the dataset's pile files. ``samples_per_worker_s`` is a wall-clock rate per worker: one core's
    rate only while each worker had a core of its own, lower where the cores were shared with other work.
    Where every counted sidecar records its process's CPU seconds (``cpu_s``, written since 0.3.0; a
    dataset of an older commit has none), ``samples_per_cpu_s`` is the rate per core whatever else ran
    beside it (``cpu_s`` is None otherwise). ``worker_processes`` counts distinct worker pids
    (a resumed run starts new ones). With the rows' ``wall_time_s``, ``paused_rows`` and ``paused_s`` say
    how much of that was a stopped process (:func:`paused_seconds`), and ``active_worker_s`` and
    ``samples_per_active_worker_s`` leave it out. ``remaining_samples`` are those of the config not in
    a counted shard, and ``remaining_worker_s`` what they would cost at the working rate (an estimate:
    a grasp's cost depends on what it lifts).

    ``by_sampler`` gives the same per action sampler (``uniform``, ``covering``): a shard's wall time is
    shared among its rows' samplers by row count, and with ``sampler`` (each row's, aligned with
    ``wall_time_s``) its stopped time is told apart per sampler. Covering grasps lift more and cost more,
    so ``remaining_worker_s`` prices each sampler's remaining samples at that sampler's working rate
    (at the pooled one for a sampler with no counted row yet)."""
    lay = schema.Layout(root)
    cfg = config_from_info(read_info(root))
    total = cfg.samples
    worker_s: float  # starts as the int 0 (kept as such when no sidecar is read)
    shards = rows = worker_s = piles = 0
    cpu_s: float | None = 0.0
    built_in_shards: set[int] = set()
    pids = set()
    per: dict[str, dict[str, float]] = {}
    remaining: dict[str, int] = {}
    for i in range(cfg.n_shards):
        samplers = [cfg.sampler_of(k) for k in cfg.shard_range(i)]
        side = None
        if lay.shard(i).exists():
            try:
                side = json.loads(lay.shard_sidecar(i).read_text())
                n, w = int(side["rows"]), float(side["wall_s"])
            except (OSError, ValueError, KeyError, TypeError):
                side = None  # validate reports missing or unreadable sidecars; the cost figures skip them
        if side is None:
            for name in samplers:
                remaining[name] = remaining.get(name, 0) + 1
            continue
        shards += 1
        rows += n
        worker_s += w
        piles += len(side.get("piles_built", []))
        built_in_shards.update(int(p) for p in side.get("piles_built", []))
        cpu_s = cpu_s + float(side["cpu_s"]) if cpu_s is not None and side.get("cpu_s") is not None else None
        pids.add(side.get("pid"))
        for name in set(samplers):
            share = samplers.count(name) / len(samplers)
            acc = per.setdefault(name, {"samples": 0.0, "worker_s": 0.0})
            acc["samples"] += n * share
            acc["worker_s"] += w * share
    if not shards:
        cpu_s = None

    def pile_shares(p: int) -> dict[str, float]:  # pile p's samples per sampler, as shares
        names = [cfg.sampler_of(k) for k in range(p * cfg.samples_per_pile, min((p + 1) * cfg.samples_per_pile, total))]
        return {name: names.count(name) / len(names) for name in set(names)} if names else {}

    builds = pile_builds(lay)
    elsewhere = {p: w for p, w in builds.items() if p not in built_in_shards}
    worker_s += sum(elsewhere.values())
    for p, w in elsewhere.items():
        for name, share in pile_shares(p).items():
            per.setdefault(name, {"samples": 0.0, "worker_s": 0.0})["worker_s"] += w * share
    paused_rows, paused_s = paused_seconds(wall_time_s) if wall_time_s is not None else (0, 0.0)
    # a pile build stopped or starved as a row would be (against the builds' own median)
    build_paused = dict(zip(builds, paused_each(np.asarray(list(builds.values()), dtype=float))))
    paused_builds = sum(1 for v in build_paused.values() if v > 0)
    paused_s += sum(build_paused.values())
    paused_build_by: dict[str, float] = {}
    for p, v in build_paused.items():
        if v > 0:
            for name, share in pile_shares(p).items():
                paused_build_by[name] = paused_build_by.get(name, 0.0) + v * share
    active = worker_s - paused_s
    rate = rows / active if active > 0 else float("nan")
    by_sampler = {}
    for name in sorted(set(per) | set(remaining)):
        acc = per.get(name, {"samples": 0.0, "worker_s": 0.0})
        p_s = 0.0
        if wall_time_s is not None and sampler is not None:
            p_s = paused_seconds(np.asarray(wall_time_s)[np.asarray(sampler) == name])[1]
            p_s += paused_build_by.get(name, 0.0)
        elif worker_s > 0:
            p_s = paused_s * acc["worker_s"] / worker_s
        act = acc["worker_s"] - p_s
        r = acc["samples"] / act if act > 0 and acc["samples"] > 0 else float("nan")
        left = remaining.get(name, 0)
        by_sampler[name] = {
            "samples": int(round(acc["samples"])),
            "worker_s": acc["worker_s"],
            "paused_s": p_s,
            "active_worker_s": act,
            "samples_per_active_worker_s": r,
            "remaining_samples": left,
            "remaining_worker_s": left / (r if math.isfinite(r) else rate) if left else 0.0,
        }
    return {
        "shards": shards,
        "samples": rows,
        "piles": len(builds),
        "piles_built": piles,
        "piles_built_elsewhere": len(elsewhere),
        "elsewhere_build_s": float(sum(elsewhere.values())),
        "worker_s": worker_s,
        "worker_processes": len(pids),
        "samples_per_worker_s": rows / worker_s if worker_s > 0 else float("nan"),
        "cpu_s": cpu_s,
        "samples_per_cpu_s": rows / cpu_s if cpu_s else float("nan"),
        "paused_rows": paused_rows,
        "paused_builds": paused_builds,
        "paused_s": paused_s,
        "active_worker_s": active,
        "samples_per_active_worker_s": rate,
        "remaining_samples": total - rows,
        "remaining_worker_s": sum(b["remaining_worker_s"] for b in by_sampler.values()) if rows < total else 0.0,
        "by_sampler": by_sampler,
    }


def cost_lines(g: dict) -> list[str]:
    """:func:`generation_cost`'s figures in words, one line each: the totals first, then (indented by two
    spaces) lost-shard pile builds, CPU time, stopped time, each sampler's rate and what remains.
    ``noodlesim summarize`` prints them; ``experiments/dataset_report.py`` writes them as a bullet and
    its sub-bullets. Empty where no shard was counted."""
    if not g["shards"]:
        return []
    lines = [
        f"{g['samples']} samples on {g['piles']} piles in {g['worker_s'] / 3600:.2f} worker-hours over "
        f"{g['worker_processes']} worker processes: {g['samples_per_worker_s']:.3f} samples/s per worker "
        "(wall clock: lower where the cores were shared with other work)"
    ]
    if g.get("piles_built_elsewhere"):
        lines.append(
            f"  including {g['piles_built_elsewhere']} pile builds ({g['elsewhere_build_s'] / 3600:.2f} h) "
            "of shards lost and made again (their piles were kept)"
        )
    if g.get("cpu_s"):
        lines.append(f"  {g['cpu_s'] / 3600:.2f} CPU-hours: {g['samples_per_cpu_s']:.3f} samples/s per core")
    else:
        lines.append("  no CPU time recorded: the shards were made before noodlesim 0.3.0 recorded cpu_s")
    if g.get("paused_rows") or g.get("paused_builds"):
        lines.append(
            f"  of which {g['paused_s'] / 3600:.2f} h stopped ({g.get('paused_rows', 0)} rows and "
            f"{g.get('paused_builds', 0)} pile builds over {PAUSE_FACTOR:g}x the median wall time: a worker "
            f"stopped, or starved by other jobs): {g['samples_per_active_worker_s']:.3f} samples/s per working worker"
        )
    by = g.get("by_sampler", {})
    if len(by) > 1:
        for name, b in by.items():
            lines.append(
                f"  {name}: {b['samples']} samples, {b['samples_per_active_worker_s']:.3f} samples/s per working "
                f"worker, {b['remaining_samples']} to make"
            )
    if g.get("remaining_samples", 0) > 0 and math.isfinite(g["remaining_worker_s"]):
        lines.append(
            f"  to finish: {g['remaining_samples']} samples, about {g['remaining_worker_s'] / 3600:.0f} "
            "worker-hours at the working rate"
            + (" of each sampler" if len(by) > 1 else "")
            + " (divide by the workers that will run them)"
        )
    return lines


def disk_usage(root: str | Path) -> dict:
    """Bytes of the dataset directory's files: ``total`` (their sizes, what a copy or an archive holds),
    ``total_allocated`` (the blocks they take on this file system, as ``du`` counts them; a hard-linked
    file once) and the sizes per top-level part (data, piles, meta, ...; they add up to ``total``).
    Safe while a generation writes into it."""
    seen: set[tuple[int, int]] = set()
    allocated = 0

    def size(path: Path) -> int:
        nonlocal allocated
        try:
            st = path.stat()
        except OSError:  # a temporary file of a running generation, renamed or removed meanwhile
            return 0
        if not path.is_file():
            return 0
        if (st.st_dev, st.st_ino) not in seen:
            seen.add((st.st_dev, st.st_ino))
            allocated += getattr(st, "st_blocks", 0) * 512 or st.st_size
        return st.st_size

    root = Path(root)
    parts = {}
    for child in sorted(root.iterdir()):
        parts[child.name] = size(child) if child.is_file() else sum(size(f) for f in child.rglob("*"))
    return {"total": sum(parts.values()), "total_allocated": allocated, **parts}


def summarize(root: str | Path, figure: str | Path | None = None, gallery: str | Path | None = None) -> dict:
    """Counts, label statistics, generation cost and disk use of the dataset ``root`` (also while it
    generates); with ``figure``, the summary figure there (``summary["figure"]``); with ``gallery``, the
    crop gallery there (:func:`noodlesim.dataset.gallery.crop_gallery`, ``summary["gallery"]``)."""
    info, c, missing = read_scalars(root)
    n = len(c["sample_index"])
    flagged = c["flagged"].astype(bool)
    ok = ~flagged
    lifted = c["lifted_mass_g"].astype(float)
    warnings: dict[str, int] = {}
    for w in c["warnings"][flagged]:
        for key in json.loads(w):
            warnings[key] = warnings.get(key, 0) + 1
    summary = {
        "samples": n,
        "expected_samples": info["n_samples"],
        "missing_shards": missing,
        "piles": int(len(np.unique(c["pile_index"]))) if n else 0,
        "flagged": int(flagged.sum()),
        "unstable": int(c["unstable"].astype(bool).sum()),
        "flag_reasons": warnings,
        "empty_grasps_share": float(np.mean(lifted[ok] == 0.0)) if ok.any() else float("nan"),
        "picks_10_80_g_share": float(np.mean((lifted[ok] >= 10) & (lifted[ok] <= 80))) if ok.any() else float("nan"),
        "lifted_mass_g": _stats(lifted[ok]),
        "load_mass_g": _stats(c["load_mass_g"].astype(float)[ok]),
        "n_clear": _stats(c["n_clear"].astype(float)[ok]),
        "wall_time_s": _stats(c["wall_time_s"].astype(float)),
        "by_sampler": _by_sampler(c, ok),
        "generation": generation_cost(root, c["wall_time_s"].astype(float), c["action_sampler"]),
        "disk_bytes": disk_usage(root),
    }
    if figure is not None and n:
        summary["figure"] = str(_figure(c, ok, Path(figure), root))
    if gallery is not None and n:
        from noodlesim.dataset.gallery import crop_gallery

        made = crop_gallery(root, gallery, c["sample_index"], lifted, ok)
        if made is not None:
            summary["gallery"] = str(made)
    return summary


def _by_sampler(c: dict, ok: np.ndarray) -> dict:
    """Per action sampler: samples, flagged per 100, and the shares of unflagged labels that are empty,
    in 10-80 g and in 60-80 g."""
    out = {}
    lifted = c["lifted_mass_g"].astype(float)
    for name in sorted(set(c["action_sampler"].tolist())):
        rows = c["action_sampler"] == name
        good = lifted[rows & ok]
        out[name] = {
            "samples": int(rows.sum()),
            "flagged_per_100": float(100.0 * np.mean(~ok[rows])),
            "empty_share": float(np.mean(good == 0.0)) if good.size else float("nan"),
            "share_10_80_g": float(np.mean((good >= 10) & (good <= 80))) if good.size else float("nan"),
            "share_60_80_g": float(np.mean((good >= 60) & (good <= 80))) if good.size else float("nan"),
            "lifted_mass_g": _stats(good),
        }
    return out


def _action_map(ax, c: dict, ok: np.ndarray, fig, bins: int = 8) -> None:
    """Mean lifted mass of the unflagged grasps over a width x depth grid (the action's effect at a
    glance); cells with fewer than 3 grasps are left blank."""
    w = c["width_mm"].astype(float)[ok]
    d = c["depth_m"].astype(float)[ok] * 1e3
    y = c["lifted_mass_g"].astype(float)[ok]
    if not y.size:
        ax.set_axis_off()
        return
    we = np.linspace(w.min(), w.max() + 1e-9, bins + 1)
    de = np.linspace(d.min(), d.max() + 1e-9, bins + 1)
    total, _, _ = np.histogram2d(w, d, bins=(we, de), weights=y)
    count, _, _ = np.histogram2d(w, d, bins=(we, de))
    mean = np.where(count >= 3, total / np.maximum(count, 1), np.nan)
    im = ax.pcolormesh(we, de, mean.T, cmap="viridis", shading="flat")
    fig.colorbar(im, ax=ax, label="mean lifted mass (g)")
    ax.set(xlabel="width (mm)", ylabel="depth (mm)", title="mean lifted mass over width x depth")


def _figure(c: dict, ok: np.ndarray, path: Path, root) -> Path:
    plt = pyplot()

    lifted = c["lifted_mass_g"].astype(float)
    load = c["load_mass_g"].astype(float)
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.2))
    good = lifted[ok][np.isfinite(lifted[ok])]
    both = np.concatenate([good, load[ok][np.isfinite(load[ok])]])
    lo = min(0.0, float(both.min())) if both.size else 0.0
    top = max(1.0, float(both.max()) if both.size else 1.0)
    bins = np.linspace(lo, top * 1.02, 30)
    samplers = sorted(set(c["action_sampler"].tolist()))
    if len(samplers) > 1:  # the body-mass label per sampler
        for name, colour in zip(samplers, ("tab:blue", "tab:green", "tab:purple")):
            sel = ok & (c["action_sampler"] == name) & np.isfinite(lifted)
            axes[0].hist(lifted[sel], bins=bins, color=colour, alpha=0.5, label=f"lifted mass (a), {name}")
    else:
        axes[0].hist(good, bins=bins, color="tab:blue", alpha=0.8, label="lifted mass (a)")
    axes[0].hist(
        load[ok][np.isfinite(load[ok])], bins=bins, histtype="step", color="tab:orange", lw=1.5, label="load (b)"
    )
    axes[0].set(xlabel="label (g)", ylabel="samples", title=f"labels of {int(ok.sum())} unflagged samples")
    axes[0].legend()
    for ax, name, scale, unit in ((axes[1], "width_mm", 1.0, "width (mm)"), (axes[2], "depth_m", 1e3, "depth (mm)")):
        x = c[name].astype(float) * scale
        ax.scatter(x[ok], lifted[ok], s=8, alpha=0.5, label="unflagged")
        if (~ok).any():
            ax.scatter(x[~ok], np.zeros(int((~ok).sum())), s=14, marker="x", color="tab:red", label="flagged (NaN / 0)")
        ax.set(xlabel=unit, ylabel="lifted mass (g)", title=f"lifted mass vs {unit.split()[0]}")
        ax.legend(loc="upper left")
    _action_map(axes[3], c, ok, fig)
    fig.suptitle(f"{Path(root).name}: {len(lifted)} samples", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)  # the path written: ".png" added where it had no suffix
