"""Frozen, typed configuration of the learning pipeline (autoencoder, estimator, training).

Construction validates every field and raises :class:`noodlesim.config.ConfigError` naming the field
and its range, as the simulator's configs do. ``to_dict``/``from_dict`` give the resolved values that
are written as ``config.json`` beside every checkpoint; ``from_dict`` refuses unknown keys.
``AutoencoderJob`` and ``EstimatorJob`` are what ``python -m learn.train`` is asked to do; its
command line is built from their fields.

Two presets share all code (``autoencoder_preset``):

- ``paper``: torchvision ``vit_b_16`` (weights=None, nothing is downloaded) per modality, crops resized
  50 -> 224 px (paper section 2.1).
- ``fast``: the same torchvision ``VisionTransformer`` class at the crop's native 50 x 50 px with
  patch 10 (25 tokens), 4 layers of width 128: an epoch over 20k samples takes minutes on one core.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from noodlesim.config import CameraConfig, ConfigError, check_choice, check_divides, check_range, literal_values

from learn.normalize import DEFAULT_RANGES, N_DEPTH_STATS

AutoencoderPreset = Literal["fast", "paper"]
PRESETS = literal_values(AutoencoderPreset)
ENCODERS = ("vit",)
# The checkpoint of a run that another run reads (learn.runs.checkpoint_path).
Checkpoint = Literal["best", "last"]


def _from_dict(cls: type, values: Mapping[str, Any]):
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(cls.__name__, f"unknown field(s) {', '.join(unknown)}")
    return cls(**dict(values))


MAX_CROP_PX = 64  # the decoders' output side (px): a crop may be at most this wide


@dataclass(frozen=True)
class AutoencoderConfig:
    """Encoder: one ViT per modality (RGB, depth), each to ``code_dim // 2``; codes concatenated.

    Decoder (per modality): FC(code_dim -> dec_channels * 8 * 8), then three stride-2 transposed
    convolutions (kernel 3) 8 -> 16 -> 32 -> 64 px and a kernel-3 convolution to the output channels;
    the 64 x 64 output is centre-cropped to ``crop_px``.
    """

    preset: AutoencoderPreset = "fast"
    crop_px: int = CameraConfig().crop_px
    image_size: int = 50  # the crop is resized to this before the encoder (paper: 224)
    patch_size: int = 10
    num_layers: int = 4
    num_heads: int = 4
    hidden_dim: int = 128
    mlp_dim: int = 256
    code_dim: int = 1024
    dec_channels: int = 64
    dropout: float = 0.0

    def __post_init__(self) -> None:
        check_choice("autoencoder.preset", self.preset, AutoencoderPreset)
        check_range("autoencoder.crop_px", self.crop_px, 4, MAX_CROP_PX, integer=True)
        check_range("autoencoder.image_size", self.image_size, 4, 512, integer=True)
        check_range("autoencoder.patch_size", self.patch_size, 1, 64, integer=True)
        check_divides("autoencoder.patch_size", self.patch_size, "image_size", self.image_size)
        check_range("autoencoder.num_layers", self.num_layers, 1, 24, integer=True)
        check_range("autoencoder.num_heads", self.num_heads, 1, 32, integer=True)
        check_range("autoencoder.hidden_dim", self.hidden_dim, 8, 2048, integer=True)
        check_divides("autoencoder.num_heads", self.num_heads, "hidden_dim", self.hidden_dim)
        check_range("autoencoder.mlp_dim", self.mlp_dim, 8, 8192, integer=True)
        check_range("autoencoder.code_dim", self.code_dim, 2, 8192, integer=True)
        if self.code_dim % 2:
            raise ConfigError("autoencoder.code_dim", f"must be even (two modalities), got {self.code_dim}")
        check_range("autoencoder.dec_channels", self.dec_channels, 4, 1024, integer=True)
        check_range("autoencoder.dropout", self.dropout, 0.0, 0.9)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict (a run's ``config.json`` ``model``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> AutoencoderConfig:
        """The config of ``values`` (missing fields: defaults); ConfigError for an unknown or invalid field."""
        return _from_dict(cls, values)


def autoencoder_preset(name: str) -> AutoencoderConfig:
    """The ``fast`` or ``paper`` preset's config (module docstring); ConfigError for another name."""
    check_choice("preset", name, AutoencoderPreset)
    if name == "paper":
        # torchvision vit_b_16: patch 16, 12 layers, 12 heads, width 768, MLP 3072 at 224 x 224 px.
        return AutoencoderConfig(
            preset="paper",
            image_size=224,
            patch_size=16,
            num_layers=12,
            num_heads=12,
            hidden_dim=768,
            mlp_dim=3072,
            dec_channels=128,
        )
    return AutoencoderConfig()


