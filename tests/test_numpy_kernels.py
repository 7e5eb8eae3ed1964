"""numpy's AVX-512 kernels and OpenBLAS's SkylakeX ones round differently from the ones every dataset was
made with: noodlesim keeps numpy off them, warns where numpy came first with them on, and its writers
refuse."""

import hashlib
import os
import subprocess
import sys

import noodlesim
from noodlesim.bench import BenchConfig, BenchError
from noodlesim.bench.run import prepare as prepare_bench
from noodlesim.bench.run import run_pile
from noodlesim.dataset.config import GenerationConfig
from noodlesim.dataset.generate import GenerationError, prepare, run_shard

import numpy as np
import pytest

# numpy's AVX-512 dispatch (on or off) and the OpenBLAS kernels it runs, printed by a child process
KERNELS = (
    "import numpy, threadpoolctl; from numpy._core._multiarray_umath import __cpu_features__ as f; "
    "print(bool(f.get('X86_V4')), *[i['architecture'] for i in threadpoolctl.threadpool_info() "
    "if i['internal_api'] == 'openblas'])"
)


def _python(code, **preset):
    unset = ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE", *noodlesim.TORCH_CPU_PINS)
    env = {k: v for k, v in os.environ.items() if k not in unset}
    res = subprocess.run([sys.executable, "-c", code], env={**env, **preset}, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return res


@pytest.mark.skipif(not noodlesim._X86, reason="the kernels are pinned on x86 machines only")
def test_importing_noodlesim_first_keeps_numpy_on_the_datasets_kernels_on_any_machine():
    res = _python(f"import noodlesim; {KERNELS}; print(noodlesim.numpy_kernel_problem())")
    assert res.stdout.split() == ["False", noodlesim.OPENBLAS_CORE, "None"]
    inherited = _python(f"import noodlesim, subprocess, sys; subprocess.run([sys.executable, '-c', {KERNELS!r}])")
    assert inherited.stdout.split() == ["False", noodlesim.OPENBLAS_CORE]  # workers inherit it


@pytest.mark.skipif(not noodlesim._X86, reason="the kernels are pinned on x86 machines only")
def test_kernels_the_environment_chose_are_pinned_all_the_same_and_the_replaced_one_is_named():
    code = f"import os, noodlesim; {KERNELS}; print(os.environ['NPY_DISABLE_CPU_FEATURES'])"
    res = _python(code, NPY_DISABLE_CPU_FEATURES="X86_V3", OPENBLAS_CORETYPE="Prescott")
    assert res.stdout.split() == [
        "False",
        noodlesim.OPENBLAS_CORE,
        "X86_V3",
        *noodlesim.NUMPY_DISABLED_CPU_FEATURES.split(),
    ]
    assert "RuntimeWarning: OPENBLAS_CORETYPE=Prescott replaced by Haswell" in res.stderr


@pytest.mark.skipif(not noodlesim._X86, reason="the kernels are pinned on x86 machines only")
def test_numpy_imported_first_with_other_kernels_is_named_in_a_warning():
    avx512, *blas = _python(KERNELS).stdout.split()
    res = _python("import numpy, noodlesim; print(noodlesim.numpy_kernel_problem())")
    if avx512 == "True" or set(blas) != {noodlesim.OPENBLAS_CORE}:  # the warning names them and the remedy
        assert "RuntimeWarning: this process runs" in res.stderr and "Import noodlesim before numpy" in res.stdout
        assert ("X86_V4" in res.stdout) == (avx512 == "True")
        assert all(f"OpenBLAS {arch} (numpy)" in res.stdout for arch in set(blas) - {noodlesim.OPENBLAS_CORE})
    else:  # a machine whose own kernels are the datasets' ones, whatever the order
        assert res.stdout.strip() == "None" and "RuntimeWarning" not in res.stderr


@pytest.mark.skipif(not noodlesim._X86, reason="the kernels are pinned on x86 machines only")
def test_the_openblas_census_names_numpy_s_copy_and_its_pinned_kernels():
    # this process imported noodlesim before numpy (the module's imports), so every copy runs Haswell
    kernels = noodlesim.openblas_kernels()
    assert ("Haswell", "numpy") in kernels and kernels == sorted(kernels)
    assert {arch for arch, _ in kernels} == {noodlesim.OPENBLAS_CORE}
    # numpy first, unpinned: the census reads what threadpoolctl reports, whatever the machine's kernels
    res = _python(f"import numpy, noodlesim; {KERNELS}; print(*noodlesim.openblas_kernels()[0])")
    raw, census = res.stdout.splitlines()
    assert census.split() == [raw.split()[1], "numpy"]


# torch: a few AdamW steps of a small ViT estimator, end to end; prints ATen's capability and a weights hash
TRAIN = (
    "import hashlib, torch; torch.set_num_threads(1); "
    "from learn.config import AutoencoderConfig, EstimatorConfig; "
    "from learn.models import Autoencoder, EndToEnd, Estimator; torch.manual_seed(0); "
    "m = EndToEnd(Autoencoder(AutoencoderConfig(hidden_dim=32, num_layers=1, num_heads=2, mlp_dim=64, "
    "dec_channels=16)), Estimator(EstimatorConfig(d_model=32, n_heads=2, ff_dim=64, n_layers=1, dropout=0.0))); "
    "opt = torch.optim.AdamW(m.parameters(), lr=1e-3); g = torch.Generator().manual_seed(1); "
    "r, d = torch.rand(16, 3, 50, 50, generator=g), torch.rand(16, 1, 50, 50, generator=g) * 2 - 1; "
    "a = torch.rand(16, 2, generator=g) * torch.tensor([50.0, 0.05]) + torch.tensor([30.0, 0.0025]); "
    "y = torch.rand(16, generator=g) * 80\n"
    "for _ in range(3):\n"
    "    mean, std = m(r, d, a); loss = (((mean - y) / std) ** 2 / 2 + torch.log(std)).mean()\n"
    "    opt.zero_grad(); loss.backward(); opt.step()\n"
    "print(torch.backends.cpu.get_cpu_capability(), "
    "hashlib.sha256(b''.join(p.detach().numpy().tobytes() for p in m.parameters())).hexdigest())"
)
AVX2 = noodlesim._X86 and noodlesim._cpu_has_avx2()


@pytest.mark.skipif(not AVX2, reason="torch's kernels are pinned on x86 machines with AVX2 only")
def test_importing_noodlesim_first_holds_torch_on_its_avx2_kernels_as_if_set_before_python_started():
    pytest.importorskip("torch")
    pinned = _python(f"import noodlesim\n{TRAIN}").stdout.split()
    assert pinned[0] == "AVX2"
    preset = _python(f"import torch\n{TRAIN}", **noodlesim.TORCH_CPU_PINS).stdout.split()
    assert preset == pinned  # the variables, set before Python starts, give the same weights
    late = _python(f"import torch, noodlesim\n{TRAIN}").stdout.split()
    assert late == pinned  # ATen, MKL and oneDNN read them at their first use, not when torch loads
    replaced = _python(f"import noodlesim\n{TRAIN}", ATEN_CPU_CAPABILITY="avx512")
    assert replaced.stdout.split() == pinned
    assert "RuntimeWarning: ATEN_CPU_CAPABILITY=avx512 replaced by avx2" in replaced.stderr


def test_torch_is_left_alone_on_a_cpu_without_avx2(monkeypatch):
    for name in (*noodlesim.TORCH_CPU_PINS, "OPENBLAS_CORETYPE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(noodlesim, "_cpu_has_avx2", lambda: False)
    noodlesim._pin_cpu_kernels()
    assert not any(name in os.environ for name in noodlesim.TORCH_CPU_PINS)  # ATen would run AVX2 code there


def test_a_worker_whose_numpy_runs_other_kernels_makes_no_shard(tmp_path, monkeypatch):
    monkeypatch.setattr(noodlesim, "numpy_kernel_problem", lambda: "numpy runs its X86_V4 kernels")
    cfg = GenerationConfig(samples=2, samples_per_pile=2, samples_per_shard=2)
    prepare(tmp_path / "ds", cfg, resume=False)
    with pytest.raises(GenerationError, match="shard 0 not made: numpy runs its X86_V4 kernels"):
        run_shard(str(tmp_path / "ds"), 0)
    assert not list((tmp_path / "ds" / "data").iterdir())


def test_a_benchmark_worker_whose_numpy_runs_other_kernels_runs_no_trial(tmp_path, monkeypatch):
    monkeypatch.setattr(noodlesim, "numpy_kernel_problem", lambda: "numpy runs its X86_V4 kernels")
    out = tmp_path / "bench"
    prepare_bench(out, BenchConfig(policy="random", targets_g=(10.0,), trials=1), resume=False)
    with pytest.raises(BenchError, match="pile 0 not run: numpy runs its X86_V4 kernels"):
        run_pile(out, 0)


# The state of `noodlesim pile --strips 12 --seed 3` (scene 0.3) on the kernels every dataset was made
# with; made on an AVX-512 machine with them pinned (session 25), where the same kernels settled the 20k
# pilot's pile 1 to the bytes of tests/fixtures/warp-c-labels. With OpenBLAS on its SkylakeX kernels
# there the state's sha256 began d28796839920 (another pile).
PILE_STATE_SHA256 = "81de8bfb8413f43ab071f761d33e801b66e779141057e748722fb7c48ece16dc"


@pytest.mark.skipif(not noodlesim._X86, reason="the kernels are pinned on x86 machines only")
def test_a_seeded_pile_settles_to_the_state_the_datasets_kernels_give(tmp_path):
    from noodlesim.cli import main

    from click.testing import CliRunner

    out = tmp_path / "pile.npz"
    res = CliRunner().invoke(main, ["pile", "--strips", "12", "--seed", "3", "--out", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    state = np.load(out)["state"]
    assert hashlib.sha256(state.tobytes()).hexdigest() == PILE_STATE_SHA256


@pytest.mark.skipif(not noodlesim._X86, reason="the kernels are pinned on x86 machines only")
def test_the_kernel_study_finds_the_stored_model_and_the_golden_pile_under_noodlesim_s_default(experiment, capsys):
    assert experiment("cpu_kernels").main([]) == 0
    rows = {line[:18].strip(): line for line in capsys.readouterr().out.splitlines()[2:]}
    assert list(rows) == ["native", "numpy pinned", "noodlesim default"]
    assert "ceaa6a14d7f8 stored" in rows["noodlesim default"] and "81de8bfb golden" in rows["noodlesim default"]


@pytest.mark.skipif(not AVX2, reason="torch's kernels are pinned on x86 machines with AVX2 only")
def test_the_kernel_study_s_torch_table_holds_noodlesim_s_default_on_avx2(experiment, capsys):
    pytest.importorskip("torch")
    assert experiment("cpu_kernels").main(["--torch", "--torch-steps", "1"]) == 0
    out = capsys.readouterr().out
    table = out[out.index("torch setting") :].splitlines()[1:]
    rows = {line[:18].strip(): line[18:].split() for line in table}
    assert list(rows) == ["native", "ATen pinned", "MKL, oneDNN pinned", "noodlesim default"]
    assert rows["noodlesim default"][:3] == ["AVX2", "AVX2", "AVX2"]  # ATen, MKL_CBWR, ONEDNN_MAX_CPU_ISA
    assert rows["ATen pinned"][0] == "AVX2"


# libraries that load numpy (torch, pandas, mujoco, ... all do) or are numpy
LOADS_NUMPY = {"numpy", "pandas", "pyarrow", "torch", "torchvision", "scipy", "sklearn", "cv2", "matplotlib", "mujoco"}


def _top_level_imports(path):
    import ast

    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Import):
            yield from (alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0]


def test_every_experiment_script_imports_noodlesim_before_numpy():
    # a script run as __main__ that loads numpy first runs its AVX-512 kernels: its replays fail and its
    # trainings differ on such a machine (dataset_report.py and estimator_study.py did, until session 26)
    from pathlib import Path

    late = []
    for script in sorted((Path(__file__).parents[1] / "experiments").glob("*.py")):
        names = list(_top_level_imports(script))
        first = next((k for k, name in enumerate(names) if name in LOADS_NUMPY), None)
        ours = next((k for k, name in enumerate(names) if name in ("noodlesim", "learn")), None)
        if first is not None and (ours is None or ours > first):
            late.append(f"{script.name}: {names[first]} before noodlesim")
    assert not late, late
