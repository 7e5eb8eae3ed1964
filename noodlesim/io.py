"""Small file and randomness helpers shared by generate, bench, the environments and learn.

- Atomic writes: a file appears whole or not at all. It is written to a temporary file in the same
  folder (``.NAME.*.tmp``), flushed to disk, then renamed over the final name (``os.replace``); a
  process killed at any moment leaves at most a stray temporary file (:func:`remove_stray_temps`).
- SHA-256 of files and bytes, and the sidecar pattern: a file's hash recorded in a JSON file written
  before the file itself is renamed into place (:func:`write_with_sidecar`).
- The seed streams: every seed derived from a run's seed is ``SeedSequence(seed, spawn_key=(stream,
  *index))``; :data:`SEED_STREAMS` names each stream once.
- Paths a record keeps to other folders (:func:`links_from`, :func:`linked_path`): absolute, and relative
  to the record's folder, so a folder moved whole with what it names still finds it.
- :class:`RunDir`: an output directory that holds one run of one config and refuses to resume under
  another.
- :class:`PileStore`: settled pile snapshots by seed (in memory, in folders, else settled now).

Nothing here imports MuJoCo at module level (learn uses this module; :class:`PileStore` imports the
simulator when it first settles or loads a pile).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from noodlesim.config import PileConfig, SceneConfig
    from noodlesim.scene import Scene
    from noodlesim.snapshot import Snapshot

TMP_SUFFIX = ".tmp"


# ----------------------------------------------------------------------------------------- atomic writes
def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _file_mode() -> int:
    """The mode ``open()`` gives a new file under the process's umask (0o644 under the usual 022)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


FILE_MODE = _file_mode()  # mkstemp's own 0o600 would hide a shared dataset from its other readers


