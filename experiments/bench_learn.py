"""Training and scoring throughput of the learning pipeline on this CPU.

    python experiments/bench_learn.py [--threads 1] [--fast-steps 5] [--paper-steps 2]

Prints, per preset: autoencoder training samples/s (AdamW steps on random 50 x 50 RGB-D crops, after
one warm-up step) and the extrapolated wall time of one epoch over 20,000 samples; encoding
throughput (crops/s, eval mode); the estimator's training samples/s on frozen codes; and the
candidate-scoring throughput of ``Estimator.score(code[1,1024], actions[N,2])`` (actions/s), the
call the policy makes once per candidate position with the code fixed (default estimator with code
tokens isolated from the action token, and the plain unmasked encoder for comparison).

It also counts the floating-point operations of one training step (``torch.utils.flop_counter``:
matrix products and convolutions, forward and backward) and projects the paper's schedule (10,000
autoencoder epochs + 2,000 estimator epochs over 20,000 samples) onto this CPU (from the measured
step times) and onto a GPU at ``--gpu-tflops`` sustained (default 200: a quarter of the 798 TFLOP/s
bf16 matrix-product rate measured on the H100 lent to this project; an assumption, not a
measurement, printed as such).
"""

from __future__ import annotations

import argparse
import time

import noodlesim  # noqa: F401  (before torch, which imports numpy: it pins their CPU kernels)

import torch
from torch.utils.flop_counter import FlopCounterMode

from learn.config import EstimatorConfig, autoencoder_preset
from learn.models import Autoencoder, Estimator, gaussian_nll

EPOCH = 20_000
PAPER_AE_EPOCHS, PAPER_EST_EPOCHS = 10_000, 2_000


def _flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def _timed_steps(fn, steps: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - t0) / steps


def bench_autoencoder(preset: str, batch: int, steps: int) -> dict:
    """Times ``steps`` AdamW steps of the ``preset`` autoencoder on random crops ((batch, 3|1, 50, 50)) and its
    encoding: seconds per step, samples/s, the 20k-sample epoch (s), crops/s and training FLOPs per sample."""
    torch.manual_seed(0)
    m = Autoencoder(autoencoder_preset(preset))
    opt = torch.optim.AdamW(m.parameters(), lr=1e-4)
    r, d = torch.rand(batch, 3, 50, 50), torch.rand(batch, 1, 50, 50) * 2 - 1

    def step():
        _, rh, dh = m(r, d)
        loss, _, _ = m.loss(r, d, rh, dh)
        opt.zero_grad()
        loss.backward()
        opt.step()

    s_step = _timed_steps(step, steps)
    flops = _flops(step)
    m.eval()
    with torch.no_grad():
        s_enc = _timed_steps(lambda: m.encode(r, d), max(1, steps))
    return {
        "preset": preset,
        "params_M": sum(p.numel() for p in m.parameters()) / 1e6,
        "batch": batch,
        "s_per_step": s_step,
        "train_samples_s": batch / s_step,
        "epoch_20k_s": EPOCH * s_step / batch,
        "encode_crops_s": batch / s_enc,
        "train_flops_per_sample": flops / batch,
    }


