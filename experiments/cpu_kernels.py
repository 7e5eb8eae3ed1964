"""Whether this machine's CPU kernels reproduce the stored model, piles and samples, with and without
noodlesim's pinning of numpy's and OpenBLAS's kernels (docs/results/2026-12-21-cpu-kernels.md).

    python experiments/cpu_kernels.py                    # model hash and a 12-strip pile, three settings
    python experiments/cpu_kernels.py --fixture-pile 1   # also rebuild a stored 150-strip pile (~45 s each)
    python experiments/cpu_kernels.py --torch            # also torch's kernels: ATen, MKL, oneDNN (a few s)

Each setting runs in a fresh process, since numpy and OpenBLAS read their variables once, at load:
- ``native``: numpy imported before noodlesim, so numpy's and OpenBLAS's own choice for this CPU;
- ``numpy pinned``: the same with ``NPY_DISABLE_CPU_FEATURES`` set: numpy off its AVX-512 kernels;
- ``noodlesim default``: noodlesim imported first, so both pinned.

It prints, per setting, numpy's AVX-512 dispatch, OpenBLAS's kernels, scene 0.3's model hash against
the one stored with every 0.3 dataset (``tests/fixtures/dataset-v03c-d73b645``), the state of
``noodlesim pile --strips 12 --seed 3`` against its golden hash (``tests/test_numpy_kernels.py``),
and with ``--fixture-pile K`` pile K of ``tests/fixtures/warp-c-labels`` (the 20k pilot's) settled
again from its seed against its stored state, byte for byte.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import noodlesim  # its pins are what this study switches off and on; it sets them here, and children drop them

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
SETTINGS = {  # (the first import, the environment)
    "native": ("numpy", {}),
    "numpy pinned": ("numpy", {"NPY_DISABLE_CPU_FEATURES": noodlesim.NUMPY_DISABLED_CPU_FEATURES}),
    "noodlesim default": ("noodlesim", {}),
}

CHILD = r"""
import hashlib, json, sys, warnings
warnings.simplefilter("ignore")  # numpy first: noodlesim's warning says what this study measures
__import__(sys.argv[2])
import noodlesim
import numpy as np
from numpy._core._multiarray_umath import __cpu_features__
from noodlesim import snapshot
from noodlesim.config import PileConfig, SceneConfig, scene_preset
from noodlesim.pile import make_pile
from noodlesim.scene import build_scene
import dataclasses

fixture_piles = json.loads(sys.argv[1])
out = {
    "numpy_avx512": bool(__cpu_features__.get("X86_V4")),
    "openblas": sorted({arch for arch, _ in noodlesim.openblas_kernels()}),
}
scene = build_scene(scene_preset("0.3"))
out["model_hash"] = scene.model_hash
small = make_pile(dataclasses.replace(scene_preset("0.3"), strips=12), PileConfig(seed=3), progress=False)
out["pile12_state_sha256"] = hashlib.sha256(snapshot.capture(small.scene, small.data, small.pile_config).state.tobytes()).hexdigest()
out["fixture_piles"] = {}
for k, path in fixture_piles.items():
    meta = json.loads(open(path + ".json").read())
    pile = make_pile(scene=scene, pile=PileConfig(**meta["pile_config"]), progress=False)
    got = snapshot.capture(pile.scene, pile.data, pile.pile_config).state
    want = np.load(path + ".npz")["state"]
    out["fixture_piles"][k] = bool(got.shape == want.shape and got.tobytes() == want.tobytes())
print(json.dumps(out))
"""


# torch's settings: (noodlesim imported first, the environment); "native" imports torch alone
TORCH_SETTINGS = {
    "native": (False, {}),
    "ATen pinned": (False, {k: v for k, v in noodlesim.TORCH_CPU_PINS.items() if k == "ATEN_CPU_CAPABILITY"}),
    "MKL, oneDNN pinned": (False, {k: v for k, v in noodlesim.TORCH_CPU_PINS.items() if k != "ATEN_CPU_CAPABILITY"}),
    "noodlesim default": (True, {}),
}
TORCH_CHILD = r"""
import hashlib, json, os, sys, time
if sys.argv[1] == "1":
    import noodlesim
import torch
from torch import nn
torch.set_num_threads(1)
torch.manual_seed(0)
# the fast encoder's shape (learn.config.AutoencoderConfig): 10 px patches of a 50 px RGB-D crop,
# 4 Transformer layers of width 128 (4 heads, MLP 256), then a Gaussian read-out; pure torch, so that
# "native" runs without noodlesim
patches = nn.Sequential(nn.Conv2d(4, 128, 10, stride=10), nn.Flatten(2))
layer = nn.TransformerEncoderLayer(128, 4, 256, dropout=0.0, batch_first=True)
encoder = nn.TransformerEncoder(layer, 4, enable_nested_tensor=False)
head = nn.Linear(128, 2)
params = [*patches.parameters(), *encoder.parameters(), *head.parameters()]
opt = torch.optim.AdamW(params, lr=1e-3)
g = torch.Generator().manual_seed(1)
x, y = torch.rand(64, 4, 50, 50, generator=g), torch.rand(64, generator=g) * 80
def step():
    mean, log_std = head(encoder(patches(x).transpose(1, 2))[:, 0]).unbind(-1)
    loss = (((mean - y) / log_std.exp()) ** 2 / 2 + log_std).mean()
    opt.zero_grad(); loss.backward(); opt.step()
