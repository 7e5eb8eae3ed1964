"""What this installation is and can do, for ``noodlesim info`` and for bug reports.

:func:`report` gathers, without building a pile:

- ``noodlesim``: its version, and the git commit of its checkout (with ``dirty`` when the work tree
  has changes) when it runs from one;
- ``platform``: Python, the OS, the CPU count, and the CPU cores this process may use;
- ``packages``: each pinned dependency of every extra, its pin (``==``) and the installed version
  (None when it is not installed; ``matches`` False when another version is), and ``pins_from``:
  the checkout's pyproject.toml or the installed metadata;
- ``rendering``: the OpenGL backend (``MUJOCO_GL``) and an off-screen RGB-D render of a tiny inline
  model (the path every dataset, env and benchmark uses), with its time or its error;
- ``viewer``: whether MuJoCo's interactive viewer can open a window here (``noodlesim view``, ``replay
  --viewer``, ``render_mode="human"``), and why not (:func:`noodlesim.viewer.display_problem`); headless
  machines are fine for everything else;
- ``accelerator``: torch's CUDA devices, when torch is installed (``.[learn]``);
- ``cpu_kernels``: the numpy kernel groups turned off, the OpenBLAS kernels loaded, torch's CPU
  capability (``.[learn]``), and why they would not reproduce the stored datasets
  (:func:`noodlesim.numpy_kernel_problem`), if they would not.

:func:`problems` lists what would stop the core (simulation, rendering, datasets) from working.
"""

from __future__ import annotations

import importlib.metadata as metadata
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import noodlesim

# A box on a floor under a camera: enough to exercise the off-screen context, RGB and depth.
TINY_MODEL = """
<mujoco>
  <worldbody>
    <geom type="plane" size="0.2 0.2 0.01"/>
    <geom type="box" size="0.02 0.02 0.02" pos="0 0 0.02" rgba="0.8 0.3 0.2 1"/>
    <camera name="top" pos="0 0 0.5"/>
  </worldbody>
</mujoco>
"""


def _parse_requirement(req: str) -> tuple[str, str | None]:
    """("name", pin or None) of a requirement string such as ``"mujoco==4.0.1"`` or ``"ray[default]"``."""
    spec = req.partition(";")[0].strip()
    name, pin = spec, None
    if "==" in spec:
        name, pin = (s.strip() for s in spec.split("==", 1))
    return name.split("[", 1)[0].strip().lower(), pin


def checkout_pyproject() -> Path | None:
    """The pyproject.toml of the checkout noodlesim runs from (an editable install), or None."""
    path = Path(noodlesim.__file__).resolve().parents[1] / "pyproject.toml"
    return path if path.is_file() else None


def pinned_requirements(dist: str = "noodlesim") -> tuple[dict[str, dict[str, Any]], str]:
    """({package: {"pin": version or None, "extras": [extra, ...]}}, source). ``[]`` extras: a core
    dependency. Read from the checkout's pyproject.toml when noodlesim runs from one (an editable
    install's metadata keeps the pins of the day it was installed), else from the installed
    distribution's metadata; ``({}, "none")`` when neither is there."""
    entries: list[tuple[str, str | None]] = []  # (requirement, extra or None)
    pyproject = checkout_pyproject()
    source = "none"
    if pyproject is not None:
        import tomllib

        project = tomllib.loads(pyproject.read_text()).get("project", {})
        if project.get("name") == dist:
            entries = [(r, None) for r in project.get("dependencies", [])]
            for extra, reqs in project.get("optional-dependencies", {}).items():
                entries += [(r, extra) for r in reqs]
            source = "pyproject.toml"
    if source == "none":
        try:
            for req in metadata.requires(dist) or []:
                marker = req.partition(";")[2]
                extra = marker.split("extra ==", 1)[1].strip().strip("'\"") if "extra ==" in marker else None
                entries.append((req, extra))
            source = "metadata"
        except metadata.PackageNotFoundError:
            return {}, "none"
    out: dict[str, dict[str, Any]] = {}
    for req, extra in entries:
        name, pin = _parse_requirement(req)
        if name == dist:
            continue  # an extra that pulls in another extra ("noodlesim[learn]")
        entry = out.setdefault(name, {"pin": pin, "extras": []})
        entry["pin"] = entry["pin"] or pin
        if extra is None:
            entry["core"] = True
        else:
            entry["extras"].append(extra)
    for entry in out.values():
        if entry.pop("core", False):
            entry["extras"] = []  # a core dependency, whatever extras name it too
    return out, source


def extra_name(extras: list[str]) -> str:
    """The extra to name for a package: its own extra rather than ``test`` (which pulls in every extra);
    ``core`` for a core dependency."""
    return ", ".join([e for e in extras if e != "test"] or extras) or "core"


