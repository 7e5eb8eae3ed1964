"""Training CLI.

    python -m learn.train autoencoder --data DIR --preset fast|paper --out RUN [--epochs N] [--resume]
    python -m learn.train estimator --data DIR --autoencoder AE_RUN --out RUN [--end-to-end] [--use-xy] [--depth-token]

Both split the kept samples by pile (``learn.data.split_by_pile``, seeded; no pile in both parts;
the estimator takes the autoencoder run's split unless told otherwise, and refuses a different one),
train with AdamW, validate after every epoch, and write to RUN:

- ``config.json`` (resolved: kind, model, train, data, split, data report), ``split.json``
- ``last.safetensors`` (every epoch, with optimizer and RNG state) and ``best.safetensors``
  (lowest validation loss), each with its resolved config as ``.json`` beside it
- ``log.csv`` (one row per epoch), ``steps.csv`` (one row per optimisation step), ``curve.png``
- autoencoder: ``recon.png`` (validation crops and reconstructions); estimator on frozen codes:
  ``codes.safetensors`` (the codes of every kept sample, computed once with the autoencoder's
  ``--autoencoder-checkpoint`` (best by default); reused on resume; a ``--depth-token`` run's depth statistics are not in it, they are
  computed from the crops at the start of every run)

``--resume`` continues from ``last.safetensors`` (model, optimizer, RNG, epoch counter; an epoch cut
short by ``--max-steps`` is redone from its start). Without ``--resume`` an existing checkpoint is
refused. Bad arguments exit with code 2 and the option named.

The library entry points are ``train_autoencoder(AutoencoderJob)`` and ``train_estimator(EstimatorJob)``
(:mod:`learn.config`); the command line is made from those jobs' fields and TrainConfig's, with their
defaults (``build_parser``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from noodlesim.cli_options import add_argument, field_spec
from noodlesim.config import ConfigError
from noodlesim.io import atomic_write, atomic_write_text, linked_path, links_from, sha256_file
from noodlesim.plotting import pyplot, save_figure

import numpy as np
import torch
from tqdm import tqdm

from learn import checkpoint
from learn.augment import augment_batch
from learn.config import (
    ESTIMATOR_TRAIN,
    MAX_CROP_PX,
    RESUMABLE_TRAIN_FIELDS,
    AutoencoderConfig,
    AutoencoderJob,
    EstimatorConfig,
    EstimatorJob,
    TrainConfig,
    TrainingJob,
    autoencoder_preset,
)
from learn.data import (
    DatasetError,
    NoodleDataset,
    crop_geometry,
    crop_text,
    load_samples,
    split_by_pile,
    test_pile_mask,
)
from learn.models import (
    Autoencoder,
    EndToEnd,
    Estimator,
    append_depth_stats,
    beta_nll_weight,
    depth_stats_tensor,
    gaussian_nll,
)
from learn.normalize import action_ranges_from_info
from learn.runs import RunError, checkpoint_path, load_autoencoder, read_run_config, read_split, run_crop


class UsageError(ValueError):
    """Options that do not fit each other, the run directories or the data they name; :func:`main`
    prints it and returns 2."""

    pass


def _same_crop(crop: dict, run_config: dict | None, what: str) -> None:
    """Refuses ``--data`` whose crops (:func:`learn.data.crop_geometry`) differ from those that ``what``
    (a run being resumed, or the autoencoder read; its ``config.json`` is ``run_config``) was trained on."""
    trained = run_crop(run_config) if run_config else None
    if trained is not None and crop != trained:
        raise UsageError(
            f"--data: its crops are {crop_text(crop)}, {what} was trained on {crop_text(trained)}; "
            "train on a dataset of the same crop geometry (learn.recrop makes one)"
        )


# ----------------------------------------------------------------------------------------------- utils
def _batches(n: int, batch_size: int, generator: torch.Generator | None):
    order = torch.randperm(n, generator=generator) if generator is not None else torch.arange(n)
    for k in range(0, n, batch_size):
        yield order[k : k + batch_size]


def _epoch_generator(seed: int, epoch: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed * 1_000_003 + epoch)


def _append_csv(path: Path, row: dict) -> None:
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)


def _read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def plot_curves(run: Path, title: str) -> Path:
    """Writes ``run/curve.png`` under ``title``: the training loss per optimisation step (``steps.csv``,
    with a moving mean over len / 50 steps once that is more than one) and the training and validation
    loss per epoch (``log.csv``). Returns its path."""
    plt = pyplot()

    steps = _read_csv(run / "steps.csv")
    epochs = _read_csv(run / "log.csv")
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    if steps:
        s = np.array([float(r["step"]) for r in steps])
        loss = np.array([float(r["loss"]) for r in steps])
        ax[0].plot(s, loss, lw=0.6, alpha=0.4, label="train (step)")
        k = max(1, len(loss) // 50)
        if k > 1:
            sm = np.convolve(loss, np.ones(k) / k, mode="valid")
            ax[0].plot(s[k - 1 :], sm, lw=1.5, label=f"train (mean of {k})")
        ax[0].set_xlabel("optimisation step")
        ax[0].set_ylabel("loss")
        ax[0].legend()
    if epochs:
        e = [int(r["epoch"]) for r in epochs]
        ax[1].plot(e, [float(r["train_loss"]) for r in epochs], "o-", label="train")
        val = [float(r["val_loss"]) for r in epochs]
        if not all(math.isnan(v) for v in val):
            ax[1].plot(e, val, "o-", label="validation (held-out piles)")
        ax[1].set_xlabel("epoch")
        ax[1].set_ylabel("loss")
        ax[1].legend()
    fig.suptitle(title)
    fig.tight_layout()
    out = run / "curve.png"
    save_figure(fig, out, dpi=110)
    return out


def _prepare_run(out: Path, resume: bool) -> dict | None:
    """The saved run config when resuming, None for a fresh run."""
    last = out / "last.safetensors"
    if last.exists() and not resume:
        raise UsageError(f"--out: {out} already has a checkpoint; pass --resume or choose another --out")
    if resume and not last.exists():
        raise UsageError(f"--resume: no {last} to resume from")
    saved = read_run_config(out, "--out") if resume else None
    out.mkdir(parents=True, exist_ok=True)
    return saved


def _training_piles(samples, tr: np.ndarray, sampler: str, fraction: float, seed: int) -> np.ndarray:
    """The rows of ``tr`` (training rows) on the piles a run learns from: with ``sampler`` other than
    "all", the piles whose every row that sampler drew (a pile of both is dropped); then the first
    ``fraction`` of them (at least one) in a permutation seeded by ``seed``, so that a smaller fraction
    keeps a subset of a larger one's piles. Raises UsageError when no training row is left."""
    if sampler != "all":
        piles = samples.pile_index[tr]
        other = np.unique(piles[samples.action_sampler[tr] != sampler])
        tr = tr[~np.isin(piles, other)]
    if fraction < 1.0:
        piles = np.unique(samples.pile_index[tr])
        order = np.random.default_rng(np.random.SeedSequence([seed, 1])).permutation(piles)
        tr = tr[np.isin(samples.pile_index[tr], order[: max(1, round(fraction * len(piles)))])]
    if len(tr) == 0:
        raise UsageError(
            f"--train-sampler {sampler}: no training pile is left (the dataset's samplers: "
            f"{', '.join(sorted(set(samples.action_sampler.tolist())))})"
        )
    return tr


