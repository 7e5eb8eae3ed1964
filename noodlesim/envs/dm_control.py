"""The target-weight picking task as a dm_control environment (a ``dm_env.Environment`` with specs).

    from noodlesim.envs import dm_control as nd
    env = nd.load(scene="0.3", pile_seeds=2, random=0)
    timestep = env.reset()                      # observation: rgb (H, W, 3) uint8, depth (H, W) m, target_g
    timestep = env.step([0.0, 0.0, 60.0, 0.02])  # x_m, y_m, width_mm, depth_m: one grasp

dm_control style: :class:`PilePhysics` holds the state (a settled pile per seed, restored exactly, and
the grasp that one ``step`` executes), :class:`PickTargetWeight` the observation, reward and
termination. One environment step is one whole grasp (descend, close, lift, hold: ~0.5-1.5 s
simulated), so ``control.Environment`` runs with ``n_sub_steps=1`` and the physics' ``step`` executes
the pending grasp with :class:`noodlesim.episode.Episode`, the same code as dataset generation. An
episode is one grasp; the reward is ``-|lifted_mass_g - target_g|``, as in the Gymnasium env.

:func:`load_portion` is the multi-grasp task of :mod:`noodlesim.portion` (``PickPortion-v0`` in
Gymnasium): an episode is a portion and a step a grasp (:class:`PortionPhysics` runs it: scale read,
excess shed, held strips to the tray, pile resettled). The observation adds ``scale_g``, the sum of the
z-stage scale readings so far (never the strips' true mass). The reward is 0 until the portion ends and
then ``-|tray mass - target_g|``; the episode ends with discount 0 once the scale reads within the
tolerance or above it, and with discount 1 (a truncation) at the grasp budget::

    env = nd.load_portion(scene="0.3", pile_seeds=2, random=0, portion=PortionConfig(max_grasps=4))
"""

from __future__ import annotations

import collections

import noodlesim  # noqa: F401  (selects headless EGL before dm_control imports mujoco)
from noodlesim.action import Action
from noodlesim.config import DEFAULT_SCENE, SceneConfig, scene_preset
from noodlesim.envs.pick_target_weight import grasp_reward
from noodlesim.episode import Episode, EpisodeConfig, EpisodeResult, FinalState
from noodlesim.io import PileStore
from noodlesim.portion import Portion, PortionConfig
from noodlesim.sensor import observe, sensor_preset

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs


class PilePhysics(dm_mujoco.Physics):
    """The scene's model with one settled pile restored per episode; ``step`` runs the pending grasp."""

    _pending: Action | None  # the grasp set_grasp stored for the next step
    last_result: EpisodeResult | None  # the outcome of the last executed grasp

    @classmethod
    def for_scene(cls, scene_config: SceneConfig, episode_config: EpisodeConfig) -> PilePhysics:
        """A physics of ``scene_config``'s compiled model, no pile loaded yet (:meth:`load_pile`); its grasps
        run with ``episode_config``."""
        from noodlesim.scene import build_scene

        scene = build_scene(scene_config)
        physics = cls.from_model(wrapper.MjModel(scene.model))
        physics._scene = scene
        physics._piles = PileStore(scene=scene)
        physics._episode_config = episode_config
        physics._episodes = {}
        physics._current = None
        physics._pending = None
        physics.last_result = None
        return physics

    @property
    def episode(self) -> Episode:
        """The :class:`~noodlesim.episode.Episode` of the current pile; RuntimeError before the first reset."""
        if self._current is None:
            raise RuntimeError("no pile: the environment must be reset first")
        return self._current

    def load_pile(self, pile_seed: int) -> None:
        """Restores the settled pile of ``pile_seed`` (built once, then kept) into this physics."""
        if pile_seed not in self._episodes:
            snap = self._piles.get(pile_seed)
            camera = next(iter(self._episodes.values())).camera if self._episodes else None
            self._episodes[pile_seed] = Episode(snap, self._episode_config, scene=self._scene, camera=camera)
        self._current = self._episodes[pile_seed]
        self._copy_state(self._current.start_data)
        self._pending = None
        self.last_result = None

    def set_grasp(self, action: Action) -> None:
        """Stores ``action`` as the grasp the next :meth:`step` executes."""
        self._pending = action

    def step(self, nstep: int = 1) -> None:
        """Executes the pending grasp (one environment step), leaving the state at the end of its hold."""
        if self._pending is None:
            return
        final = FinalState()
        self.last_result = self.episode.run(self._pending, keep_images=False, recorder=final)
        self._pending = None
        if final.data is not None:
            self._copy_state(final.data)

    def _copy_state(self, data: mujoco.MjData) -> None:
        mujoco.mj_copyData(self.data.ptr, self.model.ptr, data)

    def close(self) -> None:
        """Closes the renderer the piles' episodes share and drops the episodes."""
        if self._episodes:
            next(iter(self._episodes.values())).camera.close()
        self._episodes.clear()