def installed_version(name: str) -> str | None:
    """The installed version of distribution ``name``, or None if it is not installed."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def packages() -> tuple[list[dict[str, Any]], str]:
    """(every pinned dependency: name, pin, extras (empty: core), installed version, matches; where the
    pins were read, see :func:`pinned_requirements`). A local version label (``2.14.1+cu130``) matches
    its public version."""
    rows = []
    pins, source = pinned_requirements()
    for name, req in sorted(pins.items()):
        have = installed_version(name)
        rows.append(
            dict(
                name=name,
                pin=req["pin"],
                extras=req["extras"],
                installed=have,
                matches=have is not None and (req["pin"] is None or have.split("+", 1)[0] == req["pin"]),
            )
        )
    return rows, source


def git_commit(path: Path | None = None) -> dict[str, Any] | None:
    """{"commit", "dirty"} of the git checkout that holds ``path`` (noodlesim's own folder), or None
    when it is not in one (an installed wheel, even one in a virtual environment inside some git
    checkout) or git is missing."""
    if path is None:
        if checkout_pyproject() is None:
            return None
        path = Path(noodlesim.__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(path), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": bool(status.strip())}


def render_check(width_px: int = 64, height_px: int = 48) -> dict[str, Any]:
    """An off-screen RGB and depth render of :data:`TINY_MODEL`: {"backend", "ok", "seconds",
    "depth_m" (the centre pixel's depth, ~0.46 m: the box top 0.46 m below the camera), "error"}."""
    backend = os.environ.get("MUJOCO_GL", "")
    t0 = time.perf_counter()
    try:
        import mujoco

        model = mujoco.MjModel.from_xml_string(TINY_MODEL)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with mujoco.Renderer(model, height_px, width_px) as renderer:
            renderer.update_scene(data, camera="top")
            rgb = renderer.render()
            renderer.enable_depth_rendering()
            renderer.update_scene(data, camera="top")
            depth = renderer.render()
        centre = float(depth[height_px // 2, width_px // 2])
        ok = rgb.shape == (height_px, width_px, 3) and abs(centre - 0.46) < 0.01
        error = None if ok else f"unexpected image: rgb {rgb.shape}, centre depth {centre:.4f} m (expected 0.46)"
    except Exception as e:  # noqa: BLE001  (reported, never raised: this is the diagnosis)
        ok, centre, error = False, float("nan"), f"{type(e).__name__}: {' '.join(str(e).split())}"
    return {
        "backend": backend or "unset",
        "ok": ok,
        "seconds": time.perf_counter() - t0,
        "depth_m": centre,
        "error": error,
    }


def viewer_check() -> dict[str, Any]:
    """{"display": DISPLAY or WAYLAND_DISPLAY or None, "ok": bool, "reason": why not, or None}. It opens no
    window: a missing display (or mjpython on macOS) is what stops the viewer in practice."""
    from noodlesim.viewer import display_problem

    problem = display_problem()
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or None
    return {"display": display, "ok": problem is None, "reason": problem}


def accelerator() -> dict[str, Any]:
    """torch's view of CUDA: {"torch", "cuda", "devices": [name, ...]}; {"torch": None} without torch."""
    if installed_version("torch") is None:
        return {"torch": None, "cuda": False, "devices": []}
    try:
        import torch

        cuda = bool(torch.cuda.is_available())
        devices = [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())] if cuda else []
        return {"torch": torch.__version__, "cuda": cuda, "devices": devices}
    except Exception as e:  # noqa: BLE001
        return {"torch": installed_version("torch"), "cuda": False, "devices": [], "error": str(e)}


def cpu_kernels() -> dict[str, Any]:
    """{"numpy_disabled": NPY_DISABLE_CPU_FEATURES, "openblas": [kernels of each OpenBLAS loaded],
    "torch": ATen's CPU capability (None without torch), "problem"}."""
    problem = noodlesim.numpy_kernel_problem()  # imports numpy, so before the OpenBLAS census
    blas = [arch for arch, _ in noodlesim.openblas_kernels()]
    capability = None
    if installed_version("torch") is not None:
        try:
            import torch

            capability = str(torch.backends.cpu.get_cpu_capability())
        except Exception:  # noqa: BLE001 - a broken torch is the accelerator check's to report
            capability = None
    return {
        "numpy_disabled": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
        "openblas": blas,
        "torch": capability,
        "problem": problem,
    }


def report(render: bool = True, gpu: bool = True) -> dict[str, Any]:
    """Everything in the module docstring; ``render`` and ``gpu`` False skip those checks."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count() or 1
    out: dict[str, Any] = {
        "noodlesim": {"version": noodlesim.__version__, "git": git_commit()},
        "platform": {
            "python": sys.version.split()[0],
            "system": platform.platform(),
            "cpus": os.cpu_count(),
            "usable_cpus": usable,
        },
    }
    out["packages"], out["pins_from"] = packages()
    out["cpu_kernels"] = cpu_kernels()
    if render:
        out["rendering"] = render_check()
    out["viewer"] = viewer_check()
    if gpu:
        out["accelerator"] = accelerator()
    return out


def problems(rep: dict[str, Any]) -> list[str]:
    """What stops the core from working: a core dependency missing or at another version than its pin,
    a failed render. Extras that are absent are not problems (``installed`` None is reported)."""
    out = []
    for p in rep["packages"]:
        if p["extras"]:
            if p["installed"] is not None and not p["matches"]:
                out.append(
                    f"{p['name']} {p['installed']} is installed, the pin is =={p['pin']} (extra {extra_name(p['extras'])})"
                )
            continue
        if p["installed"] is None:
            out.append(f"{p['name']} is not installed (pinned =={p['pin']}): reinstall noodlesim")
        elif not p["matches"]:
            out.append(f"{p['name']} {p['installed']} is installed, the pin is =={p['pin']}")
    if problem := rep.get("cpu_kernels", {}).get("problem"):
        out.append(problem)
    r = rep.get("rendering")
    if r is not None and not r["ok"]:
        out.append(
            f"off-screen rendering failed with MUJOCO_GL={r['backend']}: {r['error']}. On a headless Debian machine "
            "install libegl1 libopengl0 libgl1-mesa-dri (install.sh does), or try MUJOCO_GL=osmesa with libosmesa6"
        )
    return out