def _split(
    samples,
    val_fraction: float,
    seed: int,
    val_piles: list[int] | None = None,
    test_fraction: float = 0.0,
    train_sampler: str = "all",
    train_pile_fraction: float = 1.0,
):
    """Train/validation rows by pile: the test piles (``test_pile_mask``) left out of both, then
    seeded (``split_by_pile``) over the rest, or exactly ``val_piles`` validating; then only the
    training piles of ``train_sampler`` and ``train_pile_fraction`` are kept (``_training_piles``:
    validation and test piles are those of the whole dataset either way)."""
    is_test = test_pile_mask(samples.pile_index, test_fraction)
    rest = np.flatnonzero(~is_test)
    if val_piles is None:
        tr, va = split_by_pile(samples.pile_index[rest], val_fraction, seed)
        tr, va = rest[tr], rest[va]
    else:
        is_val = np.isin(samples.pile_index, np.asarray(val_piles, dtype=np.int64))
        if (is_val & is_test).any():
            raise UsageError(
                "the validation piles include test piles (another --test-fraction than the autoencoder's?)"
            )
        tr, va = np.flatnonzero(~is_val & ~is_test), np.flatnonzero(is_val)
    part = train_sampler != "all" or train_pile_fraction < 1.0  # a run on part of the training piles
    if part:
        tr = _training_piles(samples, tr, train_sampler, train_pile_fraction, seed)
    split = {
        "val_fraction": val_fraction,
        "seed": seed,
        "train_piles": sorted(int(p) for p in np.unique(samples.pile_index[tr])),
        "val_piles": sorted(int(p) for p in np.unique(samples.pile_index[va])),
        "n_train": int(len(tr)),
        "n_val": int(len(va)),
    }
    if part:  # (absent otherwise: older runs' split.json)
        split["train_sampler"] = train_sampler
        split["train_pile_fraction"] = train_pile_fraction
    if test_fraction > 0:
        split["test_fraction"] = test_fraction
        split["test_piles"] = sorted(int(p) for p in np.unique(samples.pile_index[is_test]))
        split["n_test"] = int(is_test.sum())
    return tr, va, split