for _ in range(5):
    step()
digest = hashlib.sha256(b"".join(p.detach().numpy().tobytes() for p in params)).hexdigest()
t = time.perf_counter()
for _ in range(int(sys.argv[2])):
    step()
print(json.dumps({
    "aten": str(torch.backends.cpu.get_cpu_capability()),
    "env": {k: os.environ.get(k, "") for k in json.loads(sys.argv[3])},
    "weights_sha256": digest,
    "ms_per_step": 1000 * (time.perf_counter() - t) / max(int(sys.argv[2]), 1),
}))
"""


def _child_env(overrides: dict[str, str]) -> dict[str, str]:
    """This process's environment without any of noodlesim's CPU-kernel pins, then ``overrides``: each
    setting starts from the machine's own kernels and sets exactly its variables."""
    pins = {"NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE", *noodlesim.TORCH_CPU_PINS}
    return {**{k: v for k, v in os.environ.items() if k not in pins}, **overrides}


def run_torch_setting(noodlesim_first: bool, overrides: dict[str, str], steps: int) -> dict:
    """TORCH_CHILD's result (a dict) in a fresh process: noodlesim imported first or not, ``overrides`` set."""
    pins = json.dumps(list(noodlesim.TORCH_CPU_PINS))
    cmd = [sys.executable, "-c", TORCH_CHILD, "1" if noodlesim_first else "0", str(steps), pins]
    res = subprocess.run(cmd, env=_child_env(overrides), capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        raise SystemExit(f"cpu_kernels: the torch child process failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def torch_table(steps: int) -> None:
    """torch's kernels per setting: whether 5 AdamW steps of a model of the fast encoder's shape (batch
    64, one thread) end in the same weights, and the time of ``steps`` more."""
    rows = {name: run_torch_setting(*setting, steps) for name, setting in TORCH_SETTINGS.items()}
    ref = rows["noodlesim default"]["weights_sha256"]
    print(
        f"\n{'torch setting':<18} {'ATen':<8} {'MKL_CBWR':<9} {'ONEDNN_MAX_CPU_ISA':<19} "
        f"{'weights after 5 steps':<24} ms per step ({steps} steps)"
    )
    for name, r in rows.items():
        same = "the default's" if r["weights_sha256"] == ref else "OTHER"
        env = r["env"]
        print(
            f"{name:<18} {r['aten']:<8} {env['MKL_CBWR'] or '-':<9} {env['ONEDNN_MAX_CPU_ISA'] or '-':<19} "
            f"{r['weights_sha256'][:8] + ' ' + same:<24} {r['ms_per_step']:.1f}"
        )


def run_setting(first: str, overrides: dict[str, str], fixture_piles: dict[str, str]) -> dict:
    """CHILD's result (a dict) in a fresh process that imports ``first`` first, with ``overrides`` set; it
    settles again each of ``fixture_piles`` (pile -> fixture path without its suffix)."""
    cmd = [sys.executable, "-c", CHILD, json.dumps(fixture_piles), first]
    res = subprocess.run(cmd, env=_child_env(overrides), capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        raise SystemExit(f"cpu_kernels: the child process failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table of the settings; returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fixture-pile", type=int, action="append", default=[], help="a pile of warp-c-labels")
    ap.add_argument("--torch", action="store_true", help="also torch's kernels (needs the learn extra)")
    ap.add_argument("--torch-steps", type=int, default=20, help="training steps timed per torch setting")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "tests"))
    from test_numpy_kernels import PILE_STATE_SHA256  # type: ignore[import-not-found]  # the golden state, kept in one place

    stored_hash = json.loads((FIXTURES / "dataset-v03c-d73b645" / "meta" / "info.json").read_text())["model_hash"]
    piles = {}
    for k in args.fixture_pile:
        base = FIXTURES / "warp-c-labels" / f"pile-{k:06d}"
        if not base.with_suffix(".npz").is_file():
            ap.error(f"--fixture-pile {k}: no {base.relative_to(ROOT)}.npz (the fixture holds piles 1, 4, 5, 6)")
        piles[str(k)] = str(base)
    print(f"CPU: {_cpu_name()}; stored model hash of scene 0.3: {stored_hash[:12]}")
    header = f"{'setting':<18} {'numpy AVX-512':<14} {'OpenBLAS':<10} {'model hash':<24} {'12-strip pile':<16}"
    print(header + "".join(f" pile {k:<9}" for k in piles))
    for name, (first, overrides) in SETTINGS.items():
        r = run_setting(first, overrides, piles)
        model = f"{r['model_hash'][:12]} {'stored' if r['model_hash'] == stored_hash else 'OTHER'}"
        pile12 = (
            f"{r['pile12_state_sha256'][:8]} {'golden' if r['pile12_state_sha256'] == PILE_STATE_SHA256 else 'OTHER'}"
        )
        row = f"{name:<18} {'on' if r['numpy_avx512'] else 'off':<14} {','.join(r['openblas']):<10} {model:<24} {pile12:<16}"
        print(row + "".join(f" {'same bytes' if r['fixture_piles'][k] else 'OTHER':<14}" for k in piles))
    if args.torch:
        torch_table(args.torch_steps)
    return 0


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


if __name__ == "__main__":
    sys.exit(main())
