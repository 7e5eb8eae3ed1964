"""The benchmark's config (single source of its options), its errors and its option parsers."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import noodlesim  # noqa: F401  (MUJOCO_GL before mujoco)
from noodlesim import plugins
from noodlesim.config import (
    DEFAULT_SCENE,
    ConfigError,
    Fidelity,
    LiftedLabel,
    SceneConfig,
    StripConfig,
    check_choice,
    check_range,
    preset_name,
    scene_preset,
)
from noodlesim.io import linked_path, links_from
from noodlesim.paper import TABLE1_TARGETS_G as PAPER_TARGETS_G
from noodlesim.policy import (
    CUSTOM_POLICY,
    LEARNED_POLICIES,
    SINGLE_GRASP_POLICIES,
    OracleSearch,
    PolicyName,
    default_depths_m,
)
from noodlesim.sensor import SensorName

if TYPE_CHECKING:  # imported where used: noodlesim.portion builds scenes
    from noodlesim.portion import PortionConfig


class BenchError(RuntimeError):
    """The output directory or the config does not allow this run; the message names the option."""


@dataclass(frozen=True)
class BenchConfig:
    """A benchmark's options (``noodlesim bench``), stored as its ``config.json``: the policy (and its
    estimator run, oracle, custom factory or portion options), the targets (g), the trials per target,
    the seed, the scene, the episode's fidelity and label rule, the depth grid (m) and the sensor noise.
    Checked on construction; ``depths_m`` None becomes :func:`noodlesim.policy.default_depths_m`."""

    policy: PolicyName = "paper"
    run: str | None = None  # estimator run directory: the LEARNED_POLICIES (as policy or portion_inner)
    targets_g: tuple = PAPER_TARGETS_G
    trials: int = 100
    seed: int = 0
    # The benchmark's scene: its piles are settled in it and its grasps run in it. It should be the scene
    # of the estimator's training data (the command line defaults to that, see run_scene).
    scene: SceneConfig = field(default_factory=lambda: scene_preset(DEFAULT_SCENE))
    fidelity: Fidelity = "full"  # = EpisodeConfig().fidelity (episode is imported lazily, see _policy)
    lifted_label: LiftedLabel = "carried"  # = EpisodeConfig().lifted_label: what a grasp's outcome counts
    oracle_budget: int = 32
    # None resolves to noodlesim.policy.default_depths_m() at construction, so config.json holds the
    # depths a run really used and a resume under another default action space is refused
    depths_m: tuple | None = None
    oracle_search: OracleSearch = "adaptive"
    # policy custom (noodlesim.policy.custom_policy): "module:attribute" or "file.py:attribute" (a relative
    # file from the working directory, every worker's: a benchmark restored on another machine finds its
    # factory in the same checkout layout) of a callable factory(estimator=, depths_m=, **policy_options)
    # -> Policy; `run`, where given, is its estimator
    policy_factory: str | None = None
    # sha256 of the file that defines the factory, taken when the config is made (None: now). A resume, and
    # every worker, under another version of that file is refused: its trials would not be one policy's.
    policy_factory_sha256: str | None = None
    # more keywords for the factory, as (name, text) pairs sorted by name (config.json: an object); files they
    # name are the user's to keep unchanged, only the factory's own file is fingerprinted
    policy_options: tuple = ()
    # policy portion (noodlesim.portion): the single-grasp policy of each grasp, and when to stop
    portion_inner: PolicyName = "robust"
    portion_tolerance_g: float = 2.0
    portion_max_grasps: int = 6
    portion_undershoot: float = 0.3  # without shedding
    portion_shed_speed_mm_s: float = 5.0  # over-grasp and shed the excess (noodlesim.portion.shed_to); 0: never
    portion_overshoot: float = 0.3  # with shedding
    portion_overshoot_max_g: float = 15.0  # ...but at most this many grams over the remainder (0: no bound)
    portion_shed_max_s: float = 8.0  # simulated seconds of shedding per grasp at most
    portion_shed_stage_g: float = 0.0  # each opening of a shed also stops after this drop (0: one opening)
    portion_transfer_lift_m: float = 0.05  # the scale is read this much above the hold height (0: at it)
    portion_shed_aim: float = 0.5  # a shed stops at the remainder plus this fraction of the tolerance
    portion_shed_regrip: bool = True  # the fingers close back once a shed has reached the remainder
    portion_still_g: float = 1.0  # a scale reading repeats until windows agree within this (0: one window)
    portion_transfer_still_windows: int = 3  # ... this many in a row at the transfer height (a shed's: two)
    # what the policy sees through (noodlesim.sensor.SENSOR_PRESETS): the exact render, or a stereo RGB-D
    # sensor's noise on every view it decides on (the grasp's heights still come from the exact depth)
    sensor_noise: SensorName = "none"

    @property
    def grasp_policy(self) -> str:
        """The policy that chooses each grasp: ``portion_inner`` for a portion, else ``policy``."""
        return self.portion_inner if self.policy == "portion" else self.policy

    def __post_init__(self) -> None:
        check_choice("policy", self.policy, PolicyName)
        check_choice("portion_inner", self.portion_inner, SINGLE_GRASP_POLICIES)
        check_choice("lifted_label", self.lifted_label, LiftedLabel)
        check_choice("sensor_noise", self.sensor_noise, SensorName)
        if self.grasp_policy in LEARNED_POLICIES and not self.run:
            raise ConfigError("run", f"the {self.grasp_policy!r} policy needs an estimator run")
        self._check_factory()
        check_range("portion_tolerance_g", self.portion_tolerance_g, 0.0, 1000.0)
        check_range("portion_max_grasps", self.portion_max_grasps, 1, 100, integer=True)
        check_range("portion_undershoot", self.portion_undershoot, 0.0, 0.9)
        check_range("portion_shed_speed_mm_s", self.portion_shed_speed_mm_s, 0.0, 200.0)
        check_range("portion_overshoot", self.portion_overshoot, 0.0, 3.0)
        check_range("portion_overshoot_max_g", self.portion_overshoot_max_g, 0.0, 10_000.0)
        check_range("portion_shed_max_s", self.portion_shed_max_s, 0.0, 30.0)
        check_range("portion_shed_stage_g", self.portion_shed_stage_g, 0.0, 10_000.0)
        check_range("portion_transfer_lift_m", self.portion_transfer_lift_m, 0.0, 0.2)
        if not isinstance(self.portion_shed_regrip, bool):
            raise ConfigError("portion_shed_regrip", f"must be true or false, got {self.portion_shed_regrip!r}")
        check_range("portion_still_g", self.portion_still_g, 0.0, 100.0)
        check_range("portion_transfer_still_windows", self.portion_transfer_still_windows, 2, 10, integer=True)
        check_range("portion_shed_aim", self.portion_shed_aim, 0.0, 1.0)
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
        if not isinstance(self.scene, SceneConfig):
            raise ConfigError("scene", f"must be a SceneConfig, got {type(self.scene).__name__}")
        if not self.scene.with_gripper:
            raise ConfigError("scene.with_gripper", "must be true (trials need the gripper)", "true")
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

    def _check_factory(self) -> None:
        """policy_options as sorted (name, text) pairs of keywords a factory can take; policy_factory and
        policy_options only for the custom policy (its own, or a portion's inner one); the factory's source
        sha256 taken unless the config already holds one (a stored config: run.py's workers compare it
        with the file)."""
        options = self.policy_options
        if isinstance(options, dict):
            options = tuple(options.items())
        try:
            pairs = tuple(sorted((str(k), v) for k, v in options))
        except (TypeError, ValueError):
            raise ConfigError("policy_options", f"must be (name, value) pairs, got {options!r}") from None
        object.__setattr__(self, "policy_options", pairs)
        for k, v in pairs:
            if not k.isidentifier() or k in ("estimator", "depths_m"):
                raise ConfigError(
                    "policy_options",
                    f"{k!r} is not a keyword the factory can take",
                    "a Python name other than estimator and depths_m",
                )
            if not isinstance(v, str):
                raise ConfigError("policy_options", f"{k}: the value must be text, got {v!r}")
        if len({k for k, _ in pairs}) != len(pairs):
            raise ConfigError("policy_options", f"a name given twice in {[k for k, _ in pairs]}")
        if self.grasp_policy != CUSTOM_POLICY:
            if self.policy_factory is not None or self.policy_factory_sha256 is not None:
                raise ConfigError(
                    "policy_factory", f"only for the {CUSTOM_POLICY!r} policy, not {self.grasp_policy!r}", "none"
                )
            if pairs:
                raise ConfigError("policy_options", f"only for the {CUSTOM_POLICY!r} policy, not {self.grasp_policy!r}")
            return
        allowed = "'module:attribute' or 'file.py:attribute'"
        if not self.policy_factory:
            raise ConfigError("policy_factory", f"the {CUSTOM_POLICY!r} policy needs a factory", allowed)
        try:
            if self.policy_factory_sha256 is None:
                object.__setattr__(
                    self, "policy_factory_sha256", plugins.source_sha256(self.policy_factory, "policy_factory")
                )
        except ValueError as e:
            raise ConfigError("policy_factory", str(e).removeprefix("policy_factory: "), allowed) from None

    def portion_config(self, target_g: float) -> PortionConfig:
        """The :class:`noodlesim.portion.PortionConfig` of a portion toward ``target_g``: every
        ``portion_<field>`` of this config that names a PortionConfig field, the tolerance at most the
        target."""
        from noodlesim.portion import PortionConfig

        names = {f.name for f in fields(PortionConfig)}
        given = {
            f.name.removeprefix("portion_"): getattr(self, f.name)
            for f in fields(self)
            if f.name.startswith("portion_") and f.name.removeprefix("portion_") in names
        }
        return PortionConfig(**{**given, "target_g": target_g, "tolerance_g": min(self.portion_tolerance_g, target_g)})

    @property
    def scene_name(self) -> str:
        """The scene preset the benchmark runs (``custom`` for a scene that is none of them)."""
        return preset_name(self.scene) or "custom"

    def to_dict(self) -> dict:
        """As config.json holds it (JSON types: lists, ``policy_options`` an object); :meth:`from_dict` reads
        it back."""
        d = asdict(self)
        d["targets_g"] = list(self.targets_g)
        assert self.depths_m is not None  # resolved by __post_init__
        d["depths_m"] = list(self.depths_m)
        d["policy_options"] = dict(self.policy_options)
        return json.loads(json.dumps(d))  # as config.json holds it: lists, not tuples (the scene's)

    def record(self, out: str | Path) -> dict:
        """What ``out/config.json`` holds: :meth:`to_dict` and, where ``run`` is a folder here, that folder
        relative to ``out`` as ``run_from_run`` (:func:`noodlesim.io.links_from`), so a folder of
        benchmarks and runs moved whole still finds its estimator (:func:`stored_run`)."""
        d = self.to_dict()
        if self.run and Path(self.run).is_dir():
            d["run_from_run"] = links_from(out, run=self.run)["run_from_run"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> BenchConfig:
        """The config of a :meth:`to_dict` (or stored config.json) dict, an older one upgraded first
        (:func:`upgrade_config`)."""
        d = upgrade_config(d)
        d["targets_g"] = tuple(d["targets_g"])
        d["depths_m"] = tuple(d["depths_m"])
        d["policy_options"] = tuple(d["policy_options"].items())
        d["scene"] = SceneConfig.from_dict(d["scene"])
        return cls(**d)


def upgrade_config(d: dict) -> dict:
    """A config.json of noodlesim 0.1: its null ``depths_m`` meant 0.1's default grid (2.5-45 mm), and without
    ``oracle_search`` its oracle searched at random (the other policies never read the field, so they
    resume under the current default). Configs from before the portion policy get its defaults, and
    those from before shedding do not shed, and those from before the transfer lift read the scale at the
    hold height, and those from before the regrip and still readings neither regrip nor wait, and shed to the edge
    of the tolerance; those from before the overshoot's bound in grams have none, and shed in one opening of
    at most 4 s; those from before sensor noise saw the exact render, and scenes from before the strips' material spreads have none. The record's link to its run (``run_from_run``, :meth:`BenchConfig.record`) is not an
    option and is dropped."""
    d = dict(d)
    d.pop("run_from_run", None)
    if d.get("depths_m") is None:
        # written by noodlesim 0.1, whose default depths were 2.5-45 mm every 2.5 mm
        d["depths_m"] = [round(0.0025 * i, 6) for i in range(1, 19)]
    if "oracle_search" not in d:
        d["oracle_search"] = "random" if d.get("policy") == "oracle" else BenchConfig.oracle_search
    for name in ("portion_inner", "portion_tolerance_g", "portion_max_grasps", "portion_undershoot"):
        d.setdefault(name, getattr(BenchConfig, name))  # before 0.3's portion policy: never read
    if "portion_shed_speed_mm_s" not in d:  # before shedding: portions never shed
        d["portion_shed_speed_mm_s"] = 0.0
        d.setdefault("portion_overshoot", BenchConfig.portion_overshoot)
    d.setdefault("portion_transfer_lift_m", 0.0)  # before the transfer lift: read at the hold height
    d.setdefault("portion_shed_regrip", False)  # before the regrip: the fingers stayed where a shed stopped
    d.setdefault("portion_still_g", 0.0)  # before still readings: one window
    d.setdefault("portion_transfer_still_windows", 2)  # to session 20: two windows in a row agreed
    d.setdefault("portion_shed_aim", 1.0)  # before the aim: a shed stopped at the tolerance's edge
    d.setdefault("portion_overshoot_max_g", 0.0)  # before the bound: the overshoot had none
    d.setdefault("portion_shed_max_s", 4.0)  # PortionConfig's limit from shedding's start to session 16
    d.setdefault("portion_shed_stage_g", 0.0)  # before stages: one opening
    d.setdefault("lifted_label", "clear")  # before the carried label: every strip clear of the pile
    d.setdefault("policy_factory", None)  # before custom policies
    d.setdefault("policy_factory_sha256", None)
    d.setdefault("policy_options", {})
    d.setdefault("sensor_noise", "none")  # before sensor noise: the exact render
    if "scene" not in d:  # before the scene field: scene 0.2's strips with these three options
        old = {k: d.pop(k) for k in ("strips", "section", "segments") if k in d}
        strip = StripConfig(**{k: old[k] for k in ("section", "segments") if k in old})
        scene = SceneConfig(**({"strips": old["strips"]} if "strips" in old else {}), strip=strip)
        d["scene"] = json.loads(json.dumps(scene.to_dict()))  # as a config.json holds it
    else:  # fields added to the scene since (the strips' material spreads) take their defaults
        try:
            d["scene"] = json.loads(json.dumps(SceneConfig.from_dict(d["scene"]).to_dict()))
        except ConfigError:
            pass  # an invalid stored scene shows up as a difference (or fails where it is built)
    return d


def run_scene(run: str | Path) -> SceneConfig | None:
    """The scene of the dataset an estimator run was trained on (a learn.train run, or a learn.ensemble's
    first member, either of them through a learn.calibrate run's ``base``): its ``config.json`` names the
    dataset, whose ``meta/info.json`` holds the scene. None when the run or its dataset cannot be read
    here (moved, or an in-memory test run)."""
    path = Path(run)
    try:
        if (path / "calibration.json").is_file():
            path = path / json.loads((path / "calibration.json").read_text())["base"]  # an absolute base wins
        if (path / "ensemble.json").is_file():
            members = json.loads((path / "ensemble.json").read_text())["members"]
            path = path / members[0]
        data = linked_path(path, json.loads((path / "config.json").read_text()), "data")
        if data is None:
            return None
        info = json.loads((data / "meta" / "info.json").read_text())
        return SceneConfig.from_dict(info["generation"]["scene"])
    except (OSError, ValueError, KeyError, IndexError, TypeError, ConfigError):
        return None


def stored_run(out: str | Path, record: dict) -> Path | None:
    """The estimator run that the benchmark in ``out`` (``record``: its config.json) names, as this machine
    finds it: relative to ``out`` where that exists (the folders moved together), else as stored. None for
    a benchmark without a run."""
    return linked_path(out, record, "run")


def same_run(out: str | Path, record: dict, run: str | Path | None) -> bool:
    """Whether ``run`` (a resume's ``--run``) is the run that the stored ``record`` of ``out`` names: the
    same text, or the same folder here."""
    if record.get("run") == (None if run is None else str(run)):
        return True
    here = stored_run(out, record)
    return here is not None and run is not None and here.is_dir() and here.resolve() == Path(run).resolve()


def calibration_bench_seeds(run: str | Path) -> list[int]:
    """The benchmark seeds whose piles a ``learn.calibrate --trials`` run was fitted on ([] for any other
    run, or one whose calibration cannot be read here: loading it will say why)."""
    try:
        rec = json.loads((Path(run) / "calibration.json").read_text())
        return [int(s) for s in rec.get("fitted_on", {}).get("bench_seeds", [])]
    except (OSError, ValueError, TypeError, AttributeError):
        return []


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


def parse_policy_options(texts) -> tuple[tuple[str, str], ...]:
    """``("name=text", ...)`` (``--policy-option``, repeated) as (name, text) pairs; a ConfigError naming
    ``policy_options`` for an item without ``=``."""
    pairs = []
    for t in texts:
        name, sep, value = str(t).partition("=")
        if not sep or not name.strip():
            raise ConfigError("policy_options", f"must be NAME=TEXT, got {t!r}", "NAME=TEXT")
        pairs.append((name.strip(), value))
    return tuple(pairs)
