from noodlesim import snapshot
from noodlesim.config import DEFAULT_SCENE, PileConfig, SceneConfig, scene_preset
from noodlesim.pile import PileError, initial_positions, mujoco_warnings, rest_kinetic_energy_j

import mujoco
import numpy as np
import pytest


def test_default_pile_settles_inside_the_bin(default_pile):
    pile = default_pile
    cfg = pile.scene.config
    assert cfg == scene_preset(DEFAULT_SCENE) and cfg.strips == 150 and cfg.strip.curl_radius_m is not None
    report = pile.report
    assert report.settled, report
    assert report.warnings == {} and mujoco_warnings(pile.data) == {}
    pos = pile.scene.vertex_positions(pile.data)
    hx, hy = cfg.bin.inner_length_m / 2, cfg.bin.inner_width_m / 2
    r = cfg.strip.collision_radius_m
    # Every vertex of every strip inside the walls, above the floor top and below the wall top.
    assert np.all(np.abs(pos[..., 0]) < hx), np.abs(pos[..., 0]).max()
    assert np.all(np.abs(pos[..., 1]) < hy), np.abs(pos[..., 1]).max()
    assert pos[..., 2].min() > 0.5 * r, pos[..., 2].min()
    assert pos[..., 2].max() < cfg.bin.wall_height_m
    ke = pile.scene.kinetic_energy_j(pile.data)
    assert ke < rest_kinetic_energy_j(pile.scene, pile.pile_config)


def test_initial_positions_are_seeded_and_inextensible():
    cfg = SceneConfig(strips=30)
    a = initial_positions(cfg, PileConfig(seed=5))
    b = initial_positions(cfg, PileConfig(seed=5))
    c = initial_positions(cfg, PileConfig(seed=6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    seg = np.linalg.norm(np.diff(a, axis=1), axis=2)
    np.testing.assert_allclose(seg, cfg.strip.length_m / cfg.strip.segments, rtol=1e-9)


def test_too_many_strips_for_the_bin_is_a_clear_error():
    with pytest.raises(PileError, match="strips: 2000 strips stack higher"):
        initial_positions(SceneConfig(strips=2000), PileConfig())


def _step(model, data, n):
    out = []
    for _ in range(n):
        mujoco.mj_step(model, data)
        out.append(data.qpos.copy())
    return np.array(out)


def test_snapshot_restored_in_fresh_model_continues_bit_identically(default_pile, tmp_path):
    pile = default_pile
    path = snapshot.save(
        tmp_path / "pile.npz", snapshot.capture(pile.scene, pile.data, pile.pile_config, pile.report.to_dict())
    )
    scene2, data2 = snapshot.restore(snapshot.load(path))  # compiles a fresh model from the stored config
    assert scene2.model is not pile.scene.model
    data1 = mujoco.MjData(pile.scene.model)
    mujoco.mj_setState(
        pile.scene.model, data1, snapshot.capture(pile.scene, pile.data, pile.pile_config).state, snapshot.STATE_SPEC
    )
    # Reference: continue the original data itself (copied, so the fixture is left untouched).
    original = mujoco.MjData(pile.scene.model)
    mujoco.mj_copyData(original, pile.scene.model, pile.data)
    ref = _step(pile.scene.model, original, 200)
    got = _step(scene2.model, data2, 200)
    np.testing.assert_array_equal(got, ref)
    assert np.array_equal(data2.plastic, original.plastic)


def test_snapshot_without_plastic_state_would_drift(small_pile):
    """Guards the test above: restoring only qpos/qvel is not enough for rods."""
    pile = small_pile
    m = pile.scene.model
    full = mujoco.MjData(m)
    mujoco.mj_copyData(full, m, pile.data)
    partial = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_PHYSICS
    state = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, pile.data, state, spec)
    mujoco.mj_setState(m, partial, state, spec)
    partial.ctrl[:] = pile.data.ctrl
    assert not np.array_equal(_step(m, full, 50), _step(m, partial, 50))


def test_snapshot_errors(tmp_path, small_pile):
    with pytest.raises(snapshot.SnapshotError, match="no such snapshot"):
        snapshot.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(snapshot.SnapshotError, match="not a readable"):
        snapshot.load(bad)
    snap = snapshot.capture(small_pile.scene, small_pile.data, small_pile.pile_config)
    wrong = snapshot.Snapshot(snap.scene_config, snap.pile_config, snap.state, "0" * 64, snap.mujoco_version, {})
    with pytest.raises(snapshot.SnapshotError, match="model hash mismatch"):
        snapshot.restore(wrong)
    # Truncated file: the atomic writer never leaves one, but a copied or damaged file is reported.
    good = snapshot.save(tmp_path / "good.npz", snap)
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(good.read_bytes()[:200])
    with pytest.raises(snapshot.SnapshotError):
        snapshot.load(trunc)
    assert not list(tmp_path.glob(".*.tmp"))
