"""A dataset's piles: :class:`DatasetPiles`, the :class:`noodlesim.io.PileStore` of ``DIR/piles``.

Pile ``p`` (PileConfig seed ``pile_seed(seed, p)``) is four files: ``pile-{p:06d}.npz`` (the snapshot,
byte-reproducible: fixed zip timestamps, no wall times inside), its top-down renders ``_rgb.png`` and
``_depth.png`` (the episode's view, gripper hidden), and ``pile-{p:06d}.json`` (configs, settle report,
every other file's sha256), written last. So a pile is reused iff its ``.json`` exists and the hashes
match. Piles are built on demand by whichever task needs one first, under a per-pile file lock
(``DIR/.locks``; others wait, then load it); even two builders racing without the lock (a shared file
system without ``flock``) write identical bytes.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

from noodlesim import io, sample
from noodlesim.dataset import schema
from noodlesim.dataset.config import GenerationConfig

if TYPE_CHECKING:
    from noodlesim.rendering import RgbdCamera
    from noodlesim.scene import Scene
    from noodlesim.snapshot import Snapshot


def pile_seed(seed: int, pile_index: int) -> int:
    """PileConfig.seed of a dataset's pile ``pile_index`` (:data:`noodlesim.io.DATASET_PILE_STREAM`)."""
    return io.stream_seed(seed, io.DATASET_PILE_STREAM, pile_index)


class DatasetPiles(io.PileStore):
    """The piles of the dataset at ``lay``, made in ``scene`` (compiled from ``cfg.scene``) and rendered
    with ``camera``; ``model_hash``: the dataset's (meta/info.json), which every pile must have."""

    def __init__(self, lay: schema.Layout, cfg: GenerationConfig, scene: Scene, camera: RgbdCamera, model_hash: str):
        super().__init__(scene=scene, folders=[lay.piles], pile_config=cfg.pile, reproducible=True)
        self.lay, self.cfg, self.camera, self.model_hash = lay, cfg, camera, model_hash
        self._build_t0 = 0.0

    def ensure(self, p: int) -> tuple[Snapshot, bool]:
        """Pile ``p``, loaded or (missing or invalid) built and saved: (snapshot, built now)."""
        with io.file_lock(self.lay.pile_lock(p)):
            return self.fetch(pile_seed(self.cfg.seed, p), p)

    def load_pile(self, folder: Path, index: int, seed: int) -> Snapshot | None:
        """The snapshot if the pile's files are complete, match their recorded hashes, and are of
        ``seed`` and the dataset's model; else None."""
        lay = self.lay
        try:
            meta = json.loads(lay.pile_json(index).read_text())
            for key, path in lay.pile_files(index).items():
                if io.sha256_file(path) != meta["sha256"][key]:
                    return None
        except (OSError, ValueError, KeyError, TypeError):
            return None
        snap = self.load(lay.pile_npz(index), seed)
        if snap is None or meta.get("pile_seed") != seed or snap.model_hash != self.model_hash:
            return None
        return snap

    def settle(self, seed: int) -> tuple[Snapshot, dict]:
        """As :meth:`noodlesim.io.PileStore.settle`, starting the clock of the pile's ``build_wall_s``."""
        self._build_t0 = time.perf_counter()
        return super().settle(seed)

    def copy_pile(self, source: Path, folder: Path, index: int, snap: Snapshot, report: dict) -> None:
        """Its own layout (npz, renders, the JSON with their hashes): saved whole."""
        self.save_pile(folder, index, snap, report)

    def save_pile(self, folder: Path, index: int, snap: Snapshot, report: dict) -> None:
        """Writes pile ``index``'s four files to the dataset's ``piles/`` (``folder`` is not read): the snapshot,
        its top-down RGB and depth PNGs rendered now, then the JSON with their sha256."""
        from noodlesim.episode import Episode

        lay, cfg = self.lay, self.cfg
        self.save(lay.pile_npz(index), snap)
        with Episode(snap, cfg.episode, scene=self.scene, camera=self.camera) as ep:
            frame = ep.frame
        io.atomic_write_bytes(lay.pile_rgb(index), sample.encode_rgb_png(frame.rgb))
        io.atomic_write_bytes(lay.pile_depth(index), sample.encode_depth_png(frame.depth_m))
        meta = {
            "pile_index": index,
            "pile_seed": snap.pile_config.seed,
            "pile_config": snap.pile_config.to_dict(),
            "strips": cfg.scene.strips,
            "model_hash": snap.model_hash,
            "settle_report": report,
            "build_wall_s": time.perf_counter() - self._build_t0,
            "sha256": {k: io.sha256_file(path) for k, path in lay.pile_files(index).items()},
        }
        io.atomic_write_json(lay.pile_json(index), meta)  # last: the pile is complete
