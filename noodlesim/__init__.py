"""noodlesim: a MuJoCo testbed for picking a target weight of tangled, noodle-like strips from a bin.

Importing the package selects headless EGL rendering unless ``MUJOCO_GL`` is already set: MuJoCo reads
the variable once, when it is first imported, so this must run before ``import mujoco``. For the same
reason it pins numpy's CPU kernels, before numpy loads: off its AVX-512 ones (added to
``NPY_DISABLE_CPU_FEATURES``) and its OpenBLAS on the AVX2 ones (``OPENBLAS_CORETYPE=Haswell``, a
warning where another value was set; see :data:`NUMPY_DISABLED_CPU_FEATURES`), and warns where numpy
was imported first with other kernels. torch's are held on AVX2 the same way (:data:`TORCH_CPU_PINS`).
It also
registers the Gymnasium environments ``noodlesim/PickTargetWeight-v0`` (one grasp) and
``noodlesim/PickPortion-v0`` (a portion of several grasps) lazily: an environment's module is imported
only by ``gymnasium.make``.
"""

import os
import platform
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

#: numpy's AVX-512 kernels of sin, cos, exp and the like round differently from its AVX2 and baseline
#: ones, and OpenBLAS's AVX-512 (SkylakeX) matrix kernels sum in another order than its AVX2 (Haswell)
#: ones. The strips' rest shapes go through numpy into the compiled model, the pile's drop through
#: BLAS, and the chaotic settle and grasp dynamics grow a last-bit difference into another pile: on an
#: AVX-512 machine scene 0.3 compiled to another model hash, the same seed settled another pile, and
#: the 20k dataset's stored samples did not replay (session 25). Every dataset so far was made on AVX2
#: kernels, so noodlesim keeps numpy there on every x86 machine, whatever the environment said (a
#: machine may set OPENBLAS_CORETYPE for its own reasons: noodlesim's rows need these kernels). Child
#: processes inherit the setting; feature names numpy does not dispatch (another architecture) are
#: ignored with an ImportWarning.
NUMPY_DISABLED_CPU_FEATURES = "X86_V4 AVX512_ICL AVX512_SPR"
OPENBLAS_CORE = "Haswell"
#: torch's kernels too (the learn extra): ATen's vectorised ops, MKL's BLAS (its conditional numerical
#: reproducibility mode) and oneDNN's convolutions each take the AVX-512 path on an AVX-512 machine, and
#: each changes a training run's weights in the last bits. Held on their AVX2 paths, as on the machines
#: every study so far ran on, at no measured cost in speed. Set only where the CPU has AVX2: ATen would
#: run AVX2 code on a CPU without it.
TORCH_CPU_PINS = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
_X86 = platform.machine().lower() in ("x86_64", "amd64")


def _cpu_has_avx2() -> bool:
    """Whether /proc/cpuinfo lists AVX2 (True where it cannot be read: not Linux)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return "avx2" in line.split()
    except OSError:
        pass
    return True


def _pin(name: str, value: str, loaded: str) -> None:
    """Sets ``name`` to ``value``, warning where another value was set before the library ``loaded`` loaded."""
    before = os.environ.get(name, "")
    os.environ[name] = value
    if before and before.lower() != value.lower() and loaded not in sys.modules:
        import warnings

        warnings.warn(
            f"{name}={before} replaced by {value}: noodlesim's piles, grasps and trainings are made with "
            "these kernels (docs/results/2026-12-21-cpu-kernels.md)",
            RuntimeWarning,
            stacklevel=4,
        )


def _pin_cpu_kernels() -> None:
    disabled = os.environ.get("NPY_DISABLE_CPU_FEATURES", "").split()
    disabled += [name for name in NUMPY_DISABLED_CPU_FEATURES.split() if name not in disabled]
    os.environ["NPY_DISABLE_CPU_FEATURES"] = " ".join(disabled)
    if not _X86:
        return
    _pin("OPENBLAS_CORETYPE", OPENBLAS_CORE, "numpy")
    if _cpu_has_avx2():
        for name, value in TORCH_CPU_PINS.items():
            _pin(name, value, "torch")


_pin_cpu_kernels()


def openblas_kernels() -> list[tuple[str, str]]:
    """(kernels, library) of every OpenBLAS loaded in this process, sorted: ("Haswell", "numpy") for
    numpy's own. numpy's, scipy's and opencv's copies each read OPENBLAS_CORETYPE when they load. Import
    numpy first to include its copy."""
    from pathlib import Path

    import threadpoolctl

    return sorted(
        (str(i.get("architecture")), Path(i["filepath"]).parent.name.removesuffix(".libs"))
        for i in threadpoolctl.threadpool_info()
        if i["internal_api"] == "openblas"
    )


def numpy_kernel_problem() -> str | None:
    """Why this process's numpy may not reproduce datasets made elsewhere (its AVX-512 kernels or
    OpenBLAS kernels other than Haswell are on: numpy was imported before noodlesim), or None."""
    import numpy

    try:
        from numpy._core._multiarray_umath import __cpu_features__  # type: ignore[import-not-found]
    except ImportError:  # another numpy layout: nothing to check
        __cpu_features__ = {}
    on = [
        f"numpy {numpy.__version__}'s {name}"
        for name in NUMPY_DISABLED_CPU_FEATURES.split()
        if __cpu_features__.get(name)
    ]
    if _X86:
        on += [f"OpenBLAS {arch} ({lib})" for arch, lib in openblas_kernels() if arch != OPENBLAS_CORE]
    if not on:
        return None
    return (
        f"this process runs the {', '.join(on)} kernels, not the ones every "
        "noodlesim dataset was made with (they round differently on AVX-512 machines): piles and grasps may differ "
        "from those made elsewhere. Import noodlesim "
        f"before numpy, or set NPY_DISABLE_CPU_FEATURES='{NUMPY_DISABLED_CPU_FEATURES}' and "
        f"OPENBLAS_CORETYPE={OPENBLAS_CORE} before Python starts"
    )


if "numpy" in sys.modules and (_problem := numpy_kernel_problem()):
    import warnings

    warnings.warn(_problem, RuntimeWarning, stacklevel=2)

__version__ = "0.3.0"

ENV_ID = "noodlesim/PickTargetWeight-v0"
PORTION_ENV_ID = "noodlesim/PickPortion-v0"


def _register_env() -> None:
    import gymnasium

    entry_points = {
        ENV_ID: "noodlesim.envs.pick_target_weight:PickTargetWeightEnv",
        PORTION_ENV_ID: "noodlesim.envs.pick_portion:PickPortionEnv",
    }
    for env_id, entry_point in entry_points.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


_register_env()
