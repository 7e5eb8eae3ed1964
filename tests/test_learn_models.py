"""learn.models: shapes, the Gaussian NLL, positive std, a few steps reduce the loss, the score API."""

import math

import pytest
import torch

torch.set_num_threads(1)

from noodlesim.config import ConfigError

from learn.config import AutoencoderConfig, EstimatorConfig, autoencoder_preset
from learn.models import Autoencoder, Estimator, gaussian_nll, vit_encoder

TINY = AutoencoderConfig(hidden_dim=32, num_layers=1, num_heads=2, mlp_dim=64, dec_channels=16)


def _batch(b=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, 3, 50, 50, generator=g), torch.rand(b, 1, 50, 50, generator=g) * 2 - 1


@pytest.mark.parametrize("cfg", [TINY, autoencoder_preset("fast")], ids=["tiny", "fast"])
def test_autoencoder_shapes(cfg):
    torch.manual_seed(0)
    m = Autoencoder(cfg)
    r, d = _batch(2)
    with torch.no_grad():
        code, rh, dh = m(r, d)
    assert code.shape == (2, 1024)
    assert rh.shape == (2, 3, 50, 50) and dh.shape == (2, 1, 50, 50)
    assert 0 <= float(rh.min()) and float(rh.max()) <= 1 and float(dh.abs().max()) <= 1


def test_paper_preset_is_vit_b_16_at_224():
    from torchvision.models import vit_b_16

    cfg = autoencoder_preset("paper")
    assert (cfg.image_size, cfg.patch_size, cfg.num_layers, cfg.hidden_dim, cfg.mlp_dim) == (224, 16, 12, 768, 3072)
    ours = {k: v.shape for k, v in vit_encoder(cfg, 3).state_dict().items()}
    ref = {k: v.shape for k, v in vit_b_16(weights=None, num_classes=512).state_dict().items()}
    assert ours == ref
    # the resize path 50 -> 224 on a shallow variant of the same configuration
    m = Autoencoder(
        AutoencoderConfig(
            preset="paper",
            image_size=224,
            patch_size=16,
            num_layers=1,
            num_heads=2,
            hidden_dim=32,
            mlp_dim=64,
            dec_channels=16,
        )
    )
    code, rh, dh = m(*_batch(1))
    assert code.shape == (1, 1024) and rh.shape == (1, 3, 50, 50) and dh.shape == (1, 1, 50, 50)


def test_autoencoder_steps_reduce_loss():
    torch.manual_seed(0)
    m = Autoencoder(TINY)
    r, d = _batch(8)
    opt = torch.optim.Adam(m.parameters(), lr=1e-3)
    losses = []
    for _ in range(8):
        _, rh, dh = m(r, d)
        loss, lr_, ld = m.loss(r, d, rh, dh)
        assert loss.item() == pytest.approx(lr_.item() + ld.item())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0]


def test_gaussian_nll_closed_form():
    y, mu, sd = torch.tensor([3.0]), torch.tensor([1.0]), torch.tensor([2.0])
    expected = 0.5 * math.log(2 * math.pi * 4.0) + 4.0 / 8.0
    assert float(gaussian_nll(y, mu, sd)) == pytest.approx(expected, rel=1e-6)
    ref = torch.nn.GaussianNLLLoss(full=True, reduction="none")(mu, y, sd**2)
    assert float(gaussian_nll(y, mu, sd)) == pytest.approx(float(ref), rel=1e-6)
    assert float(gaussian_nll(torch.tensor([0.0]), torch.tensor([0.0]), torch.tensor([1.0]))) == pytest.approx(
        0.5 * math.log(2 * math.pi)
    )


def test_estimator_std_positive_and_in_grams():
    torch.manual_seed(0)
    cfg = EstimatorConfig(d_model=32, n_heads=2, ff_dim=64, n_layers=1, label_mean_g=10.0, label_scale_g=5.0)
    est = Estimator(cfg).eval()
    with torch.no_grad():
        est.head.bias.fill_(-1e4)  # drives softplus to 0: the floor keeps std positive
        code = torch.randn(16, 1024) * 100
        a = torch.tensor([[30.0, 0.0025], [80.0, 0.02]]).repeat(8, 1)
        mean, std = est(code, a)
    assert mean.shape == std.shape == (16,)
    assert torch.all(std > 0) and torch.all(std >= cfg.std_floor_g * 0.999)
    assert torch.isfinite(gaussian_nll(torch.zeros(16), mean, std)).all()


@pytest.mark.parametrize("isolate", [True, False], ids=["isolated-code-tokens", "unmasked"])
def test_estimator_steps_reduce_nll_and_score_api(isolate):
    torch.manual_seed(0)
    cfg = EstimatorConfig(
        d_model=32, n_heads=2, ff_dim=64, n_layers=2, dropout=0.0, label_scale_g=5.0, isolate_code_tokens=isolate
    )
    est = Estimator(cfg)
    code = torch.randn(32, 1024)
    a = torch.stack([torch.rand(32) * 50 + 30, torch.rand(32) * 0.0175 + 0.0025], dim=1)
    y = 0.01 * a[:, 0] * a[:, 1] * 1000
    opt = torch.optim.Adam(est.parameters(), lr=1e-3)
    losses = []
    for _ in range(10):
        m, s = est(code, a)
        loss = gaussian_nll(y, m, s).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0]
    est.train()
    m1, s1 = est.score(code[:1], a, batch_size=7)
    assert est.training  # score restores the mode
    assert m1.shape == s1.shape == (32,)
    est.eval()
    with torch.no_grad():
        m2, s2 = est(code[:1].expand(32, -1), a)
    torch.testing.assert_close(m1, m2)
    torch.testing.assert_close(s1, s2)
    with pytest.raises(ValueError, match="code"):
        est.score(code[:2], a)


def test_use_xy_changes_action_token():
    cfg = EstimatorConfig(d_model=32, n_heads=2, ff_dim=64, n_layers=1, use_xy=True)
    est = Estimator(cfg)
    assert est.action_mlp[0].in_features == 4
    m, s = est(torch.randn(3, 1024), torch.tensor([[50.0, 0.01, 0.02, -0.01]] * 3))
    assert m.shape == (3,)
    with pytest.raises(ValueError, match="x_m, y_m"):
        est.score(torch.randn(1, 1024), torch.tensor([[50.0, 0.01]]))


def test_configs_name_the_field():
    with pytest.raises(ConfigError, match="autoencoder.patch_size"):
        AutoencoderConfig(patch_size=7)
    with pytest.raises(ConfigError, match="preset"):
        autoencoder_preset("huge")
    with pytest.raises(ConfigError, match="estimator.n_code_tokens"):
        EstimatorConfig(n_code_tokens=7)
    with pytest.raises(ConfigError, match="estimator.std_floor_g"):
        EstimatorConfig(std_floor_g=0.0)
    with pytest.raises(ConfigError, match="unknown"):
        EstimatorConfig.from_dict({"bogus": 1})
    assert EstimatorConfig.from_dict(EstimatorConfig().to_dict()) == EstimatorConfig()


def test_an_estimator_saved_before_isolated_code_tokens_loads_unmasked():
    old = EstimatorConfig().to_dict()
    del old["isolate_code_tokens"]  # a run saved before the mask existed was trained without it
    assert EstimatorConfig.from_dict(old).isolate_code_tokens is False
    assert EstimatorConfig.from_dict(EstimatorConfig().to_dict()).isolate_code_tokens is True
