"""Strips that differ in mass, friction and stiffness (StripConfig's spreads), and a pile's state carried
into a scene of other materials (snapshot.with_materials)."""

import dataclasses

from noodlesim import snapshot
from noodlesim.config import ConfigError, PileConfig, SceneConfig, StripConfig, scene_preset
from noodlesim.scene import build_scene, new_data

import mujoco
import numpy as np
import pytest


def _scene(strips: int = 4, **strip) -> SceneConfig:
    base = scene_preset("0.3")
    return dataclasses.replace(base, strips=strips, strip=dataclasses.replace(base.strip, **strip))


def test_material_factors_are_seeded_per_strip_and_within_their_spreads():
    strip = StripConfig(mass_spread=0.1, friction_spread=0.3, young_spread=0.5, material_seed=3)
    f = strip.material_factors(400)
    assert f.shape == (400, 3)
    np.testing.assert_array_equal(f, strip.material_factors(400))  # the same config, the same strips
    np.testing.assert_array_equal(f[:10], strip.material_factors(10))  # a strip's factors do not depend on count
    assert not np.array_equal(f, dataclasses.replace(strip, material_seed=4).material_factors(400))
    for column, spread in enumerate((0.1, 0.3, 0.5)):
        assert 1 - spread <= f[:, column].min() and f[:, column].max() <= 1 + spread
        assert f[:, column].std() > spread / 2.5  # uniform on +/- spread: std = spread / sqrt(3)
    # each column is its own: setting another spread leaves a strip's friction factor as it was
    only_friction = StripConfig(friction_spread=0.3, material_seed=3).material_factors(400)
    np.testing.assert_array_equal(only_friction[:, 1], f[:, 1])
    np.testing.assert_array_equal(only_friction[:, [0, 2]], 1.0)
    np.testing.assert_array_equal(StripConfig().material_factors(5), np.ones((5, 3)))


def test_spread_errors_name_the_field_and_its_range():
    with pytest.raises(ConfigError, match=r"strip.mass_spread: must be a number in \[0.0, 0.5\]"):
        StripConfig(mass_spread=0.6)
    with pytest.raises(ConfigError, match="strip.young_spread"):
        StripConfig(young_spread=-0.1)
    with pytest.raises(ConfigError, match=r"strip.friction_spread: must be a number in \[0.0, 0.5\] with strip"):
        StripConfig(friction=2.0, friction_spread=0.6)  # the stickiest strip would be at 3.2
    with pytest.raises(ConfigError, match="strip.material_seed"):
        StripConfig(material_seed=-1)


def test_identical_strips_compile_as_before_whatever_the_material_seed():
    a = build_scene(_scene(3))
    assert build_scene(_scene(3, material_seed=7)).model_hash == a.model_hash
    assert build_scene(_scene(3, mass_spread=0.1)).model_hash != a.model_hash


def test_each_strip_compiles_with_its_own_mass_friction_and_stiffness():
    config = _scene(4, mass_spread=0.2, friction_spread=0.4, young_spread=0.5, material_seed=1)
    scene = build_scene(config)
    f = config.strip.material_factors(4)
    nominal = config.strip
    np.testing.assert_allclose(scene.strip_mass_kg, nominal.mass_kg * f[:, 0], rtol=1e-12)
    np.testing.assert_allclose(scene.model.flex_friction[:, 0], nominal.friction * f[:, 1], rtol=1e-12)
    # a strip's bending data equals its own in a scene of strips that all have its modulus
    m = scene.model
    for i in (0, 3):
        same = build_scene(_scene(4, young_pa=float(nominal.young_pa * f[i, 2]))).model
        start, stop = m.flex_bendingadr[i], m.flex_bendingadr[i] + same.flex_bending.size // 4
        np.testing.assert_allclose(m.flex_bending[start:stop], same.flex_bending[start:stop], rtol=1e-9)
        assert not np.allclose(m.flex_bending[start:stop], build_scene(_scene(4)).model.flex_bending[start:stop])


def test_labels_weigh_each_strip_by_its_own_mass():
    """The body-mass label sums the model's strip masses, so with a mass spread it is no longer a whole
    number of nominal strips."""
    from noodlesim.episode.labels import classify_strips

    config = _scene(4, mass_spread=0.3, material_seed=2)
    scene = build_scene(config)
    data = new_data(scene)
    mujoco.mj_forward(scene.model, data)
    pos = scene.vertex_positions(data)
    rows = np.array([2, 3])
    scene.set_strip_positions(data, rows, pos[rows] + [0.0, 0.0, 0.05])  # two strips lifted 5 cm
    mujoco.mj_forward(scene.model, data)
    clear, _ = classify_strips(scene.vertex_positions(data), float(pos[..., 2].max()) + 0.01, 0.0)
    lifted_g = 1e3 * scene.strip_mass_kg[clear].sum()
    assert list(np.flatnonzero(clear)) == [2, 3]
    strips = lifted_g / (1e3 * config.strip.mass_kg)
    assert abs(strips - round(strips)) > 1e-3