@dataclass(frozen=True)
class EstimatorConfig:
    """Transformer encoder over [action token] + code tokens; Gaussian over lifted mass (g).

    The code (``code_dim``) is cut into ``n_code_tokens`` equal pieces, each projected to ``d_model``
    with a learned position embedding; the action (width_mm, depth_m[, x_m, y_m], normalised to [-1, 1]
    with the ranges below) goes through a 2-layer MLP. Mean and std are read out of the action token;
    std = softplus(.) * label_scale_g + ``std_floor_g``. ``label_mean_g``/``label_scale_g`` standardise
    the target and are set from the training labels.

    ``depth_token`` adds one more code-side token: the crop's 7 depth statistics
    (:func:`learn.normalize.depth_stats`, metric), standardised with the training samples' mean and std
    and projected by a 2-layer MLP. The estimator's input is then the code followed by those statistics,
    (B, ``input_dim``) = (B, code_dim + 7) (:func:`learn.models.estimator_input`).
    """

    code_dim: int = 1024
    n_code_tokens: int = 16
    d_model: int = 128
    n_layers: int = 3
    n_heads: int = 4
    ff_dim: int = 256
    dropout: float = 0.1
    use_xy: bool = False
    # Code tokens attend only to code tokens (the action token attends to all): their states do not
    # depend on the action, so Estimator.score computes them once per crop and runs only the action
    # token per candidate. False: a plain, unmasked encoder (score runs the full forward per action).
    isolate_code_tokens: bool = True
    # One more code-side token from the crop's depth statistics (absolute level and spread, which the
    # crop's depth normalisation drops). A run saved before the field existed loads without it.
    depth_token: bool = False
    std_floor_g: float = 0.05
    label_mean_g: float = 0.0
    label_scale_g: float = 1.0
    # Fixed action normalisation ranges. Training sets them from the dataset's meta/info.json
    # (learn.normalize.action_ranges_from_info) and every run stores them; these defaults are the
    # simulator's: noodlesim.action.ActionSpace (30-80 mm, 2.5-55 mm deep) and the bin's inner half
    # extents (0.075, 0.060 m), the same in scenes 0.2 and 0.3.
    width_min_mm: float = DEFAULT_RANGES["width_min_mm"]
    width_max_mm: float = DEFAULT_RANGES["width_max_mm"]
    depth_min_m: float = DEFAULT_RANGES["depth_min_m"]
    depth_max_m: float = DEFAULT_RANGES["depth_max_m"]
    x_half_m: float = DEFAULT_RANGES["x_half_m"]
    y_half_m: float = DEFAULT_RANGES["y_half_m"]

    def __post_init__(self) -> None:
        check_range("estimator.code_dim", self.code_dim, 2, 8192, integer=True)
        check_range("estimator.n_code_tokens", self.n_code_tokens, 1, 1024, integer=True)
        check_divides("estimator.n_code_tokens", self.n_code_tokens, "code_dim", self.code_dim)
        check_range("estimator.d_model", self.d_model, 8, 2048, integer=True)
        check_range("estimator.n_layers", self.n_layers, 1, 24, integer=True)
        check_range("estimator.n_heads", self.n_heads, 1, 32, integer=True)
        check_divides("estimator.n_heads", self.n_heads, "d_model", self.d_model)
        check_range("estimator.ff_dim", self.ff_dim, 8, 8192, integer=True)
        check_range("estimator.dropout", self.dropout, 0.0, 0.9)
        for name in ("use_xy", "isolate_code_tokens", "depth_token"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    f"estimator.{name}", f"must be true or false, got {getattr(self, name)!r}", "true or false"
                )
        check_range("estimator.std_floor_g", self.std_floor_g, 1e-6, 100.0)
        check_range("estimator.label_mean_g", self.label_mean_g, -1e4, 1e4)
        check_range("estimator.label_scale_g", self.label_scale_g, 1e-6, 1e4)
        check_range("estimator.width_min_mm", self.width_min_mm, 0.0, 200.0)
        check_range("estimator.width_max_mm", self.width_max_mm, self.width_min_mm + 1e-9, 200.0)
        check_range("estimator.depth_min_m", self.depth_min_m, 0.0, 0.2)
        check_range("estimator.depth_max_m", self.depth_max_m, self.depth_min_m + 1e-12, 0.2)
        check_range("estimator.x_half_m", self.x_half_m, 1e-3, 2.0)
        check_range("estimator.y_half_m", self.y_half_m, 1e-3, 2.0)

    @property
    def action_dim(self) -> int:
        """Columns of the normalised action: 4 with ``use_xy`` (width, depth, x, y), else 2."""
        return 4 if self.use_xy else 2

    @property
    def input_dim(self) -> int:
        """Width of the estimator's input: the code, then the depth statistics with ``depth_token``."""
        return self.code_dim + (N_DEPTH_STATS if self.depth_token else 0)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict (a run's ``config.json`` ``model``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> EstimatorConfig:
        """As :meth:`AutoencoderConfig.from_dict`, but a missing ``isolate_code_tokens`` is False."""
        # A run saved before isolate_code_tokens existed was trained unmasked: it loads as it was trained.
        return _from_dict(cls, {"isolate_code_tokens": False, **values})


# crop augmentation while training (learn.augment): none, mirror flips with x/y negated, or flips and
# 90-degree turns (only without x/y in the action)
Augment = Literal["none", "flips", "dihedral"]
# which training piles a run learns from, by the sampler that drew their actions (noodlesim generate
# --actions): all, or only the piles whose every row one sampler drew (the data levers of a study)
TrainSampler = Literal["all", "uniform", "covering"]
# the learning rate over a run: constant, or a half cosine from ``lr`` down to 0 at the run's last step
LrSchedule = Literal["constant", "cosine"]


@dataclass(frozen=True)
class TrainConfig:
    """One training run. Epoch count, batch, optimiser (AdamW), split (by pile) and seed."""

    epochs: int = 2
    batch_size: int = 64
    lr: float = 1e-3
    lr_schedule: LrSchedule = "constant"
    weight_decay: float = 1e-4
    val_fraction: float = 0.2
    # share of piles held out as test piles (learn.data.test_pile_mask: by pile index, seed-independent),
    # never trained or selected on; learn.evaluate --split test reports on them
    test_fraction: float = 0.0
    seed: int = 0
    # the model initialisation and the sample order (-1: ``seed``); deep-ensemble members differ in it
    # alone, so that they share the split (learn.ensemble)
    init_seed: int = -1
    augment: Augment = "none"
    max_steps: int = 0  # stop after this many optimisation steps in total (0: no limit)
    max_samples: int = 0  # use at most this many training samples per epoch (0: all)
    # Training piles kept, after the split (validation and test piles never change): those of one sampler,
    # then a seeded share of them (nested: a smaller share keeps a subset of a larger one's piles).
    train_sampler: TrainSampler = "all"
    train_pile_fraction: float = 1.0
    grad_clip: float = 1.0
    # estimator only: the beta of the beta-NLL loss (learn.models.beta_nll); 0 is the paper's plain
    # Gaussian NLL, 0.5 the value its authors recommend
    nll_beta: float = 0.0
    num_threads: int = 1

    def __post_init__(self) -> None:
        check_range("train.epochs", self.epochs, 1, 100000, integer=True)
        check_range("train.batch_size", self.batch_size, 1, 65536, integer=True)
        check_range("train.lr", self.lr, 1e-8, 1.0)
        check_choice("train.lr_schedule", self.lr_schedule, LrSchedule)
        check_range("train.weight_decay", self.weight_decay, 0.0, 1.0)
        check_range("train.val_fraction", self.val_fraction, 0.0, 0.9)
        check_range("train.test_fraction", self.test_fraction, 0.0, 0.5)
        check_range("train.seed", self.seed, 0, 2**31 - 1, integer=True)
        check_range("train.init_seed", self.init_seed, -1, 2**31 - 1, integer=True)
        check_choice("train.augment", self.augment, Augment)
        check_range("train.max_steps", self.max_steps, 0, 10**9, integer=True)
        check_range("train.max_samples", self.max_samples, 0, 10**9, integer=True)
        check_choice("train.train_sampler", self.train_sampler, TrainSampler)
        check_range("train.train_pile_fraction", self.train_pile_fraction, 0.01, 1.0)
        check_range("train.grad_clip", self.grad_clip, 0.0, 1e6)
        check_range("train.nll_beta", self.nll_beta, 0.0, 1.0)
        check_range("train.num_threads", self.num_threads, 1, 256, integer=True)

    def lr_at(self, step: int, total_steps: int) -> float:
        """The learning rate of optimisation step ``step`` (0-based) of a run of ``total_steps``."""
        if self.lr_schedule == "constant" or total_steps <= 0:
            return self.lr
        return 0.5 * self.lr * (1.0 + math.cos(math.pi * min(step, total_steps) / total_steps))

    @property
    def model_seed(self) -> int:
        """The seed of the model initialisation and the sample order."""
        return self.seed if self.init_seed < 0 else self.init_seed

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict (a run's ``config.json`` ``train``)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> TrainConfig:
        """The config of ``values`` (missing fields: defaults); ConfigError for an unknown or invalid field."""
        return _from_dict(cls, values)


# Training defaults of each kind of run (the command line shows them): the estimator is smaller and
# trains longer, in larger batches, at a lower rate.
AUTOENCODER_TRAIN = TrainConfig()
ESTIMATOR_TRAIN = TrainConfig(epochs=30, batch_size=128, lr=3e-4)
TRAIN_FIELDS = frozenset(f.name for f in dataclasses.fields(TrainConfig))
# The TrainConfig fields that a resumed run takes from its job (only the length of training may change).
RESUMABLE_TRAIN_FIELDS = frozenset({"epochs", "max_steps"})


@dataclass(frozen=True)
class TrainingJob:
    """What a training run is asked to do: train on dataset ``data`` (a dataset directory) into run
    directory ``out``, fresh or (``resume``) continuing its ``last.safetensors``.

    ``train`` is a fresh run's TrainConfig; ``train_set`` names the fields of it that the caller set (on
    the command line: the options given). A resumed run keeps its saved TrainConfig but for the set
    ``epochs`` and ``max_steps``; an estimator takes an unset ``val_fraction``, ``seed`` and ``test_fraction``
    from its autoencoder run."""

    data: str
    out: str
    train: TrainConfig = AUTOENCODER_TRAIN
    resume: bool = False
    train_set: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        for name in ("data", "out"):
            value = getattr(self, name)
            if isinstance(value, Path):  # a path is welcome; the job holds its text
                object.__setattr__(self, name, str(value))
            elif not isinstance(value, str) or not value:
                raise ConfigError(name, f"must be a directory path, got {value!r}")
        if not isinstance(self.train, TrainConfig):
            raise ConfigError("train", f"must be a TrainConfig, got {type(self.train).__name__}")
        if not isinstance(self.resume, bool):
            raise ConfigError("resume", f"must be true or false, got {self.resume!r}", "true or false")
        object.__setattr__(self, "train_set", frozenset(self.train_set))
        unknown = sorted(self.train_set - TRAIN_FIELDS)
        if unknown:
            raise ConfigError("train_set", f"unknown TrainConfig field(s) {', '.join(unknown)}")


@dataclass(frozen=True)
class AutoencoderJob(TrainingJob):
    """``python -m learn.train autoencoder``: a fresh run builds the ``preset`` autoencoder (a resumed
    run keeps its saved model)."""

    preset: AutoencoderPreset = "fast"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("preset", self.preset, AutoencoderPreset)
        if self.train.nll_beta != 0:
            raise ConfigError("train.nll_beta", "only the estimator has a Gaussian NLL loss", "0")


@dataclass(frozen=True)
class EstimatorJob(TrainingJob):
    """``python -m learn.train estimator``: a weight estimator on the codes of ``autoencoder`` (a run
    directory; its ``autoencoder_checkpoint``), frozen, or trained through the encoder too
    (``end_to_end``; without an autoencoder run, from a fresh ``preset`` encoder, "fast" if None).
    ``preset``, when given, must be the autoencoder run's. ``use_xy`` adds the grasp's x, y to the
    action token; ``depth_token`` adds the crop's depth statistics as a token. A resumed run keeps its
    saved autoencoder, mode and model."""

    train: TrainConfig = ESTIMATOR_TRAIN
    autoencoder: str | None = None
    autoencoder_checkpoint: Checkpoint = "best"
    preset: AutoencoderPreset | None = None
    end_to_end: bool = False
    use_xy: bool = False
    depth_token: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.autoencoder, Path):
            object.__setattr__(self, "autoencoder", str(self.autoencoder))
        if self.autoencoder is not None and (not isinstance(self.autoencoder, str) or not self.autoencoder):
            raise ConfigError("autoencoder", f"must be a run directory or None, got {self.autoencoder!r}")
        check_choice("autoencoder_checkpoint", self.autoencoder_checkpoint, Checkpoint)
        if self.preset is not None:
            check_choice("preset", self.preset, AutoencoderPreset)
        for name in ("end_to_end", "use_xy", "depth_token"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(name, f"must be true or false, got {getattr(self, name)!r}", "true or false")
