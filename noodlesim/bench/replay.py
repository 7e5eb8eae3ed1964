"""Replaying one benchmark trial: its held-out pile, its executed grasp, its outcome compared exactly.

``noodlesim replay OUT --target-g 30 --trial 4`` (``OUT`` a ``noodlesim bench`` directory) restores
trial 4's pile (from ``OUT/piles``, a ``--pile-cache`` or settled again from its seed; nothing is
written into ``OUT``), runs the grasp
the policy executed there for the 30 g target, and compares what the trial file stored with what the
simulation gives now. ``--video`` films it and ``--viewer`` shows it, as for a dataset sample. It needs
no estimator: the executed action is in the trial file, so a learned policy's trial replays without its
run. Portion trials (several grasps, sheds and tray transfers) are not replayed grasp by grasp.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from noodlesim.bench.config import BenchConfig, BenchError, trial_path
from noodlesim.dataset.replay import ReplayOutcome, differing

#: the trial row's outcome columns that a replay must reproduce
COMPARED = ("lifted_mass_g", "load_mass_g", "n_clear", "n_dangling", "flagged")


@dataclass
class TrialReplay(ReplayOutcome):
    """A benchmark trial's replay: ``stored`` the trial file's row, ``replayed`` the :data:`COMPARED`
    columns as the simulation gives them now."""

    target_g: float = field(kw_only=True)
    trial: int = field(kw_only=True)


def read_trial(out: str | Path, target_g: float, k: int) -> tuple[BenchConfig, dict]:
    """The benchmark's config and trial ``k``'s row for ``target_g``; :class:`BenchError` names the
    option (``--target-g``, ``--trial``) and its allowed values when there is no such trial."""
    out = Path(out)
    try:
        cfg = BenchConfig.from_dict(json.loads((out / "config.json").read_text()))
    except (OSError, ValueError) as e:
        raise BenchError(f"{out}: not a noodlesim bench directory ({out / 'config.json'}: {e})") from e
    targets = [float(t) for t in cfg.targets_g]
    if float(target_g) not in targets:
        raise BenchError(
            f"--target-g: one of this benchmark's targets {', '.join(f'{t:g}' for t in targets)}, got {target_g:g}"
        )
    if not 0 <= k < cfg.trials:
        raise BenchError(f"--trial: must be in [0, {cfg.trials - 1}] (the benchmark's --trials {cfg.trials}), got {k}")
    path = trial_path(out, float(target_g), k)
    if not path.is_file():
        raise BenchError(
            f"{path}: trial {k} of {target_g:g} g has not been run (complete it with noodlesim bench --resume)"
        )
    try:
        row = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise BenchError(f"{path}: unreadable trial file ({e})") from e
    return cfg, row


def replay_trial(
    out: str | Path,
    target_g: float,
    k: int,
    pile_cache: str | Path | None = None,
    video: str | Path | None = None,
    every: int = 5,
    viewer: Callable | None = None,
) -> TrialReplay:
    """Re-simulates trial ``k`` of ``target_g`` in the benchmark directory ``out`` (:class:`TrialReplay`).
    ``video``: film the side camera every ``every`` steps; ``viewer``: an episode recorder that watches it
    (:class:`noodlesim.viewer.ViewerRecorder`)."""
    import noodlesim
    from noodlesim.action import Action
    from noodlesim.bench.run import pile_snapshot
    from noodlesim.dataset.replay import SideRecorder, tee, write_video
    from noodlesim.episode import Episode, EpisodeConfig

    out = Path(out)
    cfg, row = read_trial(out, target_g, k)
    if cfg.policy == "portion":
        raise BenchError(
            f"--trial: {out} is a portion benchmark; a portion is several grasps with sheds and tray transfers, "
            "and replay re-runs single grasps (paper, tolerance, robust, random, oracle)"
        )
    if not all(isinstance(row.get(f), float | int) for f in ("x_m", "y_m", "width_mm", "depth_m")):
        raise BenchError(
            f"--trial: trial {k} of {target_g:g} g executed no grasp (flagged: {row.get('warnings', '{}')})"
        )
    notes = []
    if problem := noodlesim.numpy_kernel_problem():
        notes.append(problem)
    snap = pile_snapshot(out, cfg, k, pile_cache, keep=False)
    if snap.pile_config.seed != row.get("pile_seed"):
        raise BenchError(f"pile {k}: seed {snap.pile_config.seed} is not the trial's pile_seed {row.get('pile_seed')}")
    action = Action(float(row["x_m"]), float(row["y_m"]), float(row["width_mm"]), float(row["depth_m"]))
    recorder = SideRecorder(every) if video is not None else None
    try:
        with Episode(snap, EpisodeConfig(fidelity=cfg.fidelity, lifted_label=cfg.lifted_label)) as ep:
            r = ep.run(action, recorder=tee(recorder, viewer))
            timestep_s = float(ep.scene.model.opt.timestep)
    finally:
        if recorder is not None:
            recorder.close()
    replayed = {
        "lifted_mass_g": float(r.lifted_mass_g),
        "load_mass_g": float(r.load_mass_g),
        "n_clear": int(r.n_clear),
        "n_dangling": int(r.n_dangling),
        "flagged": bool(r.flagged),
    }
    compared = [name for name in COMPARED if name in row]  # rows of older runs may lack a column
    res = TrialReplay(row, replayed, differing(compared, row, replayed), notes, target_g=float(target_g), trial=k)
    if recorder is not None:
        assert video is not None
        title = f"{cfg.policy}, {target_g:g} g, trial {k}: lifted {r.lifted_mass_g:.2f} g"
        res.video, kind = write_video(recorder.frames, Path(video), recorder.fps(timestep_s), title)
        res.frames = len(recorder.frames)
        if kind != "mp4" and Path(video).suffix.lower() != ".png":
            res.notes.append(f"no mp4 encoder available: wrote key frames to {res.video}")
    return res
