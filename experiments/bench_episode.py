"""Grasp-episode throughput at full (the default) and local fidelity, and the local model's validation.

For each of --piles settled piles (fresh seeds) the same --episodes random actions run at full
fidelity (the whole pile simulated, EpisodeConfig's default) and at local fidelity (only the strips
the grasp can move; the rest frozen as static geometry). Prints samples/s for both, the speed-up, the
per-phase wall-time split, and the validation figures of the approximation against full simulation on
the same snapshots and actions: mean and 90th percentile of |difference| in lifted mass and the share
of samples that differ by more than 2 g. One process, one core; both fidelities measured in the same
run.

    python experiments/bench_episode.py --piles 2 --episodes 6          # README figures
    python experiments/bench_episode.py --strips 60 --piles 1 --episodes 3   # quick look
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import noodlesim  # noqa: E402,F401
from noodlesim import snapshot  # noqa: E402
from noodlesim.config import SECTIONS, PileConfig, SceneConfig, StripConfig  # noqa: E402
from noodlesim.dataset.actions import sample_uniform  # noqa: E402
from noodlesim.episode import Episode, EpisodeConfig  # noqa: E402
from noodlesim.pile import make_pile  # noqa: E402

import numpy as np  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table, writes ``--out`` (JSON); returns 0."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--strips", type=int, default=SceneConfig().strips)
    parser.add_argument("--section", choices=SECTIONS, default=StripConfig().section)
    parser.add_argument("--piles", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=6, help="random actions per pile")
    parser.add_argument("--seed", type=int, default=1000, help="first pile seed (and action seed)")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_episode.json"))
    args = parser.parse_args(argv)

    scene_config = SceneConfig(strips=args.strips, strip=StripConfig(section=args.section))
    fidelities = {"full": EpisodeConfig(fidelity="full"), "local": EpisodeConfig(fidelity="local")}
    rng = np.random.default_rng(args.seed)
    rows = []
    for p in range(args.piles):
        pile = make_pile(scene_config, PileConfig(seed=args.seed + p), progress=False)
        snap = snapshot.capture(pile.scene, pile.data, pile.pile_config, pile.report.to_dict())
        space, bin_ = fidelities["full"].action_space, scene_config.bin
        actions = [sample_uniform(space, bin_, int(rng.integers(2**63))) for _ in range(args.episodes)]
        for name, cfg in fidelities.items():
            with Episode(snap, cfg, scene=pile.scene) as ep:
                for k, action in enumerate(actions):
                    r = ep.run(action, keep_images=False)
                    rows.append({"pile": p, "episode": k, **r.labels()})
                    print(
                        f"  pile {p} ep {k} {name:5s} {r.lifted_mass_g:6.2f} g (load {r.load_mass_g:6.2f} g) "
                        f"{r.n_simulated_strips:3d} strips {r.wall_time_s:5.1f} s{' FLAGGED' if r.flagged else ''}",
                        file=sys.stderr,
                        flush=True,
                    )

    def of(fid: str, key: str) -> np.ndarray:
        return np.array([r[key] for r in rows if r["fidelity"] == fid], dtype=float)

    summary = {}
    for fid in fidelities:
        wall = of(fid, "wall_time_s")
        phases = [r["phase_wall_s"] for r in rows if r["fidelity"] == fid]
        summary[fid] = {
            "samples_per_s": len(wall) / wall.sum(),
            "mean_wall_s": float(wall.mean()),
            "mean_simulated_strips": float(of(fid, "n_simulated_strips").mean()),
            "phase_share": {k: float(np.sum([ph.get(k, 0.0) for ph in phases]) / wall.sum()) for k in phases[0]},
            "flagged": int(sum(1 for r in rows if r["fidelity"] == fid and (r["warnings"] or r["unstable"]))),
        }
    flagged = np.array([bool(r["warnings"]) or r["unstable"] for r in rows if r["fidelity"] == "local"]) | np.array(
        [bool(r["warnings"]) or r["unstable"] for r in rows if r["fidelity"] == "full"]
    )
    # Flagged episodes (either fidelity) are reported, not compared: their labels are not physical.
    diff = np.abs(of("local", "lifted_mass_g") - of("full", "lifted_mass_g"))[~flagged]
    diff_load = np.abs(of("local", "load_mass_g") - of("full", "load_mass_g"))[~flagged]
    validation = {
        "n": int(len(diff)),
        "n_flagged_pairs_excluded": int(flagged.sum()),
        "mean_abs_diff_g": float(diff.mean()),
        "p90_abs_diff_g": float(np.percentile(diff, 90)),
        "share_diff_over_2g": float(np.mean(diff > 2.0)),
        "mean_abs_diff_load_g": float(diff_load.mean()),
        "full_mean_lifted_g": float(of("full", "lifted_mass_g").mean()),
    }
    speedup = summary["local"]["samples_per_s"] / summary["full"]["samples_per_s"]
    phase_names = list(summary["full"]["phase_share"])
    lines = [
        f"Pile: {args.strips} {args.section}-section strips; {args.piles} piles x {args.episodes} random actions, "
        "same snapshots and actions at both fidelities, one process.",
        "",
        "| fidelity | samples/s | s per sample | simulated strips | " + " | ".join(phase_names) + " | flagged |",
        "|---|---|---|---|" + "---|" * len(phase_names) + "---|",
    ]
    for fid, s in summary.items():
        lines.append(
            f"| {fid} | {s['samples_per_s']:.3f} | {s['mean_wall_s']:.1f} | {s['mean_simulated_strips']:.0f} | "
            + " | ".join(f"{100 * s['phase_share'][k]:.0f}%" for k in phase_names)
            + f" | {s['flagged']} |"
        )
    lines += [
        "",
        f"Speed-up local vs full: {speedup:.2f}x.",
        f"Validation (local - full, lifted mass, n = {validation['n']}, "
        f"{validation['n_flagged_pairs_excluded']} flagged pairs excluded): mean |diff| {validation['mean_abs_diff_g']:.2f} g, "
        f"p90 {validation['p90_abs_diff_g']:.2f} g, share > 2 g {100 * validation['share_diff_over_2g']:.0f}% "
        f"(full-fidelity mean lift {validation['full_mean_lifted_g']:.1f} g; load label mean |diff| "
        f"{validation['mean_abs_diff_load_g']:.2f} g).",
    ]
    text = "\n".join(lines)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "rows": rows,
                "summary": summary,
                "validation": validation,
                "speedup": speedup,
                "scene_config": scene_config.to_dict(),
                "episode_config": dataclasses.asdict(fidelities["local"]),
                "table_markdown": text,
            },
            indent=2,
            default=str,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
