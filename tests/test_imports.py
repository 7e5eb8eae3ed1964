"""The package layering: noodlesim never imports learn (nor torch), and loads an estimator run by name."""

import ast
import pkgutil
import subprocess
import sys
import types
from pathlib import Path

import noodlesim
from noodlesim.estimator import DEFAULT_LOADER, load_weight_estimator, resolve_loader

import pytest

import learn  # noqa: F401  (torch and triton before any MuJoCo EGL context: loading them after one segfaults)

ROOT = Path(noodlesim.__file__).resolve().parent


def test_importing_every_noodlesim_module_loads_neither_learn_nor_torch():
    modules = ["noodlesim"] + sorted(m.name for m in pkgutil.walk_packages([str(ROOT)], "noodlesim."))
    assert {"noodlesim.cli", "noodlesim.bench", "noodlesim.policy", "noodlesim.episode.run"} <= set(modules)
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('learn', 'torch', 'triton')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


def test_no_noodlesim_source_imports_learn_even_lazily():
    offenders = []
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            line = getattr(node, "lineno", 0)  # every import statement has one
            offenders += [f"{path.relative_to(ROOT)}:{line}: {n}" for n in names if n.split(".")[0] == "learn"]
    assert offenders == []


def test_the_default_loader_is_learns_weight_model_loader():
    import learn.runs

    assert resolve_loader(DEFAULT_LOADER) is learn.runs.load_weight_model


def test_load_weight_estimator_calls_the_named_loader_with_the_run_directory(monkeypatch, tmp_path):
    fake = types.ModuleType("fake_estimators")
    calls = []

    class Loader:
        @staticmethod
        def load(run_dir):
            calls.append(run_dir)
            return "an estimator"

    fake.Loader = Loader  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "fake_estimators", fake)
    assert load_weight_estimator(tmp_path, loader="fake_estimators:Loader.load") == "an estimator"
    assert calls == [str(tmp_path)]


@pytest.mark.parametrize(
    "spec, message",
    [
        ("learn.runs", "must be 'module:attribute'"),
        (":load", "must be 'module:attribute'"),
        ("noodlesim.estimator:no_such_loader", "no attribute 'no_such_loader'"),
        ("noodlesim.estimator:DEFAULT_LOADER", "is not callable"),
    ],
)
def test_a_bad_loader_path_names_the_loader(spec, message):
    with pytest.raises(ValueError, match=f"loader: .*{message}"):
        resolve_loader(spec)
