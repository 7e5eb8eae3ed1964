"""``noodlesim/PickTargetWeight-v0``: one grasp per episode, reward = -|picked mass - target|.

- reset(seed, options={"target_g": float, "pile_seed": int}): makes (or reuses) a pile and renders it.
  Without options the target is drawn uniformly from ``target_range_g`` and the pile seed from the
  environment's RNG (``pile_seeds`` piles are cached; a new seed builds and settles a new pile).
- observation: {"rgb": (H, W, 3) uint8, "depth": (H, W) float32 metres} from the top-down camera:
  exact, or through a stereo RGB-D sensor's errors (``sensor_noise="d435"`` or ``"d435-shadows"``,
  :mod:`noodlesim.sensor`; drawn from the environment's RNG once per view, so a seed fixes them; the
  grasp still plans from the exact depth, and ``render()`` shows the exact frame).
- action: Box[x_m, y_m, width_mm, depth_m]. x and y are clipped to the range that keeps the fingers
  inside the bin at the commanded width (an RL action space must be a box); ``info["action"]`` holds
  the executed action.
- reward: -|lifted_mass_g - target_g| with the body-mass label, and -target_g (as for an empty grasp)
  where MuJoCo failed and the label is NaN (``info["flagged"]`` is then True), as in the dm_control task:
  a NaN reward would poison a learner's returns. ``info`` carries both mass measures, flags and the
  simulated time (wall timings are in ``env.unwrapped.last_result``). Every episode
  terminates after its one step.
- render_mode: ``"rgb_array"`` (``render()`` returns the top camera's RGB frame) or ``"human"`` (each
  step's grasp plays in MuJoCo's interactive viewer as it is simulated, :class:`noodlesim.viewer.ViewerRecorder`;
  needs a display). Watching does not change the episode.
"""

from __future__ import annotations

from typing import Any

from noodlesim.action import Action
from noodlesim.config import DEFAULT_SCENE, SceneConfig, scene_preset
from noodlesim.episode import Episode, EpisodeConfig, EpisodeResult
from noodlesim.io import PileStore
from noodlesim.rendering import RgbdCamera, RgbdFrame
from noodlesim.sensor import observe, sensor_preset

import gymnasium as gym
import numpy as np
from gymnasium import spaces


def grasp_reward(lifted_mass_g: float, target_g: float) -> float:
    """``-|lifted_mass_g - target_g|`` (g), and ``-target_g`` (the empty grasp's) where the label is NaN
    because MuJoCo failed: the reward of this env and of the dm_control task
    (:class:`noodlesim.envs.dm_control.PickTargetWeight`)."""
    return -abs(lifted_mass_g - target_g) if np.isfinite(lifted_mass_g) else -target_g


