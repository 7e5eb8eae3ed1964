"""Checkpoints as safetensors with the resolved config as JSON beside them; nothing is unpickled.

``save(path, model, optimizer=None, meta=None)`` writes one ``.safetensors`` file holding

- ``model.<name>``: every tensor of ``model.state_dict()``,
- ``optim.<param id>.<key>``: AdamW's per-parameter state tensors (``step``, ``exp_avg``,
  ``exp_avg_sq``), with its ``param_groups`` (hyperparameters, JSON) in the file's metadata,
- ``rng.torch``: the torch CPU generator state (uint8), so dropout continues identically on resume,

and ``meta`` (epoch, step, best validation loss, ...) as JSON in the metadata. A model may name tensors
that are never read and need not be kept (``UNSAVED_PREFIXES``, such as the decoders of an end-to-end
estimator): ``save`` leaves them out, and ``load`` lets exactly those be missing (older files that
hold them still load). Both files are written
atomically (:func:`noodlesim.io.atomic_write`). ``load`` reads with ``safetensors.torch.load_file`` only: the
format holds tensors and strings, so loading a checkpoint never runs code.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from noodlesim import io

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file


def save(
    path: str | Path,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer | None = None,
    meta: dict | None = None,
    config: dict | None = None,
) -> Path:
    """Writes ``path`` (module docstring; parent directories made): ``model``'s tensors but those of its
    ``UNSAVED_PREFIXES``, ``optimizer``'s state if given, torch's CPU RNG state, and ``meta`` and
    ``config`` as JSON metadata; with ``config``, also ``path`` with suffix ``.json`` holding it.
    Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors: dict[str, torch.Tensor] = {}
    unsaved = _unsaved_prefixes(model)
    for k, v in model.state_dict().items():
        if not k.startswith(unsaved):
            tensors[f"model.{k}"] = v.detach().contiguous().clone()
    metadata: dict[str, str] = {"meta": json.dumps(meta or {})}
    if optimizer is not None:
        sd = optimizer.state_dict()
        for pid, st in sd["state"].items():
            for key, val in st.items():
                t = val if torch.is_tensor(val) else torch.tensor(val)
                tensors[f"optim.{pid}.{key}"] = t.detach().contiguous().clone()
        metadata["optim.param_groups"] = json.dumps(sd["param_groups"])
    tensors["rng.torch"] = torch.get_rng_state().clone()
    if config is not None:
        metadata["config"] = json.dumps(config)
    io.atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata=metadata))
    if config is not None:
        io.atomic_write_text(path.with_suffix(".json"), json.dumps(config, indent=2))
    return path


def _unsaved_prefixes(model: torch.nn.Module) -> tuple[str, ...]:
    return tuple(getattr(model, "UNSAVED_PREFIXES", ()))


def read_metadata(path: str | Path) -> dict[str, Any]:
    """A safetensors file's metadata, every value JSON-decoded (a checkpoint's: ``meta``, and ``config``
    and ``optim.param_groups`` where saved)."""
    with safe_open(str(path), framework="pt") as f:
        md = f.metadata() or {}
    out: dict[str, Any] = {k: json.loads(v) for k, v in md.items()}
    return out


class CheckpointError(RuntimeError):
    """A checkpoint that does not fit the model it is loaded into (another config or architecture)."""


def load(
    path: str | Path,
    model: torch.nn.Module | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    restore_rng: bool = False,
) -> dict[str, Any]:
    """Loads tensors into ``model`` (strict) and ``optimizer`` when given; returns the metadata
    (``meta``, ``config``) plus ``state_dict`` (the model tensors)."""
    tensors = load_file(str(path))
    md = read_metadata(path)
    state = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    if model is not None:
        unsaved = _unsaved_prefixes(model)
        try:
            missing, unexpected = model.load_state_dict(state, strict=not unsaved)
        except RuntimeError as e:  # missing or unexpected keys, or a tensor of another shape
            raise CheckpointError(f"{path}: not a checkpoint of this {type(model).__name__} config: {e}") from e
        missing = [k for k in missing if not k.startswith(unsaved)]
        if missing or unexpected:  # strict but for the tensors the model does not keep
            raise CheckpointError(
                f"{path}: error(s) in loading state_dict for {type(model).__name__}: "
                f"missing keys {missing}, unexpected keys {list(unexpected)}"
            )
    if optimizer is not None:
        if "optim.param_groups" not in md:
            raise ValueError(f"{path}: no optimizer state in this checkpoint")
        opt_state: dict[int, dict[str, torch.Tensor]] = {}
        for k, v in tensors.items():
            if k.startswith("optim."):
                _, pid, key = k.split(".", 2)
                opt_state.setdefault(int(pid), {})[key] = v
        groups = md["optim.param_groups"]
        for g in groups:  # JSON has no tuples: Adam's betas were one
            if isinstance(g.get("betas"), list):
                g["betas"] = tuple(g["betas"])
        optimizer.load_state_dict({"state": opt_state, "param_groups": groups})
    if restore_rng and "rng.torch" in tensors:
        torch.set_rng_state(tensors["rng.torch"])
    return {"meta": md.get("meta", {}), "config": md.get("config"), "state_dict": state}
