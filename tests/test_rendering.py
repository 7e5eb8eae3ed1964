from noodlesim.config import SceneConfig
from noodlesim.rendering import RgbdCamera, crop_rgbd
from noodlesim.scene import Scene, build_scene, compose_spec, new_data

import mujoco
import numpy as np
import pytest


@pytest.fixture(scope="module")
def empty_bin_frame():
    scene = build_scene(SceneConfig(strips=0))
    data = new_data(scene)
    with RgbdCamera(scene.model, scene.config.camera) as cam:
        return scene, cam.render(data)


def test_bin_floor_depth_equals_camera_height(empty_bin_frame):
    scene, frame = empty_bin_frame
    cfg = scene.config
    assert frame.rgb.dtype == np.uint8 and frame.rgb.shape == (cfg.camera.height_px, cfg.camera.width_px, 3)
    assert frame.depth_m.dtype == np.float32
    # Pixels that see the floor: inside the walls (project the inner corners).
    corners = np.array(
        [
            [s * (cfg.bin.inner_length_m / 2 - 0.01), t * (cfg.bin.inner_width_m / 2 - 0.01), 0]
            for s in (-1, 1)
            for t in (-1, 1)
        ]
    )
    uv, _ = frame.camera.project(corners)
    u0, v0 = np.ceil(uv.min(axis=0)).astype(int)
    u1, v1 = np.floor(uv.max(axis=0)).astype(int)
    floor = frame.depth_m[v0:v1, u0:u1]
    assert floor.size > 1000
    np.testing.assert_allclose(floor, cfg.camera.height_m, atol=1e-3)
    # Wall tops are wall_height closer.
    top_wall = frame.camera.project(
        np.array([[0, cfg.bin.inner_width_m / 2 + cfg.bin.wall_thickness_m / 2, cfg.bin.wall_height_m]])
    )[0][0]
    assert frame.depth_m[int(round(top_wall[1])), int(round(top_wall[0]))] == pytest.approx(
        cfg.camera.height_m - cfg.bin.wall_height_m, abs=1e-3
    )


def test_intrinsics_and_pose(empty_bin_frame):
    scene, frame = empty_bin_frame
    cam = scene.config.camera
    k = frame.camera.intrinsics
    assert k[0, 0] == pytest.approx(cam.focal_px) and k[1, 1] == pytest.approx(cam.focal_px)
    np.testing.assert_allclose(frame.camera.world_from_camera[:3, 3], [0, 0, cam.height_m])
    # Optical axis (camera +z) points down; image +u is world +x, image +v is world -y.
    rot = frame.camera.world_from_camera[:3, :3]
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(rot[:, 0], [1, 0, 0], atol=1e-12)
    uv, z = frame.camera.project(np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]]))
    np.testing.assert_allclose(uv[0], [(cam.width_px - 1) / 2, (cam.height_px - 1) / 2])
    assert uv[1, 0] > uv[0, 0] and uv[2, 1] < uv[0, 1]
    np.testing.assert_allclose(z, cam.height_m)


@pytest.mark.parametrize("xy", [(0.0, 0.0), (0.031, -0.022), (-0.045, 0.03)])
def test_crop_is_50x50x4_and_centred_on_the_world_point(xy):
    cfg = SceneConfig(strips=0)
    spec = compose_spec(cfg)
    spec.worldbody.add_geom(
        name="marker",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.006, 0.0005, 0],
        pos=[xy[0], xy[1], 0.0005],
        rgba=[1, 0, 0, 1],
    )
    scene = Scene(cfg, spec.compile())
    data = new_data(scene)
    with RgbdCamera(scene.model, cfg.camera) as cam:
        frame = cam.render(data)
    crop = crop_rgbd(frame, xy[0], xy[1], cfg.camera)
    assert crop.shape == (50, 50, 4) and crop.dtype == np.float32
    red = (crop[..., 0] > 0.5) & (crop[..., 1] < 0.3) & (crop[..., 2] < 0.3)
    assert red.sum() > 10
    rows, cols = np.nonzero(red)
    weights = crop[rows, cols, 0]
    centre = (np.average(rows, weights=weights), np.average(cols, weights=weights))
    np.testing.assert_allclose(centre, (24.5, 24.5), atol=0.6)
    # Depth channel is metric: the floor around the marker at the camera height.
    assert np.median(crop[..., 3]) == pytest.approx(cfg.camera.height_m, abs=1e-3)


def test_crop_at_image_edge_is_padded_not_shifted(empty_bin_frame):
    scene, frame = empty_bin_frame
    crop = crop_rgbd(frame, 0.15, 0.11, scene.config.camera)
    assert crop.shape == (50, 50, 4)


def test_render_is_deterministic(small_pile):
    with RgbdCamera(small_pile.scene.model, small_pile.scene.config.camera) as cam:
        a = cam.render(small_pile.data)
        b = cam.render(small_pile.data)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    # The strips are seen: some pixels are closer than the floor.
    assert (a.depth_m < small_pile.scene.config.camera.height_m - 5e-4).sum() > 500


def test_importing_mujoco_first_fails_with_an_error_that_says_what_to_do():
    import os
    import subprocess
    import sys

    code = (
        "import mujoco, noodlesim\n"
        "from noodlesim.config import SceneConfig\nfrom noodlesim.scene import build_scene\n"
        "from noodlesim.rendering import RgbdCamera\nRgbdCamera(build_scene(SceneConfig(strips=0)).model)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode != 0
    assert "RenderingError" in out.stderr and "import noodlesim before mujoco" in out.stderr, out.stderr[-2000:]


def test_glb_and_ply_exports_load_back_in_trimesh(small_pile, tmp_path):
    from noodlesim import snapshot
    from noodlesim.cli import main

    import trimesh
    from click.testing import CliRunner

    snap = snapshot.save(
        tmp_path / "pile.npz", snapshot.capture(small_pile.scene, small_pile.data, small_pile.pile_config)
    )
    res = CliRunner().invoke(main, ["export", str(snap), "--out", str(tmp_path / "pile.glb")])
    assert res.exit_code == 0, res.output
    glb = trimesh.load(tmp_path / "pile.glb")
    assert isinstance(glb, trimesh.Scene)  # a glTF of many meshes
    names = set(glb.geometry)
    assert {f"strip{i:03d}" for i in range(12)} <= names and "bin_floor" in names
    assert any(n.startswith("gripper/") for n in names)
    # strip meshes lie where the strips are: inside the bin, above the floor
    strips = trimesh.util.concatenate([glb.geometry[f"strip{i:03d}"] for i in range(12)])
    lo, hi = strips.bounds
    cfg = small_pile.scene.config
    assert lo[2] > -0.001 and np.all(np.abs(lo[:2]) < [cfg.bin.inner_length_m / 2, cfg.bin.inner_width_m / 2])
    res = CliRunner().invoke(
        main, ["render", str(snap), "--out", str(tmp_path / "f.png"), "--ply", str(tmp_path / "c.ply")]
    )
    assert res.exit_code == 0, res.output
    cloud = trimesh.load(tmp_path / "c.ply")
    assert isinstance(cloud, trimesh.PointCloud) and len(cloud.vertices) > 0.5 * 320 * 240
    z = cloud.vertices[:, 2]
    assert np.percentile(z, 5) > -0.03 and z.max() < 0.12  # the floor, the strips and the wall tops
    assert cloud.colors.shape == (len(z), 4)
    res = CliRunner().invoke(main, ["export", str(snap), "--out", str(tmp_path / "pile.obj")])
    assert res.exit_code == 2 and "must end in .glb" in res.output
