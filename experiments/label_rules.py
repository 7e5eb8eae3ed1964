"""The body-mass label's two rules on the same grasps: how often they differ, how each agrees with the
scale, and how chaotic each is under a 0.1 mm shift of the grasp.

``EpisodeConfig.lifted_label`` chooses which clear strips (lowest vertex above the pile top plus the
margin) the body-mass label counts: ``clear`` all of them (the rule of datasets made before
2026-12-17), ``carried`` those the gripper carries at the end of the hold (a chain of contacts to its
geoms). Both are read from one simulated end state, so each grasp is simulated once per position: the
stored action and the action moved by +/- ``--shift-mm`` in x. Stored grasps of ``--data`` are taken
pile by pile (``--piles``, ``--per-pile`` each, flagged ones skipped); the unshifted label of the
dataset's own rule must equal the stored one (the replay is exact; the exit status is 1 otherwise).

    python experiments/label_rules.py --data DATA/noodlesim-20k-0.3 --piles 0,1,2,3,4,5 --per-pile 4 \\
        --out RUNS/label-rules

One JSON file per grasp in OUT/grasps (rerunning completes an interrupted run; the table reads only
this run's selection, and a grasp stored with another ``--shift-mm`` is refused), then a table:
per rule, the share of grasps whose label differs from the other rule's, mean |label - load| and the
share off the scale by half a strip or more, and under the shift the mean |change| and the share
changed by half a strip or more (the chaos floor), with the load label's own shift for reference.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import noodlesim  # noqa: F401  (selects the OpenGL backend before mujoco is imported)
from noodlesim import io, snapshot
from noodlesim.action import Action
from noodlesim.cli_options import comma_ints, int_in
from noodlesim.dataset import schema
from noodlesim.dataset.generate import config_from_info
from noodlesim.dataset.summarize import first_grasps, read_scalars
from noodlesim.episode import Episode, FinalState, classify_strips

import numpy as np
from tqdm import tqdm

RULES = ("clear", "carried")


def run_grasp(ep: Episode, action, margin_m: float) -> dict:
    """One grasp: both body-mass labels (g) from its end state, the load label (g) and the flags."""
    rec = FinalState()
    r = ep.run(action, keep_images=False, recorder=rec)
    out = {"load_g": float(r.load_mass_g), "carried_g": float(r.lifted_mass_g), "flagged": bool(r.flagged)}
    if rec.data is None:
        return out | {"clear_g": float("nan")}
    scene = ep.scene
    clear, _ = classify_strips(scene.vertex_positions(rec.data), ep.pile_top_z_m, margin_m)
    return out | {"clear_g": float(1e3 * scene.strip_mass_kg[clear].sum())}


def summary(rows: list[dict], strip_g: float) -> list[str]:
    """The markdown table of the module docstring."""
    half = strip_g / 2
    ok = [r for r in rows if not any(p["flagged"] for p in r["runs"].values())]
    base = {rule: np.array([r["runs"]["0"][f"{rule}_g"] for r in ok]) for rule in RULES}
    load = np.array([r["runs"]["0"]["load_g"] for r in ok])
    shifts = [k for k in (ok[0]["runs"] if ok else {}) if k != "0"]
    lines = [
        f"{len(ok)} grasps ({len(rows) - len(ok)} with a flagged run left out); "
        f"rules differ on {np.mean(base['clear'] != base['carried']):.0%} of them "
        f"(mean clear - carried {np.mean(base['clear'] - base['carried']):+.2f} g)",
        "",
        "| label | mean abs(label - load) g | off the scale by >= half a strip | "
        + " | ".join(f"shift {s} mm: mean abs change g / changed by >= half a strip" for s in shifts)
        + " |",
        "|---|---|---|" + "---|" * len(shifts),
    ]
    for name in (*RULES, "load"):
        values = load if name == "load" else base[name]
        cells = (
            ["-", "-"]
            if name == "load"
            else [f"{np.mean(np.abs(values - load)):.2f}", f"{np.mean(np.abs(values - load) >= half):.0%}"]
        )
        for s in shifts:
            key = "load_g" if name == "load" else f"{name}_g"
            moved = np.array([r["runs"][s][key] for r in ok])
            d = np.abs(moved - values)
            cells.append(f"{np.mean(d):.2f} / {np.mean(d >= half):.0%}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table, writes OUT/report.md; returns 1 where the
    unshifted run under the dataset's own rule misses a stored label, else 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--piles", type=comma_ints, default=[0, 1, 2, 3, 4, 5], help="pile indices, comma-separated")
    p.add_argument("--per-pile", type=int_in(1, 1000), default=4)
    p.add_argument("--shift-mm", type=float, default=0.1)
    args = p.parse_args(argv)
    piles = args.piles
    if not 0 < args.shift_mm <= 10:
        p.error(f"--shift-mm: 0 < shift <= 10, got {args.shift_mm}")
    info, cols, _ = read_scalars(args.data)
    cfg = config_from_info(info)
    stored_rule = cfg.episode.lifted_label
    lay = schema.Layout(args.data)
    by_pile = first_grasps(cols, piles, args.per_pile)
    todo = [i for rows in by_pile.values() for i in rows]
    if not todo:
        p.error(f"--piles {','.join(map(str, piles))}: no unflagged stored grasps on these piles in {args.data}")
    out_dir = args.out / "grasps"
    out_dir.mkdir(parents=True, exist_ok=True)
    offsets = {"0": 0.0, f"+{args.shift_mm:g}": args.shift_mm, f"-{args.shift_mm:g}": -args.shift_mm}
    episode_cfg = dataclasses.replace(cfg.episode, lifted_label="carried")
    mismatches = 0
    rows: list[dict] = []  # this selection's grasps only: OUT/grasps may hold other --piles' too
    bar = tqdm(total=len(todo), desc="label rules", unit="grasp")
    for pile, indices in by_pile.items():
        snap = snapshot.load(lay.pile_npz(pile))
        with Episode(snap, episode_cfg) as ep:
            for i in indices:
                k = int(cols["sample_index"][i])
                path = out_dir / f"s{k:06d}.json"
                if not path.is_file():
                    action = Action(
                        float(cols["x_m"][i]),
                        float(cols["y_m"][i]),
                        float(cols["width_mm"][i]),
                        float(cols["depth_m"][i]),
                    )
                    runs = {
                        name: run_grasp(
                            ep, dataclasses.replace(action, x_m=action.x_m + 1e-3 * dx), episode_cfg.clear_margin_m
                        )
                        for name, dx in offsets.items()
                    }
                    row = {
                        "sample_index": k,
                        "pile": pile,
                        "stored_lifted_g": float(cols["lifted_mass_g"][i]),
                        "runs": runs,
                    }
                    io.atomic_write_json(path, row)
                row = json.loads(path.read_text())
                if set(row["runs"]) != set(offsets):
                    bar.close()
                    p.error(
                        f"--shift-mm {args.shift_mm:g}: {path} was run with {sorted(row['runs'])}; give another --out"
                    )
                rows.append(row)
                if row["runs"]["0"][f"{stored_rule}_g"] != row["stored_lifted_g"]:
                    mismatches += 1
                bar.update()
    bar.close()
    strip_g = 1e3 * cfg.scene.strip.mass_kg
    text = "\n".join(
        [f"dataset {args.data.name} (its rule: {stored_rule}); {mismatches} stored labels not reproduced", ""]
        + summary(rows, strip_g)
    )
    (args.out / "report.md").write_text(text + "\n")
    print(text)
    return 1 if mismatches else 0


if __name__ == "__main__":
    sys.exit(main())
