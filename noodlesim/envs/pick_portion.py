"""``noodlesim/PickPortion-v0``: a portion per episode, a grasp per step, the scale in the loop.

The multi-grasp task of :mod:`noodlesim.portion` for RL and planning libraries:

- reset(seed, options={"target_g": float, "pile_seed": int}): a pile (made or reused) and an empty tray.
- observation: {"rgb": (H, W, 3) uint8, "depth": (H, W) float32 m, "target_g": (1,), "scale_g": (1,)}:
  the top-down view of the pile as it is now (exact, or through ``sensor_noise`` as in
  ``PickTargetWeight-v0``), the target and the scale's sum so far (the z-stage load readings: never the
  strips' true mass).
- action: Box[x_m, y_m, width_mm, depth_m] (or each in [-1, 1] with ``normalized_actions=True``),
  clipped as in ``PickTargetWeight-v0``.
- step: one grasp; an excess over the remainder is shed (``shed_speed_mm_s``, 0: never), the strips
  held clear go to the tray, the pile resettles. ``portion`` (a :class:`~noodlesim.portion.PortionConfig`)
  sets how, every field but the target (each reset's); the keyword options override its fields. The episode terminates
  when the scale reads within ``tolerance_g`` of the target or above it, and is truncated at
  ``max_grasps``; the reward is 0 until then and -|tray mass - target| (g, the true mass) at the end.
- render_mode: ``"rgb_array"`` only (``render()`` returns the current view's exact RGB frame); through
  ``gymnasium.make``, ``"human"`` gets gymnasium's ``HumanRendering`` of those frames (needs pygame).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from noodlesim.envs.pick_target_weight import PickTargetWeightEnv
from noodlesim.portion import Portion, PortionConfig

import numpy as np
from gymnasium import spaces


class PickPortionEnv(PickTargetWeightEnv):
    """``noodlesim/PickPortion-v0`` (see the module docstring): :class:`PickTargetWeightEnv`'s piles, actions
    and sensor, an episode a portion and a step a grasp. ``portion`` is the template of every reset's
    :class:`~noodlesim.portion.PortionConfig` (:meth:`~noodlesim.portion.PortionConfig.for_target` of the
    reset's target); ``tolerance_g``, ``max_grasps``, ``undershoot`` and ``shed_speed_mm_s`` override its
    fields where not None. Only ``render_mode="rgb_array"`` (or None): a portion's grasps, sheds and
    resettles do not play in the interactive viewer, so ``"human"`` is refused rather than showing nothing.
    (``gymnasium.make(..., render_mode="human")`` does not reach this class with it: gymnasium wraps the
    ``"rgb_array"`` env in its ``HumanRendering``, a pygame window of the views, pygame not installed.)"""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(
        self,
        *args,
        portion: PortionConfig | None = None,
        tolerance_g: float | None = None,
        max_grasps: int | None = None,
        undershoot: float | None = None,
        shed_speed_mm_s: float | None = None,
        **kwargs,
    ):
        super().__init__(*args, **kwargs)
        given: dict[str, Any] = dict(
            tolerance_g=tolerance_g, max_grasps=max_grasps, undershoot=undershoot, shed_speed_mm_s=shed_speed_mm_s
        )
        base = portion if portion is not None else PortionConfig()
        if not isinstance(base, PortionConfig):
            raise TypeError(f"portion: a noodlesim.portion.PortionConfig, got {type(base).__name__}")
        # the template of every reset's portion (its target_g is replaced by the reset's target)
        self.portion_defaults = dataclasses.replace(base, **{k: v for k, v in given.items() if v is not None})
        assert isinstance(self.observation_space, spaces.Dict)
        obs = dict(self.observation_space.spaces)
        obs["target_g"] = spaces.Box(0.0, 10_000.0, (1,), dtype=np.float32)
        obs["scale_g"] = spaces.Box(-10_000.0, 10_000.0, (1,), dtype=np.float32)
        self.observation_space = spaces.Dict(obs)
        self.portion: Portion | None = None

    def _obs(self) -> dict:
        frame = self._view  # the view as the sensor reports it (PickTargetWeightEnv._seen)
        assert frame is not None
        scale = 0.0 if self.portion is None else self.portion.result_.scale_total_g
        return {
            "rgb": frame.rgb.copy(),
            "depth": frame.depth_m.copy(),
            "target_g": np.array([self.target_g], dtype=np.float32),
            "scale_g": np.array([scale], dtype=np.float32),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """As :meth:`PickTargetWeightEnv.reset`, then closes any previous portion and starts one toward the
        target on the pile as settled; the observation adds ``target_g`` and ``scale_g`` (0)."""
        if self.portion is not None:
            self.portion.close()
            self.portion = None
        _, info = super().reset(seed=seed, options=options)
        assert self._episode is not None
        cfg = self.portion_defaults.for_target(self.target_g)
        self.portion = Portion(self._episode.snapshot, cfg, self.episode_config, scene=self._piles.scene)
        self._frame = self._episode.frame
        return self._obs(), info

    def step(self, action):
        """One grasp of the portion (``action`` clipped as in :class:`PickTargetWeightEnv`). Reward 0 until the
        portion ends, then ``-|tray_mass_g - target_g|`` (g); it is truncated when it ends on the grasp budget
        and terminated otherwise. The observation is the next grasp's view (the last one again once the
        portion ends); ``info`` holds the scale readings, ``stop`` and, at the end, ``tray_mass_g``.
        RuntimeError before reset or once the portion is done."""
        if self.portion is None:
            raise RuntimeError("call reset() before step()")
        if self.portion.done:
            raise RuntimeError(f"the portion is done ({self.portion.stop}): call reset()")
        executed = self._executed_action(action)
        grasp = self.portion.grasp(executed)
        done = self.portion.done
        truncated = done and self.portion.stop == "budget"
        terminated = done and not truncated
        if not done:
            self._frame = self.portion.frame
            self._view = self._seen(self._frame)
        result = self.portion.result()
        reward = -abs(result.tray_mass_g - self.target_g) if done else 0.0
        info = {
            "target_g": self.target_g,
            "scale_reading_g": grasp.scale_reading_g,
            "scale_total_g": grasp.scale_total_g,
            "lifted_reading_g": grasp.lifted_reading_g,
            "shed_s": grasp.shed_s,
            "grasps": len(result.grasps),
            "stop": self.portion.stop,
            "action": executed.to_dict(),
            "flagged": grasp.flagged,
        }
        if done:
            info["tray_mass_g"] = result.tray_mass_g
        return self._obs(), float(reward), terminated, truncated, info

    def render(self):
        """The exact top-camera RGB (H, W, 3) uint8 of the current view; None before reset."""
        return None if self.portion is None else self._frame.rgb.copy()

    def close(self):
        """Closes the portion (un-parking its tray strips), then as :meth:`PickTargetWeightEnv.close`."""
        if self.portion is not None:
            self.portion.close()
            self.portion = None
        super().close()
