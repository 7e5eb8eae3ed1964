"""``noodlesim replay DIR --sample K``: re-simulate one stored sample and compare its labels.

The sample's pile snapshot is restored into a freshly compiled model of the dataset's scene config,
its stored action is run with the dataset's episode config, and every deterministic column (labels,
flags, heights, simulated time, the crop PNGs' bytes) is compared for exact equality: on the same
machine and versions they are bit-identical. Differences of MuJoCo version, noodlesim version, asset
or model hash, or a pile file whose sha256 is not the recorded one, are stated up front; a model hash
mismatch makes exact replay impossible (the snapshot would not even restore) and is an error.

Optionally the episode is filmed from the scene's ``side`` camera (gripper visible), one frame every
``every`` physics steps: an ``.mp4`` (cv2.VideoWriter, mp4v) or, for a ``.png`` path, a strip of key
frames.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from noodlesim import io
from noodlesim.dataset import schema
from noodlesim.dataset.generate import (
    GenerationError,
    asset_changes,
    config_from_info,
    dataset_action,
    read_info,
)
from noodlesim.sample import SampleRow

import numpy as np
import pyarrow.parquet as pq

if TYPE_CHECKING:
    from noodlesim.rendering import RgbdCamera

# Compared for exact equality (everything deterministic that the episode produces).
COMPARED = (
    "lifted_mass_g",
    "load_mass_g",
    "n_clear",
    "n_dangling",
    "dangling_mass_g",
    "surface_z_m",
    "target_z_m",
    "depth_clamped",
    "final_width_mm",
    "flagged",
    "unstable",
    "warnings",
    "n_simulated_strips",
    "sim_time_s",
    "crop_rgb_png",
    "crop_depth_png",
)


class ReplayError(RuntimeError):
    """The sample cannot be replayed here (missing, or made with a different model); says why."""


@dataclass
class ReplayOutcome:
    """What a replay found: ``stored`` what was recorded, ``replayed`` what the simulation gives now, the
    names of the compared columns that ``differences`` (NaN equals NaN), ``notes`` to show, and the video
    written (``video``, ``frames``) if one was asked for."""

    stored: Any
    replayed: Any
    differences: list[str]
    notes: list[str] = field(default_factory=list)
    video: Path | None = None
    frames: int = 0

    @property
    def reproduced(self) -> bool:
        """Whether every compared column came out equal."""
        return not self.differences


@dataclass
class ReplayResult(ReplayOutcome):
    """A dataset sample's replay: ``stored`` the row as read from its shard, ``replayed`` the row the
    episode gives now, with the stored row's context (indices, seeds, action, sampler)."""

    sample_index: int = field(kw_only=True)


def differing(columns, stored, replayed) -> list[str]:
    """The ``columns`` whose stored and replayed values differ (NaN equals NaN)."""
    return [name for name in columns if not same_value(stored[name], replayed[name])]


