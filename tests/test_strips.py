"""Strip physics: rest curl, draping against the elastica, curled piles, and the 0.2 scene kept exact."""

import dataclasses
import math
from pathlib import Path

from noodlesim.config import ConfigError, PileConfig, SceneConfig, StripConfig, scene_preset
from noodlesim.pile import initial_state, make_pile
from noodlesim.scene import build_scene, new_data, rigid_twist_rad, strip_rest_shape

import mujoco
import numpy as np
import pytest
from conftest import load_experiment

_theory = load_experiment("strip_theory")  # the elastica and the one-strip models
heavy_elastica_droop, _strip_model = _theory.heavy_elastica_droop, _theory.strip_model
_rest = _theory.rest  # steps a model; raises on a MuJoCo warning or a strip not at rest


def test_elastica_matches_the_small_deflection_formula():
    # w L^4 / (8 EI) = L^4 / (8 lb^3) when the droop is small
    assert heavy_elastica_droop(0.05, 0.2) == pytest.approx(0.05**4 / (8 * 0.2**3), rel=0.01)


def test_curled_strip_at_rest_on_the_floor_keeps_its_curl():
    """Rest curl, not gravity, is under test: a strip stiff enough that its own weight barely bends it
    (bending length 0.13 m against a half-length of 0.05 m), 11 segments so the middle edge lies flat."""
    radius = 0.04
    strip = StripConfig(segments=11, young_pa=3e7, curl_radius_m=radius)
    model = _strip_model(strip, radius, pin_first_edge=False, floor=True)
    z = _rest(model, 2.0).flexvert_xpos[:, 2]
    rise = 0.5 * (z[0] + z[-1]) - z.min()
    expected = radius * (1.0 - math.cos(strip.length_m / (2.0 * radius)))
    assert rise == pytest.approx(expected, rel=0.2), (rise, expected)
    # the same strip with no rest curl lies flat
    flat = _strip_model(dataclasses.replace(strip, curl_radius_m=None), None, pin_first_edge=False, floor=True)
    z = _rest(flat, 2.0).flexvert_xpos[:, 2]
    assert np.ptp(z) < 1e-3


@pytest.mark.parametrize("preset", ["0.3", "drape", "thin-band"])
def test_clamped_strip_droops_like_the_elastica(preset):
    """The scene's own strip (segments, modulus, mass) clamped at its first edge: the free part, a
    strip length less one segment, droops within 20% of the heavy elastica with the same bending length."""
    droop, expected = _theory.clamped_droop(scene_preset(preset).strip)  # straight: any rest curl left out
    assert droop == pytest.approx(expected, rel=0.2), (droop, expected)


def test_the_0_2_strip_droops_more_than_the_elastica_an_error_that_shrinks_with_more_segments():
    # small deflection: the 6-segment rod is softer than E I says; 12 segments halve the error
    strip = scene_preset("0.2").strip
    six, six_expected = _theory.clamped_droop(strip)
    twelve, twelve_expected = _theory.clamped_droop(
        dataclasses.replace(strip, segments=12, edge_solref_timeconst_s=0.008)
    )
    assert 1.3 < six / six_expected < 1.6 and 1.1 < twelve / twelve_expected < 1.3


def test_stiffer_edge_constraints_keep_a_hanging_strip_near_its_length():
    # MuJoCo's default time constant (0.02 s) lets the strip stretch under its own weight; scene 0.3's
    # 2 time steps (0.008 s) keep it near 1%; more segments, more compliant edges in series
    strip = scene_preset("0.3").strip
    assert strip.edge_solref_timeconst_s == 0.008
    assert _theory.hanging_stretch(strip) < 0.015
    assert 0.03 < _theory.hanging_stretch(dataclasses.replace(strip, edge_solref_timeconst_s=None)) < 0.05
    assert _theory.hanging_stretch(dataclasses.replace(strip, segments=12)) > 0.03