def _train_config(job: TrainingJob, saved: dict | None, inherited: dict[str, Any] | None = None) -> TrainConfig:
    """The run's TrainConfig. Fresh: the job's, with the ``inherited`` values for fields the job did not
    set. Resumed: the saved one, with the job's ``epochs`` and ``max_steps`` where it set them."""
    if saved:
        base = TrainConfig.from_dict(saved["train"])
        return dataclasses.replace(base, **{k: getattr(job.train, k) for k in job.train_set & RESUMABLE_TRAIN_FIELDS})
    return dataclasses.replace(job.train, **{k: v for k, v in (inherited or {}).items() if k not in job.train_set})


def _loop(
    run: Path,
    model: torch.nn.Module,
    params,
    tcfg: TrainConfig,
    n_train: int,
    step_fn,
    val_fn,
    run_config: dict,
    title: str,
    resume: bool,
    extra_epoch_end=None,
) -> dict:
    """Shared epoch loop: AdamW at ``tcfg.lr_at`` each step, gradient clipping, tqdm, csv logs, checkpoints,
    plots."""
    opt = torch.optim.AdamW(params, lr=tcfg.lr, weight_decay=tcfg.weight_decay)
    start_epoch, step, best = 0, 0, math.inf
    if resume:
        info = checkpoint.load(run / "last.safetensors", model, opt, restore_rng=True)
        start_epoch = int(info["meta"]["epoch"])
        step = int(info["meta"]["step"])
        best = float(info["meta"].get("best_val_loss", math.inf))
        print(f"resumed {run} at epoch {start_epoch}, step {step}")
    run_config = {**run_config, "train": tcfg.to_dict()}
    atomic_write_text(run / "config.json", json.dumps(run_config, indent=2))
    n_epoch = min(n_train, tcfg.max_samples) if tcfg.max_samples else n_train
    total_steps = tcfg.epochs * math.ceil(n_epoch / tcfg.batch_size)
    if tcfg.max_steps:
        total_steps = min(total_steps, tcfg.max_steps)
    lr = tcfg.lr_at(step, total_steps)
    summary: dict = {}
    for epoch in range(start_epoch, tcfg.epochs):
        model.train()
        g = _epoch_generator(tcfg.model_seed, epoch)
        order = torch.randperm(n_train, generator=g)[:n_epoch]
        t0 = time.perf_counter()
        tot, seen = 0.0, 0
        parts_sum: dict[str, float] = {}
        stopped = False
        bar = tqdm(
            range(0, n_epoch, tcfg.batch_size),
            desc=f"{title} epoch {epoch + 1}/{tcfg.epochs}",
            unit="batch",
            leave=False,
            file=sys.stderr,
            dynamic_ncols=True,
        )
        for k in bar:
            idx = order[k : k + tcfg.batch_size]
            loss, parts = step_fn(idx)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if tcfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(params, tcfg.grad_clip)
            lr = tcfg.lr_at(step, total_steps)
            for group in opt.param_groups:
                group["lr"] = lr
            opt.step()
            step += 1
            b = len(idx)
            lv = float(loss.detach())
            tot += lv * b
            seen += b
            for pk, pv in parts.items():
                parts_sum[pk] = parts_sum.get(pk, 0.0) + pv * b
            dt = time.perf_counter() - t0
            bar.set_postfix(loss=f"{lv:.4f}", samples_s=f"{seen / dt:.1f}")
            _append_csv(
                run / "steps.csv",
                {
                    "step": step,
                    "epoch": epoch + 1,
                    "loss": lv,
                    "wall_s": round(dt, 3),
                    **{k2: v2 for k2, v2 in parts.items()},
                },
            )
            if tcfg.max_steps and step >= tcfg.max_steps:
                stopped = True
                break
        bar.close()
        train_wall = time.perf_counter() - t0
        completed = epoch + (0 if stopped and seen < n_epoch else 1)
        model.eval()
        with torch.no_grad():
            val = val_fn()
        val_loss = float(val.pop("val_loss", math.nan))
        row = {
            "epoch": epoch + 1,
            "step": step,
            "train_loss": tot / max(seen, 1),
            "val_loss": val_loss,
            **{f"train_{k2}": v2 / max(seen, 1) for k2, v2 in parts_sum.items()},
            **val,
            "samples": seen,
            "train_wall_s": round(train_wall, 2),
            "samples_per_s": round(seen / train_wall, 2) if train_wall > 0 else math.nan,
            "lr": lr,
        }
        _append_csv(run / "log.csv", row)
        is_best = not math.isnan(val_loss) and val_loss < best
        best = val_loss if is_best else best
        meta = {"epoch": completed, "step": step, "best_val_loss": best, "val_loss": val_loss}
        cfg_for_ckpt = {**run_config, "meta": meta}
        if is_best or (math.isnan(val_loss) and not (run / "best.safetensors").exists()):
            checkpoint.save(run / "best.safetensors", model, None, meta, cfg_for_ckpt)
        checkpoint.save(run / "last.safetensors", model, opt, meta, cfg_for_ckpt)
        if extra_epoch_end is not None:
            extra_epoch_end()
        plot_curves(run, title)
        print(
            f"{title} epoch {epoch + 1}: train {row['train_loss']:.4f}  val {val_loss:.4f}  "
            f"{row['samples_per_s']} samples/s  {train_wall:.1f} s" + (" (stopped: --max-steps)" if stopped else "")
        )
        summary = row
        if stopped:
            break
    if not summary:
        print(f"{title}: nothing to do (already at epoch {start_epoch} of {tcfg.epochs})")
    return summary


