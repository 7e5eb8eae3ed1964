"""noodlesim.viewer: the interactive viewer's display checks, and a passive viewer that watches an episode
without changing it. MuJoCo's launchers are replaced by fakes that record what they are given, and one
test opens the real viewer on a virtual display (xvfb-run, which .ci/run installs)."""

import shutil
import subprocess
import sys

import noodlesim.envs  # noqa: F401  (registers the environments)
from noodlesim.config import SceneConfig
from noodlesim.envs.pick_target_weight import PickTargetWeightEnv
from noodlesim.viewer import ViewerError, ViewerRecorder, display_problem

import gymnasium
import mujoco
import numpy as np
import pytest
from conftest import FakeLauncher

BALL = "<mujoco><worldbody><body pos='0 0 1'><freejoint/><geom size='.1' mass='1'/></body></worldbody></mujoco>"


class Scene:  # what an Episode hands its recorder: something with .model
    def __init__(self, model):
        self.model = model


def test_no_display_is_named_with_the_headless_alternative():
    problem = display_problem(environ={}, platform="linux")
    assert problem is not None and "DISPLAY" in problem and "--video" in problem
    assert display_problem(environ={"DISPLAY": ":0"}, platform="linux") is None
    assert display_problem(environ={"WAYLAND_DISPLAY": "wayland-0"}, platform="linux") is None
    # macOS: the passive viewer needs mjpython, the managed one does not
    assert "mjpython" in str(display_problem(environ={}, platform="darwin", passive=True))
    assert display_problem(environ={}, platform="darwin", passive=False) is None


def test_bad_recorder_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="speed: must be a number > 0"):
        ViewerRecorder(speed=0)
    with pytest.raises(ValueError, match="speed"):
        ViewerRecorder(speed=float("nan"))
    with pytest.raises(ValueError, match="every: must be an integer >= 1"):
        ViewerRecorder(every=0)


def test_the_viewer_watches_copies_and_cannot_change_the_simulation():
    model = mujoco.MjModel.from_xml_string(BALL)
    data = mujoco.MjData(model)
    launch = FakeLauncher()
    rec = ViewerRecorder(speed=100.0, every=2, title="ball", launch=launch)
    scene = Scene(model)
    for _ in range(10):
        mujoco.mj_step(model, data)
        rec("fall", scene, data)
    (handle,) = launch.handles
    assert handle.model is not model and handle.data is not data  # the viewer's own copies
    assert rec.syncs == handle.syncs == 5
    np.testing.assert_array_equal(handle.seen_qpos[-1], data.qpos)  # it shows the episode's state
    assert handle.texts[-1][2:] == ("ball  fall", f"t = {data.time:.3f} s")
    # what the viewer's panels or mouse do to its copies never reaches the episode
    handle.model.opt.timestep = 0.5
    handle.data.xfrc_applied[:] = 7.0
    assert model.opt.timestep != 0.5 and not data.xfrc_applied.any()
    free = mujoco.MjData(model)
    for _ in range(10):
        mujoco.mj_step(model, free)
    np.testing.assert_array_equal(free.qpos, data.qpos)  # watched or not: the same trajectory
    rec.close()
    assert handle.closed


def test_a_window_closed_by_the_user_stops_the_updates_and_a_new_model_opens_a_new_one():
    model = mujoco.MjModel.from_xml_string(BALL)
    data = mujoco.MjData(model)
    launch = FakeLauncher(running_for=3)
    rec = ViewerRecorder(speed=100.0, every=1, launch=launch)
    for _ in range(6):
        mujoco.mj_step(model, data)
        rec("fall", Scene(model), data)
    assert rec.closed_by_user and rec.syncs == 3
    rec.hold()  # returns at once: nothing to wait for
    other = mujoco.MjModel.from_xml_string(BALL)  # local fidelity compiles a model of its own
    launch2 = FakeLauncher()
    rec2 = ViewerRecorder(speed=100.0, every=1, launch=launch2)
    rec2("a", Scene(model), data)
    rec2("b", Scene(other), mujoco.MjData(other))
    assert len(launch2.handles) == 2 and launch2.handles[0].closed and not launch2.handles[1].closed


def test_human_render_mode_needs_a_display_and_plays_the_grasp_unchanged(monkeypatch, fake_viewer):
    with pytest.raises(ValueError, match="render_mode: one of"):
        PickTargetWeightEnv(render_mode="movie")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ViewerError, match="no display"):
        gymnasium.make("noodlesim/PickTargetWeight-v0", render_mode="human")
    monkeypatch.setenv("DISPLAY", ":99")
    action = np.array([0.0, 0.0, 70.0, 0.02], dtype=np.float32)
    infos = []
    for mode in ("human", None):
        env = gymnasium.make(
            "noodlesim/PickTargetWeight-v0", scene_config=SceneConfig(strips=6), pile_seeds=1, render_mode=mode
        ).unwrapped
        env.reset(seed=0, options={"target_g": 10.0, "pile_seed": 0})
        infos.append(env.step(action)[4])
        assert (env.render() is None) == (mode == "human")
        env.close()
    (handle,) = fake_viewer.handles
    assert handle.syncs > 10 and handle.closed
    assert infos[0]["lifted_mass_g"] > 0 and infos[0] == infos[1]  # a strip lifted; watching changed nothing


REAL_VIEWER = """
import noodlesim, gymnasium, mujoco, numpy as np
from noodlesim.config import SceneConfig
from noodlesim.viewer import ViewerRecorder
model = mujoco.MjModel.from_xml_string({ball!r})
data = mujoco.MjData(model)
class Scene: pass
scene = Scene(); scene.model = model
rec = ViewerRecorder(speed=50.0, every=5)
for _ in range(200):
    mujoco.mj_step(model, data)
    rec("fall", scene, data)
handle = rec._handle
assert handle.is_running() and rec.syncs == 40 and not rec.closed_by_user
rec.close()
assert handle._sim() is None, "the viewer's thread still holds its window"
env = gymnasium.make("noodlesim/PickTargetWeight-v0", scene_config=SceneConfig(strips=6), pile_seeds=1,
                     render_mode="human").unwrapped
env.reset(seed=0, options={{"target_g": 10.0, "pile_seed": 0}})
info = env.step(np.array([0.0, 0.0, 70.0, 0.02], dtype=np.float32))[4]
print("lifted", info["lifted_mass_g"], "syncs", env._viewer.syncs)
env.close()
"""


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="needs xvfb-run (a virtual display); .ci/run installs it")
def test_the_real_viewer_opens_follows_and_releases_its_window_on_a_virtual_display():
    code = REAL_VIEWER.format(ball=BALL)
    out = subprocess.run(
        ["xvfb-run", "-a", "-s", "-screen 0 1024x768x24", sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stdout + out.stderr  # a crash in GLFW's teardown exits with -11 / 139
    assert "lifted 2.76" in out.stdout and "syncs" in out.stdout