def _tiny_snapshot(config: SceneConfig) -> snapshot.Snapshot:
    scene = build_scene(config)
    data = new_data(scene)
    mujoco.mj_forward(scene.model, data)
    for _ in range(20):
        mujoco.mj_step(scene.model, data)
    return snapshot.capture(scene, data, PileConfig(seed=0, max_settle_s=0.5), {"settled": False})


def test_a_pile_state_carries_into_other_materials_and_restores_exactly(tmp_path):
    snap = _tiny_snapshot(_scene(3))
    sticky = _scene(3, friction=1.2, friction_spread=0.2, young_pa=9.6e5, density_kg_m3=1200.0)
    moved = snapshot.with_materials(snap, sticky)
    assert moved.scene_config == sticky and moved.model_hash == build_scene(sticky).model_hash
    assert moved.settle_report["materials_from"]["model_hash"] == snap.model_hash
    np.testing.assert_array_equal(moved.state, snap.state)
    path = snapshot.save(tmp_path / "sticky.npz", moved)
    scene, data = snapshot.restore(snapshot.load(path))
    a, b = snapshot.restore(snap)[1], data
    np.testing.assert_array_equal(a.qpos, b.qpos)  # the same pile, in the other model
    np.testing.assert_allclose(scene.model.flex_friction[:, 0], 1.2 * sticky.strip.material_factors(3)[:, 1])


@pytest.mark.parametrize(
    ("change", "field"),
    [(dict(segments=5), "strip.segments"), (dict(curl_radius_m=0.05), "strip.curl_radius_m")],
)
def test_only_materials_may_differ_when_a_state_is_carried_over(change, field):
    snap = _tiny_snapshot(_scene(3))
    with pytest.raises(snapshot.SnapshotError, match=field):
        snapshot.with_materials(snap, _scene(3, **change))
    with pytest.raises(snapshot.SnapshotError, match="strips differ"):
        snapshot.with_materials(snap, dataclasses.replace(_scene(3), strips=4))
    with pytest.raises(snapshot.SnapshotError, match="not scene_config's"):
        snapshot.with_materials(snap, _scene(3, friction=1.0), scene=build_scene(_scene(3)))


def test_cli_spread_options_reach_the_scene_and_bad_ones_name_the_option(tmp_path):
    from noodlesim.cli import _scene_config, main

    from click.testing import CliRunner

    config = _scene_config("0.3", strips=5, friction=1.1, mass_spread=0.1, young_spread=0.2, material_seed=4)
    assert config.strip.friction == 1.1 and config.strip.mass_spread == 0.1 and config.strip.material_seed == 4
    assert config.strip.young_spread == 0.2 and config.strip.friction_spread == 0.0
    assert _scene_config("0.3") == scene_preset("0.3")
    res = CliRunner().invoke(main, ["pile", "--mass-spread", "0.7", "--out", str(tmp_path / "p.npz")])
    assert res.exit_code == 2 and "'--mass-spread'" in res.output and "[0.0, 0.5]" in res.output
    res = CliRunner().invoke(
        main, ["pile", "--friction", "2.5", "--friction-spread", "0.5", "--out", str(tmp_path / "p.npz")]
    )
    assert res.exit_code == 2 and "'--friction-spread'" in res.output
    assert not (tmp_path / "p.npz").exists()
    res = CliRunner().invoke(
        main,
        ["pile", "--strips", "3", "--mass-spread", "0.1", "--material-seed", "1", "--out", str(tmp_path / "p.npz")],
    )
    assert res.exit_code == 0, res.output
    assert "strips differ (material seed 1): mass " in res.output and "friction 0.80-0.80" in res.output
    assert snapshot.load(tmp_path / "p.npz").scene_config.strip.mass_spread == 0.1


