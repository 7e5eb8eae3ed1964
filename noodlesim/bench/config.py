"""The benchmark's config (single source of its options), its errors and its option parsers."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import noodlesim  # noqa: F401  (MUJOCO_GL before mujoco)
from noodlesim.config import (
    ConfigError,
    Fidelity,
    SceneConfig,
    Section,
    StripConfig,
    check_choice,
    check_range,
)
from noodlesim.paper import TABLE1_TARGETS_G as PAPER_TARGETS_G
from noodlesim.policy import LEARNED_POLICIES, SINGLE_GRASP_POLICIES, OracleSearch, PolicyName, default_depths_m


class BenchError(RuntimeError):
    """The output directory or the config does not allow this run; the message names the option."""


@dataclass(frozen=True)
class BenchConfig:
    policy: PolicyName = "paper"
    run: str | None = None  # estimator run directory (paper, tolerance)
    targets_g: tuple = PAPER_TARGETS_G
    trials: int = 100
    seed: int = 0
    # The benchmark's scene: scene 0.2's strips (its estimators were trained on 0.2 data)
    strips: int = SceneConfig().strips
    section: Section = StripConfig().section
    segments: int = StripConfig().segments
    fidelity: Fidelity = "full"  # = EpisodeConfig().fidelity (episode is imported lazily, see _policy)
    oracle_budget: int = 32
    # None resolves to noodlesim.policy.default_depths_m() at construction, so config.json holds the
    # depths a run really used and a resume under another default action space is refused
    depths_m: tuple | None = None
    oracle_search: OracleSearch = "adaptive"
    # policy portion (noodlesim.portion): the single-grasp policy of each grasp, and when to stop
    portion_inner: PolicyName = "robust"
    portion_tolerance_g: float = 2.0
    portion_max_grasps: int = 6
    portion_undershoot: float = 0.3

    @property
    def grasp_policy(self) -> str:
        """The policy that chooses each grasp: ``portion_inner`` for a portion, else ``policy``."""
        return self.portion_inner if self.policy == "portion" else self.policy

    def __post_init__(self) -> None:
        check_choice("policy", self.policy, PolicyName)
        check_choice("portion_inner", self.portion_inner, SINGLE_GRASP_POLICIES)
        if self.grasp_policy in LEARNED_POLICIES and not self.run:
            raise ConfigError("run", f"the {self.grasp_policy!r} policy needs an estimator run")
        check_range("portion_tolerance_g", self.portion_tolerance_g, 0.0, 1000.0)
        check_range("portion_max_grasps", self.portion_max_grasps, 1, 100, integer=True)
        check_range("portion_undershoot", self.portion_undershoot, 0.0, 0.9)
        if not self.targets_g:
            raise ConfigError("targets_g", "at least one target")
        for t in self.targets_g:
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0:
                raise ConfigError("targets_g", f"every target must be a number > 0 g, got {t!r}")
        if len(set(self.targets_g)) != len(self.targets_g):
            raise ConfigError("targets_g", f"duplicate targets in {list(self.targets_g)}")
        check_range("trials", self.trials, 1, 100_000, integer=True)
        check_range("seed", self.seed, 0, 2**63 - 1, integer=True)
        check_choice("fidelity", self.fidelity, Fidelity)
        check_range("oracle_budget", self.oracle_budget, 1, 100_000, integer=True)
        check_choice("oracle_search", self.oracle_search, OracleSearch)
        self.scene_config()  # checks strips/section/segments
        if self.depths_m is None:
            object.__setattr__(self, "depths_m", tuple(default_depths_m()))
        from noodlesim.action import ActionSpace

        space = ActionSpace()
        assert self.depths_m is not None  # resolved just above
        for d in self.depths_m:
            if not isinstance(d, (int, float)) or not (space.depth_min_m - 1e-12 <= d <= space.depth_max_m + 1e-12):
                raise ConfigError(
                    "depths_m",
                    f"every depth must be in [{1e3 * space.depth_min_m:g}, "
                    f"{1e3 * space.depth_max_m:g}] mm, got {1e3 * d:g} mm",
                    f"depths in [{1e3 * space.depth_min_m:g}, {1e3 * space.depth_max_m:g}] mm",
                )

    def scene_config(self) -> SceneConfig:
        return SceneConfig(strips=self.strips, strip=StripConfig(section=self.section, segments=self.segments))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["targets_g"] = list(self.targets_g)
        assert self.depths_m is not None  # resolved by __post_init__
        d["depths_m"] = list(self.depths_m)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> BenchConfig:
        d = upgrade_config(d)
        d["targets_g"] = tuple(d["targets_g"])
        d["depths_m"] = tuple(d["depths_m"])
        return cls(**d)


def upgrade_config(d: dict) -> dict:
    """A config.json of noodlesim 0.1: its null ``depths_m`` meant 0.1's default grid (2.5-45 mm), and without
    ``oracle_search`` its oracle searched at random (the other policies never read the field, so they
    resume under the current default). Configs from before the portion policy get its defaults."""
    d = dict(d)
    if d.get("depths_m") is None:
        # written by noodlesim 0.1, whose default depths were 2.5-45 mm every 2.5 mm
        d["depths_m"] = [round(0.0025 * i, 6) for i in range(1, 19)]
    if "oracle_search" not in d:
        d["oracle_search"] = "random" if d.get("policy") == "oracle" else BenchConfig.oracle_search
    for name in ("portion_inner", "portion_tolerance_g", "portion_max_grasps", "portion_undershoot"):
        d.setdefault(name, getattr(BenchConfig, name))  # before 0.3's portion policy: never read
    return d


def parse_targets(text: str) -> tuple:
    """'10,20,...,80' style lists: numbers > 0 separated by commas."""
    vals = []
    for part in str(text).split(","):
        part = part.strip()
        try:
            v = float(part)
        except ValueError:
            raise ConfigError("targets_g", f"{part!r} is not a number (expected e.g. 10,20,30)") from None
        if not math.isfinite(v) or v <= 0:
            raise ConfigError("targets_g", f"every target must be > 0 g, got {part!r}")
        vals.append(int(v) if v.is_integer() else v)
    if len(set(vals)) != len(vals):
        raise ConfigError("targets_g", f"duplicate targets in {text!r}")
    return tuple(vals)


def parse_depths_mm(text: str | None) -> tuple | None:
    """'2.5,5,10' in mm -> metres; None/'' -> None (the default grid)."""
    if text is None or str(text).strip() == "":
        return None
    out = []
    for part in str(text).split(","):
        try:
            out.append(round(float(part) / 1000.0, 7))
        except ValueError:
            raise ConfigError("depths_m", f"{part.strip()!r} is not a number of mm") from None
    return tuple(out)


def trial_path(out: Path, target_g: float, k: int) -> Path:
    """The trial file of target ``target_g`` on pile ``k`` in the benchmark directory ``out``."""
    return out / "trials" / f"T{target_g:g}-K{k:05d}.json"
