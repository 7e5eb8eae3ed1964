"""The dataset's action samplers: uniform (the paper's) and covering (fitted from a pilot)."""

import json

from noodlesim.action import ActionSpace
from noodlesim.config import BinConfig, ConfigError
from noodlesim.dataset.actions import CoveringFit, covering_action, fit_covering, sample_covering, sample_uniform
from noodlesim.dataset.config import GenerationConfig

import numpy as np
import pytest

SPACE, BIN = ActionSpace(), BinConfig()


def synthetic_mean_g(width_mm, depth_m):
    """A response surface shaped like the piles': nothing at shallow depth, growing with width and depth."""
    w = (np.asarray(width_mm) - 30.0) / 50.0
    d = np.clip((np.asarray(depth_m) - 0.010) / 0.045, 0.0, None)
    return 130.0 * (0.3 + 0.7 * w) * d**1.5


def _pilot(n: int = 2000, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    acts = [sample_uniform(SPACE, BIN, int(s)) for s in rng.integers(0, 2**62, n)]
    w = np.array([a.width_mm for a in acts])
    d = np.array([a.depth_m for a in acts])
    noise = np.random.default_rng(seed + 1).normal(0.0, 3.0, n)
    return w, d, np.clip(synthetic_mean_g(w, d) + noise, 0.0, None)


def test_covering_is_deterministic_per_seed_and_valid():
    fit = fit_covering(*_pilot(), SPACE)
    a, b = sample_covering(SPACE, BIN, 123, fit), sample_covering(SPACE, BIN, 123, fit)
    assert a == b and a != sample_covering(SPACE, BIN, 124, fit)
    for s in range(200):
        sample_covering(SPACE, BIN, s, fit).validate(SPACE, BIN)  # inside the action space and the bin


def test_covering_covers_the_label_range_on_a_synthetic_surface():
    fit = fit_covering(*_pilot(), SPACE)
    rng = np.random.default_rng(5)
    labels = {}
    for name, draw in (
        ("uniform", lambda s: sample_uniform(SPACE, BIN, s)),
        ("covering", lambda s: sample_covering(SPACE, BIN, s, fit)),
    ):
        acts = [draw(int(s)) for s in rng.integers(0, 2**62, 3000)]
        mean = synthetic_mean_g([a.width_mm for a in acts], [a.depth_m for a in acts])
        labels[name] = np.clip(mean + rng.normal(0.0, 3.0, len(acts)), 0.0, None)
    share = np.histogram(labels["covering"], bins=np.arange(0, 91, 10))[0] / len(labels["covering"])
    # about even over 0-90 g: every 10 g bin holds between half and 1.6x its even share (1/9)
    assert share.min() > 0.5 / 9 and share.max() < 1.6 / 9, share
    for name in labels:
        in_10_80 = np.mean((labels[name] >= 10) & (labels[name] <= 80))
        in_60_80 = np.mean((labels[name] >= 60) & (labels[name] <= 80))
        labels[name] = (in_10_80, in_60_80)
    assert labels["covering"][0] >= 0.5 and labels["covering"][1] >= 0.1, labels
    assert labels["covering"][1] > 2 * labels["uniform"][1], labels  # the point of it


def test_a_covering_action_for_a_given_target_has_that_fitted_mean():
    fit = fit_covering(*_pilot(), SPACE)
    for target in (5.0, 30.0, 70.0):
        rng = np.random.default_rng(int(target))
        a = covering_action(SPACE, BIN, fit, target, rng)
        a.validate(SPACE, BIN)
        assert float(fit.mean_lift_g_at(a.width_mm, a.depth_m)) == pytest.approx(target, abs=0.5)
        assert covering_action(SPACE, BIN, fit, target, np.random.default_rng(int(target))) == a
    # beyond every width's reach: the deepest grasp at the widest reach found
    huge = covering_action(SPACE, BIN, fit, 1e6, np.random.default_rng(0))
    assert huge.depth_m == SPACE.depth_max_m


def test_the_fit_round_trips_through_json_and_the_generation_config():
    fit = fit_covering(*_pilot(400), SPACE, pilot="synthetic")
    assert CoveringFit.from_dict(json.loads(json.dumps(fit.to_dict()))) == fit
    cfg = GenerationConfig(samples=10, actions="covering", uniform_samples=4, covering=fit.to_dict())
    again = GenerationConfig.from_dict(json.loads(cfg.to_json()))
    assert again == cfg and again.covering_fit == fit
    assert [again.sampler_of(k) for k in (0, 3, 4, 9)] == ["uniform", "uniform", "covering", "covering"]


def test_bad_samplers_and_fits_name_the_field():
    fit = fit_covering(*_pilot(400), SPACE).to_dict()
    with pytest.raises(ConfigError, match="generation.actions: must be one of uniform, covering"):
        GenerationConfig(actions="sobol")  # type: ignore[arg-type]  # deliberately outside the Literal
    with pytest.raises(ConfigError, match="generation.covering: actions covering needs a fit"):
        GenerationConfig(actions="covering")
    with pytest.raises(ConfigError, match="generation.uniform_samples"):
        GenerationConfig(samples=10, actions="covering", uniform_samples=11, covering=fit)
    with pytest.raises(ConfigError, match="go with actions covering only"):
        GenerationConfig(covering=fit)
    broken = dict(fit, mean_lift_g=[[1.0]])
    with pytest.raises(ConfigError, match="covering.mean_lift_g"):
        GenerationConfig(actions="covering", covering=broken)
    with pytest.raises(ConfigError, match="too small"):
        fit_covering(*_pilot(10), SPACE)


def test_the_fit_is_monotone_and_pools_noisy_cells_instead_of_taking_their_maximum():
    from noodlesim.dataset.actions import isotonic_fit

    np.testing.assert_allclose(
        isotonic_fit(np.array([1.0, 3.0, 2.0, 0.0, 5.0]), np.array([1.0, 1, 1, 0, 1])), [1, 2.5, 2.5, 2.5, 5]
    )
    np.testing.assert_allclose(isotonic_fit(np.array([9.0, 0.0, 2.0]), np.array([0.0, 1, 1])), [0, 0, 2])  # empty lead
    fit = fit_covering(*_pilot(400), SPACE)
    grid = np.array(fit.mean_lift_g)
    assert np.all(np.diff(grid, axis=0) >= 0) and np.all(np.diff(grid, axis=1) >= 0)
    # pooled, not maxed: the fit's mean stays near the pilot's mean where the surface is flat-ish
    w, d, y = _pilot(4000, seed=3)
    fine = fit_covering(w, d, y, SPACE)
    assert abs(np.mean(fine.mean_lift_g_at(w, d)) - y.mean()) < 0.1 * y.mean()


def test_a_resume_with_another_covering_fit_is_refused(tmp_path):
    from noodlesim.config import SceneConfig
    from noodlesim.dataset.generate import GenerationError, prepare

    fit_a = fit_covering(*_pilot(400, seed=0), SPACE).to_dict()
    fit_b = fit_covering(*_pilot(400, seed=7), SPACE).to_dict()
    assert fit_a != fit_b

    def cfg(fit):
        return GenerationConfig(samples=4, scene=SceneConfig(strips=2), actions="covering", covering=fit)

    prepare(tmp_path / "d", cfg(fit_a), resume=False)
    prepare(tmp_path / "d", cfg(fit_a), resume=True)  # the same fit resumes
    with pytest.raises(GenerationError, match="generation.covering"):
        prepare(tmp_path / "d", cfg(fit_b), resume=True)
