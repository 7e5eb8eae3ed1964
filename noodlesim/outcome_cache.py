"""Stored outcomes of grasp episodes, keyed by everything that determines them.

An episode is deterministic: the same snapshot, episode config and action give a bit-identical
result on the same machine and versions (``tests/test_episode.py``). Benchmarks of different
policies on the same held-out piles often execute the same grasp (``paper`` and ``tolerance`` chose
the same candidate in 129 of 132 trials of one run), so their second simulation of it is pure cost.
:class:`OutcomeCache` stores the scalar outcome (:meth:`EpisodeResult.labels`, no images) of each
simulated grasp under a SHA-256 key of

- the snapshot's model hash and full integration state (bytes),
- the resolved :class:`~noodlesim.episode.EpisodeConfig`,
- the action as validated (x, y in m, width in mm, depth in m),
- the noodlesim and MuJoCo versions,

so a stored outcome is only ever returned for the exact episode that produced it. The key holds no
machine: on another CPU (a cache on a shared file system) MuJoCo's floating point may differ in the
last bits and a chaotic grasp may then come out a strip apart, so a stored outcome is what *a*
simulation of that episode gave, bit-identical to a new one on the machine that stored it. One JSON file
per outcome, written atomically (``DIR/ab/abcdef....json``, :func:`noodlesim.io.atomic_write`);
a corrupt or unreadable file is a miss and is overwritten. Safe to share between concurrent processes
(same key, same content). Without a directory the cache lives in memory only (one process, e.g. the
targets of one pile).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import noodlesim
from noodlesim.action import Action
from noodlesim.io import atomic_write

import mujoco


@dataclass(frozen=True)
class StoredOutcome:
    """A stored episode outcome: the fields of :meth:`EpisodeResult.labels` (masses in g, times in s)."""

    labels: dict

    def __getattr__(self, name: str):
        try:
            return self.__dict__["labels"][name]
        except KeyError as e:
            raise AttributeError(name) from e

    @property
    def flagged(self) -> bool:
        """As :attr:`EpisodeResult.flagged`: unstable, or any warning."""
        return bool(self.labels["unstable"]) or bool(self.labels["warnings"])


def outcome_key(snap, episode_config, action: Action) -> str:
    """SHA-256 (hex) of everything an episode's outcome depends on (see the module docstring)."""
    h = hashlib.sha256()
    h.update(snap.model_hash.encode())
    h.update(snap.state.tobytes())
    meta = {
        "episode_config": episode_config.to_dict(),
        "action": action.to_dict(),
        "noodlesim": noodlesim.__version__,
        "mujoco": mujoco.__version__,
    }
    h.update(json.dumps(meta, sort_keys=True, default=float).encode())
    return h.hexdigest()


class OutcomeCache:
    """Stored episode outcomes: in memory, and in the directory ``root`` when given (see the module
    docstring)."""

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = Path(root) if root is not None else None
        self._memory: dict[str, object] = {}

    def _path(self, key: str) -> Path:
        assert self.root is not None  # only called when a directory is set (get, put)
        return self.root / key[:2] / f"{key}.json"

    def get(self, key: str):
        """The outcome stored under ``key`` (in memory: as put; from the directory: a :class:`StoredOutcome`),
        or None if there is none or its file is unreadable or of another key."""
        if key in self._memory:
            return self._memory[key]
        if self.root is None:
            return None
        try:
            d = json.loads(self._path(key).read_text())
            if d.get("key") != key:
                raise ValueError("key mismatch")
            out = StoredOutcome(d["labels"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
        self._memory[key] = out
        return out

    def put(self, key: str, result) -> None:
        """Keeps ``result`` under ``key`` in memory and, with a directory, writes its ``labels()`` there
        atomically."""
        self._memory[key] = result
        if self.root is not None:
            text = json.dumps({"key": key, "labels": result.labels()}, default=float)
            atomic_write(self._path(key), lambda tmp: tmp.write_text(text))

    def run(self, episode, action: Action):
        """The outcome of ``action`` on ``episode``'s snapshot: stored if present, else simulated
        (``keep_images=False``) and stored. Returns (result, was_stored)."""
        action = action.validate(episode.config.action_space, episode.scene.config.bin)
        key = outcome_key(episode.snapshot, episode.config, action)
        hit = self.get(key)
        if hit is not None:
            return hit, True
        result = episode.run(action, keep_images=False)
        self.put(key, result)
        return result, False
