"""Shared fixtures. The default-size pile is settled once per test session (about a minute)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from noodlesim.config import PileConfig, SceneConfig
from noodlesim.pile import make_pile


@pytest.fixture(scope="session")
def default_pile():
    """The default configuration's pile, seed 0, settled for real."""
    return make_pile(SceneConfig(), PileConfig(seed=0), progress=False)


@pytest.fixture(scope="session")
def small_pile():
    """A 12-strip pile for tests that need a pile but not its size."""
    return make_pile(SceneConfig(strips=12), PileConfig(seed=3), progress=False)
