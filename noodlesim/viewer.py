"""MuJoCo's interactive viewer on piles and grasp episodes (a desktop with a display).

- :func:`view_snapshot`: a pile snapshot in the managed viewer, its physics running live from the stored
  state (double-click a strip to select it, Ctrl + right-drag to pull it; space pauses). ``noodlesim view``.
- :class:`ViewerRecorder`: an episode recorder (``Episode.run(..., recorder=...)``) that shows the grasp
  in a passive viewer as it is simulated, at most at ``speed`` times real time. ``noodlesim replay
  --viewer`` and the Gymnasium env's ``render_mode="human"``.

The viewer needs a display (GLFW): :func:`display_problem` says why there is none, before anything is
simulated. Headless machines film a replay instead (``noodlesim replay --video``). On macOS the passive
viewer needs the script to run under ``mjpython`` (MuJoCo's launcher); the managed one does not.

The passive viewer is given copies: its own ``MjModel`` and an ``MjData`` that the episode's state is
copied into at every update. Its panels (model options) and mouse perturbations act on those copies
only, so watching an episode cannot change it: a replay watched in the viewer reproduces its labels as
one without does. (MuJoCo's passive viewer otherwise writes the UI's option changes into the model it
was given, and clears and sets ``xfrc_applied`` of the data at every sync.)
"""

from __future__ import annotations

import copy
import os
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import mujoco


class ViewerError(RuntimeError):
    """No interactive viewer can open here (no display, or macOS without mjpython)."""


def display_problem(
    environ: Mapping[str, str] | None = None, platform: str | None = None, passive: bool = True
) -> str | None:
    """Why MuJoCo's viewer cannot open a window here, or None. ``passive``: the viewer that follows a
    simulation run by this process (replay, env), which macOS allows only under ``mjpython``."""
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if plat.startswith("linux") and not env.get("DISPLAY") and not env.get("WAYLAND_DISPLAY"):
        return (
            "no display: DISPLAY and WAYLAND_DISPLAY are unset (a headless machine or an ssh session "
            "without -X); film it instead with `noodlesim replay DIR --sample K --video out.mp4`"
        )
    if plat == "darwin" and passive and not _under_mjpython():
        return "on macOS the passive viewer needs MuJoCo's launcher: run the command under `mjpython`"
    return None


def _under_mjpython() -> bool:
    import mujoco.viewer

    return isinstance(getattr(mujoco.viewer, "_MJPYTHON", None), mujoco.viewer._MjPythonBase)


def require_display(passive: bool = True) -> None:
    """Raises :class:`ViewerError` with :func:`display_problem`'s reason, if any."""
    if problem := display_problem(passive=passive):
        raise ViewerError(problem)


def view_snapshot(path: str | Path) -> None:
    """Opens the pile snapshot ``path`` (``noodlesim pile``'s ``.npz``, or a dataset's
    ``piles/pile-NNNNNN.npz``) in MuJoCo's managed viewer, restored bit for bit; returns when the window
    is closed. Raises :class:`ViewerError` without a display and ``noodlesim.snapshot.SnapshotError``
    for a file that is not a snapshot."""
    from noodlesim import snapshot

    require_display(passive=False)
    scene, data = snapshot.restore(snapshot.load(path))
    import mujoco.viewer

    mujoco.viewer.launch(scene.model, data)