def temp_path(path: Path) -> Path:
    """A new empty temporary file beside ``path`` (creating its folder), to be :func:`commit`-ed; its
    mode is an ordinary new file's (:data:`FILE_MODE`), not mkstemp's owner-only 0o600."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TMP_SUFFIX)
    try:
        os.fchmod(fd, FILE_MODE)
    finally:
        os.close(fd)
    return Path(tmp)


def commit(tmp: Path, path: Path) -> None:
    """fsyncs ``tmp`` and renames it to ``path`` (atomic on POSIX file systems)."""
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def atomic_write(path: str | os.PathLike, write: Callable[[Path], object]) -> Path:
    """Calls ``write(tmp_path)`` then atomically moves the result to ``path``; returns ``path``."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        write(tmp)
        commit(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Writes ``data`` to ``path`` atomically (:func:`atomic_write`); returns ``path``."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Writes ``text`` to ``path`` atomically (:func:`atomic_write`); returns ``path``."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def json_text(obj: Any) -> str:
    """The JSON of the dataset's metadata files: indented, sorted keys, NaN allowed, a final newline."""
    return json.dumps(obj, indent=2, sort_keys=True, allow_nan=True) + "\n"


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """``obj`` as :func:`json_text`, written atomically."""
    return atomic_write_text(path, json_text(obj))


def normalize_zip(src: str | os.PathLike | IO[bytes], dst: str | os.PathLike) -> None:
    """Rewrites a zip (an ``.npz``) with fixed member timestamps, so equal contents give equal bytes."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            info = zipfile.ZipInfo(item.filename, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zout.writestr(info, zin.read(item.filename))


@contextlib.contextmanager
def file_lock(path: str | os.PathLike) -> Iterator[None]:
    """Exclusive advisory lock (flock) held for the block; released by the OS if the process dies."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def remove_stray_temps(*folders: Path) -> list[Path]:
    """Deletes the temporary files an interrupted run left behind; returns them."""
    removed = []
    for folder in folders:
        if folder.is_dir():
            for p in folder.glob(f".*{TMP_SUFFIX}"):
                p.unlink(missing_ok=True)
                removed.append(p)
    return removed


# ----------------------------------------------------------------------------------------- sha256
def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_bytes(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def write_with_sidecar(
    path: str | os.PathLike, write: Callable[[Path], object], sidecar: str | os.PathLike, fields: dict
) -> dict:
    """Writes ``path`` (by ``write(tmp)``) with a JSON sidecar holding ``fields`` and the file's
    ``sha256``: the file goes to a temporary name, the sidecar is written atomically, then the file is
    renamed into place. So the file never exists without its sidecar. Returns the sidecar's content."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        write(tmp)
        content = {**fields, "sha256": sha256_file(tmp)}
        atomic_write_json(sidecar, content)
        commit(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return content


# ----------------------------------------------------------------------------------------- seed streams
# Every seed a run derives from its own ``seed`` is SeedSequence(seed, spawn_key=(stream, *index)). The
# streams are disjoint, so no two uses ever share a seed (63-bit collisions aside): in particular no
# benchmark pile is a dataset pile, whatever either run's seed.
SAMPLE_ACTION_STREAM = 0  # generate: sample k's action draw, index (k,)
DATASET_PILE_STREAM = 1  # generate: pile p's PileConfig.seed, index (p,)
BENCH_PILE_STREAM = 2  # bench: held-out pile k's PileConfig.seed, index (k,)
BENCH_DECISION_STREAM = 3  # bench: the random/oracle decision of trial k at target i, index (k, i)
PORTION_GRASP_STREAM = 4  # portion: grasp j of a portion seeded s: the policy's seed, index (j,)
STRIP_CURL_STREAM = 7  # StripConfig: the strips' rest curl radii, no index
SHED_STUDY_ACTION_STREAM = 8  # experiments/shed_study.py: the grasp of pile k at target i, index (k, i)
SENSOR_NOISE_STREAM = 9  # bench: the sensor noise of pile k's view before grasp j, index (k, j)
STRIP_MATERIAL_STREAM = 10  # StripConfig: the strips' mass, friction and stiffness factors, no index
SEED_STREAMS: dict[int, str] = {
    SAMPLE_ACTION_STREAM: "generate: sample k's action draw (k)",
    DATASET_PILE_STREAM: "generate: pile p's PileConfig.seed (p)",
    BENCH_PILE_STREAM: "bench: held-out pile k's PileConfig.seed (k)",
    BENCH_DECISION_STREAM: "bench: random/oracle decision of trial k at target index i (k, i)",
    PORTION_GRASP_STREAM: "portion: grasp j's policy seed, from the portion's own seed (j)",
    STRIP_CURL_STREAM: "StripConfig.curl_seed: the strips' rest curl radii ()",
    SHED_STUDY_ACTION_STREAM: "experiments/shed_study.py: the grasp of pile k at target index i (k, i)",
    SENSOR_NOISE_STREAM: "bench: the sensor noise of pile k's view before grasp j (k, j)",
    STRIP_MATERIAL_STREAM: "StripConfig.material_seed: the strips' mass, friction and stiffness factors ()",
}


def links_from(folder: str | os.PathLike, **paths: str | os.PathLike | None) -> dict[str, str | None]:
    """The record entries for ``paths`` (key -> a path, or None) kept in a file in ``folder``: each
    absolute as KEY, and relative to ``folder`` as ``KEY_from_run`` (read back by :func:`linked_path`)."""
    out: dict[str, str | None] = {}
    for key, path in paths.items():
        if not path:
            out[key] = None
            continue
        absolute = Path(path).resolve()
        out[key] = str(absolute)
        out[f"{key}_from_run"] = os.path.relpath(absolute, Path(folder).resolve())
    return out


def linked_path(folder: str | os.PathLike, record: dict, key: str) -> Path | None:
    """The path that ``record`` (kept in ``folder``) names under ``key``, as this machine finds it: the
    relative form (``KEY_from_run``, :func:`links_from`) where it exists, the folder having moved with
    what it names; else the absolute one (the folder moved alone, or a record written before the
    relative form). None where the record names none."""
    rel = record.get(f"{key}_from_run")
    if rel is not None:
        here = Path(os.path.normpath(Path(folder) / rel))
        if here.exists():
            return here
    value = record.get(key)
    return Path(value) if value else None


def seed_sequence(seed: int, stream: int, *index: int) -> np.random.SeedSequence:
    """``SeedSequence(seed, spawn_key=(stream, *index))`` of a registered stream."""
    if stream not in SEED_STREAMS:
        raise ValueError(f"stream: {stream} is not a registered seed stream ({sorted(SEED_STREAMS)})")
    return np.random.SeedSequence(entropy=seed, spawn_key=(stream, *index))


def stream_seed(seed: int, stream: int, *index: int) -> int:
    """A 63-bit seed (fits int64 and PileConfig.seed): the first uint64 of :func:`seed_sequence`'s
    state, shifted right by one."""
    state = seed_sequence(seed, stream, *index).generate_state(1, np.uint64)[0]
    return int(state) >> 1


# ----------------------------------------------------------------------------------------- run directories
class RunDirError(RuntimeError):
    """The directory does not allow this run; the message says why and what to pass instead."""


def config_differences(stored: Any, requested: Any, prefix: str = "") -> list[str]:
    """``"a.b: stored X, requested Y"`` for every leaf where two JSON-like values differ."""
    if isinstance(stored, dict) and isinstance(requested, dict):
        out = []
        for k in sorted(set(stored) | set(requested)):
            key = f"{prefix}.{k}" if prefix else k
            out += config_differences(stored.get(k, "<missing>"), requested.get(k, "<missing>"), key)
        return out
    return [] if stored == requested else [f"{prefix}: stored {stored!r}, requested {requested!r}"]


@dataclass(frozen=True)
class RunDir:
    """An output directory holding one run of one config, stored (as JSON) in ``root / config_file``.

    :meth:`open` starts a fresh run only in a directory that holds no file (empty folders do not
    count: a run killed before it wrote its config left only those) and continues one (``resume``)
    only under the same config: nothing already written is ever overwritten or mixed with another
    config's results.
    """

    root: Path
    config_file: str = "config.json"
    noun: str = "run"  # what the directory holds, for the messages: "dataset", "benchmark"

    @property
    def config_path(self) -> Path:
        """``root / config_file``."""
        return Path(self.root) / self.config_file

    def is_empty(self) -> bool:
        """Whether ``root`` holds no file (it may be missing, or hold only empty folders)."""
        root = Path(self.root)
        return not (root.is_dir() and any(p.is_file() for p in root.rglob("*")))

    def stored_config(self) -> dict:
        """The stored config; RunDirError if it is missing or unreadable."""
        path = self.config_path
        try:
            return json.loads(path.read_text())
        except FileNotFoundError:
            raise RunDirError(f"{path}: missing (the directory holds no {self.noun})") from None
        except (OSError, ValueError) as e:
            raise RunDirError(f"{path}: unreadable ({e})") from e

    def open(
        self,
        config: dict,
        resume: bool,
        *,
        differences: Callable[[dict, dict], list[str]] = config_differences,
        text: str | None = None,
        why: str = "another config",
    ) -> dict | None:
        """Fresh run: writes ``text`` (default :func:`json_text` of ``config``) atomically and returns
        None. Resume: returns the stored config if ``differences(stored, config)`` is empty. Otherwise
        RunDirError: the directory is not one, holds files but no run, holds a run and ``resume`` is
        off, or holds a run of ``why`` (the first 20 differences listed)."""
        root = Path(self.root)
        if root.exists() and not root.is_dir():
            raise RunDirError(f"{root} is not a directory")
        if self.is_empty():
            atomic_write_text(self.config_path, json_text(config) if text is None else text)
            return None
        if not self.config_path.is_file():
            raise RunDirError(
                f"{root} exists and is not empty but holds no {self.noun} (no {self.config_file}): "
                "choose a new --out (existing data is never overwritten)"
            )
        if not resume:
            raise RunDirError(
                f"{root} exists and is not empty: pass --resume to continue that {self.noun}, "
                "or choose a new --out (existing data is never overwritten)"
            )
        stored = self.stored_config()
        diffs = differences(stored, config)
        if diffs:
            raise RunDirError(
                f"cannot resume {root}: it was made with {why}:\n  "
                + "\n  ".join(diffs[:20])
                + ("\n  ..." if len(diffs) > 20 else "")
            )
        return stored


# ----------------------------------------------------------------------------------------- piles
def pile_file_name(index: int) -> str:
    """A benchmark's pile file name (5 digits; a dataset's have 6, see noodlesim.dataset.schema.Layout)."""
    return f"pile-{index:05d}.npz"


class PileStore:
    """Settled piles of one scene config, by seed: in memory (``memory``), then in ``folders`` (the first
    that holds a usable one), else settled now (``pile_config`` with the seed replaced) and saved to
    every folder that lacked it.

    A stored pile is used only if its snapshot loads, its PileConfig seed is the one asked for and its
    scene config is the store's, so a store shared between runs (a ``--pile-cache``) never changes
    results. ``reproducible``: the settle wall time stays out of the snapshot and its zip has fixed
    timestamps, so one seed always gives the same file bytes. Saves are atomic.
    """

    def __init__(
        self,
        scene_config: SceneConfig | None = None,
        folders: Sequence[str | os.PathLike | None] = (),
        *,
        scene: Scene | None = None,
        pile_config: PileConfig | None = None,
        name: Callable[[int], str] = pile_file_name,
        memory: bool = False,
        reproducible: bool = False,
    ):
        if scene is not None:
            scene_config = scene.config
        elif scene_config is None:
            raise ValueError("PileStore: give a scene_config or a scene")
        self.scene_config: SceneConfig = scene_config
        self.folders = [Path(f) for f in folders if f]
        self.pile_config = pile_config
        self.name = name
        self.reproducible = reproducible
        self._scene = scene
        self._memory: dict[int, Snapshot] | None = {} if memory else None

    @property
    def scene(self) -> Scene:
        """The compiled scene piles are settled in (built on first use, then reused)."""
        if self._scene is None:
            from noodlesim.scene import build_scene

            self._scene = build_scene(self.scene_config)
        return self._scene

    def settle(self, seed: int) -> tuple[Snapshot, dict]:
        """Drops and settles the pile of ``seed`` now: (snapshot, settle report with its wall time)."""
        from noodlesim import snapshot
        from noodlesim.config import PileConfig
        from noodlesim.pile import make_pile

        pile_config = replace(self.pile_config or PileConfig(), seed=seed)
        pile = make_pile(self.scene_config, pile_config, scene=self._scene, progress=False)
        self._scene = pile.scene
        report = pile.report.to_dict()
        kept = {k: v for k, v in report.items() if k != "wall_time_s"} if self.reproducible else report
        return snapshot.capture(pile.scene, pile.data, pile.pile_config, kept), report

    def load(self, path: str | os.PathLike, seed: int) -> Snapshot | None:
        """The snapshot at ``path`` if it loads and is the pile of ``seed`` in this scene, else None."""
        from noodlesim import snapshot

        path = Path(path)
        if not path.is_file():
            return None
        try:
            snap = snapshot.load(path)
        except Exception:  # noqa: BLE001  (a corrupt file is settled again)
            return None
        if snap.pile_config.seed != seed or snap.scene_config.to_dict() != self.scene_config.to_dict():
            return None
        return snap

    def save(self, path: str | os.PathLike, snap: Snapshot) -> None:
        """Writes ``snap`` to ``path`` (:func:`noodlesim.snapshot.save` with this store's ``reproducible``)."""
        from noodlesim import snapshot

        snapshot.save(path, snap, reproducible=self.reproducible)

    def load_pile(self, folder: Path, index: int, seed: int) -> Snapshot | None:
        """The usable pile ``index`` of ``seed`` in ``folder``, or None (a subclass's file layout)."""
        return self.load(folder / self.name(index), seed)

    def save_pile(self, folder: Path, index: int, snap: Snapshot, report: dict) -> None:
        """Saves pile ``index`` to ``folder``; ``report``: its settle report, with the wall time."""
        self.save(folder / self.name(index), snap)

    def copy_pile(self, source: Path, folder: Path, index: int, snap: Snapshot, report: dict) -> None:
        """Puts pile ``index``, found in ``source``, into ``folder`` too: its file's very bytes, so every
        copy is one git blob and one file's worth of a checkpoint (a save again would stamp the zip with
        the time). A subclass with its own file layout overrides this with its own copy."""
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(folder / self.name(index), (source / self.name(index)).read_bytes())

    def fetch(self, seed: int, index: int | None = None) -> tuple[Snapshot, bool]:
        """(the pile of ``seed``, whether it was settled now); ``index`` names its files in the
        folders (default: the seed)."""
        index = seed if index is None else index
        if self._memory is not None and seed in self._memory:
            return self._memory[seed], False
        snap, missing, source = None, [], None
        for folder in self.folders:
            snap = self.load_pile(folder, index, seed)
            if snap is not None:
                source = folder
                break
            missing.append(folder)
        built = snap is None
        if snap is None:
            snap, report = self.settle(seed)
        else:
            report = dict(snap.settle_report)
        for folder in reversed(missing):  # a shared cache (listed last) first
            if source is None:
                self.save_pile(folder, index, snap, report)
            else:
                self.copy_pile(source, folder, index, snap, report)
        if self._memory is not None:
            self._memory[seed] = snap
        return snap, built

    def get(self, seed: int, index: int | None = None) -> Snapshot:
        """The pile of ``seed`` (see :meth:`fetch`)."""
        return self.fetch(seed, index)[0]
