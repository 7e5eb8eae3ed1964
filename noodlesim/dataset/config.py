"""The generation config: everything that decides a dataset's content (not how fast it is made)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from noodlesim.config import (
    DEFAULT_SCENE,
    ConfigError,
    PileConfig,
    SceneConfig,
    check_choice,
    check_range,
    from_dict,
    scene_preset,
)
from noodlesim.dataset.actions import ActionSampler, CoveringFit
from noodlesim.episode import EpisodeConfig

# Where the shard tasks run (noodlesim.dataset.generate.generate): a process pool on this machine, or
# a Ray cluster. Not part of the config: it decides how fast a dataset is made, not its content.
# The order shards are made in (noodlesim.dataset.generate.shard_order). Not part of the config either:
# rows depend only on the seed and their index, so the order decides what a dataset read while it
# generates holds, never what the finished one holds.
ShardOrder = Literal["alternate", "index"]
DEFAULT_SHARD_ORDER: ShardOrder = "alternate"


@dataclass(frozen=True)
class GenerationConfig:
    """``samples`` grasps, a new pile every ``samples_per_pile``, ``samples_per_shard`` rows per file.

    ``pile`` is the template of every pile's PileConfig: its ``seed`` is replaced per pile by the seed
    derived from (``seed``, pile index), so it must be left at 0.

    ``actions`` picks the action sampler (:mod:`noodlesim.dataset.actions`): ``uniform`` (the paper's
    random grasps) or ``covering``, whose fit (``covering``, a ``CoveringFit.to_dict()``) is part of
    the config; with ``covering`` the first ``uniform_samples`` samples are still uniform, so that a
    dataset can hold the paper's design and the covering one side by side.
    """

    samples: int = 20_000
    samples_per_pile: int = 50
    samples_per_shard: int = 25
    seed: int = 0
    scene: SceneConfig = field(default_factory=lambda: scene_preset(DEFAULT_SCENE))
    pile: PileConfig = field(default_factory=PileConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    actions: ActionSampler = "uniform"
    uniform_samples: int = 0
    covering: dict | None = None

    def __post_init__(self) -> None:
        check_range("generation.samples", self.samples, 1, 10_000_000, integer=True)
        check_range("generation.samples_per_pile", self.samples_per_pile, 1, 1_000_000, integer=True)
        check_range("generation.samples_per_shard", self.samples_per_shard, 1, 100_000, integer=True)
        check_range("generation.seed", self.seed, 0, 2**63 - 1, integer=True)
        for name, cls in (("scene", SceneConfig), ("pile", PileConfig), ("episode", EpisodeConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(
                    f"generation.{name}", f"must be a {cls.__name__}, got {type(getattr(self, name)).__name__}"
                )
        if self.pile.seed != 0:
            raise ConfigError(
                "generation.pile.seed", f"must be 0 (pile seeds derive from generation.seed), got {self.pile.seed}"
            )
        check_range("generation.scene.strips", self.scene.strips, 1, 2000, integer=True)
        if not self.scene.with_gripper:
            raise ConfigError("generation.scene.with_gripper", "must be true (episodes need the gripper)", "true")
        check_choice("generation.actions", self.actions, ActionSampler)
        check_range("generation.uniform_samples", self.uniform_samples, 0, self.samples, integer=True)
        if self.actions == "uniform" and (self.covering is not None or self.uniform_samples):
            raise ConfigError("generation.covering", "a covering fit and uniform_samples go with actions covering only")
        if self.actions == "covering":
            if self.covering is None:
                raise ConfigError(
                    "generation.covering", "actions covering needs a fit (from a pilot of uniform grasps)"
                )
            CoveringFit.from_dict(self.covering)  # raises naming the field

    @property
    def covering_fit(self) -> CoveringFit | None:
        """``covering`` as a :class:`CoveringFit`, or None without one."""
        return None if self.covering is None else CoveringFit.from_dict(self.covering)

    def sampler_of(self, sample_index: int) -> str:
        """The sampler that draws sample ``sample_index``'s action."""
        if self.actions == "covering" and sample_index >= self.uniform_samples:
            return "covering"
        return "uniform"

    @property
    def n_shards(self) -> int:
        """Shard files: ``samples / samples_per_shard``, rounded up."""
        return -(-self.samples // self.samples_per_shard)

    @property
    def n_piles(self) -> int:
        """Piles: ``samples / samples_per_pile``, rounded up."""
        return -(-self.samples // self.samples_per_pile)

    def shard_range(self, shard: int) -> range:
        """The sample indices of shard ``shard`` (the last shard may be short)."""
        s = self.samples_per_shard
        return range(shard * s, min((shard + 1) * s, self.samples))

    def to_dict(self) -> dict[str, Any]:
        """The fields by name, nested configs as dicts (:meth:`from_dict` rebuilds the config)."""
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON with sorted keys."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> GenerationConfig:
        """The config of a :meth:`to_dict` mapping; unknown keys raise ConfigError naming them."""
        return from_dict(cls, values)
