"""Pile snapshots: the full integration state of a settled pile, restorable bit for bit.

A snapshot is one ``.npz`` file (readable with plain numpy) holding
- ``state``: ``mj_getState(..., mjSTATE_INTEGRATION)``, i.e. time, qpos, qvel, act, ctrl, warm-start
  accelerations, applied forces, mocap, equality activations, plugin state and ``mjData.plastic``
  (the rods' reference frames and twist), so a restored pile continues exactly as the original;
- ``scene_config`` and ``pile_config``: the resolved configs as JSON;
- ``model_hash``: SHA-256 of the compiled model, checked on restore;
- ``mujoco_version``, ``settle_report`` (JSON) and ``format_version``.
Files are written atomically (:func:`noodlesim.io.atomic_write`): an interrupted save leaves no half file.
"""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path

from noodlesim.config import MATERIAL_FIELDS, ConfigError, PileConfig, SceneConfig, from_dict
from noodlesim.io import atomic_write, normalize_zip
from noodlesim.scene import Scene, build_scene

import mujoco
import numpy as np

FORMAT_VERSION = 1
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


class SnapshotError(RuntimeError):
    """A snapshot file is missing, corrupt, or does not match the model it is restored into."""


@dataclass(frozen=True)
class Snapshot:
    """A settled pile: the configs, the (n,) float64 ``mj_getState`` vector (mjSTATE_INTEGRATION), the compiled
    model's SHA-256 and the MuJoCo version that made it, and the settling report."""

    scene_config: SceneConfig
    pile_config: PileConfig
    state: np.ndarray
    model_hash: str
    mujoco_version: str
    settle_report: dict


def capture(scene: Scene, data: mujoco.MjData, pile_config: PileConfig, settle_report: dict | None = None) -> Snapshot:
    """A snapshot of ``data``'s current integration state in ``scene`` (a copy; ``data`` is not changed)."""
    size = mujoco.mj_stateSize(scene.model, STATE_SPEC)
    state = np.empty(size, dtype=np.float64)
    mujoco.mj_getState(scene.model, data, state, STATE_SPEC)
    return Snapshot(scene.config, pile_config, state, scene.model_hash, mujoco.__version__, settle_report or {})


def save(path: str | os.PathLike, snapshot: Snapshot, reproducible: bool = False) -> Path:
    """Writes the snapshot atomically. ``reproducible``: the zip members get fixed timestamps, so equal
    snapshots give equal bytes (keep wall times out of ``settle_report`` for that too)."""

    def write(tmp: Path) -> None:
        buf = BytesIO()
        np.savez_compressed(
            buf,
            format_version=np.int64(FORMAT_VERSION),
            state=snapshot.state,
            state_spec=np.int64(int(STATE_SPEC)),
            scene_config=np.array(snapshot.scene_config.to_json()),
            pile_config=np.array(json.dumps(snapshot.pile_config.to_dict(), sort_keys=True)),
            model_hash=np.array(snapshot.model_hash),
            mujoco_version=np.array(snapshot.mujoco_version),
            settle_report=np.array(json.dumps(snapshot.settle_report, sort_keys=True)),
        )
        if reproducible:
            buf.seek(0)
            normalize_zip(buf, tmp)
        else:
            tmp.write_bytes(buf.getvalue())

    return atomic_write(path, write)


def load(path: str | os.PathLike) -> Snapshot:
    """Reads a snapshot written by :func:`save`; raises :class:`SnapshotError` if the file is missing, unreadable,
    of another format version or state spec, or holds an invalid config. The model hash is checked only on
    :func:`restore`."""
    path = Path(path)
    if not path.is_file():
        raise SnapshotError(f"{path}: no such snapshot file")
    try:
        with np.load(path, allow_pickle=False) as z:
            version = int(z["format_version"])
            if version != FORMAT_VERSION:
                raise SnapshotError(f"{path}: snapshot format {version}, this noodlesim reads {FORMAT_VERSION}")
            if int(z["state_spec"]) != int(STATE_SPEC):
                raise SnapshotError(f"{path}: state_spec {int(z['state_spec'])} is not mjSTATE_INTEGRATION")
            scene_config = SceneConfig.from_dict(json.loads(str(z["scene_config"])))
            pile_config = from_dict(PileConfig, json.loads(str(z["pile_config"])))
            return Snapshot(
                scene_config=scene_config,
                pile_config=pile_config,
                state=np.array(z["state"], dtype=np.float64),
                model_hash=str(z["model_hash"]),
                mujoco_version=str(z["mujoco_version"]),
                settle_report=json.loads(str(z["settle_report"])),
            )
    except SnapshotError:
        raise
    except ConfigError as e:
        raise SnapshotError(f"{path}: invalid stored config: {e}") from e
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError) as e:
        raise SnapshotError(f"{path}: not a readable noodlesim snapshot ({type(e).__name__}: {e})") from e


