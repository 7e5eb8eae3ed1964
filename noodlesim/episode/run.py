"""The C MuJoCo stepper: :class:`Episode` runs grasps on one pile snapshot (full or local fidelity)."""

from __future__ import annotations

import contextlib
import time

from noodlesim import snapshot as snapshot_mod
from noodlesim.action import Action
from noodlesim.episode.config import EpisodeConfig, EpisodeResult
from noodlesim.episode.labels import grasp_labels
from noodlesim.episode.local import active_strips, local_scene
from noodlesim.episode.plan import GraspPlan, plan_grasp
from noodlesim.rendering import RgbdCamera
from noodlesim.scene import GRIPPER_PREFIX, Scene

import mujoco
import numpy as np


@contextlib.contextmanager
def grasp_solver_options(model: mujoco.MjModel, config: EpisodeConfig):
    """The episode's solver tolerance and time step (``config``, where not None) on ``model`` while the
    block runs, the model's own again afterwards: a scene's model is shared with later episodes and
    with pile settling, which needs the tighter tolerance."""
    saved = model.opt.tolerance, model.opt.timestep
    try:
        if config.solver_tolerance is not None:
            model.opt.tolerance = config.solver_tolerance
        if config.timestep_s is not None:
            model.opt.timestep = config.timestep_s
        yield model
    finally:
        model.opt.tolerance, model.opt.timestep = saved


class FinalState:
    """A recorder for :meth:`Episode.run` that keeps the episode's own scene and data, so that after the
    run they hold the state at the end of the hold (``scene`` and ``data`` stay None if no step ran)."""

    def __init__(self) -> None:
        self.scene: Scene | None = None
        self.data: mujoco.MjData | None = None

    def __call__(self, phase: str, scene: Scene, data: mujoco.MjData) -> None:
        """Called after every simulated step: keeps the episode's scene and data (not copies)."""
        self.scene, self.data = scene, data


