"""Shared fixtures. The default pile is settled once per test process (one to two minutes)."""

import contextlib
import importlib.util
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from noodlesim import snapshot
from noodlesim.config import DEFAULT_SCENE, PileConfig, SceneConfig, scene_preset
from noodlesim.pile import make_pile

import numpy as np
import pytest


@pytest.fixture(scope="session")
def default_pile():
    """The default scene's pile (scene 0.3: 150 curled strips, poured in batches), seed 0, settled for real."""
    return make_pile(scene_preset(DEFAULT_SCENE), PileConfig(seed=0), progress=False)


@pytest.fixture(scope="session")
def small_pile():
    """A 12-strip pile for tests that need a pile but not its size."""
    return make_pile(SceneConfig(strips=12), PileConfig(seed=3), progress=False)


@pytest.fixture(scope="session")
def sparse_pile_empty_spot():
    """(snapshot, x_m, y_m): a 3-strip pile and the grid point of the bin farthest from every strip
    vertex (checked > 30 mm away, so a 30 mm grasp there touches nothing)."""
    pile = make_pile(SceneConfig(strips=3), PileConfig(seed=0), progress=False)
    pos = pile.scene.vertex_positions(pile.data)
    grid = [(x, y) for x in np.linspace(-0.05, 0.05, 11) for y in np.linspace(-0.03, 0.03, 7)]
    x, y = max(grid, key=lambda p: np.hypot(pos[..., 0] - p[0], pos[..., 1] - p[1]).min())
    assert np.hypot(pos[..., 0] - x, pos[..., 1] - y).min() > 0.03  # really empty under the fingers
    return snapshot.capture(pile.scene, pile.data, pile.pile_config), float(x), float(y)


def load_experiment(name: str):
    """``experiments/<name>.py`` as a module (the scripts are not a package)."""
    path = Path(__file__).resolve().parents[1] / "experiments" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def experiment():
    """``experiment("shed_study")``: an experiments/ script as a module."""
    return load_experiment


class FakeHandle:
    """What ``mujoco.viewer.launch_passive`` returns, as far as ViewerRecorder uses it; it "closes" (as a
    user closing the window) after ``running_for`` calls of is_running."""

    def __init__(self, model, data, running_for: int | None = None):
        self.model, self.data, self.running_for = model, data, running_for
        self.syncs, self.closed = 0, False
        self.texts: list[tuple] = []
        self.seen_qpos: list[np.ndarray] = []

    def is_running(self) -> bool:
        if self.running_for is not None:
            self.running_for -= 1
            if self.running_for < 0:
                return False
        return not self.closed

    def lock(self):
        return contextlib.nullcontext()

    def set_texts(self, texts):
        self.texts.append(texts)

    def sync(self):
        self.syncs += 1
        self.seen_qpos.append(self.data.qpos.copy())

    def close(self):
        self.closed = True


class FakeLauncher:
    def __init__(self, running_for: int | None = None):
        self.handles: list[FakeHandle] = []
        self.launched: list[tuple] = []
        self.running_for = running_for

    def __call__(self, model, data, **kwargs):
        assert kwargs == {"show_left_ui": False, "show_right_ui": False}
        self.handles.append(FakeHandle(model, data, self.running_for))
        return self.handles[-1]

    def managed(self, model, data):
        """Stands in for ``mujoco.viewer.launch`` (which blocks until the window closes)."""
        self.launched.append((model, data))


@pytest.fixture
def fake_viewer(monkeypatch):
    """A display (DISPLAY set, Linux) whose MuJoCo viewers are fakes: ``launch_passive`` returns
    :class:`FakeHandle` objects (in ``.handles``), ``launch`` records its (model, data) in ``.launched``."""
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr("sys.platform", "linux")
    launcher = FakeLauncher()
    monkeypatch.setattr("mujoco.viewer.launch_passive", launcher)
    monkeypatch.setattr("mujoco.viewer.launch", launcher.managed)
    return launcher
