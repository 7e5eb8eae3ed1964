"""Shared fixtures. The default pile is settled once per test process (one to two minutes)."""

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