def same_value(a, b) -> bool:
    """``a == b``, with a float NaN equal to a float NaN."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def read_sample(root: str | Path, k: int) -> tuple[dict, SampleRow]:
    """(info, row) of sample ``k``, read straight from its shard; ReplayError if ``root`` is no dataset
    (or its ``meta/info.json`` is unreadable), ``k`` is out of range, or its shard is missing or corrupt."""
    try:
        info = read_info(root)
        cfg = config_from_info(info)
    except GenerationError as e:
        raise ReplayError(str(e)) from e
    if not 0 <= k < cfg.samples:
        raise ReplayError(
            f"--sample: must be in [0, {cfg.samples - 1}] (the dataset has {cfg.samples} samples), got {k}"
        )
    lay = schema.Layout(root)
    path = lay.shard(k // cfg.samples_per_shard)
    if not path.exists():
        raise ReplayError(f"{path}: missing (sample {k} not generated yet; generate --resume completes it)")
    try:
        rows = pq.read_table(path).to_pylist()
    except Exception as e:  # noqa: BLE001
        raise ReplayError(f"{path}: unreadable ({type(e).__name__}: {e}); run noodlesim validate") from e
    match = [r for r in rows if r["sample_index"] == k]
    if len(match) != 1:
        raise ReplayError(f"{path}: holds {len(match)} rows for sample {k}; run noodlesim validate")
    try:
        return info, SampleRow.from_arrow(match[0])
    except KeyError as e:
        raise ReplayError(
            f"{path}: no column {e} (schema v{info.get('schema_version')}?); run noodlesim validate"
        ) from e


class SideRecorder:
    """Episode recorder: renders the side camera every ``every`` steps (a new camera per model, since
    local-fidelity episodes simulate a model of their own)."""

    def __init__(self, every: int = 5, width_px: int = 480, height_px: int = 360):
        self.every, self.width_px, self.height_px = every, width_px, height_px
        self.frames: list[tuple[str, float, np.ndarray]] = []
        self._step = 0
        self._cam: RgbdCamera | None = None
        self._model = None

    def __call__(self, phase: str, scene, data) -> None:
        """Called after every simulated step: keeps (phase, simulated time s, (H, W, 3) uint8 RGB) every
        ``every`` steps."""
        from noodlesim.rendering import RgbdCamera

        self._step += 1
        if self._step % self.every:
            return
        if scene.model is not self._model:
            self.close()
            self._cam = RgbdCamera(
                scene.model,
                scene.config.camera,
                name="side",
                hide_gripper=False,
                width_px=self.width_px,
                height_px=self.height_px,
            )
            self._model = scene.model
        # made above for this model (a recorder called again after close() fails here, as it did)
        self.frames.append((phase, float(data.time), cast(RgbdCamera, self._cam).render(data).rgb))

    def close(self) -> None:
        """Frees the side camera's renderer; the frames are kept."""
        if self._cam is not None:
            self._cam.close()
            self._cam = None

    def fps(self, timestep_s: float) -> float:
        """The frame rate that plays the frames at simulated speed: one frame per ``every`` steps of ``timestep_s``."""
        return 1.0 / (self.every * timestep_s)


def tee(*recorders: Callable | None) -> Callable | None:
    """One episode recorder that calls each of ``recorders`` (None ones left out) in turn; None if none."""
    watchers = [r for r in recorders if r is not None]
    if not watchers:
        return None

    def record(phase: str, scene, data) -> None:
        for w in watchers:
            w(phase, scene, data)

    return record


def _label(img: np.ndarray, text: str) -> np.ndarray:
    import cv2

    out = np.ascontiguousarray(img[..., ::-1])  # BGR for cv2
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return out


def write_video(frames: list[tuple[str, float, np.ndarray]], path: Path, fps: float, title: str) -> tuple[Path, str]:
    """An mp4 (or a key-frame PNG strip if ``path`` ends in .png or no mp4 encoder is available)."""
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    if not frames:
        raise ReplayError("no frames recorded")
    h, w = frames[0][2].shape[:2]
    if path.suffix.lower() != ".png":
        # VideoWriter_fourcc exists at runtime but opencv's stubs list only VideoWriter.fourcc
        vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))  # type: ignore[attr-defined]
        if vw.isOpened():
            for phase, t, img in frames:
                vw.write(_label(img, f"{title}  {phase}  t={t:.2f} s"))
            vw.release()
            return path, "mp4"
        path = path.with_suffix(".png")
    keys = [frames[i] for i in np.linspace(0, len(frames) - 1, min(8, len(frames))).round().astype(int)]
    tiles = [_label(img, f"{phase} {t:.2f}s") for phase, t, img in keys]
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % 4)
    grid = np.concatenate([np.concatenate(tiles[i : i + 4], axis=1) for i in range(0, len(tiles), 4)], axis=0)
    cv2.imwrite(str(path), grid)
    return path, "png strip"