class Episode:
    """Runs grasp episodes on one pile snapshot. Reuses the compiled full model and the renderer.

    The steps of :meth:`run` are public for other steppers (:class:`noodlesim.warp_episodes.WarpEpisodes`
    runs the same grasps in MuJoCo Warp): :meth:`plan`, :attr:`start_data` and :meth:`start_state` give
    a world's commanded grasp and start state, :meth:`result` its labels from the state at the end of
    its hold."""

    def __init__(
        self,
        snap: snapshot_mod.Snapshot,
        config: EpisodeConfig | None = None,
        scene: Scene | None = None,
        camera: RgbdCamera | None = None,
    ):
        self.snapshot = snap
        self.config = config or EpisodeConfig()
        self.scene, self._data0 = snapshot_mod.restore(snap, scene)
        self._own_camera = camera is None
        self.camera = camera or RgbdCamera(self.scene.model, self.scene.config.camera)
        self.frame = self.camera.render(self._data0)
        pos = self.scene.vertex_positions(self._data0)
        self.pile_top_z_m = float(pos[..., 2].max()) if pos.size else 0.0
        m = self.scene.model
        self.gripper_mass_kg = float(m.body_subtreemass[m.body(f"{GRIPPER_PREFIX}carriage_z").id])

    @property
    def start_data(self) -> mujoco.MjData:
        """The pile's state as restored, before any grasp (every run starts from a copy; do not step it)."""
        return self._data0

    def close(self) -> None:
        """Frees the renderer if this episode made it (a camera passed in is left open)."""
        if self._own_camera:
            self.camera.close()

    def __enter__(self) -> Episode:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def plan(self, action: Action, keep_images: bool = True) -> GraspPlan:
        """The grasp's heights from the depth image and its commanded (z, width) for every time step."""
        return plan_grasp(
            self.frame,
            action,
            self.config,
            self.scene.config,
            self.pile_top_z_m,
            self.scene.model.opt.timestep,
            keep_images,
        )

    def start_state(self, scene: Scene, data: mujoco.MjData, plan: GraspPlan) -> dict[str, int]:
        """Puts the open gripper above the grasp in ``data`` (pile state as restored); returns the
        actuator ids by name (stage_x, stage_y, stage_z, width)."""
        m = scene.model
        p = GRIPPER_PREFIX
        action = plan.action
        act = {name: m.actuator(p + name).id for name in ("stage_x", "stage_y", "stage_z", "width")}
        jq = {
            name: m.jnt_qposadr[m.joint(p + name).id]
            for name in ["stage_x", "stage_y", "stage_z"] + [f"finger_{k}" for k in range(6)]
        }
        gripper_dofs = [m.jnt_dofadr[m.joint(p + name).id] for name in jq]
        data.qpos[jq["stage_x"]], data.qpos[jq["stage_y"]], data.qpos[jq["stage_z"]] = (
            action.x_m,
            action.y_m,
            plan.approach_z_m,
        )
        for k in range(6):
            data.qpos[jq[f"finger_{k}"]] = action.width_mm / 2000.0
        data.qvel[gripper_dofs] = 0.0
        data.qacc_warmstart[gripper_dofs] = 0.0
        data.ctrl[act["stage_x"]], data.ctrl[act["stage_y"]] = action.x_m, action.y_m
        data.ctrl[act["stage_z"]], data.ctrl[act["width"]] = plan.approach_z_m, action.width_mm
        mujoco.mj_forward(m, data)
        return act

    def run(self, action: Action, keep_images: bool = True, recorder=None) -> EpisodeResult:
        """Runs one grasp from a copy of the restored pile state and returns its labels and flags.

        ``action`` is validated first (:class:`~noodlesim.action.ActionError` if outside the action space).
        ``keep_images``: the result holds the top-down frame and the crop (else None). ``recorder``: called
        as ``recorder(phase_name, scene, data)`` after every simulated step (with ``local`` fidelity,
        ``scene`` is the sub-model). A MuJoCo FatalError is not raised: the result is flagged, labels NaN.
        """
        cfg = self.config
        full = self.scene
        t_start = time.perf_counter()
        phases: dict[str, float] = {}

        t = time.perf_counter()
        plan = self.plan(action, keep_images)
        phases["observe"] = time.perf_counter() - t

        t = time.perf_counter()
        if cfg.fidelity == "full":
            scene = full
            data = mujoco.MjData(full.model)
            mujoco.mj_copyData(data, full.model, self._data0)
        else:
            mask = active_strips(full, self._data0, plan.action, plan.target_z_m, cfg.local_margin_m, cfg.local_below_m)
            # Frozen strips matter only where the moving ones can reach them: within a strip length
            # of the finger cylinder. Farther ones are left out (they only cost collision checks).
            keep = active_strips(
                full, self._data0, plan.action, -np.inf, cfg.local_margin_m + full.config.strip.length_m, 0.0
            )
            scene, data = local_scene(full, self._data0, mask, keep)
        m = scene.model
        phases["build"] = time.perf_counter() - t

        force_samples: list[float] = []
        unstable = False
        fatal = None
        with grasp_solver_options(m, cfg):
            act = self.start_state(scene, data, plan)
            try:
                k = 0
                for name, steps in plan.phases:
                    t0 = time.perf_counter()
                    for _ in range(steps):
                        data.ctrl[act["stage_z"]] = plan.ctrl_z_m[k]
                        data.ctrl[act["width"]] = plan.ctrl_width_mm[k]
                        mujoco.mj_step(m, data)
                        if plan.measure[k]:
                            force_samples.append(float(data.actuator_force[act["stage_z"]]))
                        if recorder is not None:
                            recorder(name, scene, data)
                        k += 1
                    if not np.all(np.isfinite(data.qpos)):
                        unstable = True
                    phases[name] = time.perf_counter() - t0
            except mujoco.FatalError as e:
                # Kept and flagged, never dropped: the labels of a failed simulation are NaN.
                fatal = " ".join(str(e).split())[:400]
                unstable = True
        return self.result(plan, scene, data, act, force_samples, unstable, fatal, phases, t_start, keep_images)

    def result(
        self,
        plan: GraspPlan,
        scene: Scene,
        data: mujoco.MjData,
        act: dict[str, int],
        force_samples: list[float],
        unstable: bool,
        fatal: str | None,
        phases: dict[str, float],
        t_start: float,
        keep_images: bool,
    ) -> EpisodeResult:
        """Both labels and the flags from the state at the end of the hold (``data``) and the z-stage
        forces (N) sampled over the measuring window (:func:`noodlesim.episode.labels.grasp_labels`)."""
        labels = grasp_labels(
            scene,
            data,
            force_samples,
            unstable,
            fatal,
            pile_top_z_m=self.pile_top_z_m,
            clear_margin_m=self.config.clear_margin_m,
            gripper_mass_kg=self.gripper_mass_kg,
            pile_mass_g=1e3 * float(self.scene.strip_mass_kg.sum()),
            lifted_label=self.config.lifted_label,
        )
        assert scene.strip_ids is not None  # set by Scene.__post_init__
        return EpisodeResult(
            action=plan.action,
            fidelity=self.config.fidelity,
            lifted_mass_g=labels.lifted_mass_g,
            load_mass_g=labels.load_mass_g,
            n_clear=labels.n_clear,
            n_dangling=labels.n_dangling,
            dangling_mass_g=labels.dangling_mass_g,
            surface_z_m=plan.surface_z_m,
            target_z_m=plan.target_z_m,
            depth_clamped=plan.depth_clamped,
            final_width_mm=float(data.actuator_length[act["width"]]),
            warnings=labels.warnings,
            unstable=labels.unstable,
            n_simulated_strips=int(len(scene.strip_ids)),
            sim_time_s=float(data.time - self._data0.time),
            wall_time_s=time.perf_counter() - t_start,
            phase_wall_s=phases,
            frame=self.frame if keep_images else None,
            crop=plan.crop,
        )


def run_episode(snap: snapshot_mod.Snapshot, action: Action, config: EpisodeConfig | None = None) -> EpisodeResult:
    """Convenience: one episode on a snapshot (compiles the model; use :class:`Episode` for many)."""
    with Episode(snap, config) as ep:
        return ep.run(action)
