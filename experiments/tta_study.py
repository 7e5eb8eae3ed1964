"""Test-time augmentation: does averaging an estimator over the crop's symmetries help?

    python experiments/tta_study.py RUNS/study/e2e-dihedral-depth-cosine RUNS/study/s0-e2e-flips-depth-cosine \\
        --split val --out RUNS/tta-val.md

Mirroring the pile about the bin's axes is a symmetry of the scene (``learn.augment``): a left-right
flip of the crop goes with x -> -x, an up-down flip with y -> -y, exactly; a 90-degree turn is only
approximate (the fingers are 60-degree symmetric, and the bin is not square). An estimator trained with
those augmentations is invariant to them only as far as it learnt to be. Test-time augmentation (TTA)
scores every variant of a crop and takes the equal-weight mixture of the variants' Gaussians, as a deep
ensemble mixes its members (``learn.ensemble.mixture``): the mean is the variants' mean, the variance
their variance plus the spread of their means.

Each run (an estimator run or a ``learn.ensemble`` directory) is scored on ``--split`` of its own
dataset (``val``: the validation piles, which may guide a choice; ``test`` only for figures no choice
reads) three ways: as it is (``none``), over the 4 flips (``flips``) and over the 8 flips and turns
(``dihedral``); turns are left out for a run that reads x and y (``use_xy``), which they cannot carry.
An ensemble's variants are mixed over members and variants together. The table gives NLL, MAE and bias
overall and MAE / NLL per range of the true label above 10 g, beside the ridge (``linear``) and
gradient-boosting (``gbm``) baselines of the first run's training piles (``learn.evaluate``'s), and the
mean spread (SD) of a row's mean over its variants, in grams: how far the run is from invariant.

Writes ``--out`` (markdown, also printed) and ``--out`` with ``.json`` (every figure).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import noodlesim  # noqa: F401  (before numpy: it pins numpy's and torch's CPU kernels)

import numpy as np

if TYPE_CHECKING:
    from learn.data import Samples

MODES = ("none", "flips", "dihedral")


def group(mode: str) -> list[tuple[bool, bool, int]]:
    """The (flip_lr, flip_ud, turns) variants of ``mode``, the identity first: 1, 4 or 8."""
    flips = [(lr, ud, 0) for lr in (False, True) for ud in (False, True)]
    if mode == "none":
        return flips[:1]
    if mode == "flips":
        return flips
    if mode == "dihedral":
        return flips + [(lr, ud, 1) for lr in (False, True) for ud in (False, True)]
    raise ValueError(f"mode: one of {MODES}, got {mode!r}")


def variant_samples(s: Samples, flip_lr: bool, flip_ud: bool, turns: int) -> Samples:
    """``s`` (``learn.data.Samples``) with every crop and action mapped by one variant of
    ``learn.augment.variant`` (the transform training used)."""
    import torch

    from learn.augment import variant

    rgb = torch.from_numpy(np.ascontiguousarray(s.rgb)).permute(0, 3, 1, 2)  # (N, 3, H, W) uint8
    depth = torch.from_numpy(np.ascontiguousarray(s.depth_m))[:, None]  # (N, 1, H, W) m
    actions = torch.from_numpy(s.actions.astype(np.float64))
    rgb, depth, actions = variant(rgb, depth, actions, flip_lr, flip_ud, turns)
    out = s.subset(np.arange(len(s)))
    out.rgb = np.ascontiguousarray(rgb.permute(0, 2, 3, 1).numpy())
    out.depth_m = np.ascontiguousarray(depth[:, 0].numpy())
    out.actions = actions.numpy().astype(s.actions.dtype)
    return out


def score(run: Path, split: str) -> tuple[dict, Samples, Samples]:
    """``run``'s figures on ``split`` of its own data under each mode; also the rows and the training
    rows (for the baselines)."""
    import torch

    from learn.data import load_samples
    from learn.ensemble import mixture
    from learn.evaluate import by_label_range, learned_run, predict_members
    from learn.runs import RunError
    from learn.train import gaussian_metrics

    torch.set_num_threads(1)
    lr = learned_run(run)
    if lr.calibration is not None:
        raise RunError(f"{run}: a calibrated run; score its base run {lr.base}")
    key = f"{split}_piles"
    if not lr.split.get(key):
        raise RunError(f"--split {split}: {run} holds out no {split} piles")
    samples = load_samples(lr.data(), verbose=False)
    rows = samples.subset(np.flatnonzero(np.isin(samples.pile_index, lr.split[key])))
    train = samples.subset(np.flatnonzero(np.isin(samples.pile_index, lr.split["train_piles"])))
    models = lr.models()
    use_xy = bool(lr.config["model"].get("use_xy"))
    per_variant = {}  # (lr, ud, turns) -> (M, N) means, stds
    for v in group("dihedral"):
        if use_xy and v[2]:
            continue
        per_variant[v] = predict_members(models, variant_samples(rows, *v))
    y = rows.labels
    out: dict[str, dict[str, Any] | None] = {}
    for mode in MODES:
        vs = [v for v in group(mode) if v in per_variant]
        if mode == "dihedral" and use_xy:
            out[mode] = None  # turns cannot carry x and y
            continue
        means = np.concatenate([per_variant[v][0] for v in vs])
        stds = np.concatenate([per_variant[v][1] for v in vs])
        m, sd = mixture(means, stds)
        variant_means = np.stack([per_variant[v][0].mean(axis=0) for v in vs])
        out[mode] = {
            "variants": len(vs),
            "metrics": gaussian_metrics(y, m, sd),
            "by_label_range": by_label_range(y, m, sd),
            "variant_spread_g": float(variant_means.std(axis=0).mean()),
        }
    return {"run": str(run), "members": len(models), "use_xy": use_xy, "n": int(len(y)), "modes": out}, rows, train


def row(name: str, mode: str, res: dict | None) -> str:
    """A markdown row of the table: ``res``'s figures under ``mode``; dashes where ``res`` is None (a mode the
    run cannot take)."""
    from learn.evaluate import RANGES_ABOVE_10G

    if res is None:
        return f"| {name} | {mode} | - | - | - | - | - | - | - |"
    m = res["metrics"]
    cells = [f"{m['nll']:.3f}", f"{m['mae_g']:.2f}", f"{m['bias_g']:+.2f}"]
    for r in RANGES_ABOVE_10G:
        v = res["by_label_range"][r]
        cells.append(f"{v['mae_g']:.2f} / {v['nll']:.2f}" if v["n"] else "-")
    spread = f"{res['variant_spread_g']:.2f}" if res["variants"] > 1 else "-"
    return f"| {name} | {mode} | " + " | ".join(cells) + f" | {spread} |"


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table (and writes ``--out`` and its .json); returns 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="estimator runs or learn.ensemble directories")
    p.add_argument("--split", default="val", choices=("val", "test"))
    p.add_argument("--out", type=Path, default=None, help="markdown table (and .json beside it)")
    args = p.parse_args(argv)
    from learn.evaluate import by_label_range, fit_baselines
    from learn.runs import RunError
    from learn.train import gaussian_metrics

    results: list[dict] = []
    first_rows: Samples | None = None
    first_train: Samples | None = None
    piles: list[int] | None = None
    try:
        for run in args.runs:
            res, rows, train = score(run, args.split)
            if first_rows is None:
                first_rows, first_train, piles = rows, train, sorted(set(rows.pile_index.tolist()))
            elif sorted(set(rows.pile_index.tolist())) != piles:
                raise RunError(f"{run}: holds out other {args.split} piles than {args.runs[0]}")
            results.append(res)
    except (RunError, ValueError, OSError) as e:
        p.error(str(e))
    assert first_rows is not None and first_train is not None
    base = {}
    for name, f in fit_baselines(first_train).items():
        if name == "constant":
            continue
        m, s = f(first_rows)
        m, s = np.asarray(m, np.float64), np.asarray(s, np.float64)
        y = first_rows.labels
        base[name] = {"metrics": gaussian_metrics(y, m, s), "by_label_range": by_label_range(y, m, s), "variants": 1}
    where = "validation" if args.split == "val" else "test"
    lines = [
        f"Test-time augmentation on the {where} piles ({len(first_rows)} rows, {len(piles or [])} piles). "
        "Cells: NLL, MAE g, bias g, then MAE g / NLL per range of the true label; the last column is the mean SD "
        "of a row's mean over its variants (g).",
        "",
        "| run | TTA | NLL | MAE g | bias g | 10-30 g | 30-60 g | >60 g | variant spread g |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        name = Path(res["run"]).name + (f" ({res['members']} members)" if res["members"] > 1 else "")
        lines += [row(name, mode, res["modes"][mode]) for mode in MODES]
    lines += [row(f"baseline {name}", "-", b) for name, b in base.items()]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
        args.out.with_suffix(".json").write_text(
            json.dumps({"split": args.split, "runs": results, "baselines": base}, indent=1) + "\n"
        )
        print(f"wrote {args.out} and {args.out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
