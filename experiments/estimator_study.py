"""The estimator study of issue 17: which lever makes the learned weight estimator beat the constant,
ridge and gradient-boosting baselines on both MAE and NLL, overall and in every label range above 10 g.

    python experiments/estimator_study.py --data DATA/noodlesim-20k-0.3 --out RUNS/study

Steps (each resumable: a finished run is kept, an unfinished one resumes):

1. one ``fast`` autoencoder, with ``--test-fraction`` of the piles held out as test piles (by pile
   index: ``learn.data.test_pile_mask``) and ``--val-fraction`` of the rest for validation;
2. one estimator per variant (``--variants``): ``paper`` (frozen codes, the paper's architecture),
   ``e2e`` (trained through the encoder), ``e2e-dihedral`` (plus flips and 90-degree turns),
   ``e2e-depth`` / ``paper-depth`` (plus the depth-statistics token), ``e2e-dihedral-depth``, and
   ``e2e-dihedral-depth-cosine`` (the same, its learning rate decayed on a half cosine), and on request
   ``e2e-dihedral-depth-beta`` (trained on the beta-NLL at beta 0.5: ``learn.models.beta_nll``);
3. the variant with the lowest **validation** NLL (MAE breaks ties) is chosen, and a deep ensemble of
   ``--members`` of it is trained (seeds 0..M-1, the same split);
4. every variant and the ensemble are evaluated on the **test** piles, which no choice above has seen,
   against the baselines fitted on the training piles;
5. the data levers (``--data-levers``, on by default when the dataset holds both samplers): the chosen
   variant, autoencoder included, trained again on half the training piles, either the uniform ones
   (the paper's design) or a seeded random half of all (both samplers), and evaluated on the same
   test piles. Uniform half against random half is the covering sampler at equal size; random half
   against all the training piles is twice the data;
6. the calibration (``--calibrate``, on by default): ``learn.calibrate`` fits a monotone correction of
   the ensemble's mean and a std factor on the validation piles. Its 2-fold cross-fit by pile on those
   piles decides whether the closed loop uses it (``closed_loop_estimator`` in ``study.json``); its
   test figures are a row of the test table.

Every run trains and is evaluated on ``OUT/data``: the dataset's shards as they are when the study
starts (hard links, or copies across file systems, with its ``meta/info.json``). A dataset that is
still generating therefore gives every model, baseline and ensemble member the same rows; a rerun
keeps them (use another OUT to study more data).

Writes ``OUT/study.json`` (every figure), ``OUT/study.md`` (the tables) and ``OUT/study.png`` (test MAE
and NLL per label range, learned vs baselines). ``--max-steps`` caps every training run (smoke runs).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import noodlesim  # noqa: F401  (before numpy: it pins numpy's and torch's CPU kernels for the trainings)
from noodlesim.plotting import pyplot, save_figure

import numpy as np

from learn.data import DatasetError, frozen_view
from learn.evaluate import BASELINES, METRICS_TABLE_HEAD, baseline_rows, beats_every_baseline, beats_line, metrics_row
from learn.evaluate import RANGES_ABOVE_10G as HEAVY_RANGES  # the label ranges above 10 g the goal names

VARIANTS: dict[str, list[str]] = {
    "paper": [],
    "paper-depth": ["--depth-token"],
    "e2e": ["--end-to-end"],
    "e2e-dihedral": ["--end-to-end", "--augment", "dihedral"],
    "e2e-depth": ["--end-to-end", "--depth-token"],
    "e2e-dihedral-depth": ["--end-to-end", "--augment", "dihedral", "--depth-token"],
    # beta-NLL (learn.models.beta_nll) at its authors' 0.5: the mean of the rare, wide (heavy) grasps fitted
    "e2e-dihedral-depth-beta": ["--end-to-end", "--augment", "dihedral", "--depth-token", "--nll-beta", "0.5"],
    # the learning rate decayed to 0 over the run (a half cosine) instead of held at --lr
    "e2e-dihedral-depth-cosine": ["--end-to-end", "--augment", "dihedral", "--depth-token", "--lr-schedule", "cosine"],
}
# every variant but -beta, which lost on the validation piles at 3,100 samples (NLL 3.062 +/- 0.012 over
# 3 seeds against 2.983 +/- 0.008, docs/results/2026-12-21-estimator-levers.md); --variants runs it
DEFAULT_VARIANTS = ",".join(v for v in VARIANTS if v != "e2e-dihedral-depth-beta")
# the data levers: (name, what it is, learn.train options that pick the training piles)
DATA_LEVERS = (
    ("uniform-half", "the uniform piles (the paper's design)", ["--train-sampler", "uniform"]),
    ("random-half", "a random half of all piles (both samplers)", ["--train-pile-fraction", "0.5"]),
)


def _done(run: Path) -> bool:
    from learn.runs import run_complete

    return run_complete(run)


def _train(kind: str, run: Path, args: list[str]) -> None:
    from learn.train import main as train_main

    if _done(run):
        print(f"  {run.name}: done already", flush=True)
        return
    resume = ["--resume"] if (run / "last.safetensors").is_file() else []
    t = time.perf_counter()
    code = train_main([kind, "--out", str(run), *resume, *args])
    if code != 0:
        raise SystemExit(f"learn.train {kind} --out {run} failed with exit code {code}")
    print(f"  {run.name}: trained in {time.perf_counter() - t:.0f} s", flush=True)


def write_report(out: Path, study: dict) -> None:
    """Writes ``OUT/study.md`` from ``study``: the validation and test tables, the baselines, which models beat
    every baseline, the data levers and the calibration."""
    head = METRICS_TABLE_HEAD
    view = study.get("data_view", {})
    lines = [f"# Estimator study ({view.get('source', study['data'])})", ""]
    if view:
        lines += [
            f"Data: its {view['shards']} shards as of {view['frozen_at']} (every model and baseline the same rows).",
            "",
        ]
    lines.append(
        f"Autoencoder and estimators trained on {study['n_train']} samples of the training piles; "
        f"validation piles {study['val_piles']}, test piles {study['test_piles']} ({study['n_test']} samples)."
    )
    lines += ["", "## Validation piles (the choice)", "", head]
    lines += [metrics_row(v, r) for v, r in study["val"].items()]
    lines += ["", f"Chosen on validation NLL: **{study['chosen']}**; ensemble of {study['members']} of it.", ""]
    lines += ["## Test piles (no choice has seen them)", "", head]
    lines += [metrics_row(v, r) for v, r in study["test"].items()]
    lines += baseline_rows(next(iter(study["test"].values())))
    lines += [""]
    lines += [beats_line(v, b) for v, b in study["beats"].items()]
    levers = study.get("data_levers")
    if levers and levers.get("rows"):
        lines += [
            "",
            f"## The data levers ({study['chosen']}, test piles)",
            "",
            "| training piles | piles | samples | NLL | MAE g | bias g | "
            + " | ".join(f"{r} g: MAE / NLL" for r in HEAVY_RANGES)
            + " |\n|---|---|---|---|---|---|"
            + "---|" * len(HEAVY_RANGES),
        ]
        for row in levers["rows"]:
            cells = metrics_row(row["what"], row["test"]).removeprefix(f"| {row['what']} |")
            lines.append(f"| {row['what']} | {row['piles']} | {row['samples']} |{cells}")
        lines.append("")
    elif levers:
        lines += ["", f"Data levers: not run ({levers['skipped']}).", ""]
    cal = study.get("calibration")
    if cal and "crossfit" in cal:
        c = cal["crossfit"]
        lines += [
            f"## Calibration of {cal['base']} (`learn.calibrate`, fitted on the validation piles)",
            "",
            f"{cal['knots']} knots, std x {cal['std_scale']:.3f}. 2-fold cross-fit by pile on the validation piles "
            f"({c['rows']} rows, {c['piles']} piles): NLL {c['uncalibrated']['nll']:.3f} -> {c['calibrated']['nll']:.3f}, "
            f"MAE {c['uncalibrated']['mae_g']:.2f} -> {c['calibrated']['mae_g']:.2f} g, so the closed loop uses "
            + ("**the calibrated one**." if cal["helps_on_crossfit"] else "**the uncalibrated one**.")
            + f" Its test figures are the row '{cal['test_row']}' above, not used for that choice.",
            "",
        ]
    elif cal:
        lines += [f"Calibration: not fitted ({cal['skipped']}).", ""]
    (out / "study.md").write_text("\n".join(lines) + "\n")


def plot(out: Path, study: dict) -> None:
    """Writes ``OUT/study.png``: test MAE and NLL per label range (those with test samples), a bar per
    evaluated model and per baseline."""
    plt = pyplot()

    test = study["test"]
    first = next(iter(test.values()))
    ranges = [r for r in first["by_label_range"]["learned"] if first["by_label_range"]["learned"][r]["n"]]
    models = [(v, test[v]["by_label_range"]["learned"]) for v in test] + [
        (f"baseline {b}", first["by_label_range"][b]) for b in BASELINES
    ]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    width = 0.8 / len(models)
    x = np.arange(len(ranges))
    for k, (name, rs) in enumerate(models):
        for ax, key in zip(axes, ("mae_g", "nll")):
            ax.bar(x + k * width, [rs[r][key] for r in ranges], width, label=name)
    for ax, title in zip(axes, ("MAE (g) on the test piles", "NLL (nats) on the test piles")):
        ax.set_xticks(x + 0.4 - width / 2, [f"{r} g\nn={first['by_label_range']['learned'][r]['n']}" for r in ranges])
        ax.set_title(title)
    axes[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    save_figure(fig, out / "study.png", dpi=110)


def data_levers(args, common: list[str], ae_args: list[str], chosen: str, split: dict, test: dict) -> dict:
    """Step 5: the chosen variant trained (autoencoder and estimator) on each lever's training piles,
    with the study's split, and evaluated on its test piles; the last row is the study's own run of it
    on all the training piles. Skipped, with the reason, when the dataset holds one sampler only."""
    from noodlesim.dataset.summarize import read_scalars

    from learn.evaluate import evaluate_cached

    samplers = set(read_scalars(args.data)[1]["action_sampler"].tolist())  # (no crop is decoded)
    if not {"uniform", "covering"} <= samplers:
        return {"skipped": f"the dataset's actions are all {', '.join(sorted(samplers))}"}
    rows = []
    for name, what, options in DATA_LEVERS:
        print(f"data lever {name}: {chosen} on {what}", flush=True)
        root = args.out / f"data-{name}"
        _train("autoencoder", root / "autoencoder", [*common, *ae_args, *options])
        run = root / chosen
        _train(
            "estimator",
            run,
            [*common, "--autoencoder", str(root / "autoencoder"), "--epochs", str(args.epochs)]
            + VARIANTS[chosen]
            + options,
        )
        lever_split = json.loads((run / "split.json").read_text())
        for key in ("val_piles", "test_piles"):  # only the training piles may differ from the study's
            if lever_split.get(key) != split.get(key):
                raise SystemExit(f"data lever {name}: its {key} differ from the study's ({run / 'split.json'})")
        rows.append(
            {
                "lever": name,
                "what": what,
                "run": str(run),
                "piles": len(lever_split["train_piles"]),
                "samples": lever_split["n_train"],
                "test": evaluate_cached(run, args.data, "test"),
            }
        )
    main_split = json.loads((args.out / chosen / "split.json").read_text())
    rows.append(
        {
            "lever": "all",
            "what": "all the training piles (the study's run)",
            "run": str(args.out / chosen),
            "piles": len(main_split["train_piles"]),
            "samples": main_split["n_train"],
            "test": test[chosen],
        }
    )
    return {"rows": rows}


def calibrate_step(args, chosen: str, test: dict) -> dict:
    """Step 6: ``learn.calibrate`` on the estimator the closed loop would use (the ensemble, or the chosen
    variant without one), fitted on the validation piles. Its 2-fold cross-fit by pile on those piles
    decides whether robust and portion use it; the test figures of both are reported, the choice is not
    made on them."""
    from learn.calibrate import CalibrationError, calibrate
    from learn.evaluate import evaluate_cached

    base = args.out / (f"ensemble-{chosen}" if args.members > 0 else chosen)
    name = f"ensemble {args.members} x {chosen}" if args.members > 0 else chosen
    cal_dir = args.out / f"{base.name}-calibrated"
    print(f"calibration of {name} on the validation piles", flush=True)
    try:
        rec = calibrate(base, args.data, cal_dir)
    except CalibrationError as e:
        print(f"calibration: not fitted ({e})", flush=True)
        return {"skipped": str(e), "chosen_run": str(base)}
    cal_name = f"{name}, calibrated on validation"
    test[cal_name] = evaluate_cached(cal_dir, args.data, "test")
    helps = bool(rec["helps_on_crossfit"])
    return {
        "base": name,
        "run": str(cal_dir),
        "crossfit": rec["crossfit"],
        "std_scale": rec["std_scale"],
        "knots": len(rec["knots_pred_g"]),
        "helps_on_crossfit": helps,
        "chosen_run": str(cal_dir if helps else base),
        "test_row": cal_name,
    }


def main(argv=None) -> int:
    """CLI entry point (see the module docstring): runs the steps not yet done, writes ``study.json``,
    ``study.md`` and ``study.png``; returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a noodlesim dataset")
    ap.add_argument("--out", type=Path, required=True, help="study directory (runs inside; resumable)")
    ap.add_argument("--variants", default=DEFAULT_VARIANTS, help=f"comma-separated, of {', '.join(VARIANTS)}")
    ap.add_argument("--members", type=int, default=5, help="ensemble members of the chosen variant (0: none)")
    ap.add_argument("--test-fraction", type=float, default=0.2)
    ap.add_argument("--val-fraction", type=float, default=0.2)
    ap.add_argument("--ae-epochs", type=int, default=20)
    ap.add_argument("--epochs", type=int, default=30, help="estimator epochs")
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--max-steps", type=int, default=0, help="cap every training run (0: none; smoke runs)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--data-levers",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="train the chosen variant on half the training piles, uniform ones or a random half (step 5)",
    )
    ap.add_argument(
        "--calibrate",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="fit learn.calibrate on the validation piles and use it in closed loop if its cross-fit helps (step 6)",
    )
    args = ap.parse_args(argv)
    variants = [v for v in args.variants.split(",") if v]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown or not variants:
        ap.error(f"--variants: unknown {unknown}; choose from {', '.join(VARIANTS)}")
    from threadpoolctl import threadpool_limits

    from learn.evaluate import evaluate_cached

    # --threads for the baselines' scikit-learn (OpenMP, BLAS) too, not torch alone: the final run gives
    # the study one core while the oracle holds the other
    threadpool_limits(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    source = args.data
    try:
        args.data, view = frozen_view(source, args.out)
    except DatasetError as e:
        raise SystemExit(str(e)) from None
    print(f"data: {view['shards']} shards of {source}, frozen {view['frozen_at']} in {args.data}", flush=True)
    common = ["--data", str(args.data), "--batch-size", str(args.batch_size), "--num-threads", str(args.threads)]
    if args.max_steps:
        common += ["--max-steps", str(args.max_steps)]
    ae_args = ["--epochs", str(args.ae_epochs), "--test-fraction", str(args.test_fraction)]
    ae_args += ["--val-fraction", str(args.val_fraction)]
    ae = args.out / "autoencoder"
    print("autoencoder", flush=True)
    _train("autoencoder", ae, [*common, *ae_args])
    est_common = [*common, "--autoencoder", str(ae), "--epochs", str(args.epochs)]
    val, test = {}, {}
    for v in variants:
        print(f"estimator {v}", flush=True)
        run = args.out / v
        _train("estimator", run, [*est_common, *VARIANTS[v]])
        val[v] = evaluate_cached(run, args.data, "val")
    chosen = min(variants, key=lambda v: (val[v]["metrics"]["learned"]["nll"], val[v]["metrics"]["learned"]["mae_g"]))
    print(f"chosen on validation NLL: {chosen}", flush=True)
    for v in variants:
        run = args.out / v
        test[v] = evaluate_cached(run, args.data, "test")
    if args.members > 0:
        from learn.ensemble import train_ensemble

        ens = args.out / f"ensemble-{chosen}"
        print(f"ensemble of {args.members} x {chosen}", flush=True)
        code = train_ensemble(["--out", str(ens), "--members", str(args.members), *est_common, *VARIANTS[chosen]])
        if code != 0:
            raise SystemExit(f"learn.ensemble failed with exit code {code}")
        name = f"ensemble {args.members} x {chosen}"
        val[name] = evaluate_cached(ens, args.data, "val")
        test[name] = evaluate_cached(ens, args.data, "test")
    calibration = calibrate_step(args, chosen, test) if args.calibrate else {"skipped": "--no-calibrate"}
    split = json.loads((ae / "split.json").read_text())
    levers: dict = {"skipped": "--no-data-levers"}
    if args.data_levers:
        # report-only: a lever that fails is reported as such, and the study (and the closed loop that
        # reads its choice) goes on
        try:
            levers = data_levers(args, common, ae_args, chosen, split, test)
        except (Exception, SystemExit) as e:  # noqa: BLE001
            import traceback

            traceback.print_exc()
            levers = {"skipped": f"failed ({type(e).__name__}: {e}); rerun the study to try again"}
            print(f"data levers: {levers['skipped']}", file=sys.stderr, flush=True)
    study = {
        "data": str(args.data),
        "data_view": view,
        "args": {k: str(v) for k, v in vars(args).items()},
        "n_train": split["n_train"],
        "val_piles": split["val_piles"],
        "test_piles": split.get("test_piles", []),
        "n_test": split.get("n_test", 0),
        "chosen": chosen,
        "members": args.members,
        "val": val,
        "test": test,
        "beats": {v: beats_every_baseline(r) for v, r in test.items()},
        "data_levers": levers,
        "calibration": calibration,
        # robust's and portion's estimator, chosen on validation piles: the calibrated ensemble when its
        # cross-fit on the validation piles helps, else the ensemble (with --members 0: the chosen
        # variant; with --no-calibrate: None, and closed_loop_study.py takes the ensemble where there is one)
        "closed_loop_estimator": calibration.get("chosen_run"),
    }
    (args.out / "study.json").write_text(json.dumps(study, indent=2, default=str))
    write_report(args.out, study)
    plot(args.out, study)
    print((args.out / "study.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