class ViewerRecorder:
    """Shows an episode in a passive viewer as it runs: an ``Episode.run`` recorder.

    Every ``every`` physics steps the viewer is synced with the episode's ``MjData``, no faster than
    ``speed`` times real time (simulated seconds per wall second; the 150-strip pile simulates slower
    than real time on one core, so it runs as fast as it computes). The overlay names the episode's
    phase and simulated time. A local-fidelity episode simulates a model of its own: the window is
    opened again for it; the next episode on the same model (a Gymnasium env's next step) reuses the
    window. Once the window is closed the episodes run on, unseen, and their labels are the same.
    :meth:`hold` keeps the window open on the last frame until the user closes it.
    """

    def __init__(self, speed: float = 1.0, every: int = 5, title: str = "", launch: Callable[..., Any] | None = None):
        if not (speed > 0 and speed < float("inf")):
            raise ValueError(f"speed: must be a number > 0 (times real time), got {speed!r}")
        if int(every) != every or every < 1:
            raise ValueError(f"every: must be an integer >= 1 (steps), got {every!r}")
        self.speed, self.every, self.title = float(speed), int(every), title
        self._launch = launch
        self._handle: Any = None
        self._model: Any = None  # the episode's model the window was opened for
        self._view_model: Any = None
        self._view_data: Any = None
        self._step = 0
        self._clock: tuple[float, float] | None = None  # (wall s, simulated s) when pacing started
        self._last_time_s = float("-inf")  # simulated time of the last update
        self.closed_by_user = False
        self.syncs = 0

    def _open(self, model, data) -> None:
        self.close()
        launch = self._launch
        if launch is None:
            from mujoco import viewer  # imports GLFW: only once a window is wanted

            launch = viewer.launch_passive
        self._view_model = copy.copy(model)  # the viewer's own: its panels cannot touch the episode's
        self._view_data = mujoco.MjData(self._view_model)
        mujoco.mj_copyData(self._view_data, self._view_model, data)
        self._handle = launch(self._view_model, self._view_data, show_left_ui=False, show_right_ui=False)
        self._model = model
        self._clock = (time.perf_counter(), float(data.time))
        self._last_time_s = float("-inf")

    def __call__(self, phase: str, scene, data) -> None:
        """Called after every simulated step: shows every ``every``-th state in the viewer (a window per
        model), at most ``speed`` times real time; does nothing once the user has closed it."""
        if self.closed_by_user:
            return
        self._step += 1
        if self._step % self.every:
            return
        if scene.model is not self._model:
            self._open(scene.model, data)
        handle = self._handle
        if not handle.is_running():
            self.closed_by_user = True
            return
        assert self._clock is not None  # set by _open
        if float(data.time) <= self._last_time_s:  # a new episode from its snapshot: pace from here
            self._clock = (time.perf_counter(), float(data.time))
        self._last_time_s = float(data.time)
        wall0, sim0 = self._clock
        ahead_s = (float(data.time) - sim0) / self.speed - (time.perf_counter() - wall0)
        if ahead_s > 0:
            time.sleep(ahead_s)
        with handle.lock():
            mujoco.mj_copyData(self._view_data, self._view_model, data)
        handle.set_texts((None, None, f"{self.title}  {phase}".strip(), f"t = {float(data.time):.3f} s"))
        handle.sync()
        self.syncs += 1

    def hold(self, poll_s: float = 0.05) -> None:
        """Waits until the user closes the window (returns at once if it is not open)."""
        while self._handle is not None and not self.closed_by_user and self._handle.is_running():
            time.sleep(poll_s)

    def close(self, timeout_s: float = 5.0) -> None:
        """Closes the window and waits (at most ``timeout_s``) for the viewer's thread to let go of it:
        a process that exits while that thread still tears the window down crashes in GLFW."""
        if self._handle is not None:
            handle, self._handle = self._handle, None
            handle.close()
            _wait_released(handle, timeout_s)
            self._model = self._view_model = self._view_data = None


def _wait_released(handle: Any, timeout_s: float) -> None:
    """Waits until the passive viewer behind ``handle`` has been destroyed. MuJoCo's ``Handle`` holds its
    simulate object by a weak reference (``_sim``), which dies once the viewer's thread has finished;
    a handle without one (another MuJoCo, a test's fake) returns at once."""
    ref = getattr(handle, "_sim", None)
    if not callable(ref):
        return
    deadline = time.perf_counter() + timeout_s
    while ref() is not None and time.perf_counter() < deadline:
        time.sleep(0.02)