def _check_resumed_split(run: Path, saved: dict | None, split: dict) -> None:
    """Refuses to resume a run (``saved``: its config) whose validation piles differ from ``split``'s.
    Autoencoder runs written before their config held the split piles have them only in split.json."""
    if not saved:
        return
    saved_val = saved.get("split_piles", {}).get("val")
    if saved_val is None:
        saved_val = json.loads((run / "split.json").read_text())["val_piles"]
    if saved_val != split["val_piles"]:
        raise UsageError("--data: the split by pile differs from the run being resumed (another dataset?)")


def _samples_and_split(data, tcfg: TrainConfig, run: Path, saved: dict | None, val_piles: list[int] | None = None):
    """A training run's start: torch's threads and seed (model initialisation; a resumed run then
    restores its RNG state), the samples of ``data``, and their split by pile (``_split``), checked
    against the run being resumed. Returns (samples, train rows, validation rows, split)."""
    torch.set_num_threads(tcfg.num_threads)
    torch.manual_seed(tcfg.model_seed)
    samples = load_samples(data)
    if len(samples) == 0:
        raise DatasetError(f"--data: {data} has no usable samples")
    tr, va, split = _split(
        samples,
        tcfg.val_fraction,
        tcfg.seed,
        val_piles,
        tcfg.test_fraction,
        tcfg.train_sampler,
        tcfg.train_pile_fraction,
    )
    _check_resumed_split(run, saved, split)
    return samples, tr, va, split


def _crop_geometry(data: str | Path) -> dict:
    """The dataset's crop geometry (:func:`learn.data.crop_geometry`), refused where the encoder cannot
    read its crops: the decoders' 64 x 64 output bounds ``crop_px``."""
    crop = crop_geometry(data)
    if not 4 <= crop["crop_px"] <= MAX_CROP_PX:
        raise DatasetError(
            f"--data: crops of {crop['crop_px']} px; the autoencoder reads 4-{MAX_CROP_PX} px "
            f"(make a view with learn.recrop --crop-px {MAX_CROP_PX} or less)"
        )
    return crop


# ------------------------------------------------------------------------------------------ autoencoder
def train_autoencoder(job: AutoencoderJob) -> dict:
    """Trains (with ``job.resume``: continues) an autoencoder run in ``job.out`` (module docstring).
    Returns the last epoch's ``log.csv`` row ({} when no epoch was left to train)."""
    run = Path(job.out)
    saved = _prepare_run(run, job.resume)
    tcfg = _train_config(job, saved)
    if tcfg.augment != "none":
        raise ConfigError("train.augment", "only the estimator trains on augmented crops (end to end)", "none")
    crop = _crop_geometry(job.data)
    _same_crop(crop, saved, "the run being resumed")
    mcfg = AutoencoderConfig.from_dict(saved["model"]) if saved else autoencoder_preset(job.preset)
    if mcfg.crop_px != crop["crop_px"]:  # the decoders' output size follows the data's crops
        mcfg = dataclasses.replace(mcfg, crop_px=crop["crop_px"])
    samples, tr, va, split = _samples_and_split(job.data, tcfg, run, saved)
    atomic_write_text(run / "split.json", json.dumps(split, indent=2))
    dtr, dva = NoodleDataset(samples, tr), NoodleDataset(samples, va)
    model = Autoencoder(mcfg)
    params = [p for p in model.parameters() if p.requires_grad]

    def step_fn(idx):
        r, d = dtr.rgb[idx], dtr.depth[idx]
        _, rh, dh = model(r, d)
        loss, lr_, ld = model.loss(r, d, rh, dh)
        return loss, {"rgb_mse": float(lr_.detach()), "depth_mse": float(ld.detach())}

    def val_fn():
        if len(dva) == 0:
            return {"val_loss": math.nan}
        tot = rgb = dep = 0.0
        for idx in _batches(len(dva), 128, None):
            r, d = dva.rgb[idx], dva.depth[idx]
            _, rh, dh = model(r, d)
            loss, lr_, ld = model.loss(r, d, rh, dh)
            tot += float(loss) * len(idx)
            rgb += float(lr_) * len(idx)
            dep += float(ld) * len(idx)
        n = len(dva)
        return {"val_loss": tot / n, "val_rgb_mse": rgb / n, "val_depth_mse": dep / n}

    def recon():
        save_reconstructions(model, dva if len(dva) else dtr, run / "recon.png")

    run_config = {
        "kind": "autoencoder",
        "model": mcfg.to_dict(),
        "crop": crop,
        **links_from(run, data=job.data),
        "data_report": samples.report,
        "split": {k: split[k] for k in ("val_fraction", "seed", "n_train", "n_val")},
        "split_piles": {"train": split["train_piles"], "val": split["val_piles"]},
    }
    return _loop(
        run,
        model,
        params,
        tcfg,
        len(dtr),
        step_fn,
        val_fn,
        run_config,
        f"autoencoder[{mcfg.preset}]",
        job.resume,
        recon,
    )