class PickTargetWeightEnv(gym.Env):
    """``noodlesim/PickTargetWeight-v0`` (see the module docstring): one grasp per episode on a settled pile of
    ``scene_config`` (its seed drawn below ``pile_seeds`` unless the reset's options name one), toward a
    target (g) drawn uniformly from ``target_range_g``.
    ``normalized_actions``: the action box is [-1, 1]^4, mapped linearly onto the physical ranges;
    ``sensor_noise``: a :data:`noodlesim.sensor.SENSOR_PRESETS` name for what the observation shows."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 1}

    def __init__(
        self,
        scene_config: SceneConfig | None = None,
        episode_config: EpisodeConfig | None = None,
        target_range_g: tuple[float, float] = (10.0, 80.0),
        pile_seeds: int = 4,
        render_mode: str | None = None,
        normalized_actions: bool = False,
        sensor_noise: str = "none",
    ):
        self.scene_config = scene_config or scene_preset(DEFAULT_SCENE)
        self.sensor_noise = sensor_noise
        self._noise = sensor_preset(sensor_noise, "sensor_noise")  # a ConfigError names the presets
        self.episode_config = episode_config or EpisodeConfig()
        self.target_range_g = target_range_g
        self.pile_seeds = pile_seeds
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self._viewer = None
        if render_mode == "human":
            from noodlesim.viewer import ViewerRecorder, require_display

            require_display()  # before a pile is settled: ViewerError names what is missing
            self._viewer = ViewerRecorder()
        cam = self.scene_config.camera
        space = self.episode_config.action_space
        hx, hy = space.xy_limits_m(self.scene_config.bin, space.width_min_mm)
        # (x_m, y_m, width_mm, depth_m) in physical units, or each in [-1, 1] for RL libraries
        # (normalized_actions=True: -1 and 1 are the ends of the physical range below).
        self.normalized_actions = bool(normalized_actions)
        self._action_low = np.array([-hx, -hy, space.width_min_mm, space.depth_min_m])
        self._action_high = np.array([hx, hy, space.width_max_mm, space.depth_max_m])
        if self.normalized_actions:
            self.action_space = spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)
        else:
            self.action_space = spaces.Box(
                low=self._action_low.astype(np.float32), high=self._action_high.astype(np.float32), dtype=np.float32
            )
        self.observation_space = spaces.Dict(
            {
                "rgb": spaces.Box(0, 255, (cam.height_px, cam.width_px, 3), dtype=np.uint8),
                "depth": spaces.Box(
                    0.0, 100.0, (cam.height_px, cam.width_px), dtype=np.float32
                ),  # m; background = far plane
            }
        )
        self._piles = PileStore(self.scene_config)  # settles a new seed's pile in one reused scene
        self._episodes: dict[int, Episode] = {}
        self._episode: Episode | None = None
        self._camera: RgbdCamera | None = None
        self.target_g = float(np.mean(target_range_g))
        self.last_result: EpisodeResult | None = None
        self._view: RgbdFrame | None = None  # what the observation shows of the current view

    def _seen(self, frame: RgbdFrame) -> RgbdFrame:
        """``frame`` as the sensor reports it (the exact frame itself without noise)."""
        return observe(frame, self._noise, self.np_random)

    def _pile_episode(self, pile_seed: int) -> Episode:
        if pile_seed not in self._episodes:
            snap = self._piles.get(pile_seed)
            ep = Episode(snap, self.episode_config, scene=self._piles.scene, camera=self._camera)
            self._camera = ep.camera
            self._episodes[pile_seed] = ep
        return self._episodes[pile_seed]

    def _obs(self) -> dict:
        assert self._view is not None  # set by reset (step checks it first)
        return {"rgb": self._view.rgb.copy(), "depth": self._view.depth_m.copy()}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Picks the target and the pile (``options`` or the environment's RNG) and renders the pile; returns
        (observation, info) with info ``target_g``, ``pile_seed`` and ``camera`` (:meth:`CameraModel.to_dict`)."""
        super().reset(seed=seed)
        options = options or {}
        lo, hi = self.target_range_g
        self.target_g = float(options.get("target_g", self.np_random.uniform(lo, hi)))
        if not np.isfinite(self.target_g) or self.target_g < 0:
            raise ValueError(f"options.target_g: must be a finite mass >= 0 g, got {self.target_g!r}")
        pile_seed = int(options.get("pile_seed", self.np_random.integers(self.pile_seeds)))
        self._episode = self._pile_episode(pile_seed)
        self._view = self._seen(self._episode.frame)
        return self._obs(), {
            "target_g": self.target_g,
            "pile_seed": pile_seed,
            "camera": self._episode.frame.camera.to_dict(),
        }

    def _executed_action(self, action) -> Action:
        """The action as executed: from [-1, 1] when normalised, clipped into the action space and to the
        x, y range that keeps the fingers inside the walls at its width."""
        a = np.asarray(action, dtype=np.float64).reshape(4)
        if self.normalized_actions:
            a = self._action_low + 0.5 * (np.clip(a, -1.0, 1.0) + 1.0) * (self._action_high - self._action_low)
        space = self.episode_config.action_space
        width = float(np.clip(a[2], space.width_min_mm, space.width_max_mm))
        depth = float(np.clip(a[3], space.depth_min_m, space.depth_max_m))
        hx, hy = space.xy_limits_m(self.scene_config.bin, width)
        return Action(float(np.clip(a[0], -hx, hx)), float(np.clip(a[1], -hy, hy)), width, depth)

    def step(self, action):
        """Runs one grasp (``action`` clipped, the executed one in ``info["action"]``); returns (observation,
        ``-|lifted_mass_g - target_g|`` (``-target_g`` where the label is NaN), True, False, info). The
        observation is the view before the grasp; ``info`` is the result's labels without wall timings, plus
        ``target_g`` and ``flagged``."""
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        executed = self._executed_action(action)
        result = self._episode.run(executed, keep_images=False, recorder=self._viewer)
        reward = grasp_reward(result.lifted_mass_g, self.target_g)
        # Wall-clock timings stay out of info (it must be deterministic); see self.last_result.
        self.last_result = result
        info = {k: v for k, v in result.labels().items() if k not in ("wall_time_s", "phase_wall_s")}
        info["target_g"] = self.target_g
        info["flagged"] = result.flagged
        return self._obs(), float(reward), True, False, info

    def render(self):
        """The current pile's exact top-camera RGB (H, W, 3) uint8, before the grasp; None before reset and in
        ``"human"`` mode."""
        if self._episode is None or self.render_mode == "human":
            return None  # human: the viewer shows each step as it runs
        return self._episode.frame.rgb.copy()

    def close(self):
        """Closes the viewer and the shared renderer and drops the cached episodes."""
        if self._viewer is not None:
            self._viewer.close()
        # All episodes share one renderer (the first one made it): close it once.
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        self._episodes.clear()