def test_a_rigidly_moved_curled_strip_is_at_rest_only_with_its_twist():
    """Vertex qpos alone leaves a curled rod's material frame behind; rigid_twist_rad carries it along."""
    config = SceneConfig(strips=1, with_gripper=False, strip=StripConfig(young_pa=4.8e5, curl_radius_m=0.04))
    scene = build_scene(config)
    scene.model.opt.gravity[:] = 0.0
    rest = strip_rest_shape(config.strip, 0.04)
    c, s = math.cos(2.5), math.sin(2.5)
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])  # flipped, then yawed
    moved = ((rest - rest.mean(axis=0)) @ rotation.T + [0, 0, 0.05])[None]

    def drift(twist: float) -> float:
        data = new_data(scene)
        scene.set_strip_positions(data, np.array([0]), moved)
        scene.set_strip_twist(data, np.array([0]), np.array([twist]))
        mujoco.mj_forward(scene.model, data)
        for _ in range(100):
            mujoco.mj_step(scene.model, data)
        return float(np.abs(scene.vertex_positions(data) - moved).max())

    assert drift(rigid_twist_rad(rest[1] - rest[0], rotation)) < 1e-6
    assert drift(0.0) > 1e-3  # guards the line above: without the twist the strip moves


def test_curl_config_errors_name_the_field_and_radii_are_per_config():
    with pytest.raises(ConfigError, match=r"strip.curl_radius_m: must be a number in \[0.0212"):
        StripConfig(curl_radius_m=0.01)
    with pytest.raises(ConfigError, match="strip.curl_spread"):
        StripConfig(curl_radius_m=0.04, curl_spread=1.5)
    with pytest.raises(ConfigError, match="needs strip.section box"):
        StripConfig(section="circle", curl_radius_m=0.04)
    strip = StripConfig(curl_radius_m=0.04, curl_spread=0.3)
    radii = strip.curl_radii_m(50)
    assert radii == strip.curl_radii_m(50) and radii != dataclasses.replace(strip, curl_seed=1).curl_radii_m(50)
    assert radii is not None  # a curled strip has radii
    assert min(radii) >= 0.04 * 0.7 and max(radii) <= 0.04 * 1.3 and np.std(radii) > 0.004
    assert StripConfig().curl_radii_m(5) is None


def test_curled_drop_poses_are_seeded_inextensible_and_apart():
    config = scene_preset("drape-curl")
    a, b = initial_state(config, PileConfig(seed=5)), initial_state(config, PileConfig(seed=5))
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.twist_rad, b.twist_rad)
    seg = np.linalg.norm(np.diff(a.positions, axis=1), axis=2)
    np.testing.assert_allclose(seg, config.strip.length_m / config.strip.segments, rtol=1e-9)
    # no two strips' centre lines closer than a strip thickness (flat strips do not overlap in 3-D)
    p = a.positions
    pts = (p[:, :-1, None] + (p[:, 1:] - p[:, :-1])[:, :, None] * np.linspace(0, 1, 6)[None, None, :, None]).reshape(
        len(p), -1, 3
    )
    for i in range(0, len(p), 7):
        others = np.delete(pts, i, axis=0).reshape(-1, 3)
        assert np.min(np.linalg.norm(others[:, None] - pts[i][None], axis=2)) > config.strip.thickness_m


V02_HASH = "e53b58825807e6acec4cb561cb05654d5f9e7b1b4c53f43ad97e6eba8c70b8d1"  # scene 0.2 at e7e9af4


def test_the_0_2_preset_compiles_to_its_old_model_hash():
    assert build_scene(scene_preset("0.2")).model_hash == V02_HASH


@pytest.mark.parametrize("sample", [0, 2])
def test_a_stored_0_2_sample_replays_exactly(sample, tmp_path):
    import shutil

    from noodlesim.cli import main

    from click.testing import CliRunner

    data = tmp_path / "dataset-v02"
    shutil.copytree(Path(__file__).parent / "fixtures" / "dataset-v02", data)
    res = CliRunner().invoke(main, ["replay", str(data), "--sample", str(sample)])
    assert res.exit_code == 0, res.output
    assert "reproduced exactly" in res.output
    assert "noodlesim differs: dataset 0.2.0" in res.output  # made by the old version, replayed by this one
    assert "lifted_label clear" in res.output  # ...under the body-mass rule it was made with
    assert not [line for line in res.output.splitlines() if line.rstrip().endswith("differs")]  # no column differs
    if sample == 2:  # the one grasp of the fixture that lifts a strip
        assert (
            "n_clear              stored                        1  replayed                        1  same"
            in res.output
        )


