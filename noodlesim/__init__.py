"""noodlesim: a MuJoCo testbed for picking a target weight of tangled, noodle-like strips from a bin.

Importing the package selects headless EGL rendering unless ``MUJOCO_GL`` is already set: MuJoCo reads
the variable once, when it is first imported, so this must run before ``import mujoco``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.2.0"
