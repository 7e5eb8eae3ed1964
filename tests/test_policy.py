"""noodlesim.policy: the paper's candidate grid, the likelihood and tolerance policies on a hand-made
estimator whose answer is known, the random policy and the oracle on a tiny pile."""

import copy
import dataclasses
import math

from noodlesim import snapshot
from noodlesim.action import Action, ActionSpace
from noodlesim.config import BinConfig
from noodlesim.policy import (
    VIEWS_KEPT,
    LikelihoodPolicy,
    OraclePolicy,
    PolicyContext,
    PolicyError,
    RandomPolicy,
    ToleranceLikelihoodPolicy,
    candidate_grid,
    default_depths_m,
    gaussian_logpdf,
    make_policy,
    tolerance_probability,
)

import numpy as np
import pytest


class HandMadeEstimator:
    """mean = 1000 * depth_m * width_mm / 20 + 100 * x_m (g); std = 0.5 + 0.2 * (width_mm - 30) g.
    Counts encode and score calls."""

    def __init__(self, fixed_std=None):
        self.fixed_std = fixed_std
        self.encoded = 0
        self.encode_calls = 0
        self.score_calls = 0

    def encode(self, rgb, depth_m):
        assert rgb.dtype == np.uint8 and rgb.ndim == 4 and rgb.shape[1:] == (50, 50, 3)
        assert depth_m.shape == rgb.shape[:3]
        self.encode_calls += 1
        self.encoded += len(rgb)
        return np.zeros((len(rgb), 8), np.float32)

    def mean(self, a):  # a: (N, 4) width_mm, depth_m, x_m, y_m
        a = np.asarray(a, np.float64)
        return 1000 * a[:, 1] * a[:, 0] / 20 + 100 * a[:, 2]

    def std(self, a):
        a = np.asarray(a, np.float64)
        return np.full(len(a), self.fixed_std) if self.fixed_std else 0.5 + 0.2 * (a[:, 0] - 30)

    def score(self, code, actions):
        assert code.shape[0] == 1
        self.score_calls += 1
        return self.mean(actions), self.std(actions)


def _frame(small_pile):
    from noodlesim.episode import Episode

    snap = snapshot.capture(small_pile.scene, small_pile.data, small_pile.pile_config)
    ep = Episode(snap)
    return ep


@pytest.fixture(scope="module")
def episode(small_pile):
    ep = _frame(small_pile)
    yield ep
    ep.close()


