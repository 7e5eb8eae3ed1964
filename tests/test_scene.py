from noodlesim.config import SCENE_PRESETS, SceneConfig, StripConfig
from noodlesim.scene import build_scene, compiled_strip_positions, new_data, strip_mjcf

import mujoco
import numpy as np
import pytest


@pytest.mark.parametrize("section", ["box", "circle"])
def test_composed_scene_compiles_with_strips_gripper_and_cameras(section):
    cfg = SceneConfig(strips=6, strip=StripConfig(section=section, segments=8))
    scene = build_scene(cfg)
    m = scene.model
    assert m.nflex == 6
    assert scene.strip_vertex_body_ids.shape == (6, 9)
    np.testing.assert_allclose(scene.strip_mass_kg, cfg.strip.mass_kg, rtol=1e-6)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE
    assert m.vis.quality.offsamples == 0
    for name in ("top", "side"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name) >= 0
    assert m.actuator("gripper/width").id >= 0
    expected_condim = 3 if section == "box" else 6
    assert set(m.flex_condim) == {expected_condim}


def test_compiled_pose_has_no_overlapping_strips():
    cfg = SceneConfig(strips=40)
    scene = build_scene(cfg)
    data = new_data(scene)
    # Strips in the compiled pose touch neither each other nor anything but (at most) the floor.
    centres = compiled_strip_positions(cfg)
    same_layer = np.isclose(centres[:, None, 2], centres[None, :, 2]) & ~np.eye(len(centres), dtype=bool)
    lateral = np.abs(centres[:, None, 1] - centres[None, :, 1])
    assert lateral[same_layer].min() > cfg.strip.width_m
    vertical = np.abs(centres[:, None, 2] - centres[None, :, 2])
    assert vertical[~same_layer & ~np.eye(len(centres), dtype=bool)].min() > cfg.strip.thickness_m
    for i in range(data.ncon):
        c = data.contact[i]
        assert c.dist >= -1e-4


def test_model_hash_is_deterministic_and_config_sensitive():
    a = build_scene(SceneConfig(strips=3)).model_hash
    assert a == build_scene(SceneConfig(strips=3)).model_hash
    assert a != build_scene(SceneConfig(strips=4)).model_hash


def test_strip_mjcf_rewrites_resolution_and_section():
    xml = strip_mjcf(StripConfig(segments=5, section="circle"), 0.01, (1, 0, 0, 1))
    assert 'count="6 1 1"' in xml and 'section="circle"' in xml and "sectionsize" not in xml
    assert "<option" not in xml


def test_bin_sized_from_config():
    cfg = SceneConfig(strips=0)
    m = build_scene(cfg).model
    floor = m.geom("bin_floor")
    assert floor.size[0] == pytest.approx(cfg.bin.inner_length_m / 2 + cfg.bin.wall_thickness_m)
    assert floor.pos[2] + floor.size[2] == pytest.approx(0.0)
    wall = m.geom("bin_wall_px")
    assert wall.pos[0] - wall.size[0] == pytest.approx(cfg.bin.inner_length_m / 2)
    assert wall.pos[2] + wall.size[2] == pytest.approx(cfg.bin.wall_height_m)


@pytest.mark.parametrize("preset", [*sorted(SCENE_PRESETS), "0.3 with strips that differ"])
def test_every_scene_preset_compiles_and_steps_without_warnings(preset):
    """Each preset as a 10-strip pile: compiles, drops and steps 0.2 s with no MuJoCo warning; and 0.3
    with the widest material spreads the config allows."""
    import dataclasses

    from noodlesim.config import PileConfig
    from noodlesim.pile import initial_state, mujoco_warnings

    import mujoco

    if preset == "0.3 with strips that differ":
        base = SCENE_PRESETS["0.3"]
        strip = dataclasses.replace(base.strip, mass_spread=0.5, friction_spread=0.9, young_spread=0.9, material_seed=1)
        config = dataclasses.replace(base, strips=10, strip=strip)
    else:
        config = dataclasses.replace(SCENE_PRESETS[preset], strips=10)
    scene = build_scene(config)
    data = mujoco.MjData(scene.model)
    plan = initial_state(config, PileConfig(seed=0))
    scene.set_vertex_positions(data, plan.positions)
    if config.strip.curl_radius_m is not None:
        scene.set_strip_twist(data, np.arange(10), plan.twist_rad)
    for _ in range(50):
        mujoco.mj_step(scene.model, data)
    assert mujoco_warnings(data) == {} and np.all(np.isfinite(data.qpos))


