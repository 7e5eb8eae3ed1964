"""Gymnasium environments. ``import noodlesim.envs`` registers ``noodlesim/PickTargetWeight-v0``."""

import gymnasium

from noodlesim.envs.pick_target_weight import PickTargetWeightEnv

if "noodlesim/PickTargetWeight-v0" not in gymnasium.registry:
    gymnasium.register(id="noodlesim/PickTargetWeight-v0",
                       entry_point="noodlesim.envs.pick_target_weight:PickTargetWeightEnv")

__all__ = ["PickTargetWeightEnv"]
