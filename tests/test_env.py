from typing import Any

import noodlesim.envs  # noqa: F401  (registers the environment)
from noodlesim.config import SceneConfig
from noodlesim.envs.pick_portion import PickPortionEnv

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env


def test_env_is_registered_and_passes_check_env():
    env = gymnasium.make("noodlesim/PickTargetWeight-v0", scene_config=SceneConfig(strips=6), pile_seeds=2)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0, options={"target_g": 20.0})
    assert obs["rgb"].shape == (240, 320, 3) and obs["depth"].dtype == np.float32
    obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, 60.0, 0.01], dtype=np.float32))
    assert terminated and not truncated
    assert reward == -abs(info["lifted_mass_g"] - 20.0)
    assert {"lifted_mass_g", "load_mass_g", "n_clear", "n_dangling", "warnings"} <= set(info)
    env.close()


def test_import_noodlesim_registers_the_env_in_a_fresh_interpreter():
    import subprocess
    import sys

    code = "import noodlesim, gymnasium; env = gymnasium.make('noodlesim/PickTargetWeight-v0'); print(type(env.unwrapped).__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "PickTargetWeightEnv"


def test_normalized_actions_map_the_unit_box_onto_the_action_ranges():
    env = gymnasium.make(
        "noodlesim/PickTargetWeight-v0", scene_config=SceneConfig(strips=6), pile_seeds=1, normalized_actions=True
    )
    assert isinstance(env.action_space, gymnasium.spaces.Box)
    assert env.action_space.low.tolist() == [-1.0] * 4 and env.action_space.high.tolist() == [1.0] * 4
    check_env(env.unwrapped, skip_render_check=True)  # and no warning about an unnormalized Box
    env.reset(seed=0, options={"target_g": 20.0})
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 1.0, -1.0], dtype=np.float32))
    assert info["action"]["width_mm"] == 80.0 and info["action"]["depth_m"] == 0.0025
    assert info["action"]["x_m"] == 0.0 and info["action"]["y_m"] == 0.0
    env.close()


def test_the_portion_env_is_a_portion_per_episode_and_a_grasp_per_step():
    env = gymnasium.make(
        "noodlesim/PickPortion-v0", scene_config=SceneConfig(strips=20), pile_seeds=1, max_grasps=3, tolerance_g=1.0
    )
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0, options={"target_g": 30.0, "pile_seed": 0})
    assert obs["scale_g"].tolist() == [0.0] and obs["target_g"].tolist() == [30.0]
    steps, done, total = 0, False, 0.0
    while not done:
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, 80.0, 0.03], dtype=np.float32))
        steps, done = steps + 1, terminated or truncated
        assert obs["scale_g"][0] == np.float32(info["scale_total_g"])
        # the sum of the readings; an empty grasp reads a few mg either side of zero, as a scale does
        assert (
            info["scale_total_g"] == pytest.approx(total + info["scale_reading_g"]) and info["scale_reading_g"] > -0.5
        )
        total = info["scale_total_g"]
        assert (reward == 0.0) != done  # the reward comes with the end of the portion
    assert steps <= 3 and truncated == (info["stop"] == "budget") and terminated == (info["stop"] != "budget")
    assert reward == -abs(info["tray_mass_g"] - 30.0) and info["tray_mass_g"] > 0
    # the next portion on the same pile starts from the full pile again: the same first reading
    env.reset(seed=0, options={"target_g": 30.0, "pile_seed": 0})
    _, _, _, _, again = env.step(np.array([0.0, 0.0, 80.0, 0.03], dtype=np.float32))
    portion = env.unwrapped.portion if isinstance(env.unwrapped, PickPortionEnv) else None
    assert portion is not None  # the portion of the reset
    first = portion.result_.grasps[0]
    assert again["scale_reading_g"] == first.scale_reading_g
    env.close()


