"""Loading trained runs and the ``WeightModel`` that the policy uses.

A run directory holds ``config.json`` (kind, model, train, data, split), ``split.json``,
``last.safetensors``/``best.safetensors`` (each with its config as ``.json`` beside it), ``log.csv``,
``steps.csv`` and ``curve.png``. Loading goes through :mod:`learn.checkpoint` (safetensors only).

``WeightModel.from_run(ESTIMATOR_RUN)`` loads the estimator and the autoencoder it was trained on
(its ``autoencoder_run``, or the encoder inside an end-to-end checkpoint). ``encode(rgb, depth_m)``
turns one raw crop (uint8 50x50x3, metres 50x50) into its code (and depth statistics, for an estimator
with ``depth_token``) once; ``score(code, actions)`` rates
N candidate (width_mm, depth_m[, x_m, y_m]) actions in batches with the code fixed: the
:class:`noodlesim.estimator.WeightEstimator` interface. :func:`load_weight_model` is the loader
``noodlesim bench --run DIR`` imports by name (:data:`noodlesim.estimator.DEFAULT_LOADER`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

from noodlesim.io import linked_path

import numpy as np
import torch

from learn import checkpoint
from learn.config import AutoencoderConfig, EstimatorConfig
from learn.models import Autoencoder, EndToEnd, Estimator, depth_stats_tensor, estimator_input
from learn.normalize import normalize_depth, rgb_to_float

if TYPE_CHECKING:
    from noodlesim.estimator import WeightEstimator


class RunError(ValueError):
    """A run directory is missing or not the expected kind."""


def read_run_config(run: str | Path, flag: str = "--run") -> dict:
    """A run's ``config.json``; ``flag`` is the option that named the run, for the error."""
    path = Path(run) / "config.json"
    if not path.is_file():
        raise RunError(f"{flag}: {path} not found (not a learn.train run directory?)")
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise RunError(f"{flag}: {path} unreadable ({e})") from e


def read_split(run: str | Path, flag: str = "--run") -> dict:
    """A run's ``split.json`` (``{"train_piles", "val_piles", ...}``); ``flag`` named the run."""
    path = Path(run) / "split.json"
    try:
        split = json.loads(path.read_text())
        if not isinstance(split, dict) or "val_piles" not in split:
            raise ValueError("no val_piles")
        return split
    except (OSError, ValueError) as e:
        raise RunError(f"{flag}: {path} missing or unreadable ({e}): not a finished learn.train run?") from e


def run_crop(cfg: dict) -> dict:
    """The crop geometry a run was trained on, from its config: ``{"crop_px", "crop_side_m"}``. Runs
    from before it was recorded were all trained on generated datasets' crops (50 px over 100 mm)."""
    from learn.data import crop_record

    return crop_record(cfg.get("crop"))


