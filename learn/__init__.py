"""learn: the RGB-D autoencoder, the Transformer weight estimator, training and evaluation.

Modules: ``data`` (dataset directories in the agreed format, torch ``Dataset``, split by pile),
``normalize`` (fixed crop/action normalisation), ``config`` (frozen configs and presets), ``models``
(``Autoencoder``, ``Estimator``), ``checkpoint`` (safetensors), ``train`` and ``evaluate`` (CLIs),
``runs`` (loading runs, ``WeightModel``), ``synthetic`` (a synthetic dataset for tests and smoke runs).
"""

import noodlesim  # noqa: F401  (before torch, which imports numpy: numpy's kernels, MUJOCO_GL)

import torch  # noqa: F401,E402

try:
    # torch imports triton lazily (optimiser steps, dynamo); loading triton's CUDA-linked extension in a
    # process that already holds a MuJoCo EGL context segfaults (MuJoCo 4.0.1, torch 2.14.1, Mesa EGL),
    # so it is loaded here, before any renderer exists. CPU-only torch builds have no triton.
    import triton  # noqa: F401
except ImportError:
    pass
