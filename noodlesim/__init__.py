"""noodlesim: a MuJoCo testbed for picking a target weight of tangled, noodle-like strips from a bin.

Importing the package selects headless EGL rendering unless ``MUJOCO_GL`` is already set: MuJoCo reads
the variable once, when it is first imported, so this must run before ``import mujoco``. It also
registers the Gymnasium environments ``noodlesim/PickTargetWeight-v0`` (one grasp) and
``noodlesim/PickPortion-v0`` (a portion of several grasps) lazily: an environment's module is imported
only by ``gymnasium.make``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.3.0"

ENV_ID = "noodlesim/PickTargetWeight-v0"
PORTION_ENV_ID = "noodlesim/PickPortion-v0"


def _register_env() -> None:
    import gymnasium

    entry_points = {
        ENV_ID: "noodlesim.envs.pick_target_weight:PickTargetWeightEnv",
        PORTION_ENV_ID: "noodlesim.envs.pick_portion:PickPortionEnv",
    }
    for env_id, entry_point in entry_points.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


_register_env()
