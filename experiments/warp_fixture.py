"""Makes the committed fixture of the GPU check (experiments/device_check.sh): some piles of a dataset
and the C MuJoCo labels of their stored grasps, without images.

    python experiments/warp_fixture.py --data DATA/pilot-0.3 --piles 1,4,5,6 --out tests/fixtures/warp-c-labels

Writes ``pile-NNNNNN.npz`` / ``.json`` (the exact snapshots, copied) and ``labels.csv`` (one row per
stored grasp of those piles: the action and its C labels), and ``source.json`` (the dataset's
scene preset, noodlesim version and model hash, so that a check on another model is refused).

C's own chaos envelope of some grasps (their labels with the grasp moved in x by a tenth of a
millimetre or two, C MuJoCo being deterministic): ``labels-shifted.csv``, which Warp's labels are
judged against (``noodlesim.warp_check.within_envelope``):

    python experiments/warp_fixture.py --shift tests/fixtures/warp-c-labels --select light --per-pile 2 --shifts-mm=-0.2,-0.1,0.1,0.2
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

import noodlesim  # noqa: F401
from noodlesim.dataset import schema
from noodlesim.dataset.generate import config_from_info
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


SHIFTED_COLUMNS = ("sample_index", "pile_index", "dx_mm", "lifted_mass_g", "flagged")


def write_shifted(root: Path, shifts_mm: tuple[float, ...], select: str, per_pile: int | None) -> None:
    """C labels of the selected stored grasps of the fixture at ``root`` moved by each shift (mm),
    merged into ``labels-shifted.csv`` (rows of other grasps or shifts already there are kept)."""
    from noodlesim import warp_check

    fx = warp_check.load_fixture(root)
    rows = warp_check.c_shift_rows(
        fx,
        shifts_mm,
        select,
        per_pile,
        progress=lambda p, n, sec: print(f"pile {p}: {n} grasps x {len(shifts_mm)} shifts in {sec:.0f} s", flush=True),
    )
    path = root / warp_check.SHIFTED_FILE
    old: dict[tuple[int, float], list] = {}
    if path.is_file():
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                old[(int(r["sample_index"]), float(r["dx_mm"]))] = [r[c] for c in SHIFTED_COLUMNS]
    for r in rows:
        old[(r["sample_index"], r["dx_mm"])] = [
            r["sample_index"],
            r["pile"],
            r["dx_mm"],
            r["moved_lifted_mass_g"],
            r["moved_flagged"],
        ]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SHIFTED_COLUMNS)
        for key in sorted(old):
            w.writerow(old[key])
    print(f"{len(rows)} shifted C labels -> {path} ({len(old)} rows in all)")


def main(argv=None) -> None:
    """CLI entry point (see the module docstring): writes the fixture to ``--out``, or with ``--shift`` adds C's
    labels of moved grasps to a fixture."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, help="a noodlesim dataset (C MuJoCo labels)")
    ap.add_argument("--piles", help="pile indices, comma-separated")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--shift", type=Path, default=None, help="a fixture: add C's labels of moved grasps to it")
    ap.add_argument("--shifts-mm", default="-0.2,-0.1,0.1,0.2", help="x shifts (mm) with --shift")
    ap.add_argument("--select", default="light", choices=["first", "light", "heavy"], help="grasps, with --shift")
    ap.add_argument("--per-pile", type=int, default=None, help="at most this many grasps per pile, with --shift")
    args = ap.parse_args(argv)
    if args.shift is not None:
        shifts = tuple(float(v) for v in args.shifts_mm.split(",") if v.strip())
        write_shifted(args.shift, shifts, args.select, args.per_pile)
        return
    if not (args.data and args.piles and args.out):
        ap.error("--data, --piles and --out are required (or --shift FIXTURE)")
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
        "lifted_label": config_from_info(info).episode.lifted_label,  # the rule of its body-mass labels
        "piles": piles,
        "grasps": len(rows),
    }
    (args.out / "source.json").write_text(json.dumps(source, indent=2) + "\n")
    print(f"{len(piles)} piles, {len(rows)} grasps -> {args.out}")


if __name__ == "__main__":
    main()