def test_the_portion_env_takes_a_whole_portion_config():
    from noodlesim.portion import PortionConfig

    template = PortionConfig(shed_speed_mm_s=0.0, still_g=0.0, transfer_lift_m=0.0, max_grasps=4)
    env = gymnasium.make(
        "noodlesim/PickPortion-v0", scene_config=SceneConfig(strips=20), pile_seeds=1, portion=template, max_grasps=2
    )
    env.reset(seed=0, options={"target_g": 1.5, "pile_seed": 0})
    portion = env.unwrapped.portion if isinstance(env.unwrapped, PickPortionEnv) else None
    assert portion is not None  # the portion of the reset
    cfg = portion.config
    # the template's fields, the keyword's override, the reset's target (and a tolerance it allows)
    assert (cfg.shed_speed_mm_s, cfg.still_g, cfg.transfer_lift_m, cfg.max_grasps) == (0.0, 0.0, 0.0, 2)
    assert cfg.target_g == 1.5 and cfg.tolerance_g == 1.5
    env.close()
    with pytest.raises(TypeError, match="portion"):
        gymnasium.make("noodlesim/PickPortion-v0", scene_config=SceneConfig(strips=20), portion={"max_grasps": 2})


def test_the_observation_can_come_through_a_stereo_sensor_and_a_seed_fixes_it():
    make: dict[str, Any] = dict(scene_config=SceneConfig(strips=6), pile_seeds=1)
    exact = gymnasium.make("noodlesim/PickTargetWeight-v0", **make)
    noisy = gymnasium.make("noodlesim/PickTargetWeight-v0", sensor_noise="d435", **make)
    check_env(noisy.unwrapped, skip_render_check=True)  # deterministic per seed, within the spaces
    e, _ = exact.reset(seed=0, options={"target_g": 20.0})
    a, _ = noisy.reset(seed=0, options={"target_g": 20.0})
    b, _ = noisy.reset(seed=0, options={"target_g": 20.0})
    c, _ = noisy.reset(seed=1, options={"target_g": 20.0, "pile_seed": 0})
    assert np.array_equal(a["depth"], b["depth"]) and np.array_equal(a["rgb"], b["rgb"])
    assert not np.array_equal(a["depth"], c["depth"])  # a new photograph of the same pile
    near = e["depth"] < 3.0  # in the sensor's range (the far plane around the bin is left as rendered)
    assert 2e-4 < float(np.median(np.abs(a["depth"][near] - e["depth"][near]))) < 2e-3
    assert np.array_equal(a["depth"][~near], e["depth"][~near])
    after, *_ = noisy.step(np.array([0.0, 0.0, 60.0, 0.01], dtype=np.float32))
    assert np.array_equal(after["depth"], c["depth"])  # the step's observation is the view it was chosen from
    with pytest.raises(ValueError, match="sensor_noise: must be one of none, d435, d435-shadows"):
        gymnasium.make("noodlesim/PickTargetWeight-v0", sensor_noise="kinect", **make)
    exact.close()
    noisy.close()


def test_a_failed_simulation_is_flagged_with_an_empty_grasps_reward_not_nan(monkeypatch):
    from noodlesim.episode import Episode

    import mujoco

    env = gymnasium.make("noodlesim/PickTargetWeight-v0", scene_config=SceneConfig(strips=6), pile_seeds=1)
    env.reset(seed=0, options={"target_g": 20.0})
    run = Episode.run

    def failing_run(self, action, keep_images=True, recorder=None):
        def fail(phase, scene, data):
            raise mujoco.FatalError("a failed step (test)")

        return run(self, action, keep_images=keep_images, recorder=fail)

    monkeypatch.setattr(Episode, "run", failing_run)
    _, reward, terminated, _, info = env.step(np.array([0.0, 0.0, 60.0, 0.01], dtype=np.float32))
    assert np.isnan(info["lifted_mass_g"]) and info["flagged"] and "a failed step" in info["warnings"]["FatalError"]
    assert reward == -20.0 and terminated  # as the dm_control task gives it
    env.close()


def test_the_portion_env_refuses_the_viewer_it_cannot_feed():
    with pytest.raises(ValueError, match=r"render_mode: one of \['rgb_array'\] or None, got 'human'"):
        PickPortionEnv(scene_config=SceneConfig(strips=6), render_mode="human")
