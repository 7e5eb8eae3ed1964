"""noodlesim.sysinfo and ``noodlesim info``: pins read from the checkout, problems named, a real render."""

import json
import tomllib
from pathlib import Path
from typing import Any

import noodlesim
from noodlesim import sysinfo
from noodlesim.cli import main

import pytest
from click.testing import CliRunner

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def test_requirements_parse_to_name_and_pin():
    assert sysinfo._parse_requirement("mujoco==4.0.1") == ("mujoco", "4.0.1")
    assert sysinfo._parse_requirement("Ray[default] == 2.61.0 ; python_version >= '3.11'") == ("ray", "2.61.0")
    assert sysinfo._parse_requirement("gymnasium") == ("gymnasium", None)


def test_the_pins_are_the_checkout_s_own():
    pins, source = sysinfo.pinned_requirements()
    assert source == "pyproject.toml"
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    for req in project["dependencies"]:
        name, pin = sysinfo._parse_requirement(req)
        assert pins[name] == {"pin": pin, "extras": []}, name  # a core dependency
    learn = [sysinfo._parse_requirement(r)[0] for r in project["optional-dependencies"]["learn"]]
    assert "torch" in learn and "learn" in pins["torch"]["extras"]
    assert "noodlesim" not in pins  # "noodlesim[learn]" in the test extra is not a package of its own


def _report(packages, render_ok=True):
    rendering = {"backend": "egl", "ok": render_ok, "seconds": 0.1, "depth_m": 0.46, "error": None}
    if not render_ok:
        rendering["error"] = "RuntimeError: cannot create an EGL context"
    return {"packages": packages, "rendering": rendering}


def _pkg(name, pin, installed, extras=()):
    return dict(name=name, pin=pin, extras=list(extras), installed=installed, matches=installed == pin)


def test_problems_name_the_package_its_pin_and_the_fix():
    rep = _report(
        [
            _pkg("mujoco", "4.0.1", "4.0.2"),
            _pkg("numpy", "2.4.6", None),
            _pkg("torch", "2.14.1", None, ["learn"]),  # an extra that is absent is not a problem
            _pkg("ray", "2.61.0", "2.60.0", ["ray"]),
            _pkg("tqdm", "4.70.1", "4.70.1"),
        ],
        render_ok=False,
    )
    problems = sysinfo.problems(rep)
    assert problems[0] == "mujoco 4.0.2 is installed, the pin is ==4.0.1"
    assert problems[1] == "numpy is not installed (pinned ==2.4.6): reinstall noodlesim"
    assert problems[2] == "ray 2.60.0 is installed, the pin is ==2.61.0 (extra ray)"
    assert problems[3].startswith("off-screen rendering failed with MUJOCO_GL=egl: RuntimeError: cannot create")
    assert "MUJOCO_GL=osmesa" in problems[3]
    assert len(problems) == 4
    assert sysinfo.problems(_report([_pkg("tqdm", "4.70.1", "4.70.1")])) == []
    other = {"numpy_disabled": "", "openblas": ["SkylakeX"], "problem": "this process runs the OpenBLAS SkylakeX ..."}
    assert sysinfo.problems({**_report([]), "cpu_kernels": other}) == [other["problem"]]


def test_the_render_check_sees_the_box_at_its_depth():
    r = sysinfo.render_check()
    assert r["ok"], r["error"]
    assert r["depth_m"] == pytest.approx(0.46, abs=1e-3)  # the box top, 0.46 m below the camera


def test_info_prints_the_report_and_exits_1_on_a_problem(monkeypatch):
    rep: dict[str, Any] = {
        "noodlesim": {"version": "0.3.0", "git": {"commit": "0123456789abcdef", "dirty": True}},
        "platform": {"python": "3.11.7", "system": "Linux", "cpus": 2, "usable_cpus": 1},
        "packages": [_pkg("mujoco", "4.0.1", "4.0.1"), _pkg("torch", "2.14.1", None, ["learn"])],
        "pins_from": "pyproject.toml",
        "rendering": {"backend": "egl", "ok": True, "seconds": 0.25, "depth_m": 0.46, "error": None},
        "viewer": {"display": None, "ok": False, "reason": "no display: DISPLAY and WAYLAND_DISPLAY are unset"},
    }
    monkeypatch.setattr(sysinfo, "report", lambda render=True, gpu=True: rep)
    res = CliRunner().invoke(main, ["info", "--no-gpu"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "noodlesim 0.3.0 (git 0123456789ab, with local changes)" in res.output
    assert "2 CPUs, 1 usable" in res.output
    assert "rendering: MUJOCO_GL=egl, off-screen RGB-D ok (0.25 s)" in res.output
    assert "core: mujoco 4.0.1" in res.output and "not installed: torch (learn)" in res.output
    assert "interactive viewer (noodlesim view, replay --viewer): not here: no display" in res.output
    assert res.output.rstrip().endswith("no problems found")
    rep["packages"][0] = _pkg("mujoco", "4.0.1", "4.0.2")
    res = CliRunner().invoke(main, ["info", "--json"], catch_exceptions=False)
    assert res.exit_code == 1
    assert json.loads(res.output)["problems"] == ["mujoco 4.0.2 is installed, the pin is ==4.0.1"]


def test_info_on_this_installation_reports_every_part():
    res = CliRunner().invoke(main, ["info", "--json", "--no-gpu"], catch_exceptions=False)
    rep = json.loads(res.output)
    assert set(rep) >= {"noodlesim", "platform", "packages", "pins_from", "rendering", "viewer", "problems"}
    assert rep["viewer"]["ok"] == (rep["viewer"]["reason"] is None)  # no display is no problem: not listed
    assert "accelerator" not in rep  # --no-gpu
    assert res.exit_code == (1 if rep["problems"] else 0)
    assert {p["name"] for p in rep["packages"]} >= {"mujoco", "numpy", "dm-control", "trimesh"}
    assert rep["cpu_kernels"]["problem"] is None  # noodlesim came first: the datasets' kernels
    assert (
        "CPU kernels: numpy without X86_V4 AVX512_ICL AVX512_SPR"
        in CliRunner().invoke(main, ["info", "--no-gpu"]).output
    )
    if noodlesim._X86 and noodlesim._cpu_has_avx2() and sysinfo.installed_version("torch"):
        assert rep["cpu_kernels"]["torch"] == "AVX2"  # held there, whatever this CPU's best