class PickTargetWeight(base.Task):
    """Observe the pile (top-down RGB-D) and a target mass, make one grasp, be scored by the mass lifted."""

    def __init__(
        self,
        scene_config: SceneConfig,
        episode_config: EpisodeConfig,
        pile_seeds: int,
        target_range_g: tuple[float, float],
        random=None,
        sensor_noise: str = "none",
    ):
        super().__init__(random=random)
        self.sensor_noise = sensor_noise
        self._noise = sensor_preset(sensor_noise, "sensor_noise")  # a ConfigError names the presets
        self._view: tuple | None = None  # (exact frame, as the sensor reported it) of the current view
        lo, hi = target_range_g
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo <= hi):
            raise ValueError(f"target_range_g: must be 0 <= low <= high, got {target_range_g!r}")
        if pile_seeds < 1:
            raise ValueError(f"pile_seeds: must be >= 1, got {pile_seeds}")
        self.scene_config, self.episode_config = scene_config, episode_config
        self.pile_seeds, self.target_range_g = pile_seeds, (float(lo), float(hi))
        self.target_g = float(np.mean(target_range_g))
        self._grasped = False

    def seen(self, frame):
        """``frame`` as the sensor reports it: drawn once per view (from the task's random state, only
        when there is noise) and kept while the view lasts; the exact frame itself without noise."""
        if self._noise.exact:
            return frame
        if self._view is None or self._view[0] is not frame:
            rng = np.random.default_rng(int(self.random.randint(2**31 - 1)))
            self._view = (frame, observe(frame, self._noise, rng))
        return self._view[1]

    def initialize_episode(self, physics: PilePhysics) -> None:
        """Draws the target (uniform over ``target_range_g``) and a pile seed below ``pile_seeds`` from the
        task's random state and restores that pile."""
        self.target_g = float(self.random.uniform(*self.target_range_g))
        physics.load_pile(int(self.random.randint(self.pile_seeds)))
        self._grasped = False
        self._view = None  # a new episode: a new photograph, even of the same pile

    def action_spec(self, physics: PilePhysics) -> specs.BoundedArray:
        """(x_m, y_m, width_mm, depth_m); x and y are clipped per width to keep the fingers inside the bin."""
        space = self.episode_config.action_space
        hx, hy = space.xy_limits_m(self.scene_config.bin, space.width_min_mm)
        return specs.BoundedArray(
            (4,),
            np.float64,
            minimum=[-hx, -hy, space.width_min_mm, space.depth_min_m],
            maximum=[hx, hy, space.width_max_mm, space.depth_max_m],
            name="grasp",
        )

    def observation_spec(self, physics: PilePhysics) -> collections.OrderedDict:
        """rgb (H, W, 3) uint8, depth (H, W) float32 metres along the optical axis, target_g (1,) grams."""
        cam = self.scene_config.camera
        return collections.OrderedDict(
            rgb=specs.Array((cam.height_px, cam.width_px, 3), np.uint8, name="rgb"),
            depth=specs.Array((cam.height_px, cam.width_px), np.float32, name="depth"),  # m along the optical axis
            target_g=specs.Array((1,), np.float64, name="target_g"),
        )

    def before_step(self, action, physics: PilePhysics) -> None:
        """Clips ``action`` (x_m, y_m, width_mm, depth_m) into the action space, x and y to where the fingers
        fit at its width, and sets it as the physics' pending grasp."""
        a = np.asarray(action, dtype=np.float64).reshape(4)
        space = self.episode_config.action_space
        width = float(np.clip(a[2], space.width_min_mm, space.width_max_mm))
        depth = float(np.clip(a[3], space.depth_min_m, space.depth_max_m))
        hx, hy = space.xy_limits_m(self.scene_config.bin, width)
        physics.set_grasp(Action(float(np.clip(a[0], -hx, hx)), float(np.clip(a[1], -hy, hy)), width, depth))
        self._grasped = True

    def get_observation(self, physics: PilePhysics) -> collections.OrderedDict:
        """The top-down view of the pile before the grasp (as the sensor reports it) and the target."""
        frame = self.seen(physics.episode.frame)  # the pile before the grasp: what the robot saw
        return collections.OrderedDict(
            rgb=frame.rgb.copy(), depth=frame.depth_m.copy(), target_g=np.array([self.target_g])
        )

    def get_reward(self, physics: PilePhysics) -> float:
        """``-|lifted_mass_g - target_g|`` (g) of the last grasp; 0 before it, ``-target_g`` where its label is NaN."""
        result: EpisodeResult | None = physics.last_result
        return 0.0 if result is None else grasp_reward(result.lifted_mass_g, self.target_g)

    def get_termination(self, physics: PilePhysics):
        """Discount 0.0 once the grasp has been made (the episode ends), None before."""
        return 0.0 if self._grasped else None