def restore(snapshot: Snapshot, scene: Scene | None = None) -> tuple[Scene, mujoco.MjData]:
    """Builds the snapshot's scene (or checks ``scene`` matches it) and a data holding its exact state."""
    scene = scene or build_scene(snapshot.scene_config)
    if scene.model_hash != snapshot.model_hash:
        raise SnapshotError(
            f"model hash mismatch: snapshot {snapshot.model_hash[:12]} (MuJoCo {snapshot.mujoco_version}) vs "
            f"model {scene.model_hash[:12]} (MuJoCo {mujoco.__version__}); the assets, config or MuJoCo "
            "version differ from those that made the snapshot"
        )
    expected = mujoco.mj_stateSize(scene.model, STATE_SPEC)
    if snapshot.state.shape != (expected,):
        raise SnapshotError(f"state has {snapshot.state.shape} values, the model needs {expected}")
    data = mujoco.MjData(scene.model)
    mujoco.mj_setState(scene.model, data, snapshot.state, STATE_SPEC)
    mujoco.mj_forward(scene.model, data)
    return scene, data


def with_materials(snapshot: Snapshot, scene_config: SceneConfig, scene: Scene | None = None) -> Snapshot:
    """The same pile state in a scene whose strips differ from the snapshot's only in their material
    (``noodlesim.config.MATERIAL_FIELDS``: density, stiffness, damping, friction and their per-strip
    spreads): a what-if on one pile, such as grasping the same strips with more friction.

    The pile was settled under the snapshot's materials and need not be at rest in the new ones: a
    slipperier or softer pile slumps, and a grasp on it meets the slump (measured in
    docs/results/2026-12-23-material-sensitivity.md). Settle it again first with :func:`resettled`. The
    returned snapshot's ``settle_report`` records where it came from. ``scene``: the new scene if already
    built (it must be ``scene_config``'s; restore it with it). Raises :class:`SnapshotError` naming what
    differs beyond the material."""
    old, new = snapshot.scene_config, scene_config
    if dataclasses.replace(new, strip=old.strip) != old:
        diffs = [f.name for f in dataclasses.fields(old) if getattr(old, f.name) != getattr(new, f.name)]
        diffs = [d for d in diffs if d != "strip"]
        raise SnapshotError(f"only strip materials may differ from the snapshot's scene; {', '.join(diffs)} differ")
    for f in dataclasses.fields(old.strip):
        if f.name not in MATERIAL_FIELDS and getattr(old.strip, f.name) != getattr(new.strip, f.name):
            raise SnapshotError(
                f"strip.{f.name} differs from the snapshot's ({getattr(old.strip, f.name)!r} vs "
                f"{getattr(new.strip, f.name)!r}); only {', '.join('strip.' + n for n in MATERIAL_FIELDS)} may"
            )
    if scene is not None and scene.config != new:
        raise SnapshotError("the scene given is not scene_config's")
    scene = scene or build_scene(new)
    expected = mujoco.mj_stateSize(scene.model, STATE_SPEC)
    if snapshot.state.shape != (expected,):  # guards the field list above
        raise SnapshotError(f"state has {snapshot.state.shape} values, the model needs {expected}")
    report = {
        **snapshot.settle_report,
        "materials_from": {"model_hash": snapshot.model_hash, "strip": dataclasses.asdict(old.strip)},
    }
    return dataclasses.replace(snapshot, scene_config=new, model_hash=scene.model_hash, settle_report=report)


def resettled(snapshot: Snapshot, scene: Scene | None = None, progress: bool = False) -> Snapshot:
    """The snapshot's pile settled again in its own scene, as a pile is settled when it is made
    (:func:`noodlesim.pile.settle` under its ``pile_config``: the drop's damping for at least 0.1 s, then
    the model's own physics until the strips have been at rest for ``rest_window_s``). For a pile carried
    into other materials (:func:`with_materials`): a slipperier or softer pile slumps here, not under the
    gripper. ``settle_report["resettle"]`` holds this settling's report."""
    from noodlesim.pile import settle  # the pile step builds on the scene, not on snapshots

    scene, data = restore(snapshot, scene)
    report = settle(scene, data, snapshot.pile_config, progress=progress)
    return capture(scene, data, snapshot.pile_config, {**snapshot.settle_report, "resettle": report.to_dict()})
