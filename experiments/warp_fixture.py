"""Makes the committed fixture of the GPU check (experiments/device_check.sh): some piles of a dataset
and the C MuJoCo labels of their stored grasps, without images.

    python experiments/warp_fixture.py --data DATA/pilot-0.3 --piles 1,4,5,6 --out tests/fixtures/warp-c-labels

Writes ``pile-NNNNNN.npz`` / ``.json`` (the exact snapshots, copied) and ``labels.csv`` (one row per
stored grasp of those piles: the action and its C labels), and ``source.json`` (the dataset's
scene preset, noodlesim version and model hash, so that a check on another model is refused).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

import noodlesim  # noqa: F401
from noodlesim.dataset import schema
from noodlesim.dataset.summarize import read_scalars

COLUMNS = (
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
    "flagged",
    "action_sampler",
)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a noodlesim dataset (C MuJoCo labels)")
    ap.add_argument("--piles", required=True, help="pile indices, comma-separated")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    piles = [int(p) for p in args.piles.split(",") if p.strip()]
    info, cols, _ = read_scalars(args.data)
    lay = schema.Layout(args.data)
    args.out.mkdir(parents=True, exist_ok=True)
    for p in piles:
        for src in (lay.pile_npz(p), lay.pile_json(p)):
            shutil.copyfile(src, args.out / src.name)
    rows = [i for i in range(len(cols["sample_index"])) if int(cols["pile_index"][i]) in piles]
    with open(args.out / "labels.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for i in rows:
            w.writerow([cols[c][i].item() if hasattr(cols[c][i], "item") else cols[c][i] for c in COLUMNS])
    source = {
        "dataset": args.data.name,
        "scene_preset": info.get("scene_preset"),
        "noodlesim_version": info.get("noodlesim_version"),
        "model_hash": info.get("model_hash"),
        "piles": piles,
        "grasps": len(rows),
    }
    (args.out / "source.json").write_text(json.dumps(source, indent=2) + "\n")
    print(f"{len(piles)} piles, {len(rows)} grasps -> {args.out}")


if __name__ == "__main__":
    main()