def bench_estimator(batch: int = 256, steps: int = 10) -> dict:
    """Times the estimator's training steps on random codes (batch, 1024), and ``Estimator.score`` of one code
    against the paper's 21 x 8 grid and against 4,096 actions at batch sizes 1,024 and 4,096 (and unmasked at 4,096)."""
    torch.manual_seed(0)
    est = Estimator(EstimatorConfig(label_scale_g=5.0))
    opt = torch.optim.AdamW(est.parameters(), lr=3e-4)
    code = torch.randn(batch, 1024)
    a = torch.stack([torch.rand(batch) * 50 + 30, torch.rand(batch) * 0.0175 + 0.0025], dim=1)
    y = torch.rand(batch) * 20

    def step():
        mu, sd = est(code, a)
        loss = gaussian_nll(y, mu, sd).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    s_step = _timed_steps(step, steps)
    out = {
        "train_samples_s": batch / s_step,
        "epoch_20k_s": EPOCH * s_step / batch,
        "train_flops_per_sample": _flops(step) / batch,
    }
    # candidate scoring: the paper's grid of widths 30-80 mm step 2.5 (21) x depths 2.5-20 mm step 2.5 (8)
    widths = torch.arange(30.0, 80.01, 2.5)
    depths = torch.arange(0.0025, 0.02001, 0.0025)
    grid = torch.cartesian_prod(widths, depths)
    one = torch.randn(1, 1024)
    for n, bs in ((len(grid), 4096), (4096, 1024), (4096, 4096)):
        acts = grid if n == len(grid) else torch.cat([grid] * (n // len(grid) + 1))[:n]
        s = _timed_steps(lambda acts=acts, bs=bs: est.score(one, acts, batch_size=bs), 3)
        out[f"score_N{n}_bs{bs}_actions_s"] = n / s
        out[f"score_N{n}_bs{bs}_ms"] = 1e3 * s
    plain = Estimator(EstimatorConfig(label_scale_g=5.0, isolate_code_tokens=False))
    acts = torch.cat([grid] * 25)[:4096]
    s = _timed_steps(lambda: plain.score(one, acts, batch_size=4096), 2)
    out["score_N4096_bs4096_unmasked_actions_s"] = 4096 / s
    out["score_N4096_bs4096_unmasked_ms"] = 1e3 * s
    return out


def _dur(seconds: float) -> str:
    for unit, size in (("years", 365 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            return f"{seconds / size:.1f} {unit}"
    return f"{seconds:.1f} s"


def main() -> None:
    """CLI entry point (see the module docstring): prints the tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--fast-batch", type=int, default=64)
    ap.add_argument("--fast-steps", type=int, default=5)
    ap.add_argument("--paper-batch", type=int, default=4)
    ap.add_argument("--paper-steps", type=int, default=2)
    ap.add_argument("--skip-paper", action="store_true")
    ap.add_argument(
        "--gpu-tflops", type=float, default=200.0, help="assumed sustained GPU rate for the projection (TFLOP/s)"
    )
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    print(f"torch {torch.__version__}, {a.threads} thread(s)")
    rows = [bench_autoencoder("fast", a.fast_batch, a.fast_steps)]
    if not a.skip_paper:
        rows.append(bench_autoencoder("paper", a.paper_batch, a.paper_steps))
    print(
        "\n| autoencoder preset | params (M) | batch | s/step | train samples/s | epoch of 20k (min) | encode crops/s |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['preset']} | {r['params_M']:.1f} | {r['batch']} | {r['s_per_step']:.3f} | "
            f"{r['train_samples_s']:.1f} | {r['epoch_20k_s'] / 60:.1f} | {r['encode_crops_s']:.1f} |"
        )
    e = bench_estimator()
    print(
        f"\nestimator on frozen codes: {e['train_samples_s']:.0f} training samples/s "
        f"(epoch of 20k: {e['epoch_20k_s']:.1f} s)"
    )
    print(
        f"\nthe paper's schedule ({PAPER_AE_EPOCHS:,} autoencoder + {PAPER_EST_EPOCHS:,} estimator epochs of "
        f"{EPOCH:,} samples); GPU columns: an estimate at {a.gpu_tflops:.0f} TFLOP/s sustained, not measured "
        "(a floor for the small models, which launch-bound kernels keep far below that rate)"
    )
    print(
        "| preset | training GFLOP per sample | autoencoder epoch: this CPU | GPU (est.) | 10,000 epochs: this CPU "
        "| GPU (est.) | + 2,000 estimator epochs: this CPU | GPU (est.) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    est_cpu = PAPER_EST_EPOCHS * e["epoch_20k_s"]
    est_gpu = PAPER_EST_EPOCHS * EPOCH * e["train_flops_per_sample"] / (a.gpu_tflops * 1e12)
    for r in rows:
        gpu_epoch = EPOCH * r["train_flops_per_sample"] / (a.gpu_tflops * 1e12)
        print(
            f"| {r['preset']} | {r['train_flops_per_sample'] / 1e9:.2f} | {_dur(r['epoch_20k_s'])} | {_dur(gpu_epoch)} | "
            f"{_dur(PAPER_AE_EPOCHS * r['epoch_20k_s'])} | {_dur(PAPER_AE_EPOCHS * gpu_epoch)} | {_dur(est_cpu)} | "
            f"{_dur(est_gpu)} |"
        )
    print("\n| candidate scoring (one code, N actions) | actions/s | ms per call |")
    print("|---|---|---|")
    for k, v in e.items():
        if k.endswith("_actions_s"):
            tag = k[len("score_") : -len("_actions_s")]
            print(f"| {tag} | {v:.0f} | {e[f'score_{tag}_ms']:.1f} |")


if __name__ == "__main__":
    main()
