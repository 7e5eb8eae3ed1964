"""The weight-estimator interface the learned policies score grasps with, and loading one from a run.

:class:`WeightEstimator` is what :mod:`noodlesim.policy` calls: it encodes each candidate position's
crop once and scores all (width, depth, x, y) actions there against that code. ``learn``'s
``learn.runs.WeightModel`` is one; so is any object with these two methods (the tests use hand-made
ones). noodlesim never imports ``learn`` statically: :func:`load_weight_estimator` imports the loader
that a dotted path names (default :data:`DEFAULT_LOADER`) only when a run directory is loaded, so
``import noodlesim`` and all its modules stay free of ``learn`` and torch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from noodlesim import plugins
from noodlesim.config import CameraConfig

import numpy as np

# "module:attribute" (attribute may be dotted): called with the run directory, returns a WeightEstimator.
DEFAULT_LOADER = "learn.runs:load_weight_model"


class WeightEstimator(Protocol):
    """Predicts the lifted mass (g) of candidate grasps on one crop: encode the crop once, score many.

    - ``encode(rgb, depth_m)``: crops as rgb uint8 (B, 50, 50, 3) and depth in metres (B, 50, 50)
      (:func:`noodlesim.rendering.crop_rgbd`, top-down camera) -> codes, any array-like whose first
      axis is B (the policy slices ``codes[i : i + 1]``, one crop's code, and passes it back unchanged).
    - ``score(code, actions)``: one crop's code (1, ...) and actions float32 (N, 4) with columns
      (width_mm, depth_m, x_m, y_m), x and y in the bin frame (m) -> (mean_g (N,), std_g (N,)): the
      Gaussian N(mean, std) of the lifted mass in grams, std > 0. An estimator trained without x and y
      reads the first two columns only.

    An estimator may also name the crops it was trained on: ``crop_px`` (px) and ``crop_side_m`` (m at
    the bin floor), as ``learn``'s runs do. The policies then cut its crops with that geometry
    (:func:`crop_camera`); without them, or where they are None, with the scene camera's.
    """

    def encode(self, rgb: np.ndarray, depth_m: np.ndarray) -> Any:
        """Codes of B crops: rgb (B, P, P, 3) uint8 and depth_m (B, P, P) float32 metres, P the crop side in px
        (50 by default) -> an array-like whose first axis is B."""
        ...

    def score(self, code: Any, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean_g (N,), std_g (N,)), grams, std > 0, for one crop's code (1, ...) and actions (N, 4) float32
        (width_mm, depth_m, x_m, y_m)."""
        ...


@runtime_checkable
class EnsembleEstimator(WeightEstimator, Protocol):
    """A :class:`WeightEstimator` made of M members (a deep ensemble): besides the pooled ``score``,
    ``score_members(code, actions)`` -> (mean_g (M, N), std_g (M, N)), each member's Gaussian of the
    lifted mass in grams for the same (N, 4) actions as ``score``. The members' disagreement is the
    estimator's epistemic uncertainty: large where the training data did not reach."""

    def score_members(self, code: Any, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each member's (mean_g (M, N), std_g (M, N)) in grams, for the same code and (N, 4) actions as ``score``."""
        ...


@runtime_checkable
class SupportAware(Protocol):
    """An estimator that knows its training support: ``support_distance(code, actions)`` -> (N,) >= 0,
    the distance of each candidate (this crop's code, the (N, 4) actions) to the training samples in the
    estimator's own normalised units, 0 inside the support and about 1 at its edge."""

    def support_distance(self, code: Any, actions: np.ndarray) -> np.ndarray:
        """(N,) >= 0: each action's distance to the training support, 0 inside it and about 1 at its edge."""
        ...


def crop_camera(estimator: Any, camera: CameraConfig) -> CameraConfig:
    """``camera`` with the crop geometry ``estimator`` declares (``crop_px``, ``crop_side_m``), where it
    declares one: an estimator trained on recropped data (``learn.recrop``) must be shown the same crops."""
    px, side_m = getattr(estimator, "crop_px", None), getattr(estimator, "crop_side_m", None)
    changes: dict[str, Any] = {}
    if px is not None and px != camera.crop_px:
        changes["crop_px"] = int(px)
    if side_m is not None and side_m != camera.crop_side_m:
        changes["crop_side_m"] = float(side_m)
    return dataclasses.replace(camera, **changes) if changes else camera


def resolve_loader(spec: str) -> Callable[[str], WeightEstimator]:
    """The callable a ``"module:attribute"`` (or ``"file.py:attribute"``) path names, the attribute
    possibly dotted (e.g. ``"learn.runs:WeightModel.from_run"``), its module imported now
    (:func:`noodlesim.plugins.resolve`)."""
    return plugins.resolve(spec, "loader")


def load_weight_estimator(run_dir: str | Path, loader: str = DEFAULT_LOADER) -> WeightEstimator:
    """The estimator of the run directory ``run_dir`` (for the default loader: a ``learn.train``
    estimator run), loaded by the callable ``loader`` names (:func:`resolve_loader`). Importing torch in a
    process that already holds a MuJoCo EGL context segfaults, so call it before any renderer exists."""
    return resolve_loader(loader)(str(run_dir))
