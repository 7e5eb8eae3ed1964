"""Random grasp episodes at default fidelity: the label distribution and the cost per sample.

    python experiments/random_episodes.py --episodes 200 --piles 4 --out runs/random_episodes

Writes ``episodes.csv`` (one row per episode), ``histogram.png`` (lifted mass, both labels) and
``summary.json``, and prints: share of empty grasps, share of picks in 10-80 g, the largest lift,
mean |load - body| (all episodes, and those where nothing dangles), flagged episodes (counted, left
out of the statistics), samples/s per core (this process is single-threaded; pile building is timed
separately). ``--from-csv`` re-summarizes an existing run; ``--from-dataset DIR`` summarizes the
first --episodes samples of a ``noodlesim generate`` dataset instead (they are the same kind of
random grasps; samples/s per core then comes from the stored per-episode wall times).

    python experiments/random_episodes.py --from-dataset DATA/noodlesim-5k --episodes 200
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import noodlesim  # noqa: E402,F401
from noodlesim import snapshot  # noqa: E402
from noodlesim.config import PileConfig, SceneConfig  # noqa: E402
from noodlesim.episode import Episode, EpisodeConfig  # noqa: E402
from noodlesim.pile import make_pile  # noqa: E402

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from noodlesim.dataset.actions import sample_uniform  # noqa: E402
from noodlesim.plotting import pyplot, save_figure  # noqa: E402


def summarize(rows: list[dict], out: Path, piles: int, strips: int) -> dict:
    """Label statistics and the histogram PNG. Flagged episodes (MuJoCo warnings, instability) are
    counted and left out of the statistics, never silently dropped."""
    flagged = np.array([str(r["unstable"]) == "True" or r["warnings"] not in ("{}", {}) for r in rows])
    ok = [r for r, f in zip(rows, flagged) if not f]
    body = np.array([float(r["lifted_mass_g"]) for r in ok])
    load = np.array([float(r["load_mass_g"]) for r in ok])
    dangling = np.array([int(r["n_dangling"]) for r in ok])
    no_dangle = dangling == 0
    summary = {
        "episodes": len(rows),
        "flagged": int(flagged.sum()),
        "piles": piles,
        "strips": strips,
        "share_empty": float(np.mean(body == 0.0)),
        "share_10_80_g": float(np.mean((body >= 10.0) & (body <= 80.0))),
        "max_lifted_g": float(body.max()),
        "mean_lifted_g": float(body.mean()),
        "mean_abs_load_minus_body_g": float(np.mean(np.abs(load - body))),
        "mean_abs_load_minus_body_no_dangling_g": float(np.mean(np.abs(load - body)[no_dangle]))
        if no_dangle.any()
        else None,
    }
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    bins = np.arange(0, max(85.0, body.max() + 5), 2.5)
    ax[0].hist(body, bins=bins, color="tab:blue", alpha=0.8, label="body mass (strips held clear)")
    ax[0].hist(
        np.clip(load, 0, bins[-1]), bins=bins, histtype="step", color="tab:red", lw=1.5, label="load on the z axis"
    )
    ax[0].axvspan(10, 80, color="grey", alpha=0.12, label="paper targets 10-80 g")
    ax[0].set(
        xlabel="lifted mass (g)",
        ylabel="episodes",
        title=f"{len(ok)} random grasps ({int(flagged.sum())} flagged left out), {piles} piles",
    )
    ax[0].legend(fontsize=8)
    ax[1].scatter(body, load, s=10, c=dangling, cmap="viridis")
    lim = max(body.max(), load.max()) + 2
    ax[1].plot([0, lim], [0, lim], "k--", lw=0.8)
    ax[1].set(xlabel="body-mass label (g)", ylabel="load label (g)", title="load vs body (colour: dangling strips)")
    fig.tight_layout()
    save_figure(fig, out / "histogram.png", dpi=110)
    return summary


def from_dataset(args) -> int:
    """``--from-dataset``: the dataset's first ``--episodes`` samples (by sample index) written to
    OUT/episodes.csv and summarised, samples/s per core from their stored wall times; returns 0."""
    from noodlesim.dataset.generate import read_info

    import pyarrow.parquet as pq

    info = read_info(args.from_dataset)
    cols = [
        "sample_index",
        "pile_index",
        "x_m",
        "y_m",
        "width_mm",
        "depth_m",
        "lifted_mass_g",
        "load_mass_g",
        "n_clear",
        "n_dangling",
        "dangling_mass_g",
        "depth_clamped",
        "unstable",
        "warnings",
        "n_simulated_strips",
        "sim_time_s",
        "wall_time_s",
    ]
    rows = []
    for shard in sorted((args.from_dataset / "data").glob("shard-*.parquet")):
        rows += pq.read_table(shard, columns=cols).to_pylist()
    rows = sorted(rows, key=lambda r: r["sample_index"])[: args.episodes]
    if len(rows) < args.episodes:
        print(f"note: the dataset has only {len(rows)} finished samples", file=sys.stderr)
    for r in rows:
        r["pile"], r["episode"] = r.pop("pile_index"), r.pop("sample_index")
    with open(args.out / "episodes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    strips = info["generation"]["scene"]["strips"]
    summary = summarize(rows, args.out, len({r["pile"] for r in rows}), strips)
    summary["source"] = str(args.from_dataset)
    summary["samples_per_s_per_core"] = len(rows) / sum(r["wall_time_s"] for r in rows)
    summary["mean_simulated_time_s"] = float(np.mean([r["sim_time_s"] for r in rows]))
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring); returns 0."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--piles", type=int, default=4)
    parser.add_argument("--strips", type=int, default=SceneConfig().strips)
    parser.add_argument("--seed", type=int, default=2000)
    parser.add_argument("--out", type=Path, default=Path("runs/random_episodes"))
    parser.add_argument("--from-csv", action="store_true", help="only re-summarize OUT/episodes.csv")
    parser.add_argument(
        "--from-dataset",
        type=Path,
        default=None,
        help="summarize the first --episodes samples of this dataset instead of simulating",
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.from_csv:
        with open(args.out / "episodes.csv") as f:
            rows = list(csv.DictReader(f))
        summary = summarize(rows, args.out, args.piles, args.strips)
        print(json.dumps(summary, indent=2))
        return 0

    if args.from_dataset is not None:
        return from_dataset(args)

    scene_config = SceneConfig(strips=args.strips)
    cfg = EpisodeConfig()
    rng = np.random.default_rng(args.seed)
    per_pile = [args.episodes // args.piles + (1 if i < args.episodes % args.piles else 0) for i in range(args.piles)]
    rows, pile_wall, episode_wall = [], 0.0, 0.0
    bar = tqdm(total=args.episodes, unit="episode")
    scene = None
    for p, n in enumerate(per_pile):
        t0 = time.perf_counter()
        pile = make_pile(scene_config, PileConfig(seed=args.seed + p), scene=scene, progress=False)
        scene = pile.scene
        snap = snapshot.capture(pile.scene, pile.data, pile.pile_config)
        pile_wall += time.perf_counter() - t0
        with Episode(snap, cfg, scene=scene) as ep:
            for k in range(n):
                t0 = time.perf_counter()
                r = ep.run(
                    sample_uniform(cfg.action_space, scene_config.bin, int(rng.integers(2**63))), keep_images=False
                )
                episode_wall += time.perf_counter() - t0
                row = {
                    "pile": p,
                    "episode": k,
                    **r.action.to_dict(),
                    **{
                        key: r.labels()[key]
                        for key in (
                            "lifted_mass_g",
                            "load_mass_g",
                            "n_clear",
                            "n_dangling",
                            "dangling_mass_g",
                            "depth_clamped",
                            "unstable",
                            "n_simulated_strips",
                            "sim_time_s",
                            "wall_time_s",
                        )
                    },
                    "warnings": json.dumps(r.warnings),
                }
                rows.append(row)
                bar.update(1)
                bar.set_postfix_str(f"{r.lifted_mass_g:.1f} g, {len(rows) / episode_wall:.3f} samples/s")
    bar.close()

    with open(args.out / "episodes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = summarize(rows, args.out, args.piles, args.strips)
    summary["samples_per_s_per_core"] = len(rows) / episode_wall
    summary["pile_build_wall_s_mean"] = pile_wall / args.piles
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