def replay(
    root: str | Path, k: int, video: str | Path | None = None, every: int = 5, viewer: Callable | None = None
) -> ReplayResult:
    """Re-simulates sample ``k`` of the dataset ``root`` from its pile snapshot and stored action and
    compares the labels (:class:`ReplayResult`). ``video``: also film the side camera every ``every``
    steps into an mp4 (or a PNG strip). ``viewer``: an episode recorder that watches the grasp as it
    runs, such as :class:`noodlesim.viewer.ViewerRecorder` (it must not change the simulation)."""
    import noodlesim
    from noodlesim import snapshot
    from noodlesim.episode import Episode
    from noodlesim.scene import build_scene

    import mujoco

    lay = schema.Layout(root)
    info, row = read_sample(root, k)
    cfg = config_from_info(info)
    notes = []
    if info.get("mujoco_version") != mujoco.__version__:
        notes.append(f"MuJoCo differs: dataset {info.get('mujoco_version')}, here {mujoco.__version__}")
    if info.get("noodlesim_version") != noodlesim.__version__:
        notes.append(f"noodlesim differs: dataset {info.get('noodlesim_version')}, here {noodlesim.__version__}")
    changed = asset_changes(info.get("asset_hashes", {}))
    if changed:
        notes.append(f"asset files differ from the dataset's: {', '.join(changed[:8])}")
    if cfg.episode.lifted_label == "clear":
        notes.append(
            "the dataset's body-mass label counts every strip clear of the pile (lifted_label clear: made "
            "before the carried label, or with --lifted-label clear); replayed under the same rule"
        )
    if problem := noodlesim.numpy_kernel_problem():
        notes.append(problem)
    scene = build_scene(cfg.scene)
    if scene.model_hash != info.get("model_hash"):
        raise ReplayError(
            f"model hash differs: dataset {str(info.get('model_hash'))[:12]} (MuJoCo {info.get('mujoco_version')}, "
            f"noodlesim {info.get('noodlesim_version')}), this installation {scene.model_hash[:12]} (MuJoCo "
            f"{mujoco.__version__}, noodlesim {noodlesim.__version__}): the compiled model is not the one that made "
            "the dataset, so its samples cannot be replayed exactly" + (f" ({'; '.join(notes)})" if notes else "")
        )
    p = row.pile_index
    try:
        pile_meta = json.loads(lay.pile_json(p).read_text())
    except (OSError, ValueError) as e:
        raise ReplayError(f"{lay.pile_json(p)}: unreadable ({e})") from e
    sha = io.sha256_file(lay.pile_npz(p)) if lay.pile_npz(p).exists() else None
    if sha != pile_meta.get("sha256", {}).get("npz"):
        raise ReplayError(
            f"{lay.pile_npz(p)}: sha256 {str(sha)[:12]} is not the recorded "
            f"{str(pile_meta.get('sha256', {}).get('npz'))[:12]}: the pile snapshot was changed"
        )
    try:
        snap = snapshot.load(lay.pile_npz(p))
    except snapshot.SnapshotError as e:
        raise ReplayError(str(e)) from e
    action = row.action
    sampler, drawn = dataset_action(cfg, k)
    if action != drawn:
        notes.append(
            f"the stored action is not the one its sample_seed draws with the {sampler} sampler "
            "(replaying the stored one)"
        )
    if row.action_sampler != sampler:
        notes.append(f"the row says action_sampler {row.action_sampler!r}, its config draws it with {sampler!r}")
    recorder = SideRecorder(every) if video is not None else None
    try:
        with Episode(snap, cfg.episode, scene=scene) as ep:
            result = ep.run(action, recorder=tee(recorder, viewer))
    finally:
        if recorder is not None:
            recorder.close()
    replayed = SampleRow.from_episode(row.context, result)
    out = ReplayResult(row, replayed, differing(COMPARED, row, replayed), notes, sample_index=k)
    if recorder is not None:
        assert video is not None  # the recorder is made only for a video
        title = f"sample {k}: lifted {result.lifted_mass_g:.2f} g"
        out.video, kind = write_video(recorder.frames, Path(video), recorder.fps(scene.model.opt.timestep), title)
        out.frames = len(recorder.frames)
        if kind != "mp4" and Path(video).suffix.lower() != ".png":
            out.notes.append(f"no mp4 encoder available: wrote key frames to {out.video}")
    return out