def test_a_stored_sample_of_the_20k_dataset_s_commit_replays_exactly(tmp_path):
    """The fixture was made by the commit the 20,000-sample dataset is generated from (d73b645, scene 0.3,
    carried label, covering actions fitted on its pilot): its pile is that dataset's pile 0 byte for
    byte, and its sample 0 that dataset's sample 0. Later code must validate it and replay it exactly,
    the covering action re-drawn from the stored fit included."""
    import shutil

    from noodlesim.cli import main

    from click.testing import CliRunner

    data = tmp_path / "dataset-v03c"
    shutil.copytree(Path(__file__).parent / "fixtures" / "dataset-v03c-d73b645", data)
    res = CliRunner().invoke(main, ["validate", str(data)])
    assert res.exit_code == 0 and res.output.startswith("OK: 3 samples"), res.output
    res = CliRunner().invoke(main, ["replay", str(data), "--sample", "1"])  # covering, lifts 9 strips
    assert res.exit_code == 0, res.output
    assert "reproduced exactly" in res.output and "the stored action is not" not in res.output, res.output
    assert not [line for line in res.output.splitlines() if line.rstrip().endswith("differs")]
    assert "n_clear              stored                        9  replayed                        9  same" in res.output


def test_parked_strips_float_without_contact_and_come_back():
    scene = build_scene(SceneConfig(strips=3, strip=StripConfig(curl_radius_m=0.04)))
    m = scene.model
    assert m.ngravcomp == 0  # so body_gravcomp set now would do nothing: the parking force is in data
    data = new_data(scene)
    mujoco.mj_forward(m, data)
    contype = m.flex_contype.copy()
    start = scene.vertex_positions(data)
    scene.set_strips_parked(data, np.array([1, 2]), True)
    assert list(m.flex_contype) == [contype[0], 0, 0]
    for _ in range(100):  # 0.4 s: a free fall of 0.78 m
        mujoco.mj_step(m, data)
    moved = np.linalg.norm(scene.vertex_positions(data) - start, axis=-1).max(axis=1)
    assert moved[1:].max() < 1e-4 and moved[0] > 1e-3, moved  # parked ones float, the other one falls
    scene.set_strips_parked(data, np.arange(3), False)
    np.testing.assert_array_equal(m.flex_contype, contype)
    assert not data.xfrc_applied.any()
    before = scene.vertex_positions(data)[1:]
    for _ in range(25):
        mujoco.mj_step(m, data)
    assert (before - scene.vertex_positions(data)[1:])[..., 2].min() > 1e-3  # un-parked: gravity pulls them again
    scene.set_strips_parked(data, np.array([2]), True)
    scene.reset_strip_contacts()  # the model's side alone
    np.testing.assert_array_equal(m.flex_contype, contype)


def test_a_pile_poured_in_batches_lands_inside_the_bin():
    """More curled strips than the drop space holds at once (90 thin bands in a 105 x 60 mm bin): poured
    in batches, each onto the strips before it; all land inside the bin with no MuJoCo warning, and each
    batch comes to rest by the criterion (the later batches, parked, wait without falling)."""
    from noodlesim.config import BinConfig

    config = dataclasses.replace(
        scene_preset("thin-band"), strips=90, bin=BinConfig(inner_length_m=0.105, inner_width_m=0.06)
    )
    pile_config = PileConfig(seed=0, max_settle_s=6.0)  # each batch rests in 3-4 s
    plan = initial_state(config, pile_config)
    assert plan.batch.max() >= 1
    pile = make_pile(config, pile_config, progress=False)
    assert pile.report.batches == plan.batch.max() + 1 and pile.report.warnings == {}, pile.report
    pos = pile.scene.vertex_positions(pile.data)
    assert np.all(np.abs(pos[..., 0]) < config.bin.inner_length_m / 2)
    assert np.all(np.abs(pos[..., 1]) < config.bin.inner_width_m / 2)
    assert 0.0 < pos[..., 2].min() and pos[..., 2].max() < config.bin.wall_height_m
    # every batch met the rest criterion: parked strips that fell freely (until the parking force was
    # in data) kept the first batch's kinetic energy high until its budget ran out
    assert pile.report.settled and pile.report.rms_speed_m_s < pile_config.rest_speed_m_s, pile.report
    np.testing.assert_array_equal(pile.scene.model.flex_contype, pile.scene.flex_collision_masks[0])
    assert not pile.data.xfrc_applied.any()  # nothing is left parked