@torch.no_grad()
def save_reconstructions(model: Autoencoder, ds: NoodleDataset, path: Path, n: int = 6) -> None:
    """Writes to ``path`` a figure of ``ds``'s first ``n`` crops (at most ``len(ds)``), one per column:
    RGB, its reconstruction, normalised depth and its reconstruction. Leaves ``model`` in eval mode."""
    plt = pyplot()

    model.eval()
    n = min(n, len(ds))
    idx = torch.arange(n)
    _, rh, dh = model(ds.rgb[idx], ds.depth[idx])
    fig, ax = plt.subplots(4, n, figsize=(1.6 * n, 6.6), squeeze=False)
    for j in range(n):
        ax[0, j].imshow(ds.rgb[j].permute(1, 2, 0).numpy())
        ax[1, j].imshow(rh[j].permute(1, 2, 0).clamp(0, 1).numpy())
        ax[2, j].imshow(ds.depth[j, 0].numpy(), vmin=-1, vmax=1, cmap="viridis")
        ax[3, j].imshow(dh[j, 0].numpy(), vmin=-1, vmax=1, cmap="viridis")
        for i in range(4):
            ax[i, j].axis("off")
    for i, t in enumerate(("RGB", "RGB recon", "depth (norm.)", "depth recon")):
        ax[i, 0].set_title(t, fontsize=8, loc="left")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


# -------------------------------------------------------------------------------------------- estimator
@torch.no_grad()
def compute_codes(ae: Autoencoder, ds: NoodleDataset, batch_size: int = 256, desc: str = "codes") -> torch.Tensor:
    """The codes (N, code_dim) of every crop of ``ds``, in its order, in batches of ``batch_size``
    without gradient (``desc``: the progress bar's label). Leaves ``ae`` in eval mode."""
    ae.eval()
    out = []
    for idx in tqdm(list(_batches(len(ds), batch_size, None)), desc=desc, leave=False, file=sys.stderr):
        out.append(ae.encode(ds.rgb[idx], ds.depth[idx]))
    return torch.cat(out) if out else torch.zeros(0, ae.cfg.code_dim)