def test_strip_mjcf_takes_every_rewritten_value_from_the_config_not_the_asset():
    """rubber_band.xml shows the default scene's strip (edge time constant 8 ms); a config that leaves
    the edge time constant unset (scene 0.2) gets MuJoCo's default, not the asset's value."""
    import xml.etree.ElementTree as ET

    unset = ET.fromstring(strip_mjcf(StripConfig(edge_solref_timeconst_s=None), 0.008, (1, 0, 0, 1)))
    edge = unset.find("./worldbody/flexcomp/edge")
    assert edge is not None and "solref" not in edge.attrib
    stiff = ET.fromstring(strip_mjcf(StripConfig(edge_solref_timeconst_s=0.01), 0.008, (1, 0, 0, 1)))
    edge = stiff.find("./worldbody/flexcomp/edge")
    assert edge is not None and edge.get("solref") == "0.01 1"


def test_an_empty_bin_compiles_for_every_preset():
    import dataclasses

    from noodlesim.config import SCENE_PRESETS, scene_preset

    for name in SCENE_PRESETS:  # curled presets size their drop layers from the strips' arcs: none here
        assert build_scene(dataclasses.replace(scene_preset(name), strips=0)).model.nflex == 0, name


def test_without_a_config_the_default_scene_is_built_not_scene_0_2(monkeypatch):
    """build_scene() and make_pile() default to DEFAULT_SCENE (the CLI's), not SceneConfig() (0.2's strip)."""
    from noodlesim import pile as pile_module
    from noodlesim.config import DEFAULT_SCENE, PileConfig, scene_preset

    default = scene_preset(DEFAULT_SCENE)
    assert default != SceneConfig()  # the dataclass's own defaults stay scene 0.2's values
    assert build_scene().config == default
    built = []

    def pour(scene, data, pile, plan, progress):  # stands in for dropping and settling 150 strips
        built.append(scene.config)
        return pile_module.SettleReport(True, 0.0, 0.0, 0, 0.0, 0.0, 0.0, 0.0, {}, 0.0)

    monkeypatch.setattr(pile_module, "_pour", pour)
    assert pile_module.make_pile(pile=PileConfig(seed=0), progress=False).scene.config == default
    assert built == [default]
    small = SceneConfig(strips=0)
    assert pile_module.make_pile(small, progress=False).scene.config == small  # a given config is kept


def test_the_friction_cone_and_impratio_reach_the_compiled_model():
    from noodlesim.config import PhysicsConfig

    default = build_scene(SceneConfig(strips=2))
    assert default.model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and default.model.opt.impratio == 1.0
    held = build_scene(SceneConfig(strips=2, physics=PhysicsConfig(cone="elliptic", impratio=10.0)))
    assert held.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and held.model.opt.impratio == 10.0
    assert held.model_hash != default.model_hash


def test_every_solver_and_cone_choice_has_its_mujoco_enum():
    from typing import get_args

    from noodlesim.config import FrictionCone, Solver
    from noodlesim.scene import CONES, SOLVERS

    assert set(CONES) == set(get_args(FrictionCone)) and set(SOLVERS) == set(get_args(Solver))
    assert len(set(CONES.values())) == len(CONES) and len(set(SOLVERS.values())) == len(SOLVERS)


def test_elliptic_cones_with_impratio_hold_a_box_that_pyramidal_cones_let_creep():
    """A 10 g box at rest on a 15 degree slope of friction 1 (well inside the cone) still slips: MuJoCo's
    friction has no exact stick state. The scene's options (``_set_options``) decide how fast."""
    from noodlesim.config import PhysicsConfig
    from noodlesim.scene import _set_options

    xml = """<mujoco><worldbody>
      <geom type="plane" size="1 1 .1" euler="0 15 0" friction="1"/>
      <body pos="0 0 .0051" euler="0 15 0"><freejoint/><geom type="box" size=".02 .02 .005" mass=".01"/></body>
    </worldbody></mujoco>"""

    def slip_mm_s(physics: PhysicsConfig) -> float:
        spec = mujoco.MjSpec.from_string(xml)
        _set_options(spec, SceneConfig(physics=physics))
        m = spec.compile()
        d = mujoco.MjData(m)
        mujoco.mj_step(m, d, 250)  # 1 s: the contact has formed
        start = d.qpos[:3].copy()
        mujoco.mj_step(m, d, 500)
        return 1e3 * float(np.linalg.norm(d.qpos[:3] - start)) / (500 * m.opt.timestep)

    pyramidal = slip_mm_s(PhysicsConfig())
    elliptic10 = slip_mm_s(PhysicsConfig(cone="elliptic", impratio=10.0))
    assert pyramidal > 0.5  # about 1.2 mm/s, the rate of a scene 0.3 pile's creep
    assert elliptic10 < pyramidal / 10
