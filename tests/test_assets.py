"""Every scene.xml in assets/ compiles on its own and steps 1 s under random control, warning-free."""

from pathlib import Path

from noodlesim import assets
from noodlesim.pile import mujoco_warnings

import mujoco
import numpy as np
import pytest

SCENES = sorted(assets.ASSETS_DIR.glob("*/scene.xml"))


def test_scenes_found():
    names = {p.parent.name for p in SCENES}
    assert {"gripper6", "rubber_bands", "bin"} <= names


@pytest.mark.parametrize("scene_xml", SCENES, ids=lambda p: p.parent.name)
def test_scene_steps_one_second_without_warnings(scene_xml: Path):
    model = mujoco.MjModel.from_xml_path(str(scene_xml))
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    steps = int(round(1.0 / model.opt.timestep))
    for step in range(steps):
        if model.nu and step % 25 == 0:
            data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert data.time == pytest.approx(1.0, abs=model.opt.timestep)
    assert np.all(np.isfinite(data.qpos))
    assert mujoco_warnings(data) == {}


@pytest.mark.parametrize("name", ["gripper6/gripper6.xml", "rubber_bands/rubber_band.xml", "bin/bin.xml"])
def test_model_files_load_on_their_own(name):
    model = mujoco.MjModel.from_xml_path(str(assets.ASSETS_DIR / name))
    assert model.nbody > 1


def _gripper():
    model = mujoco.MjModel.from_xml_path(str(assets.ASSETS_DIR / "gripper6" / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    return model, data


def _run(model, data, seconds, ctrl):
    data.ctrl[:] = ctrl
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)


def test_gripper_stage_reads_tcp_and_width_is_in_mm():
    model, data = _gripper()
    _run(model, data, 1.5, [0.03, -0.02, 0.30, 50.0])
    mujoco.mj_forward(model, data)
    tcp = data.site("tcp").xpos
    np.testing.assert_allclose(tcp, [0.03, -0.02, 0.30], atol=1e-3)
    np.testing.assert_allclose(data.qpos[:3], tcp, atol=1e-9)
    assert data.sensor("width_mm").data[0] == pytest.approx(50.0, abs=0.5)
    # The six fingertips lie on a circle of the commanded diameter around the tcp axis (fingers are
    # 6 mm thick: the tips' sites sit on the inner faces).
    tips = np.array([data.site(f"fingertip_{k}").xpos for k in range(6)])
    radii = np.linalg.norm(tips[:, :2] - tcp[:2], axis=1)
    np.testing.assert_allclose(radii, 0.025, atol=5e-4)


@pytest.mark.parametrize("width_mm", [20.0, 30.0, 80.0])
def test_gripper_covers_paper_widths(width_mm):
    model, data = _gripper()
    _run(model, data, 1.0, [0.0, 0.0, 0.30, width_mm])
    assert data.sensor("width_mm").data[0] == pytest.approx(width_mm, abs=0.5)


def test_gripper_lifts_block_and_load_matches_payload():
    """The z-stage force and the wrist F/T both read the 40 g block's weight once it is lifted."""
    model, data = _gripper()
    _run(model, data, 1.0, [0, 0, 0.25, 80])
    empty_stage = data.sensor("stage_z_force").data[0]
    empty_wrist = data.sensor("wrist_force").data[2]
    _run(model, data, 1.0, [0, 0, 0.005, 80])
    _run(model, data, 1.0, [0, 0, 0.005, 20])
    _run(model, data, 2.0, [0, 0, 0.15, 20])
    assert data.body("block").xpos[2] > 0.12
    g = -model.opt.gravity[2]
    payload_kg = 0.04
    assert (data.sensor("stage_z_force").data[0] - empty_stage) / g == pytest.approx(payload_kg, abs=1e-3)
    assert (data.sensor("wrist_force").data[2] - empty_wrist) / g == pytest.approx(payload_kg, abs=1e-3)