def load(
    scene: str | SceneConfig = DEFAULT_SCENE,
    episode_config: EpisodeConfig | None = None,
    pile_seeds: int = 4,
    target_range_g: tuple[float, float] = (10.0, 80.0),
    random=None,
    sensor_noise: str = "none",
) -> control.Environment:
    """A ``dm_control.rl.control.Environment`` of the task (``scene``: a preset name or a SceneConfig;
    ``random``: a seed or numpy RandomState for targets and pile choice; ``sensor_noise``: a
    :data:`noodlesim.sensor.SENSOR_PRESETS` name for what the observation shows). Piles are built on
    first use."""
    scene_config = scene_preset(scene) if isinstance(scene, str) else scene
    episode_config = episode_config or EpisodeConfig()
    physics = PilePhysics.for_scene(scene_config, episode_config)
    task = PickTargetWeight(
        scene_config, episode_config, pile_seeds, target_range_g, random=random, sensor_noise=sensor_noise
    )
    return control.Environment(physics, task, n_sub_steps=1, time_limit=float("inf"))


class PortionPhysics(PilePhysics):
    """A :class:`PilePhysics` whose step is one grasp of a portion in progress (``portion``)."""

    portion: Portion | None

    @classmethod
    def for_scene(cls, scene_config: SceneConfig, episode_config: EpisodeConfig) -> PortionPhysics:
        """As :meth:`PilePhysics.for_scene`, with no portion in progress."""
        physics = super().for_scene(scene_config, episode_config)
        assert isinstance(physics, PortionPhysics)
        physics.portion = None
        return physics

    def start_portion(self, pile_seed: int, config: PortionConfig) -> None:
        """A new portion on the full settled pile of ``pile_seed``, with an empty tray."""
        self.end_portion()
        self.load_pile(pile_seed)
        self.portion = Portion(self.episode.snapshot, config, self._episode_config, scene=self._scene)
        self._frame = self.episode.frame

    @property
    def frame(self):
        """The view the next grasp is chosen from (after the last grasp: the one before it)."""
        return self._frame

    def step(self, nstep: int = 1) -> None:
        """Executes the pending grasp of the portion; the state is then the resettled pile the next grasp
        starts from (unchanged once the portion is done)."""
        if self._pending is None or self.portion is None or self.portion.done:
            return
        self.portion.grasp(self._pending)
        self._pending = None
        if not self.portion.done:
            ep = self.portion.episode
            self._frame = ep.frame
            self._copy_state(ep.start_data)

    def end_portion(self) -> None:
        """Closes the portion in progress, if any (:meth:`noodlesim.portion.Portion.close`)."""
        if self.portion is not None:
            self.portion.close()
            self.portion = None

    def close(self) -> None:
        """Ends the portion in progress, then closes as :meth:`PilePhysics.close`."""
        self.end_portion()
        super().close()