def cached_codes(run: Path, ae_run: Path, which: str, ds: NoodleDataset) -> torch.Tensor:
    """Codes (N, code_dim) of every sample of ``ds``, in its order, from the autoencoder's checkpoint, cached
    in run/codes.safetensors (keyed by the checkpoint's sha256 and the sample indices; written atomically,
    and a cache that cannot be read is made again)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file, save_file

    ck = checkpoint_path(ae_run, which)
    key = sha256_file(ck)
    cache = run / "codes.safetensors"
    sidx = torch.from_numpy(ds.samples.sample_index.copy())
    if cache.exists():
        try:
            t = load_file(str(cache))
            md = checkpoint.read_metadata(cache)
        except (OSError, ValueError, SafetensorError) as e:  # cut short by a kill before this was atomic
            print(f"{cache}: cannot be read ({e}); encoding again")
        else:
            if md.get("autoencoder_sha256") == key and torch.equal(t["sample_index"], sidx):
                return t["codes"]
    ae = load_autoencoder(ae_run, which)
    t0 = time.perf_counter()
    codes = compute_codes(ae, ds)
    print(f"encoded {len(ds)} crops in {time.perf_counter() - t0:.1f} s -> {cache}")
    tensors = {"codes": codes.contiguous(), "sample_index": sidx}
    metadata = {"autoencoder_sha256": json.dumps(key), "checkpoint": json.dumps(str(ck))}
    atomic_write(cache, lambda tmp: save_file(tensors, str(tmp), metadata=metadata))
    return codes


def gaussian_metrics(y: np.ndarray, mean: np.ndarray, std: np.ndarray) -> dict:
    """Labels ``y`` and predicted ``mean``, ``std`` (N,) in g -> mean Gaussian NLL (nats), MAE, RMSE and
    bias (mean of mean - y) in g, the shares of labels inside the central 68% and 95% intervals
    (``coverage_68``, ``coverage_95``), the mean std (g) and ``n``."""
    err = mean - y
    nll = 0.5 * np.log(2 * np.pi * std**2) + err**2 / (2 * std**2)
    z = np.abs(err) / std
    return {
        "nll": float(nll.mean()),
        "mae_g": float(np.abs(err).mean()),
        "rmse_g": float(np.sqrt((err**2).mean())),
        "bias_g": float(err.mean()),
        "coverage_68": float((z <= 0.994458).mean()),
        "coverage_95": float((z <= 1.959964).mean()),
        "mean_std_g": float(std.mean()),
        "n": int(len(y)),
    }


def _autoencoder_config(run: str | Path) -> dict:
    """The config of the autoencoder run ``--autoencoder`` names, refused if it is another kind of run."""
    cfg = read_run_config(run, "--autoencoder")
    if cfg.get("kind") != "autoencoder":
        raise UsageError(f"--autoencoder: {run} is a {cfg.get('kind')!r} run, not an autoencoder run")
    return cfg


def _check_augment(augment: str, end_to_end: bool, use_xy: bool) -> None:
    if augment != "none" and not end_to_end:
        raise ConfigError(
            "train.augment", "needs --end-to-end (frozen codes are computed once per crop)", "none without it"
        )
    if augment == "dihedral" and use_xy:
        raise ConfigError("train.augment", "dihedral turns have no matching x, y: use flips with --use-xy", "flips")


def train_estimator(job: EstimatorJob) -> dict:
    """Trains (with ``job.resume``: continues) an estimator run in ``job.out``, on frozen codes or end to
    end (module docstring). Returns the last epoch's ``log.csv`` row ({} when no epoch was left to train)."""
    run = Path(job.out)
    fresh_ae = None
    if not job.resume:  # a fresh run's own options, checked before --out is made
        fresh_ae = _autoencoder_config(job.autoencoder) if job.autoencoder else None
        _check_augment(job.train.augment, job.end_to_end, job.use_xy)
    saved = _prepare_run(run, job.resume)
    end_to_end = saved["end_to_end"] if saved else job.end_to_end
    ae_run = linked_path(run, saved, "autoencoder_run") if saved else job.autoencoder
    ae_which = saved.get("autoencoder_checkpoint", "best") if saved else job.autoencoder_checkpoint
    ae_saved = (_autoencoder_config(ae_run) if ae_run else None) if saved else fresh_ae
    if not end_to_end and not ae_run:
        raise UsageError("--autoencoder: an autoencoder run is needed for frozen codes (or pass --end-to-end)")
    if job.preset and ae_saved and ae_saved["model"]["preset"] != job.preset:
        raise UsageError(f"--preset: {job.preset} differs from the autoencoder run's {ae_saved['model']['preset']}")
    crop = _crop_geometry(job.data)
    _same_crop(crop, saved, "the run being resumed")
    _same_crop(crop, ae_saved, f"the autoencoder run {ae_run}")
    # Default split: the autoencoder's validation piles, so no validation pile was trained on; piles
    # added to the dataset since the autoencoder ran (generation still going) go to training.
    ae_val_piles = None
    if saved and saved.get("split_from_autoencoder"):
        ae_val_piles = saved["split_piles"]["val"]
    inherited: dict[str, Any] = {}
    if ae_saved and not saved:
        assert ae_run is not None  # ae_saved was read from it
        if not job.train_set & {"val_fraction", "seed", "test_fraction"}:
            ae_val_piles = read_split(ae_run, "--autoencoder")["val_piles"]
        inherited = {
            k: ae_saved["train"][k] for k in ("val_fraction", "seed", "test_fraction") if k in ae_saved["train"]
        }
    tcfg = _train_config(job, saved, inherited)
    samples, tr, va, split = _samples_and_split(job.data, tcfg, run, saved, ae_val_piles)
    if ae_run:
        ae_split = read_split(ae_run, "--autoencoder")
        if not set(ae_split["train_piles"]).isdisjoint(split["val_piles"]):
            raise UsageError(
                "--val-fraction/--seed: the autoencoder was trained on piles that this split validates on; "
                "use the autoencoder run's split (the default)"
            )
        if not set(ae_split["train_piles"]).isdisjoint(split.get("test_piles", [])):
            raise UsageError(
                "--test-fraction: the autoencoder was trained on piles that this run holds out as test piles; "
                "train the autoencoder with the same --test-fraction"
            )
    atomic_write_text(run / "split.json", json.dumps(split, indent=2))
    ds = NoodleDataset(samples)
    ytr = samples.labels[tr]
    ranges = action_ranges_from_info(job.data)
    if saved:
        ecfg = EstimatorConfig.from_dict(saved["model"])
    else:
        ecfg = EstimatorConfig(
            use_xy=job.use_xy,
            depth_token=job.depth_token,
            label_mean_g=float(ytr.mean()),
            label_scale_g=float(max(ytr.std(), 0.1)),
            **ranges,
        )
    est = Estimator(ecfg)
    labels = ds.labels
    actions = ds.actions
    tr_t, va_t = torch.from_numpy(tr), torch.from_numpy(va)
    # the depth token's input: every sample's depth statistics of its metric crop, computed once (they
    # are invariant under the flips and turns of learn.augment, so augmented crops keep them)
    stats = depth_stats_tensor(samples.depth_m) if ecfg.depth_token else None

    def stats_of(rows):
        return None if stats is None else stats[rows]

    if end_to_end:
        if ae_run:
            ae = load_autoencoder(ae_run, ae_which)
        else:
            ae = Autoencoder(autoencoder_preset(job.preset or "fast"))
        model: torch.nn.Module = EndToEnd(ae, est)
        ae_model_cfg = ae.cfg.to_dict()
        if not saved:  # code statistics of the starting encoder, then fixed
            tr_codes = compute_codes(ae, NoodleDataset(samples, tr), desc="code stats")
            est.set_code_stats(append_depth_stats(tr_codes, stats_of(tr_t)))

        def predict(rows):
            return model(ds.rgb[rows], ds.depth[rows], actions[rows], stats_of(rows))
    else:
        # frozen codes: an autoencoder run is required above, and ae_saved was read from it
        assert ae_run is not None and ae_saved is not None
        inputs = append_depth_stats(cached_codes(run, Path(ae_run), ae_which, ds), stats)
        model = est
        if not saved:
            est.set_code_stats(inputs[tr_t])
        ae_model_cfg = ae_saved["model"]

        def predict(rows):
            return est(inputs[rows], actions[rows])

    _check_augment(tcfg.augment, end_to_end, ecfg.use_xy)  # a resumed run's saved options

    def train_predict(rows):  # as predict, on an augmented variant of each crop (learn.augment)
        if tcfg.augment == "none":
            return predict(rows)
        rgb, depth, act = augment_batch(ds.rgb[rows], ds.depth[rows], actions[rows], tcfg.augment)
        return model(rgb, depth, act, stats_of(rows))

    params = [p for p in model.parameters() if p.requires_grad]

    def step_fn(idx):
        rows = tr_t[idx]
        mean, std = train_predict(rows)
        y = labels[rows]
        nll = gaussian_nll(y, mean, std)
        extra = {"mae_g": float((mean.detach() - y).abs().mean())}
        if tcfg.nll_beta == 0:
            return nll.mean(), extra
        extra["nll"] = float(nll.detach().mean())  # the weighted loss is descended; the plain NLL is logged
        return (nll * beta_nll_weight(std, tcfg.nll_beta, est.cfg.label_scale_g)).mean(), extra

    def val_fn():
        if len(va) == 0:
            return {"val_loss": math.nan}
        ms, ss = [], []
        for idx in _batches(len(va), 512, None):
            m, s = predict(va_t[idx])
            ms.append(m)
            ss.append(s)
        m, s = torch.cat(ms).numpy(), torch.cat(ss).numpy()
        met = gaussian_metrics(samples.labels[va], m, s)
        return {
            "val_loss": met["nll"],
            "val_mae_g": met["mae_g"],
            "val_rmse_g": met["rmse_g"],
            "val_coverage_68": met["coverage_68"],
            "val_coverage_95": met["coverage_95"],
        }

    run_config = {
        "kind": "estimator",
        "model": ecfg.to_dict(),
        "end_to_end": end_to_end,
        "crop": crop,
        **links_from(run, autoencoder_run=ae_run, data=job.data),
        "autoencoder_checkpoint": ae_which,
        "autoencoder_model": ae_model_cfg,
        "data_report": samples.report,
        "split": {k: split[k] for k in ("val_fraction", "seed", "n_train", "n_val")},
        "split_piles": {"train": split["train_piles"], "val": split["val_piles"]},
        "split_from_autoencoder": ae_val_piles is not None,
        "train_label_mean_g": float(ytr.mean()),
        "train_label_std_g": float(ytr.std()),
    }
    token = ", depth token" if ecfg.depth_token else ""
    title = f"estimator[{'end-to-end' if end_to_end else 'frozen'}, {ae_model_cfg['preset']}{token}]"
    return _loop(run, model, params, tcfg, len(tr), step_fn, val_fn, run_config, title, job.resume)


