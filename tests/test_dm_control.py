"""The dm_control environment: a dm_env with specs that resets and steps (one grasp per step)."""

from noodlesim.config import SceneConfig
from noodlesim.envs import dm_control as nd

import dm_env
import numpy as np
from dm_control.rl import control


def test_dm_control_env_resets_and_steps():
    env = nd.load(scene=SceneConfig(strips=6), pile_seeds=2, random=0)
    assert isinstance(env, control.Environment) and isinstance(env, dm_env.Environment)
    spec = env.action_spec()
    assert spec.shape == (4,) and spec.minimum[2] == 30.0 and spec.maximum[2] == 80.0
    obs_spec = env.observation_spec()
    assert obs_spec["rgb"].shape == (240, 320, 3) and obs_spec["depth"].shape == (240, 320)
    first = env.reset()
    assert first.first() and first.reward is None
    assert first.observation["rgb"].dtype == np.uint8 and 10.0 <= first.observation["target_g"][0] <= 80.0
    last = env.step(np.array([0.0, 0.0, 60.0, 0.01]))
    assert last.last() and last.discount == 0.0
    result = env.physics.last_result
    assert result is not None and not result.flagged
    assert last.reward == -abs(result.lifted_mass_g - first.observation["target_g"][0])
    # the physics holds the state at the end of the hold: the gripper is up
    z = env.physics.named.data.qpos["gripper/stage_z"][0]
    assert z > 0.1
    again = env.step(np.zeros(4))  # after the last step, dm_env resets
    assert again.first()
    env.physics.close()


def test_the_dm_control_portion_task_is_a_portion_per_episode_and_a_grasp_per_step():
    from noodlesim.portion import PortionConfig

    portion = PortionConfig(max_grasps=2, tolerance_g=1.0)
    env = nd.load_portion(scene=SceneConfig(strips=20), pile_seeds=1, target_range_g=(30.0, 30.0), portion=portion)
    assert env.observation_spec()["scale_g"].shape == (1,)
    first = env.reset()
    assert first.first() and first.observation["scale_g"].tolist() == [0.0]
    assert first.observation["target_g"].tolist() == [30.0]
    grasp = np.array([0.0, 0.0, 80.0, 0.03])
    steps, step = 0, first
    while not step.last():
        before = step.observation["rgb"]
        step = env.step(grasp)
        steps += 1
        p = env.physics.portion
        assert step.observation["scale_g"][0] == p.result_.scale_total_g  # the readings, never the true mass
        if not step.last():
            assert step.reward == 0.0 and step.discount == 1.0
            assert not np.array_equal(step.observation["rgb"], before)  # the pile without the tray's strips
    assert steps <= 2 and p.done
    assert step.reward == -abs(p.result().tray_mass_g - 30.0) and p.result().tray_mass_g > 0
    assert step.discount == (1.0 if p.stop == "budget" else 0.0)  # the budget truncates
    assert env.step(grasp).first() and env.physics.portion.result_.grasps == []  # a new portion, a full pile
    env.physics.close()


def test_the_dm_control_observation_can_come_through_a_stereo_sensor():
    exact = nd.load(scene=SceneConfig(strips=6), pile_seeds=1, random=0)
    noisy = nd.load(scene=SceneConfig(strips=6), pile_seeds=1, random=0, sensor_noise="d435-shadows")
    again = nd.load(scene=SceneConfig(strips=6), pile_seeds=1, random=0, sensor_noise="d435-shadows")
    e, a, b = (env.reset().observation for env in (exact, noisy, again))
    assert np.array_equal(a["depth"], b["depth"]) and not np.array_equal(a["depth"], e["depth"])
    assert a["target_g"][0] == e["target_g"][0]  # the noise draws come after the episode's own
    near = e["depth"] < 3.0
    assert 2e-4 < float(np.median(np.abs(a["depth"][near] - e["depth"][near]))) < 3e-3
    assert np.array_equal(noisy.task.get_observation(noisy.physics)["depth"], a["depth"])  # one draw a view
    for env in (exact, noisy, again):
        env.physics.close()