class PickPortion(PickTargetWeight):
    """Observe the pile, the target and the scale; grasp until the scale reads the target (a portion)."""

    def __init__(self, *args, portion: PortionConfig | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.portion_defaults = portion if portion is not None else PortionConfig()
        if not isinstance(self.portion_defaults, PortionConfig):
            raise TypeError(f"portion: a noodlesim.portion.PortionConfig, got {type(self.portion_defaults).__name__}")

    def initialize_episode(self, physics: PortionPhysics) -> None:  # type: ignore[override]
        """Draws the target (at least 0.1 g) and a pile seed, and starts a portion on that pile with an empty tray."""
        self.target_g = max(float(self.random.uniform(*self.target_range_g)), 0.1)
        physics.start_portion(
            int(self.random.randint(self.pile_seeds)), self.portion_defaults.for_target(self.target_g)
        )
        self._view = None

    def observation_spec(self, physics: PilePhysics) -> collections.OrderedDict:
        """The single-grasp task's spec plus scale_g (1,): the sum of the scale readings so far (g)."""
        spec = super().observation_spec(physics)
        spec["scale_g"] = specs.Array((1,), np.float64, name="scale_g")  # the scale readings' sum so far
        return spec

    def get_observation(self, physics: PortionPhysics) -> collections.OrderedDict:  # type: ignore[override]
        """The view the next grasp is chosen from (as the sensor reports it), the target and the scale's sum."""
        assert physics.portion is not None
        frame = self.seen(physics.frame)
        return collections.OrderedDict(
            rgb=frame.rgb.copy(),
            depth=frame.depth_m.copy(),
            target_g=np.array([self.target_g]),
            scale_g=np.array([physics.portion.result_.scale_total_g]),
        )

    def get_reward(self, physics: PortionPhysics) -> float:  # type: ignore[override]
        """0 until the portion ends, then ``-|tray mass - target_g|`` (g, the tray strips' true mass)."""
        p = physics.portion
        if p is None or not p.done:
            return 0.0
        return -abs(p.result().tray_mass_g - self.target_g)

    def get_termination(self, physics: PortionPhysics):  # type: ignore[override]
        """None while the portion runs; at its end discount 1.0 if the grasp budget ran out (a truncation),
        else 0.0."""
        p = physics.portion
        if p is None or not p.done:
            return None
        return 1.0 if p.stop == "budget" else 0.0  # the budget truncates: the value beyond it is not zero


def load_portion(
    scene: str | SceneConfig = DEFAULT_SCENE,
    episode_config: EpisodeConfig | None = None,
    pile_seeds: int = 4,
    target_range_g: tuple[float, float] = (10.0, 80.0),
    portion: PortionConfig | None = None,
    random=None,
    sensor_noise: str = "none",
) -> control.Environment:
    """The portion task (module docstring) as a ``dm_control.rl.control.Environment``; ``portion`` sets
    every field of each episode's :class:`~noodlesim.portion.PortionConfig` but its target."""
    scene_config = scene_preset(scene) if isinstance(scene, str) else scene
    episode_config = episode_config or EpisodeConfig()
    physics = PortionPhysics.for_scene(scene_config, episode_config)
    task = PickPortion(
        scene_config,
        episode_config,
        pile_seeds,
        target_range_g,
        portion=portion,
        random=random,
        sensor_noise=sensor_noise,
    )
    return control.Environment(physics, task, n_sub_steps=1, time_limit=float("inf"))
