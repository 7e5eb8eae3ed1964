"""Action-selection policies for target-weight picking (paper section 3) and their candidate grid.

Every policy answers ``choose(target_g, frame, context) -> Decision``:

- ``paper`` (:class:`LikelihoodPolicy`): enumerate the candidate grid (width 30-80 mm every 2.5 mm, grasp
  centre x and y every 1 cm over the bin where the fingers fit at that width, the configured depths),
  score each candidate with the estimator's Gaussian N(mu, s) and execute the one with the highest
  log-density of the target: ``-log s - (T - mu)^2 / (2 s^2)``.
- ``tolerance`` (:class:`ToleranceLikelihoodPolicy`, ours): the candidate with the highest predicted
  probability that the picked mass lands within +/-10% of the target:
  ``Phi((1.1 T - mu) / s) - Phi((0.9 T - mu) / s)`` (log-density as the tie-break where every
  probability underflows to 0).
- ``random`` (:class:`RandomPolicy`): the dataset's uniform random action
  (:func:`noodlesim.dataset.generate.sample_action`).
- ``oracle`` (:class:`OraclePolicy`): runs up to ``budget`` grid candidates in simulation from the
  pile's snapshot (half a width x depth stratified design shared by the pile's targets, half a search
  directed at the target; or a seeded random subset) and keeps the one whose lifted mass is closest
  to the target: the practical limit of any action-selection policy over that grid and budget.
- ``custom`` (:func:`custom_policy`): the user's own, built by the callable a ``"module:attribute"`` or
  ``"file.py:attribute"`` path names (``noodlesim bench --policy-factory``).

Each candidate position's crop is cut once from the frame (:func:`noodlesim.rendering.crop_rgbd`) and
encoded once; all its (width, depth) actions are scored in one batch. The estimator is any
:class:`noodlesim.estimator.WeightEstimator` (``learn.runs.WeightModel`` is one):
``encode(rgb_uint8 (B,H,W,3), depth_m (B,H,W)) -> codes (B, ...)`` and ``score(code (1, ...), actions
(N, 4)) -> mean_g (N,), std_g (N,)``; the action columns passed are ``(width_mm, depth_m, x_m, y_m)``
(an estimator trained without ``--use-xy`` reads the first two). This module needs no torch.

Depth grid: the paper's text gives a garbled depth range ("0.025 to 0.020 m with a 0.025 m step", read
as 2.5-20 mm every 2.5 mm: 8 levels, 21 x 8 = 168 width x depth actions per position). Our piles are
deeper (``ActionSpace`` allows 2.5-55 mm), so the default :func:`default_depths_m` keeps the paper's
2.5 mm step over the configured action space's depth range (2.5-55 mm: 22 levels). ``--depths`` sets
any other list.
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from noodlesim import plugins
from noodlesim.action import Action, ActionSpace
from noodlesim.config import BinConfig, CameraConfig, literal_values
from noodlesim.estimator import WeightEstimator

import numpy as np

PolicyName = Literal["random", "paper", "tolerance", "robust", "oracle", "custom", "portion"]
POLICIES = literal_values(PolicyName)
LEARNED_POLICIES = ("paper", "tolerance", "robust")  # the policies that score with an estimator (--run)
CUSTOM_POLICY = "custom"  # a user's own policy, built by the factory a "module:attribute" path names
# portion (noodlesim.portion) is several grasps, each chosen by one of the single-grasp policies
SINGLE_GRASP_POLICIES = tuple(p for p in POLICIES if p != "portion")
TOLERANCE_REL = 0.10
# Columns of the candidate array returned by candidate_grid.
X, Y, WIDTH, DEPTH = 0, 1, 2, 3


class PolicyError(ValueError):
    """A policy cannot be built or run as asked; the message says why."""


# ------------------------------------------------------------------------------------ candidate grid
def _steps(lo: float, hi: float, step: float) -> np.ndarray:
    """lo, lo + step, ... up to hi (inclusive within a rounding tolerance)."""
    n = int(math.floor((hi - lo) / step + 1e-9)) + 1
    return lo + step * np.arange(n)


def default_depths_m(space: ActionSpace | None = None, step_m: float = 0.0025) -> list[float]:
    """The paper's 2.5 mm depth step over the action space's depth range (2.5-55 mm: 22 levels)."""
    space = space or ActionSpace()
    return [round(float(d), 6) for d in _steps(space.depth_min_m, space.depth_max_m, step_m)]


def candidate_grid(
    space: ActionSpace | None = None,
    bin_: BinConfig | None = None,
    depths_m: list[float] | None = None,
    xy_step_m: float = 0.01,
    width_step_mm: float = 2.5,
) -> np.ndarray:
    """The paper's candidate actions as an (N, 4) float64 array of (x_m, y_m, width_mm, depth_m).

    Widths from the action space's minimum to its maximum every ``width_step_mm``; x and y on the grid
    of multiples of ``xy_step_m`` (centred on the bin axis) that keeps the finger circle inside the
    walls at that width (:meth:`ActionSpace.xy_limits_m`); every depth of ``depths_m`` (default
    :func:`default_depths_m`). Rows are sorted by (x, y), then width, then depth, so the candidates of
    one position are contiguous. Every row passes :meth:`Action.validate`.
    """
    space = space or ActionSpace()
    bin_ = bin_ or BinConfig()
    depths = np.asarray(default_depths_m(space) if depths_m is None else depths_m, dtype=np.float64)
    if depths.size == 0:
        raise PolicyError("depths: at least one depth is needed")
    bad = (depths < space.depth_min_m - 1e-12) | (depths > space.depth_max_m + 1e-12)
    if bad.any():
        raise PolicyError(
            f"depths: every depth must be in [{space.depth_min_m}, {space.depth_max_m}] m, got {depths[bad].tolist()}"
        )
    if not (xy_step_m > 0 and width_step_mm > 0):
        raise PolicyError("xy_step_m and width_step_mm must be > 0")
    rows = []
    for w in _steps(space.width_min_mm, space.width_max_mm, width_step_mm):
        w = round(float(w), 6)
        hx, hy = space.xy_limits_m(bin_, w)
        if hx < 0 or hy < 0:
            continue
        kx, ky = int(math.floor(hx / xy_step_m + 1e-9)), int(math.floor(hy / xy_step_m + 1e-9))
        for i in range(-kx, kx + 1):
            for j in range(-ky, ky + 1):
                for d in depths:
                    rows.append((round(i * xy_step_m, 6), round(j * xy_step_m, 6), w, float(d)))
    grid = np.array(rows, dtype=np.float64).reshape(-1, 4)
    order = np.lexsort((grid[:, DEPTH], grid[:, WIDTH], grid[:, Y], grid[:, X]))
    return grid[order]


def row_action(row) -> Action:
    """The :class:`Action` of one candidate row (x_m, y_m, width_mm, depth_m), as :func:`candidate_grid` lays
    them out."""
    return Action(x_m=float(row[X]), y_m=float(row[Y]), width_mm=float(row[WIDTH]), depth_m=float(row[DEPTH]))


# ------------------------------------------------------------------------------------ objectives
def gaussian_logpdf(target_g: float, mean_g: np.ndarray, std_g: np.ndarray) -> np.ndarray:
    """log N(target; mean, std), per candidate (the paper's likelihood)."""
    s = np.asarray(std_g, dtype=np.float64)
    z = (target_g - np.asarray(mean_g, dtype=np.float64)) / s
    return -np.log(s) - 0.5 * z * z - 0.5 * math.log(2 * math.pi)


def tolerance_probability(
    target_g: float, mean_g: np.ndarray, std_g: np.ndarray, rel: float = TOLERANCE_REL
) -> np.ndarray:
    """P((1 - rel) T <= m <= (1 + rel) T) under N(mean, std), per candidate."""
    from scipy.special import ndtr

    m = np.asarray(mean_g, dtype=np.float64)
    s = np.asarray(std_g, dtype=np.float64)
    return ndtr(((1 + rel) * target_g - m) / s) - ndtr(((1 - rel) * target_g - m) / s)


# ------------------------------------------------------------------------------------ interface
@dataclass
class Decision:
    """A policy's choice: the action to execute and what the policy knew of it. The predicted mass (g) is
    NaN where the policy has no estimate (random, oracle); ``wall_s`` is the decision's wall time (s)."""

    action: Action
    predicted_mean_g: float = math.nan
    predicted_std_g: float = math.nan
    n_candidates: int = 0  # candidates scored (learned policies) or simulated (oracle)
    wall_s: float = 0.0
    objective: float = math.nan  # the chosen candidate's log-density / probability / -|error|
    result: Any = None  # oracle: the EpisodeResult of the chosen action (already simulated)
    tried: list = field(default_factory=list)  # oracle: [(Action, lifted_mass_g, flagged)] in trial order


@dataclass
class PolicyContext:
    """What a policy may use besides the target and the frame."""

    action_space: ActionSpace = field(default_factory=ActionSpace)
    bin: BinConfig = field(default_factory=BinConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    seed: int = 0  # per-decision seed (random and oracle policies)
    episode: Any = None  # an open noodlesim.episode.Episode on the pile's snapshot (oracle only)
    # a seed shared by every decision on ``episode``'s snapshot, whichever target comes first (the
    # oracle's design); None: ``seed``
    design_seed: int | None = None


class Policy(Protocol):
    """What every policy provides: a ``name`` and :meth:`choose`."""

    name: str

    def choose(self, target_g: float, frame, context: PolicyContext) -> Decision:
        """The grasp for a target mass ``target_g`` (g), given the top camera's
        :class:`~noodlesim.rendering.RgbdFrame` of the pile and the ``context``."""
        ...


class RandomPolicy:
    """The dataset's uniform random action; ignores the target and the frame."""

    name = "random"

    def choose(self, target_g: float, frame, context: PolicyContext) -> Decision:
        """:func:`~noodlesim.dataset.generate.sample_action` drawn with ``context.seed``."""
        from noodlesim.dataset.generate import sample_action

        t0 = time.perf_counter()
        action = sample_action(context.action_space, context.bin, context.seed)
        return Decision(action=action, n_candidates=1, wall_s=time.perf_counter() - t0)


def crop_codes(estimator: WeightEstimator, frame, positions: np.ndarray, camera: CameraConfig):
    """Cuts the RGB-D crop at every (x, y) of ``positions`` (P, 2) and encodes them in one batch: ``camera``'s
    crop geometry (50 x 50 px over 100 mm), or the estimator's own where it names one
    (:func:`noodlesim.estimator.crop_camera`)."""
    from noodlesim.estimator import crop_camera
    from noodlesim.rendering import crop_rgbd

    camera = crop_camera(estimator, camera)
    crops = np.stack([crop_rgbd(frame, float(x), float(y), camera) for x, y in positions])
    rgb = np.clip(np.rint(crops[..., :3].astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    return estimator.encode(rgb, np.ascontiguousarray(crops[..., 3]))


#: views whose scores a policy keeps: a portion's later grasps see new views, and a pile's first view,
#: shared by every target's portion, should still be there when the next target starts
VIEWS_KEPT = 4


@dataclass
class ScoredView:
    """One view's scores on the candidate grid (:meth:`LikelihoodPolicy.score_grid`)."""

    frame: Any  # the RgbdFrame scored
    camera: CameraConfig  # the crops' camera
    grid_key: tuple[ActionSpace, BinConfig]
    grid: np.ndarray  # (N, 4)
    mean_g: np.ndarray  # (N,)
    std_g: np.ndarray  # (N,)
    wall_s: float  # the scoring's wall time
    extra: Any  # a subclass's state for its objective (robust: the members' scores)


def same_view(a, b) -> bool:
    """Whether two :class:`~noodlesim.rendering.RgbdFrame` hold the same pixels, depths and camera."""
    ca, cb = a.camera, b.camera
    return (
        (ca.width_px, ca.height_px) == (cb.width_px, cb.height_px)
        and np.array_equal(ca.intrinsics, cb.intrinsics)
        and np.array_equal(ca.world_from_camera, cb.world_from_camera)
        and np.array_equal(a.rgb, b.rgb)
        and np.array_equal(a.depth_m, b.depth_m, equal_nan=True)
    )


def grid_positions(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidate grid's (x, y) positions in grid order (P, 2), and each one's rows
    ``grid[starts[i] : ends[i]]`` (the grid lists a position's candidates together)."""
    positions, starts = np.unique(grid[:, :2], axis=0, return_index=True)
    order = np.argsort(starts)
    positions, starts = positions[order], starts[order]
    return positions, starts, np.append(starts[1:], len(grid))


class LikelihoodPolicy:
    """The paper's policy: the grid candidate with the highest Gaussian log-density of the target."""

    name = "paper"

    def __init__(
        self,
        estimator: WeightEstimator,
        depths_m: list[float] | None = None,
        xy_step_m: float = 0.01,
        width_step_mm: float = 2.5,
    ):
        self.estimator = estimator
        self.depths_m = depths_m
        self.xy_step_m = xy_step_m
        self.width_step_mm = width_step_mm
        self._grid_key: tuple[ActionSpace, BinConfig] | None = None
        self._grid: np.ndarray | None = None
        self._views: list[ScoredView] = []  # the last VIEWS_KEPT views scored, the most recent last

    def grid(self, context: PolicyContext) -> np.ndarray:
        """The (N, 4) :func:`candidate_grid` of the context's action space and bin, cached until they change."""
        key = (context.action_space, context.bin)
        if self._grid_key != key:
            self._grid = candidate_grid(
                context.action_space, context.bin, self.depths_m, self.xy_step_m, self.width_step_mm
            )
            self._grid_key = key
        assert self._grid is not None  # computed when _grid_key was set
        return self._grid

    def objective(self, target_g: float, mean_g: np.ndarray, std_g: np.ndarray) -> np.ndarray:
        """(N,) score to maximise per candidate: here the log-density of ``target_g`` (:func:`gaussian_logpdf`)."""
        return gaussian_logpdf(target_g, mean_g, std_g)

    def score_grid(self, frame, context: PolicyContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(grid (N, 4), mean_g (N,), std_g (N,)): every candidate scored, one encode per position."""
        grid = self.grid(context)
        positions, starts, ends = grid_positions(grid)
        codes = crop_codes(self.estimator, frame, positions, context.camera)
        mean = np.empty(len(grid))
        std = np.empty(len(grid))
        cols = [WIDTH, DEPTH, X, Y]  # (width_mm, depth_m, x_m, y_m)
        for i, (a, b) in enumerate(zip(starts, ends)):
            m, s = self.estimator.score(codes[i : i + 1], grid[a:b][:, cols].astype(np.float32))
            mean[a:b] = np.asarray(m, dtype=np.float64).reshape(-1)
            std[a:b] = np.asarray(s, dtype=np.float64).reshape(-1)
        return grid, mean, std

    def _kept(self, frame, context: PolicyContext) -> ScoredView | None:
        """The kept scores of this view, if any: the same frame object, or a frame of the same pixels and
        camera (a portion's first view of a pile is rendered again for every target), on the same grid
        and crop camera."""
        key = (context.action_space, context.bin)
        for i, v in enumerate(self._views):
            if v.grid_key == key and v.camera == context.camera and (v.frame is frame or same_view(v.frame, frame)):
                self._views.append(self._views.pop(i))
                return v
        return None

    def _view_extra(self) -> Any:
        """What :meth:`objective` reads besides the mean and std, as the last :meth:`score_grid` left it."""
        return None

    def _use_view_extra(self, extra: Any) -> None:
        """Restores :meth:`_view_extra` of a kept view."""

    def choose(self, target_g: float, frame, context: PolicyContext) -> Decision:
        """The best candidate for ``target_g``. The grid's scores depend on the view only, so the last
        :data:`VIEWS_KEPT` views' are kept for the next targets on them (:meth:`_kept`); ``wall_s``
        counts the scoring either way."""
        t0 = time.perf_counter()
        view = self._kept(frame, context)
        if view is not None:
            self._use_view_extra(view.extra)
        else:
            scores = self.score_grid(frame, context)
            key = (context.action_space, context.bin)
            view = ScoredView(frame, context.camera, key, *scores, time.perf_counter() - t0, self._view_extra())
            self._views = [*self._views[-(VIEWS_KEPT - 1) :], view]
        grid, mean, std, score_wall = view.grid, view.mean_g, view.std_g, view.wall_s
        t1 = time.perf_counter()
        obj = self.objective(target_g, mean, std)
        k = self._argmax(target_g, obj, mean, std)
        return Decision(
            action=row_action(grid[k]),
            predicted_mean_g=float(mean[k]),
            predicted_std_g=float(std[k]),
            n_candidates=len(grid),
            wall_s=score_wall + time.perf_counter() - t1,
            objective=float(obj[k]),
        )

    def _argmax(self, target_g, obj, mean, std) -> int:
        obj = np.where(np.isfinite(obj), obj, -np.inf)
        return int(np.argmax(obj))


class ToleranceLikelihoodPolicy(LikelihoodPolicy):
    """Ours: the grid candidate with the highest predicted probability of landing within +/-10% of T."""

    name = "tolerance"

    def __init__(
        self,
        estimator: WeightEstimator,
        depths_m: list[float] | None = None,
        xy_step_m: float = 0.01,
        width_step_mm: float = 2.5,
        rel: float = TOLERANCE_REL,
    ):
        super().__init__(estimator, depths_m, xy_step_m, width_step_mm)
        self.rel = rel

    def objective(self, target_g, mean_g, std_g):
        """(N,) probability of landing within +/-``rel`` of ``target_g`` (:func:`tolerance_probability`)."""
        return tolerance_probability(target_g, mean_g, std_g, self.rel)

    def _argmax(self, target_g, obj, mean, std) -> int:
        obj = np.where(np.isfinite(obj), obj, -np.inf)
        if not np.max(obj) > 0:  # every probability underflowed: fall back to the likelihood
            return super()._argmax(target_g, gaussian_logpdf(target_g, mean, std), mean, std)
        return int(np.argmax(obj))


def mixture_tolerance_probability(
    target_g: float, member_mean_g: np.ndarray, member_std_g: np.ndarray, rel: float = TOLERANCE_REL
) -> np.ndarray:
    """P((1 - rel) T <= m <= (1 + rel) T) under the equal-weight mixture of the members' Gaussians:
    ``member_mean_g`` and ``member_std_g`` (M, N) -> (N,). Members that disagree spread the mixture, so
    a candidate only some members like scores low even where the pooled mean is on the target."""
    return tolerance_probability(target_g, member_mean_g, member_std_g, rel).mean(axis=0)


ROBUST_SUPPORT_SCALE = 1.0  # support_distance at which a candidate's probability is discounted by e^-1/2


class RobustPolicy(ToleranceLikelihoodPolicy):
    """Ours, against the optimiser's curse: the paper's argmax over 18,810 candidates picks the ones the
    estimator over-predicts most (on 0.2 data the chosen grasps lifted 2-11 g less than predicted).

    It maximises the probability of landing within +/-``rel`` of the target under the ensemble's
    *mixture* (:func:`mixture_tolerance_probability`; a plain estimator is a one-member ensemble), times
    ``exp(-d^2 / (2 support_scale^2))`` where the estimator reports a support distance d
    (:class:`~noodlesim.estimator.SupportAware`): candidates outside the training support, or where the
    members disagree, lose to supported ones of the same mean. No estimator shipped with noodlesim or
    ``learn`` reports a support distance: with them, out-of-support candidates are discounted only
    through the members' disagreement, which widens the mixture. ``predicted_std_g`` of the decision is
    the mixture's (members' variance plus the spread of their means)."""

    name = "robust"

    def __init__(
        self,
        estimator: WeightEstimator,
        depths_m: list[float] | None = None,
        xy_step_m: float = 0.01,
        width_step_mm: float = 2.5,
        rel: float = TOLERANCE_REL,
        support_scale: float = ROBUST_SUPPORT_SCALE,
    ):
        super().__init__(estimator, depths_m, xy_step_m, width_step_mm, rel)
        if not support_scale > 0:
            raise PolicyError(f"support_scale: must be > 0, got {support_scale!r}")
        self.support_scale = support_scale
        self._members: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (M, N) means, stds; (N,) weights

    def score_grid(self, frame, context: PolicyContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As the paper's, plus each member's scores and the support weight of every candidate; returns
        the mixture's mean and std."""
        from noodlesim.estimator import EnsembleEstimator, SupportAware

        grid = self.grid(context)
        positions, starts, ends = grid_positions(grid)
        codes = crop_codes(self.estimator, frame, positions, context.camera)
        cols = [WIDTH, DEPTH, X, Y]
        means, stds, weight = [], [], np.ones(len(grid))
        for i, (a, b) in enumerate(zip(starts, ends)):
            code, actions = codes[i : i + 1], grid[a:b][:, cols].astype(np.float32)
            if isinstance(self.estimator, EnsembleEstimator):
                m, sd = self.estimator.score_members(code, actions)
            else:
                m, sd = self.estimator.score(code, actions)
            means.append(np.atleast_2d(np.asarray(m, dtype=np.float64)))
            stds.append(np.atleast_2d(np.asarray(sd, dtype=np.float64)))
            if isinstance(self.estimator, SupportAware):
                d = np.asarray(self.estimator.support_distance(code, actions), dtype=np.float64).reshape(-1)
                weight[a:b] = np.exp(-0.5 * (d / self.support_scale) ** 2)
        mm, ss = np.concatenate(means, axis=1), np.concatenate(stds, axis=1)
        self._members = (mm, ss, weight)
        mean = mm.mean(axis=0)
        std = np.sqrt((ss**2).mean(axis=0) + mm.var(axis=0))
        return grid, mean, std

    def _view_extra(self) -> Any:
        return self._members

    def _use_view_extra(self, extra: Any) -> None:
        self._members = extra

    def objective(self, target_g, mean_g, std_g):
        """(N,) mixture probability of landing within +/-``rel`` of ``target_g``, times each candidate's support
        weight, from the members' scores the last :meth:`score_grid` left (``mean_g`` and ``std_g`` unused)."""
        assert self._members is not None  # set by score_grid, which choose calls first
        mm, ss, weight = self._members
        return mixture_tolerance_probability(target_g, mm, ss, self.rel) * weight


OracleSearch = Literal["adaptive", "random"]
ORACLE_SEARCHES = literal_values(OracleSearch)
# The directed search stops this close to the target: about half a strip (a default strip weighs 2.76 g,
# so picked masses come in steps of it and a closer hit than ~1.4 g is mostly luck), or 3% of the target.
ORACLE_GOOD_ENOUGH_G = 1.5
ORACLE_GOOD_ENOUGH_REL = 0.03


class OraclePolicy:
    """Simulates up to ``budget`` grid candidates from the pile's snapshot and keeps the one whose lifted
    mass is closest to the target (flagged episodes are never chosen unless every tried one is flagged).

    ``search="random"``: a seeded random subset of ``budget`` grid candidates, the same for every
    target of a pile. ``search="adaptive"`` (default): half the budget (rounded up) is a design shared by
    the pile's targets, stratified over the grid's width and depth levels (a Latin hypercube: every
    width stratum and every depth stratum gets one candidate, at a random position where the fingers
    fit); the other half is spent per target on a line search along the grid's diagonal, from the
    narrowest, shallowest grasp (t = 0, taken to lift ~0 g) to the widest, deepest (t = 1), at the grid
    position of the design's closest outcome: first t = 1 (if even that lifts too little, the search
    ends), then bisection of the bracket between a too-light and a too-heavy outcome. It stops once an
    outcome is within 1.5 g (about half a strip) or 3% of the target; once the bracket is two adjacent
    diagonal grasps it tries their two mixes (the wider one shallower, the narrower one deeper) and then
    the closest grasp so far 1 cm aside, while budget is left. The only prior is that a wider, deeper
    grasp lifts more on average; every candidate is a grid action.

    Outcomes are cached per open Episode (one pile's snapshot): the shared design is simulated by the
    pile's first decision and reused by later ones. The design is drawn from the context's
    ``design_seed``, the same for every target of a pile whichever comes first, and a target's directed
    search uses the design and its own steps only, never another target's, so a decision is a function
    of (snapshot, design seed, target) alone and an interrupted benchmark resumes to the same result. An episode is a deterministic
    function of (snapshot, action), so reusing the design is what re-simulating it would give."""

    name = "oracle"

    def __init__(
        self,
        budget: int = 32,
        depths_m: list[float] | None = None,
        xy_step_m: float = 0.01,
        width_step_mm: float = 2.5,
        search: str = "adaptive",
    ):
        if budget < 1:
            raise PolicyError(f"--oracle-budget: must be >= 1, got {budget}")
        if search not in ORACLE_SEARCHES:
            raise PolicyError(f"--oracle-search: must be one of {', '.join(ORACLE_SEARCHES)}, got {search!r}")
        self.budget = budget
        self.depths_m = depths_m
        self.xy_step_m = xy_step_m
        self.width_step_mm = width_step_mm
        self.search = search
        # (the Episode itself, {action row: (EpisodeResult, sim wall s)}, design rows): holding the Episode,
        # not its id(), so that a later pile's Episode allocated at a freed one's address can never match
        self._cache: tuple[Any, dict, list] | None = None

    @property
    def design_size(self) -> int:
        """Candidates in the shared design: the whole budget for ``search="random"``, half of it (rounded up)
        otherwise."""
        return self.budget if self.search == "random" else (self.budget + 1) // 2

    def _grid(self, context: PolicyContext) -> np.ndarray:
        return candidate_grid(context.action_space, context.bin, self.depths_m, self.xy_step_m, self.width_step_mm)

    def candidates(self, context: PolicyContext) -> np.ndarray:
        """The shared design of a pile: ``design_size`` grid rows drawn with the context's
        ``design_seed`` (its ``seed`` where that is None)."""
        grid = self._grid(context)
        rng = np.random.default_rng(context.seed if context.design_seed is None else context.design_seed)
        k = min(self.design_size, len(grid))
        if self.search == "random":
            return grid[np.sort(rng.choice(len(grid), size=k, replace=False))]
        widths, depths = np.unique(grid[:, WIDTH]), np.unique(grid[:, DEPTH])
        # Latin hypercube over the (width, depth) levels: stratum k of each axis gets one candidate
        u_w = (rng.permutation(k) + rng.random(k)) / k
        u_d = (rng.permutation(k) + rng.random(k)) / k
        rows, taken = [], set()
        for fw, fd in zip(u_w, u_d):
            w = widths[min(int(fw * len(widths)), len(widths) - 1)]
            d = depths[min(int(fd * len(depths)), len(depths) - 1)]
            options: np.ndarray | list  # the grid rows at (w, d), then those of them not yet taken
            options = np.flatnonzero((grid[:, WIDTH] == w) & (grid[:, DEPTH] == d))
            options = [i for i in options if i not in taken] or [i for i in range(len(grid)) if i not in taken]
            i = int(options[rng.integers(len(options))])
            taken.add(i)
            rows.append(grid[i])
        return np.array(rows, dtype=np.float64).reshape(-1, 4)

    def _simulate(self, context: PolicyContext, outcomes: dict, row) -> tuple:
        key = tuple(float(v) for v in row)
        if key not in outcomes:
            t0 = time.perf_counter()
            r = context.episode.run(row_action(row), keep_images=False)
            outcomes[key] = (r, time.perf_counter() - t0)
        return outcomes[key]

    def _design(self, context: PolicyContext) -> tuple[dict, list, bool]:
        if self._cache is not None and self._cache[0] is context.episode:
            return self._cache[1], self._cache[2], True
        outcomes: dict = {}
        design = [tuple(float(v) for v in row) for row in self.candidates(context)]
        for row in design:
            self._simulate(context, outcomes, row)
        self._cache = (context.episode, outcomes, design)
        return outcomes, design, False

    @staticmethod
    def _ok(r) -> bool:
        return not r.flagged and math.isfinite(float(r.lifted_mass_g))

    def _diagonal_row(self, t: float, x: float, y: float, widths, depths, context: PolicyContext) -> tuple:
        """The grid action at fraction ``t`` of the way from (narrowest, shallowest) to (widest, deepest),
        centred at the grid position nearest (x, y) where the fingers fit at that width."""
        w = widths[min(int(round(t * (len(widths) - 1))), len(widths) - 1)]
        d = depths[min(int(round(t * (len(depths) - 1))), len(depths) - 1)]
        return self._fit(x, y, w, d, context)

    def _closest(self, keys, outcomes: dict, target_g: float):
        """The key of ``keys`` whose (unflagged) outcome is closest to the target, or None."""
        ok = [k for k in keys if self._ok(outcomes[k][0])]
        return min(ok, key=lambda k: abs(float(outcomes[k][0].lifted_mass_g) - target_g)) if ok else None

    def _fit(self, x: float, y: float, w: float, d: float, context: PolicyContext) -> tuple:
        """(x, y, w, d) with the centre moved to the nearest grid position where width w fits."""
        s = self.xy_step_m
        hx, hy = context.action_space.xy_limits_m(context.bin, w)
        kx, ky = math.floor(hx / s + 1e-9), math.floor(hy / s + 1e-9)
        return (
            round(min(max(round(x / s), -kx), kx) * s, 6),
            round(min(max(round(y / s), -ky), ky) * s, 6),
            float(w),
            float(d),
        )

    def _refinements(self, lo_row, hi_row, mine, outcomes, target_g, grid_index, context) -> list:
        """Once adjacent diagonal grasps bracket the target: the two mixes between them (the wider one
        shallower, the narrower one deeper), then the closest outcome's grasp 1 cm aside in x and y (the
        pile differs there; outcomes vary by strips from spot to spot)."""
        out = []
        if lo_row is not None and hi_row is not None:
            out += [
                self._fit(hi_row[0], hi_row[1], hi_row[2], lo_row[3], context),
                self._fit(lo_row[0], lo_row[1], lo_row[2], hi_row[3], context),
            ]
        closest = self._closest(mine, outcomes, target_g)
        if closest is not None:
            x, y, w, d = closest
            s = self.xy_step_m
            out += [self._fit(x + dx, y + dy, w, d, context) for dx, dy in ((s, 0), (-s, 0), (0, s), (0, -s))]
        return [r for r in out if r in grid_index]

    def choose(self, target_g: float, frame, context: PolicyContext) -> Decision:
        """The tried action whose lifted mass is closest to ``target_g``; ``frame`` is unused. Needs
        ``context.episode``. The decision's ``result`` is the chosen action's EpisodeResult, ``tried`` every
        simulated (action, lifted_mass_g, flagged), ``objective`` minus the error (g) and ``wall_s`` includes
        the design's simulations even where an earlier target ran them."""
        if context.episode is None:
            raise PolicyError("oracle: needs context.episode (an open Episode on the pile's snapshot)")
        t0 = time.perf_counter()
        outcomes, design, cached = self._design(context)
        mine = list(design)
        sim_wall = sum(outcomes[k][1] for k in design) if cached else 0.0
        if self.search == "adaptive":
            grid = self._grid(context)
            grid_index = {tuple(float(v) for v in row) for row in grid}
            widths, depths = np.unique(grid[:, WIDTH]), np.unique(grid[:, DEPTH])
            good = max(ORACLE_GOOD_ENOUGH_G, ORACLE_GOOD_ENOUGH_REL * target_g)
            # the search runs at the position of the design's closest outcome (the bin centre if none)
            start = self._closest(design, outcomes, target_g)
            x0, y0 = start[:2] if start is not None else (0.0, 0.0)
            # (t, mass, row): the narrowest, shallowest grasp is taken to lift ~0 g (row None: not simulated)
            lo: tuple[float, float, tuple | None]
            lo, hi = (0.0, 0.0, None), None
            t = 1.0  # first the widest, deepest grasp: is the target reachable here at all?
            stalled: list = []  # refinements once the bracket is below the diagonal's resolution
            refining = False
            for _ in range(self.budget - len(design)):
                closest = self._closest(mine, outcomes, target_g)
                if closest is not None and abs(float(outcomes[closest][0].lifted_mass_g) - target_g) <= good:
                    break
                row = None
                if not refining:
                    row = self._diagonal_row(t, x0, y0, widths, depths, context)
                    if row in mine or row not in grid_index:
                        if hi is None:
                            break
                        stalled = self._refinements(lo[2], hi[2], mine, outcomes, target_g, grid_index, context)
                        refining, row = True, None
                while row is None and stalled:
                    cand = stalled.pop(0)
                    row = cand if cand not in mine else None
                if row is None:
                    break
                fresh = row not in outcomes
                r, w = self._simulate(context, outcomes, row)
                mine.append(row)
                sim_wall += 0.0 if fresh else w  # fresh ones are inside this call's own wall time
                if refining:
                    continue
                if not self._ok(r):
                    break
                m = float(r.lifted_mass_g)
                if m < target_g:
                    lo = max(lo, (t, m, row), key=lambda v: v[0])
                    if hi is None:
                        break  # even the widest, deepest grasp here lifts too little
                else:
                    hi = (t, m, row) if hi is None or t < hi[0] else hi
                # bisection: the mass along the diagonal is ~0 for half of it and then rises steeply,
                # so a secant step (tried first) crept up from the light end by its minimum step
                t = 0.5 * (lo[0] + hi[0])
        best: Any  # an outcome (EpisodeResult) of ``outcomes``, a plain dict; None until the first
        best, best_err, tried = None, math.inf, []
        for k in mine:
            r = outcomes[k][0]
            lifted = float(r.lifted_mass_g)
            tried.append((r.action, lifted, bool(r.flagged)))
            err = abs(lifted - target_g) if self._ok(r) else math.inf
            if best is None or err < best_err:
                best, best_err = r, err
        # wall time per decision: the simulations it used, whether or not an earlier target paid them
        wall = (time.perf_counter() - t0) + sim_wall
        return Decision(
            action=best.action,
            predicted_mean_g=math.nan,
            predicted_std_g=math.nan,
            n_candidates=len(tried),
            wall_s=wall,
            objective=-best_err,
            result=best,
            tried=tried,
        )


def policy_factory(factory: str, options: dict[str, str] | None = None) -> Callable[..., Policy]:
    """The callable a custom policy's ``factory`` path names (``"module:attribute"`` or
    ``"file.py:attribute"``, :mod:`noodlesim.plugins`), checked to accept the keywords ``estimator`` and
    ``depths_m`` and those of ``options``; a PolicyError naming ``policy_factory`` otherwise."""
    try:
        make = plugins.resolve(factory, "policy_factory")
    except ValueError as e:
        raise PolicyError(str(e)) from None
    names = ", ".join(["estimator", "depths_m", *(options or {})])
    try:
        inspect.signature(make).bind(estimator=None, depths_m=None, **(options or {}))
    except TypeError as e:
        raise PolicyError(
            f"policy_factory: {factory!r} must accept the keywords {names} "
            f"(a factory that needs none of them can take **kwargs): {e}"
        ) from None
    except ValueError:  # no signature to read (some builtins): the call will say what is wrong
        pass
    return make


def custom_policy(
    factory: str,
    estimator: WeightEstimator | None = None,
    depths_m: list[float] | None = None,
    options: dict[str, str] | None = None,
) -> Policy:
    """The user's policy that ``factory`` builds (:func:`policy_factory`), called as
    ``factory(estimator=..., depths_m=..., **options)``: the estimator of the benchmark's run (None without
    one), the candidate depths in m, and the benchmark's ``--policy-option NAME=TEXT`` (text, for the
    factory to parse). What it returns must have ``choose(target_g, frame, context) -> Decision``
    (:class:`Policy`); ``context.seed`` is the decision's own seed, so a seeded policy is reproducible."""
    make = policy_factory(factory, options)
    policy = make(estimator=estimator, depths_m=None if depths_m is None else list(depths_m), **(options or {}))
    if not callable(getattr(policy, "choose", None)):
        raise PolicyError(
            f"policy_factory: {factory!r} returned {type(policy).__name__}, which has no choose(target_g, frame, context)"
        )
    return policy


def make_policy(
    name: str,
    estimator: WeightEstimator | None = None,
    depths_m: list[float] | None = None,
    oracle_budget: int = 32,
    oracle_search: str = "adaptive",
    factory: str | None = None,
    factory_options: dict[str, str] | None = None,
) -> Policy:
    """A policy by name; ``paper``, ``tolerance`` and ``robust`` need an estimator
    (:class:`~noodlesim.estimator.WeightEstimator`), ``custom`` a ``factory`` (:func:`custom_policy`)."""
    if name == "random":
        return RandomPolicy()
    if name == "oracle":
        return OraclePolicy(oracle_budget, depths_m, search=oracle_search)
    if name == CUSTOM_POLICY:
        if not factory:
            raise PolicyError(
                "policy_factory: the 'custom' policy needs a factory, 'module:attribute' or 'file.py:attribute'"
            )
        return custom_policy(factory, estimator, depths_m, factory_options)
    if name in LEARNED_POLICIES:
        if estimator is None:
            raise PolicyError(f"--run: the {name!r} policy needs an estimator run")
        cls = {"paper": LikelihoodPolicy, "tolerance": ToleranceLikelihoodPolicy, "robust": RobustPolicy}[name]
        return cls(estimator, depths_m)
    raise PolicyError(f"--policy: must be one of {', '.join(SINGLE_GRASP_POLICIES)}, got {name!r}")