# ------------------------------------------------------------------------------------------------- CLI
JOBS: dict[str, type[TrainingJob]] = {"autoencoder": AutoencoderJob, "estimator": EstimatorJob}
# Help of each option: job fields, then TrainConfig fields (their defaults come from the job).
HELP = {
    "data": "dataset directory (DIR/data/*.parquet)",
    "out": "run directory",
    "resume": "continue from RUN/last.safetensors (only --epochs and --max-steps of the training options apply)",
    "autoencoder": "autoencoder run directory (its codes are the input)",
    "autoencoder_checkpoint": "checkpoint of the autoencoder run to read",
    "end_to_end": "train through the encoder too",
    "use_xy": "add the grasp's x, y to the action token",
    "depth_token": "add the crop's 7 depth statistics (learn.normalize.depth_stats) as a token",
    "epochs": "epochs in total",
    "batch_size": "samples per optimisation step",
    "lr": "AdamW learning rate",
    "lr_schedule": "constant, or cosine: a half cosine from --lr down to 0 at the last step (of --epochs, or --max-steps if fewer)",
    "weight_decay": "AdamW weight decay",
    "val_fraction": "share of piles held out for validation (model selection)",
    "test_fraction": "share of piles held out as test piles, by pile index (learn.data.test_pile_mask); never trained or selected on",
    "seed": "seed of the split by pile, the model initialisation and the sample order",
    "init_seed": "seed of the model initialisation and the sample order only (-1: --seed)",
    "augment": "crop augmentation (learn.augment): none, flips (x/y mirrored too) or dihedral (no --use-xy); end to end only",
    "max_steps": "stop after this many optimisation steps in total (0: no limit)",
    "max_samples": "at most this many training samples per epoch (0: all)",
    "train_sampler": "learn only from the training piles whose actions this sampler drew (validation and test piles stay)",
    "train_pile_fraction": "learn from this seeded share of the training piles (nested across shares; validation and test piles stay)",
    "grad_clip": "clip the gradient norm to this (0: no clipping)",
    "nll_beta": "estimator: weight each sample's Gaussian NLL by (std / label std)^(2 beta), no gradient through the weight (beta-NLL, learn.models.beta_nll); 0: plain NLL",
    "num_threads": "torch threads",
}
# An estimator takes the split of its autoencoder run unless told otherwise.
DEFAULT_SHOWN_OF_KIND = {
    "estimator": {
        "val_fraction": f"the autoencoder run's, else {ESTIMATOR_TRAIN.val_fraction}",
        "seed": f"the autoencoder run's, else {ESTIMATOR_TRAIN.seed}",
        "test_fraction": f"the autoencoder run's, else {ESTIMATOR_TRAIN.test_fraction}",
    },
}
HELP_OF_KIND = {
    "autoencoder": {"preset": "model preset of a fresh run"},
    "estimator": {
        "preset": "must be the autoencoder run's, if given; end-to-end without one: the new encoder's (fast)"
    },
}
# Order of the job fields on the command line; the TrainConfig fields follow "out".
_JOB_ORDER = (
    "data",
    "out",
    "train",
    "preset",
    "resume",
    "autoencoder",
    "autoencoder_checkpoint",
    "end_to_end",
    "use_xy",
    "depth_token",
)


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, str]]:
    """The parser made from the job classes (options absent from the namespace unless given) and the
    option of every field it sets (``train.lr`` -> ``--lr``), for the errors of the configs."""
    ap = argparse.ArgumentParser(prog="python -m learn.train", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    flags: dict[str, str] = {}
    for what, job_cls in JOBS.items():
        p = sub.add_parser(what)
        names = [f.name for f in dataclasses.fields(job_cls) if f.name != "train_set"]
        for name in sorted(names, key=_JOB_ORDER.index):
            if name == "train":
                defaults = field_spec(job_cls, "train").default
                for tname in (f.name for f in dataclasses.fields(TrainConfig)):
                    shown = DEFAULT_SHOWN_OF_KIND.get(what, {}).get(tname, getattr(defaults, tname))
                    action = add_argument(p, TrainConfig, tname, help=HELP[tname], default=shown, dest=f"train.{tname}")
                    flags[action.dest] = action.option_strings[0]
            else:
                action = add_argument(p, job_cls, name, help=HELP_OF_KIND[what].get(name) or HELP[name])
                flags[action.dest] = action.option_strings[0]
    return ap, flags


def job_from_args(values: dict[str, Any]) -> TrainingJob:
    """The job of parsed options (``vars`` of the namespace; an option not given is absent)."""
    values = dict(values)
    job_cls = JOBS[values.pop("what")]
    given = {k.removeprefix("train."): values.pop(k) for k in list(values) if k.startswith("train.")}
    train = dataclasses.replace(field_spec(job_cls, "train").default, **given)
    return job_cls(**values, train=train, train_set=frozenset(given))


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: ``python -m learn.train``; returns the exit status."""
    ap, flags = build_parser()
    args = ap.parse_args(argv)
    try:
        job = job_from_args(vars(args))
        if isinstance(job, AutoencoderJob):
            train_autoencoder(job)
        else:
            assert isinstance(job, EstimatorJob)
            train_estimator(job)
    except ConfigError as e:
        flag = flags.get(e.field)
        print(f"error: {flag + ': ' if flag else ''}{e}", file=sys.stderr)
        return 2
    except (DatasetError, RunError, UsageError, checkpoint.CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