def test_candidate_grid_matches_the_paper():
    space, bin_ = ActionSpace(), BinConfig()
    grid = candidate_grid(space, bin_)
    widths = np.unique(grid[:, 2])
    assert np.allclose(widths, 30 + 2.5 * np.arange(21)) and widths[-1] == 80.0
    depths = default_depths_m(space)
    assert np.allclose(depths, 0.0025 * np.arange(1, 23)) and depths[-1] == pytest.approx(space.depth_max_m) == 0.055
    assert np.allclose(np.unique(grid[:, 3]), depths)
    # x and y every 1 cm, every feasible multiple present for each width, and only feasible ones
    for w in widths:
        hx, hy = space.xy_limits_m(bin_, w)
        g = grid[grid[:, 2] == w]
        xs, ys = np.unique(g[:, 0]), np.unique(g[:, 1])
        assert np.allclose(xs * 100, np.round(xs * 100)) and np.allclose(ys * 100, np.round(ys * 100))
        assert np.allclose(xs, 0.01 * np.arange(-math.floor(hx / 0.01 + 1e-9), math.floor(hx / 0.01 + 1e-9) + 1))
        assert np.allclose(ys, 0.01 * np.arange(-math.floor(hy / 0.01 + 1e-9), math.floor(hy / 0.01 + 1e-9) + 1))
        assert len(g) == len(xs) * len(ys) * len(depths)
    for row in grid[:: max(1, len(grid) // 500)]:
        Action(*row).validate(space, bin_)
    # rows of one position are contiguous
    xy = [tuple(r) for r in grid[:, :2]]
    changes = sum(1 for a, b in zip(xy, xy[1:]) if a != b)
    assert changes + 1 == len(set(xy))
    assert candidate_grid(depths_m=[0.01]).shape[0] == len(grid) // len(depths)
    with pytest.raises(PolicyError, match="depths"):
        candidate_grid(depths_m=[0.5])


def test_paper_policy_picks_the_best_likelihood(episode):
    est = HandMadeEstimator(fixed_std=2.0)
    policy = LikelihoodPolicy(est)
    ctx = PolicyContext()
    grid = candidate_grid()
    n_pos = len(np.unique(grid[:, :2], axis=0))
    est.encoded = est.encode_calls = est.score_calls = 0
    for target in (10.0, 37.0, 80.0):
        d = policy.choose(target, episode.frame, ctx)
        # one crop per position, encoded and scored once for the view whatever the number of targets
        assert est.encode_calls == 1 and est.encoded == n_pos and est.score_calls == n_pos
        a = grid[:, [2, 3, 0, 1]]
        best = gaussian_logpdf(target, est.mean(a), est.std(a)).max()
        chosen = np.array([[d.action.width_mm, d.action.depth_m, d.action.x_m, d.action.y_m]])
        assert gaussian_logpdf(target, est.mean(chosen), est.std(chosen))[0] == pytest.approx(best, abs=1e-4)
        # with a fixed std the best likelihood is the closest mean
        assert abs(d.predicted_mean_g - target) == pytest.approx(np.min(np.abs(est.mean(a) - target)), abs=1e-4)
        assert d.predicted_std_g == 2.0 and d.n_candidates == len(grid) and d.wall_s > 0
    # the same view rendered again (a portion's first view, for every target of the pile) is not scored again
    policy.choose(10.0, copy.copy(episode.frame), ctx)
    assert est.encode_calls == 1
    # another view (the next pile, another crop camera) is scored afresh
    other = dataclasses.replace(episode.frame, depth_m=episode.frame.depth_m + np.float32(0.001))
    policy.choose(10.0, other, ctx)
    assert est.encode_calls == 2
    policy.choose(10.0, other, dataclasses.replace(ctx, camera=dataclasses.replace(ctx.camera, crop_side_m=0.09)))
    assert est.encode_calls == 3
    # the last VIEWS_KEPT views are kept: the pile's view again is not scored, until enough others came
    policy.choose(20.0, episode.frame, ctx)
    assert est.encode_calls == 3
    for k in range(VIEWS_KEPT):
        policy.choose(20.0, dataclasses.replace(episode.frame, depth_m=episode.frame.depth_m + np.float32(k + 1)), ctx)
    policy.choose(20.0, episode.frame, ctx)
    assert est.encode_calls == 3 + VIEWS_KEPT + 1


class OneGoodAction(HandMadeEstimator):
    """Predicts 50 g (std 1) for one grid action and 5 g (std 1) for every other one."""

    GOOD = (0.02, -0.01, 62.5, 0.015)  # (x, y, width, depth)

    def mean(self, a):
        a = np.asarray(a, np.float64)
        good = (
            np.isclose(a[:, 2], self.GOOD[0])
            & np.isclose(a[:, 3], self.GOOD[1])
            & np.isclose(a[:, 0], self.GOOD[2])
            & np.isclose(a[:, 1], self.GOOD[3])
        )
        return np.where(good, 50.0, 5.0)

    def std(self, a):
        return np.ones(len(a))


@pytest.mark.parametrize("cls", [LikelihoodPolicy, ToleranceLikelihoodPolicy])
def test_learned_policies_find_the_one_good_action(episode, cls):
    d = cls(OneGoodAction()).choose(48.0, episode.frame, PolicyContext())
    assert (d.action.x_m, d.action.y_m, d.action.width_mm, d.action.depth_m) == OneGoodAction.GOOD
    assert d.predicted_mean_g == 50.0
    # a 5 g target: any other action is as good, never the 50 g one
    d = cls(OneGoodAction()).choose(5.0, episode.frame, PolicyContext())
    assert d.predicted_mean_g == 5.0


def test_tolerance_policy_maximises_the_probability_within_10pct(episode):
    est = HandMadeEstimator()  # std grows with the width: the two objectives disagree
    grid = candidate_grid()
    a = grid[:, [2, 3, 0, 1]]
    m, s = est.mean(a), est.std(a)
    target = 40.0
    dt = ToleranceLikelihoodPolicy(est).choose(target, episode.frame, PolicyContext())
    k = np.argmax(tolerance_probability(target, m, s))
    assert (dt.action.x_m, dt.action.y_m, dt.action.width_mm, dt.action.depth_m) == tuple(grid[k])
    p = tolerance_probability(target, np.array([target, target, 2 * target]), np.array([1.0, 100.0, 1.0]))
    assert p[0] > 0.999 and p[1] < 0.1 and p[2] < 1e-9
    assert dt.objective == pytest.approx(tolerance_probability(target, m, s).max())


def test_random_policy_is_seeded_and_valid():
    ctx = PolicyContext(seed=5)
    a, b = RandomPolicy().choose(20, None, ctx).action, RandomPolicy().choose(20, None, ctx).action
    assert a == b
    a.validate(ctx.action_space, ctx.bin)
    with pytest.raises(PolicyError, match="--run"):
        make_policy("paper")
    with pytest.raises(PolicyError, match="--policy"):
        make_policy("greedy")


@pytest.mark.parametrize("search", ["random", "adaptive"])
def test_oracle_never_worse_than_what_it_tried(episode, search):
    oracle = OraclePolicy(budget=4, search=search)
    ctx = PolicyContext(seed=11, episode=episode)
    target = 3.0
    d = oracle.choose(target, episode.frame, ctx)
    if search == "random":
        assert d.n_candidates == len(d.tried) == 4
    else:  # 2 shared design candidates, then up to 2 directed steps (fewer if within 2% or none is left)
        assert 2 <= d.n_candidates == len(d.tried) <= 4
        assert len({(a.x_m, a.y_m, a.width_mm, a.depth_m) for a, _, _ in d.tried}) == len(d.tried)
    grid = {tuple(r) for r in candidate_grid()}
    for action, _lifted, _flagged in d.tried:
        assert (action.x_m, action.y_m, action.width_mm, action.depth_m) in grid
    errs = [abs(m - target) for _, m, f in d.tried if not f and math.isfinite(m)]
    assert abs(d.result.lifted_mass_g - target) <= min(errs) + 1e-12
    assert d.action == d.result.action
    with pytest.raises(PolicyError, match="episode"):
        oracle.choose(target, episode.frame, PolicyContext())


class _MonotonePile:
    """Stands in for an Episode: lifted mass grows with width and depth (and a little with x), no noise.
    Counts the simulations it is asked for."""

    def __init__(self):
        self.runs = []

    @staticmethod
    def mass(a):
        return max(0.0, (a.width_mm - 40.0) * 1000.0 * a.depth_m / 10.0 + 20.0 * a.x_m)

    def run(self, action, keep_images=False):
        from types import SimpleNamespace

        self.runs.append(action)
        return SimpleNamespace(action=action, lifted_mass_g=self.mass(action), flagged=False)


def test_adaptive_oracle_design_is_a_latin_hypercube_over_width_and_depth():
    oracle = OraclePolicy(budget=16, search="adaptive")
    rows = oracle.candidates(PolicyContext(seed=5))
    assert len(rows) == oracle.design_size == 8
    widths = np.unique(candidate_grid()[:, 2])
    depths = np.unique(candidate_grid()[:, 3])
    # one candidate in each eighth of the width range and of the depth range: the i-th smallest level
    # index lies in the i-th stratum [floor(i L / 8), floor((i + 1) L / 8)] of the L levels
    for levels, values in ((widths, rows[:, 2]), (depths, rows[:, 3])):
        idx = np.sort(np.searchsorted(levels, values))
        n = len(levels)
        for i, j in enumerate(idx):
            assert (i * n) // 8 <= j <= min(((i + 1) * n) // 8, n - 1), (levels, values)
    grid = {tuple(r) for r in candidate_grid()}
    assert all(tuple(r) in grid for r in rows)
    np.testing.assert_array_equal(rows, oracle.candidates(PolicyContext(seed=5)))


def test_adaptive_oracle_search_beats_its_design_and_shares_only_the_design():
    pile = _MonotonePile()
    ctx = PolicyContext(seed=3, episode=pile)
    oracle = OraclePolicy(budget=16, search="adaptive")
    design_err = {}
    decisions = {}
    for target in (10.0, 40.0, 80.0):
        d = oracle.choose(target, None, ctx)
        decisions[target] = d
        design = d.tried[:8]
        design_err[target] = min(abs(m - target) for _, m, _ in design)
        assert abs(d.result.lifted_mass_g - target) <= design_err[target]
        assert d.n_candidates <= 16
        assert all(abs(m - target) >= abs(d.result.lifted_mass_g - target) for _, m, _ in d.tried)
    # the directed steps reach the target where the design alone did not
    assert sum(abs(decisions[t].result.lifted_mass_g - t) for t in decisions) < 0.5 * sum(design_err.values())
    # the design was simulated once for the three targets
    assert (
        len(pile.runs) <= 8 + 3 * 8
        and sum(1 for a in pile.runs if a in [x for x, _, _ in decisions[10.0].tried[:8]]) == 8
    )
    # a decision depends on (snapshot, seed, target) only: a fresh oracle asked for 80 g alone agrees
    alone = OraclePolicy(budget=16, search="adaptive").choose(
        80.0, None, PolicyContext(seed=3, episode=_MonotonePile())
    )
    assert alone.action == decisions[80.0].action and alone.tried == decisions[80.0].tried


def test_an_oracle_decision_is_the_same_whichever_target_of_its_pile_comes_first():
    # as the benchmark asks: each target its own decision seed, one design seed per pile; a pile resumed
    # after its first targets were written starts at a later one, and must decide it as before
    from noodlesim.bench.config import BenchConfig
    from noodlesim.bench.run import decision_context

    cfg = BenchConfig(policy="oracle", targets_g=(10.0, 40.0, 80.0), trials=2)
    for search in ("adaptive", "random"):
        pile, oracle = _MonotonePile(), OraclePolicy(budget=12, search=search)
        first = {t: oracle.choose(t, None, decision_context(cfg, 1, i, pile)) for i, t in enumerate(cfg.targets_g)}
        resumed_pile, resumed = _MonotonePile(), OraclePolicy(budget=12, search=search)
        for i in (2, 1):
            t = cfg.targets_g[i]
            d = resumed.choose(t, None, decision_context(cfg, 1, i, resumed_pile))
            assert d.action == first[t].action and d.tried == first[t].tried, (search, t)
        # the targets' own seeds differ, the design's does not; another pile gets another design
        ctx = [decision_context(cfg, 1, i, pile) for i in range(3)]
        assert len({c.seed for c in ctx}) == 3 and len({c.design_seed for c in ctx}) == 1
        assert ctx[0].design_seed == ctx[0].seed  # target 0's: what uninterrupted benchmarks always used
        other = decision_context(cfg, 0, 0, pile)
        assert not np.array_equal(oracle.candidates(other), oracle.candidates(ctx[0]))


def test_oracle_search_is_checked():
    with pytest.raises(PolicyError, match="--oracle-search"):
        OraclePolicy(budget=4, search="greedy")


class _SteppedPile(_MonotonePile):
    """Lifted mass in whole 2.76 g strips, ~0 for the lighter half of the diagonal and steep after it."""

    @staticmethod
    def mass(a):
        t = ((a.width_mm - 30.0) / 50.0 + (a.depth_m - 0.0025) / 0.0525) / 2.0
        return 2.76 * math.floor(max(0.0, t - 0.45) ** 1.5 * 250.0 / 2.76 + 0.3 * math.sin(1000 * a.x_m + 700 * a.y_m))


def test_adaptive_oracle_refines_between_adjacent_diagonal_grasps():
    grid = {tuple(r) for r in candidate_grid()}
    for target in (35.0, 60.0):  # on this pile the diagonal alone brackets both without a hit
        d = OraclePolicy(budget=10, search="adaptive").choose(
            target, None, PolicyContext(seed=1, episode=_SteppedPile())
        )
        rows = [(a.x_m, a.y_m, a.width_mm, a.depth_m) for a, _, _ in d.tried]
        assert len(set(rows)) == len(rows) == d.n_candidates <= 10 and all(r in grid for r in rows)
        searched = rows[5:]
        # the diagonal couples width and depth level by level at one position; a refinement breaks that
        # coupling (a width/depth mix) or moves the grasp 1 cm
        widths, depths = np.unique(candidate_grid()[:, 2]), np.unique(candidate_grid()[:, 3])
        t_w = [np.searchsorted(widths, r[2]) / (len(widths) - 1) for r in searched]
        t_d = [np.searchsorted(depths, r[3]) / (len(depths) - 1) for r in searched]
        assert any(abs(a - b) > 0.06 or r[:2] != searched[0][:2] for a, b, r in zip(t_w, t_d, searched)), searched
        assert abs(d.result.lifted_mass_g - target) <= min(abs(m - target) for _, m, _ in d.tried[:5])


class TwoCandidates:
    """An ensemble of 3 members over the paper's grid: every candidate's pooled mean is ``target`` g.
    The members agree (std 1 g each) on the candidates with width >= 50 mm and disagree (means
    target -/+ 8 g, target) below it; the grid lists the narrow, disagreeing ones first, so a policy
    that reads only the pooled Gaussian picks one of those."""

    def __init__(self, target_g, support=False):
        self.target_g = target_g
        self.support = support

    def encode(self, rgb, depth_m):
        return np.zeros((len(rgb), 4), np.float32)

    def _spread(self, actions):
        return np.where(np.asarray(actions)[:, 0] >= 50.0, 0.0, 8.0)

    def score_members(self, code, actions):
        spread = self._spread(actions)
        means = self.target_g + np.stack([-spread, spread, 0 * spread])
        return means, np.ones_like(means)

    def score(self, code, actions):  # the pooled Gaussian with the members' mean and a fixed std
        n = len(actions)
        return np.full(n, self.target_g), np.full(n, 1.0)


class OneMemberWithSupport(TwoCandidates):
    """No ensemble; the same mean and std everywhere, but candidates narrower than 50 mm are reported
    outside the training support."""

    score_members = None  # type: ignore[assignment]

    def __getattribute__(self, name):
        if name == "score_members":
            raise AttributeError(name)
        return super().__getattribute__(name)

    def support_distance(self, code, actions):
        return np.where(np.asarray(actions)[:, 0] >= 50.0, 0.0, 3.0)


class ViewDependent(TwoCandidates):
    """TwoCandidates whose members disagree on the narrow candidates in a view of the pile, and on the
    wide ones in a view whose depths are 1 m deeper."""

    def encode(self, rgb, depth_m):
        return np.full((len(rgb), 4), float(np.mean(depth_m) > 1.0), np.float32)

    def score_members(self, code, actions):
        wide = np.asarray(actions)[:, 0] >= 50.0
        spread = np.where(wide if code[0, 0] > 0.5 else ~wide, 8.0, 0.0)
        means = self.target_g + np.stack([-spread, spread, 0 * spread])
        return means, np.ones_like(means)


def test_robust_scores_a_kept_view_with_that_view_s_members(episode):
    from noodlesim.policy import RobustPolicy

    ctx = PolicyContext()
    deeper = dataclasses.replace(episode.frame, depth_m=episode.frame.depth_m + np.float32(1.0))
    policy = RobustPolicy(ViewDependent(20.0))
    first = policy.choose(20.0, episode.frame, ctx)
    assert first.action.width_mm >= 50.0  # the members agree on the wide candidates here
    assert policy.choose(20.0, deeper, ctx).action.width_mm < 50.0  # and on the narrow ones there
    again = policy.choose(20.0, copy.copy(episode.frame), ctx)  # kept: scored with its own members
    assert again.action == first.action and again.objective == first.objective


def test_robust_prefers_a_supported_candidate_over_an_out_of_support_one_with_the_same_mean(episode):
    from noodlesim.estimator import EnsembleEstimator, SupportAware
    from noodlesim.policy import WIDTH, RobustPolicy, mixture_tolerance_probability

    frame = episode.frame
    ctx = PolicyContext()
    est = TwoCandidates(20.0)
    assert isinstance(est, EnsembleEstimator) and not isinstance(est, SupportAware)
    paper = LikelihoodPolicy(est).choose(20.0, frame, ctx)
    robust = RobustPolicy(est).choose(20.0, frame, ctx)
    assert paper.action.width_mm < 50.0  # the pooled Gaussian cannot tell them apart: the first wins
    assert robust.action.width_mm >= 50.0 and robust.predicted_mean_g == pytest.approx(20.0)
    assert robust.objective == pytest.approx(
        float(mixture_tolerance_probability(20.0, np.full((3, 1), 20.0), np.ones((3, 1)))[0])
    )
    # the mixture of members 8 g apart is wide: its std says so
    bad = RobustPolicy(est)
    grid, mean, std = bad.score_grid(frame, ctx)
    narrow = grid[:, WIDTH].astype(np.float32) < 50.0  # as the estimator sees the widths (float32)
    assert (
        np.allclose(mean, 20.0) and np.allclose(std[narrow], math.sqrt(1 + 128 / 3)) and np.allclose(std[~narrow], 1.0)
    )
    # a one-member estimator that reports its support: the supported candidate wins too
    one = OneMemberWithSupport(20.0)
    assert isinstance(one, SupportAware) and not isinstance(one, EnsembleEstimator)
    assert LikelihoodPolicy(one).choose(20.0, frame, ctx).action.width_mm < 50.0
    assert RobustPolicy(one).choose(20.0, frame, ctx).action.width_mm >= 50.0
    assert make_policy("robust", est).name == "robust"
    with pytest.raises(PolicyError, match="support_scale"):
        RobustPolicy(est, support_scale=0.0)


class _CropRecorder:
    """A stub estimator that names its crop geometry and keeps the crops it is shown."""

    def __init__(self, crop_px=None, crop_side_m=None):
        self.crop_px, self.crop_side_m, self.seen = crop_px, crop_side_m, []

    def encode(self, rgb, depth_m):
        self.seen.append((rgb, depth_m))
        return np.zeros((len(rgb), 1))

    def score(self, code, actions):
        return np.zeros(len(actions)), np.ones(len(actions))


def test_crops_are_cut_with_the_estimators_own_geometry_where_it_names_one():
    from noodlesim.config import CameraConfig
    from noodlesim.policy import crop_codes
    from noodlesim.rendering import CameraModel, RgbdFrame, crop_rgbd

    # a top-down camera 0.5 m over the floor, 1 px per mm there, over a random image
    k = np.array([[500.0, 0.0, 159.5], [0.0, 500.0, 119.5], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[2, 3] = 0.5
    rng = np.random.default_rng(0)
    frame = RgbdFrame(
        rng.integers(0, 256, (240, 320, 3), dtype=np.uint8),
        rng.uniform(0.45, 0.5, (240, 320)).astype(np.float32),
        CameraModel(320, 240, k, pose),
    )
    camera = CameraConfig()
    pos = np.array([[0.01, -0.02]])
    default, wide = _CropRecorder(), _CropRecorder(crop_side_m=0.150)
    crop_codes(default, frame, pos, camera)
    crop_codes(wide, frame, pos, camera)
    for est, side_m in ((default, 0.100), (wide, 0.150)):
        expect = crop_rgbd(frame, 0.01, -0.02, dataclasses.replace(camera, crop_side_m=side_m))
        np.testing.assert_array_equal(est.seen[0][1][0], expect[..., 3])
    assert not np.array_equal(default.seen[0][1], wide.seen[0][1])
    finer = _CropRecorder(crop_px=32)
    crop_codes(finer, frame, pos, camera)
    assert finer.seen[0][0].shape == (1, 32, 32, 3)