def test_frozen_strips_of_a_local_model_keep_their_own_friction():
    """Local-fidelity episodes freeze far strips as static geoms (scene.StaticStrip): each keeps the
    friction of the strip it stands for."""
    from noodlesim.scene import StaticStrip, compose_spec

    config = _scene(4, friction_spread=0.5, material_seed=5)
    n = config.strip.segments
    seg = config.strip.length_m / n
    static = StaticStrip(
        index=2,
        centres=np.stack([np.arange(n) * seg, np.zeros(n), np.full(n, 0.01)], axis=1),
        frames=np.repeat(np.eye(3)[None], n, axis=0),
        lengths=np.full(n, seg),
    )
    model = compose_spec(config, strip_ids=[0], static_strips=[static]).compile()
    geoms = [g for g in range(model.ngeom) if model.geom(g).name.startswith("strip002/static_")]
    assert len(geoms) == n
    mu = config.strip.friction * config.strip.material_factors(4)[2, 1]
    np.testing.assert_allclose(model.geom_friction[geoms, 0], mu, rtol=1e-12)
    assert abs(mu - config.strip.friction) > 1e-3  # the factor is not 1: the test tells the strips apart


def test_a_dataset_of_strips_that_differ_validates_and_a_label_no_strips_weigh_is_named(tmp_path):
    import json

    from noodlesim.cli import main
    from noodlesim.dataset import schema

    import pyarrow as pa
    import pyarrow.parquet as pq
    from click.testing import CliRunner

    root = tmp_path / "varied"
    args = ["generate", "--samples", "2", "--samples-per-pile", "2", "--samples-per-shard", "2", "--strips", "12"]
    args += ["--mass-spread", "0.1", "--friction-spread", "0.3", "--material-seed", "2", "--workers", "1"]
    res = CliRunner().invoke(main, [*args, "--out", str(root), "--no-progress"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    info = json.loads((root / "meta" / "info.json").read_text())
    strip = StripConfig(**info["generation"]["scene"]["strip"])
    masses_g = 1e3 * strip.mass_kg * strip.material_factors(12)[:, 0]
    assert info["pile_mass_g"] == pytest.approx(masses_g.sum(), rel=1e-12)
    assert info["strip_mass_range_g"] == pytest.approx([masses_g.min(), masses_g.max()], rel=1e-12)
    res = CliRunner().invoke(main, ["validate", str(root)])
    assert res.exit_code == 0, res.output
    shard = root / "data" / "shard-000000.parquet"
    rows = pq.read_table(shard).to_pylist()
    rows[0]["n_clear"] = 1
    rows[0]["lifted_mass_g"] = float(masses_g.max()) + 0.01  # heavier than any one strip of the scene
    pq.write_table(pa.Table.from_pylist(rows, schema=schema.ARROW_SCHEMA), shard)
    res = CliRunner().invoke(main, ["validate", str(root)])
    assert res.exit_code == 1 and "is not the mass of n_clear (1) strips of this scene" in res.output


def test_a_benchmark_of_strips_that_differ_claims_no_whole_strip_floor():
    """Whole nominal strips cannot reach some targets within +/-10%; strips of their own masses can, so
    the benchmark's summary gives no whole-strip floor for them (and still does for identical strips)."""
    from noodlesim.bench.config import BenchConfig
    from noodlesim.bench.metrics import summarize

    import pandas as pd

    df = pd.DataFrame({"target_g": [10.0, 10.0], "lifted_mass_g": [8.9, 11.2], "flagged": [False, False]})
    df["decision_wall_s"], df["episode_wall_s"], df["predicted_mean_g"] = 1.0, 20.0, float("nan")
    df["outcome_stored"] = False
    varied = BenchConfig(policy="random", targets_g=(10.0,), trials=2, scene=_scene(150, mass_spread=0.1))
    assert "whole_strips" not in summarize(df, varied)["per_target"]["10"]
    same = BenchConfig(policy="random", targets_g=(10.0,), trials=2, scene=_scene(150))
    assert summarize(df, same)["per_target"]["10"]["whole_strips"]["strip_mass_g"] == pytest.approx(2.76)


def test_a_carried_over_pile_settles_again_in_its_new_materials():
    snap = _tiny_snapshot(_scene(3))
    slippery = snapshot.with_materials(snap, _scene(3, friction=0.4))
    settled = snapshot.resettled(slippery)
    report = settled.settle_report["resettle"]
    assert 0.1 <= report["settle_time_s"] <= 0.5 + 1e-9  # at least the drop phase, at most max_settle_s
    assert settled.settle_report["materials_from"]["model_hash"] == snap.model_hash
    assert settled.model_hash == slippery.model_hash and not np.array_equal(settled.state, slippery.state)
    snapshot.restore(settled)  # restores in the new materials' model
