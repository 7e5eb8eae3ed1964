"""Your own weight estimator in the paper's closed loop: a small CNN in plain PyTorch.

Train it on a dataset's training piles (learn's split: the same test piles are held out, and the
validation piles are chosen by seed), then benchmark the paper's policy with it::

    python examples/my_estimator.py --data DATA/noodlesim-20k-0.3 --out runs/mine --epochs 10
    noodlesim bench --policy custom --policy-factory examples/my_estimator.py:make_policy \
        --policy-option weights=runs/mine/model.safetensors --trials 25 --out runs/bench-mine

``--policy-option objective=tolerance`` (or ``robust``) maximises P(within +/-10%) instead of the
target's likelihood.

Two interfaces meet here. :class:`CropCnnEstimator` is a ``noodlesim.estimator.WeightEstimator``: it
encodes each candidate position's 50 x 50 RGB-D crop once (``encode``) and scores all (width, depth)
actions there against that code (``score``, a Gaussian over the lifted mass in grams). Any such object
drives noodlesim's policies. :func:`make_policy` is the factory ``noodlesim bench --policy custom``
calls; it hands the estimator to the paper's policy. The benchmark fingerprints this file, not the
weights: keep a weights file unchanged while a benchmark that reads it is resumed.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import noodlesim  # noqa: F401  (first: CPU-kernel pins and MUJOCO_GL before numpy, torch and mujoco)
from noodlesim.policy import LikelihoodPolicy, RobustPolicy, ToleranceLikelihoodPolicy

import numpy as np
import torch
from torch import nn

# the head reads log(action / this): (width_mm, depth_m)
ACTION_REF = (60.0, 0.03)


class CropCnn(nn.Module):
    """(rgb (B, 3, 50, 50) in [0, 1], depth (B, 1, 50, 50) normalised as learn's) -> code (B, 64); the
    head reads a code and (width, depth) rows and returns the mean (g) and log-std of the lifted mass."""

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        self.trunk = nn.Sequential(
            nn.Conv2d(4, width, 5, stride=2, padding=2),
            nn.GELU(),
            nn.Conv2d(width, 2 * width, 3, stride=2, padding=1),
            nn.GELU(),
            nn.Conv2d(2 * width, 2 * width, 3, stride=2, padding=1),
            nn.GELU(),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Linear(2 * width + 2, 128), nn.GELU(), nn.Linear(128, 2))

    def encode(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """rgb (B, 3, 50, 50) and depth (B, 1, 50, 50) -> codes (B, 64) (with the default width 32)."""
        return self.trunk(torch.cat([rgb, depth], dim=1))

    def head_of(self, code: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One code (1, 64) or one per row (N, 64), actions (N, >=2) -> mean (g) and log-std (N,)."""
        # log width and depth: the lifted mass is close to a power law of them (examples/power_law_policy.py),
        # which is linear in these inputs
        scaled = torch.log(actions[:, :2] / torch.tensor(ACTION_REF, dtype=actions.dtype))
        out = self.head(torch.cat([code.expand(len(actions), -1), scaled], dim=1))
        # mean 30 g exp(a), a softly bounded to +/-5; std 0.5 g + 20 g softplus(b) / softplus(0). No hard
        # clamp: a clamped log-std stalls training once it reaches the bound (its gradient is 0 there)
        mean = 30.0 * torch.exp(5.0 * torch.tanh(out[:, 0] / 5.0))
        std = 0.5 + 20.0 * nn.functional.softplus(out[:, 1]) / math.log(2.0)
        return mean, std.log()


class CropCnnEstimator:
    """A trained :class:`CropCnn` as a ``noodlesim.estimator.WeightEstimator``."""

    def __init__(self, weights: str | Path) -> None:
        from safetensors.torch import load_file

        self.model = CropCnn()
        self.model.load_state_dict(load_file(str(weights)))
        self.model.eval()

    @torch.no_grad()
    def encode(self, rgb: np.ndarray, depth_m: np.ndarray) -> torch.Tensor:
        """rgb uint8 (B, 50, 50, 3), depth in m (B, 50, 50) -> codes (B, 64)."""
        from learn.normalize import normalize_depth, rgb_to_float

        return self.model.encode(torch.from_numpy(rgb_to_float(rgb)), torch.from_numpy(normalize_depth(depth_m)))

    @torch.no_grad()
    def score(self, code: torch.Tensor, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One crop's code (1, 64) and actions (N, 4) of (width_mm, depth_m, x_m, y_m) -> mean_g (N,), std_g (N,)."""
        mean, log_std = self.model.head_of(code, torch.as_tensor(actions, dtype=torch.float32))
        return mean.numpy().astype(np.float64), log_std.exp().numpy().astype(np.float64)


def make_policy(estimator=None, depths_m=None, weights: str = "", objective: str = "paper", **_):
    """The factory of ``noodlesim bench --policy custom``: the paper's policy (``objective=paper``, the
    target's highest likelihood), ``tolerance`` (the highest P(within +/-10%)) or ``robust`` (the same,
    a one-member ensemble without a support distance) on this estimator."""
    if not weights:
        raise ValueError("weights: give --policy-option weights=RUN/model.safetensors (examples/my_estimator.py)")
    policies = {"paper": LikelihoodPolicy, "tolerance": ToleranceLikelihoodPolicy, "robust": RobustPolicy}
    if objective not in policies:
        raise ValueError(f"objective: must be one of {', '.join(policies)}, got {objective!r}")
    return policies[objective](CropCnnEstimator(weights), depths_m)


def gaussian_nll(mean: torch.Tensor, log_std: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """The mean negative log-likelihood of ``y`` under Gaussians of ``mean`` and ``exp(log_std)``."""
    return (log_std + 0.5 * ((y - mean) / log_std.exp()) ** 2 + 0.5 * math.log(2 * math.pi)).mean()


def train(data: str | Path, out: str | Path, epochs: int = 10, seed: int = 0, test_fraction: float = 0.2) -> dict:
    """Trains on the training piles, keeps the epoch with the best validation NLL (the last epoch where
    there is no validation pile: nothing to choose on), writes ``out/model.safetensors`` and
    ``out/metrics.json`` (validation figures, never the test piles')."""
    from safetensors.torch import save_file
    from torch.utils.data import DataLoader

    from learn.data import NoodleDataset, load_samples, split_by_pile, test_pile_mask

    torch.manual_seed(seed)
    samples = load_samples(data, verbose=False)
    keep = np.flatnonzero(~test_pile_mask(samples.pile_index, test_fraction))
    samples = samples.subset(keep)
    tr, va = split_by_pile(samples.pile_index, 0.2, seed)
    train_set, val_set = NoodleDataset(samples, tr), NoodleDataset(samples, va)
    loader = DataLoader(train_set, batch_size=64, shuffle=True, generator=torch.Generator().manual_seed(seed))
    model = CropCnn()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)

    def evaluate() -> dict:
        model.eval()
        with torch.no_grad():
            mean, log_std = model.head_of(model.encode(val_set.rgb, val_set.depth), val_set.actions)
            y = val_set.labels
        model.train()
        constant = float(train_set.labels.mean())
        return {
            "val_nll": float(gaussian_nll(mean, log_std, y)),
            "val_mae_g": float((mean - y).abs().mean()),
            "val_mae_g_constant": float((constant - y).abs().mean()),
        }

    Path(out).mkdir(parents=True, exist_ok=True)
    best: dict = {"val_nll": math.inf}
    t0 = time.perf_counter()
    for epoch in range(epochs):
        for rgb, depth, actions, y in loader:
            loss = gaussian_nll(*model.head_of(model.encode(rgb, depth), actions), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
        # no validation pile: the last epoch is kept, and no validation figure is made up from training loss
        m = evaluate() if len(val_set) else {"train_nll_last_batch": float(loss)}
        print(f"epoch {epoch + 1}/{epochs}: " + ", ".join(f"{k} {v:.3f}" for k, v in m.items()), flush=True)
        if not len(val_set) or m["val_nll"] < best["val_nll"]:
            best = {**m, "epoch": epoch + 1}
            save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(Path(out) / "model.safetensors"))
    best.update(train_rows=len(train_set), val_rows=len(val_set), wall_s=time.perf_counter() - t0, data=str(data))
    (Path(out) / "metrics.json").write_text(json.dumps(best, indent=2) + "\n")
    return best


def main(argv: list[str] | None = None) -> None:
    """CLI entry point (see the module docstring): trains, then prints the best epoch's validation MAE."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="a noodlesim generate dataset")
    p.add_argument("--out", required=True, help="where model.safetensors and metrics.json go")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="initialisation, batches and the validation piles")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    best = train(args.data, args.out, args.epochs, args.seed)
    mae = (
        f"validation MAE {best['val_mae_g']:.2f} g (constant {best['val_mae_g_constant']:.2f} g)"
        if "val_mae_g" in best
        else "no validation piles"
    )
    print(f"best epoch {best.get('epoch')}: {mae} -> {args.out}/model.safetensors")


if __name__ == "__main__":
    main()