def is_run(run: str | Path) -> bool:
    """Whether ``run`` is a ``learn.train`` run directory (its ``config.json`` has a ``train`` section)."""
    try:
        cfg = json.loads((Path(run) / "config.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(cfg, dict) and isinstance(cfg.get("train"), dict)


def run_finished(run: str | Path) -> bool:
    """Whether the run's last checkpoint (``last.json``) reached its configured epochs or step cap.

    False for a run still training, one cut off mid-way, and a directory that is no run."""
    run = Path(run)
    try:
        meta = json.loads((run / "last.json").read_text()).get("meta", {})
        cfg = json.loads((run / "config.json").read_text())["train"]
    except (OSError, ValueError, KeyError, AttributeError, TypeError):
        return False
    if cfg.get("max_steps") and meta.get("step", 0) >= cfg["max_steps"]:
        return True
    return meta.get("epoch", 0) >= cfg["epochs"]


def run_complete(run: str | Path) -> bool:
    """Finished (:func:`run_finished`) with its weights (``best.safetensors``): nothing left to train,
    even without the ``last.safetensors`` that a run-folder checkpoint leaves out."""
    return (Path(run) / "best.safetensors").is_file() and run_finished(run)


def checkpoint_path(run: str | Path, which: str = "best") -> Path:
    """``run/<which>.safetensors``; for "best", ``last.safetensors`` when there is no best. RunError
    when neither exists."""
    run = Path(run)
    for name in (which, "last") if which == "best" else (which,):
        p = run / f"{name}.safetensors"
        if p.is_file():
            return p
    raise RunError(f"{run}: no {which}.safetensors checkpoint")


def load_autoencoder(run: str | Path, which: str = "best") -> Autoencoder:
    """The autoencoder of run ``run`` at checkpoint ``which`` (:func:`checkpoint_path`), in eval mode;
    RunError for another kind of run."""
    cfg = read_run_config(run)
    if cfg.get("kind") != "autoencoder":
        raise RunError(f"{run}: is a {cfg.get('kind')!r} run, expected an autoencoder run")
    model = Autoencoder(AutoencoderConfig.from_dict(cfg["model"]))
    checkpoint.load(checkpoint_path(run, which), model)
    return model.eval()


def load_estimator(run: str | Path, which: str = "best") -> tuple[Estimator, Autoencoder]:
    """(estimator, the autoencoder whose codes it reads), both in eval mode."""
    cfg = read_run_config(run)
    if cfg.get("kind") != "estimator":
        raise RunError(f"{run}: is a {cfg.get('kind')!r} run, expected an estimator run")
    est = Estimator(EstimatorConfig.from_dict(cfg["model"]))
    path = checkpoint_path(run, which)
    if cfg.get("end_to_end"):
        ae = Autoencoder(AutoencoderConfig.from_dict(cfg["autoencoder_model"]))
        checkpoint.load(path, EndToEnd(ae, est))
    else:
        checkpoint.load(path, est)
        ae_run = linked_path(run, cfg, "autoencoder_run")
        if ae_run is None:
            raise RunError(f"{run}: its config.json names no autoencoder_run (frozen codes need one)")
        ae = load_autoencoder(ae_run, cfg.get("autoencoder_checkpoint", "best"))
    return est.eval(), ae.eval()


class WeightModel:
    """Predicts the lifted mass (g) of candidate actions on a crop: encode the crop once, score many."""

    def __init__(self, autoencoder: Autoencoder, estimator: Estimator, crop: dict | None = None):
        self.autoencoder = autoencoder.eval()
        self.estimator = estimator.eval()
        from learn.data import crop_record

        crop = crop_record(crop)  # None: 50 px over 100 mm
        #: the crops it reads (:class:`noodlesim.estimator.WeightEstimator`): px, and m at the bin floor
        self.crop_px: int = crop["crop_px"]
        self.crop_side_m: float = crop["crop_side_m"]

    @classmethod
    def from_run(cls, estimator_run: str | Path, which: str = "best") -> WeightModel:
        """The estimator run's model at checkpoint ``which`` (:func:`load_estimator`), reading the crops it
        was trained on (:func:`run_crop`)."""
        est, ae = load_estimator(estimator_run, which)
        return cls(ae, est, run_crop(read_run_config(estimator_run)))

    @torch.no_grad()
    def encode(self, rgb: np.ndarray, depth_m: np.ndarray) -> torch.Tensor:
        """Raw crop(s): rgb uint8 (H,W,3) or (B,H,W,3), depth in m (H,W) or (B,H,W) -> the estimator's
        input (B, input_dim): the code (B, 1024), then the crop's 7 depth statistics with ``depth_token``."""
        rgb = np.asarray(rgb)
        depth_m = np.asarray(depth_m)
        if rgb.ndim == 3:
            rgb, depth_m = rgb[None], depth_m[None]
        side = (self.crop_px, self.crop_px)
        if rgb.ndim != 4 or rgb.shape[1:] != (*side, 3):
            raise RunError(
                f"rgb: crops of shape (H, W, 3) or (B, H, W, 3) with H = W = {self.crop_px} (the run's crops), got {rgb.shape}"
            )
        if depth_m.shape != rgb.shape[:3]:
            raise RunError(
                f"depth_m: shape {depth_m.shape} does not match rgb's {rgb.shape[:3]} (one (H, W) depth per crop)"
            )
        r = torch.from_numpy(rgb_to_float(rgb))
        d = torch.from_numpy(normalize_depth(depth_m))
        stats = depth_stats_tensor(depth_m) if self.estimator.cfg.depth_token else None
        return estimator_input(self.autoencoder, r, d, stats)

    def score(self, code: torch.Tensor, actions, batch_size: int = 4096) -> tuple[np.ndarray, np.ndarray]:
        """One crop's code (1, input_dim) from :meth:`encode` and N actions (N, 2) or (N, 4): width_mm,
        depth_m[, x_m, y_m] -> the predicted lifted mass's mean (N,) and std (N,), in grams."""
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        m, s = self.estimator.score(code, a, batch_size)
        return m.numpy(), s.numpy()

    def predict(self, rgb: np.ndarray, depth_m: np.ndarray, actions) -> tuple[np.ndarray, np.ndarray]:
        """One crop and N actions -> mean (N,), std (N,) in grams."""
        return self.score(self.encode(rgb, depth_m), actions)


def load_weight_model(run: str | Path) -> WeightEstimator:
    """The estimator run's :class:`WeightModel` (best checkpoint), a deep ensemble directory's
    :class:`learn.ensemble.EnsembleModel`, or a ``learn.calibrate`` directory's
    :class:`learn.calibrate.CalibratedModel` of either, for noodlesim's learned policies, with
    torch limited to one thread: every benchmark process is single-threaded, and torch's default thread
    pool on a busy machine made scoring one view's 15,390 candidates take 20-30 s."""
    torch.set_num_threads(1)
    from learn import calibrate
    from learn.ensemble import EnsembleModel, is_ensemble

    if calibrate.is_calibrated(run):  # a learn.calibrate directory: its base run, calibrated
        base, cal, _ = calibrate.read(run)
        if calibrate.is_calibrated(base):
            raise RunError(f"--run: {run}'s base {base} is itself calibrated")
        return calibrate.CalibratedModel(load_weight_model(base), cal)
    if is_ensemble(run):  # a learn.ensemble directory: its members' mixture
        return EnsembleModel.from_dir(run)
    return WeightModel.from_run(run)
