"""learn.models: shapes, the Gaussian NLL, positive std, a few steps reduce the loss, the score API, the
depth-statistics token."""

import math

import numpy as np
import pytest
import torch

torch.set_num_threads(1)

from noodlesim.config import ConfigError

from learn.config import AutoencoderConfig, EstimatorConfig, autoencoder_preset
from learn.models import (
    Autoencoder,
    Estimator,
    append_depth_stats,
    beta_nll,
    depth_stats_tensor,
    estimator_input,
    gaussian_nll,
    vit_encoder,
)
from learn.normalize import DEPTH_STATS, N_DEPTH_STATS, depth_stats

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


def test_beta_nll_gives_the_wide_samples_their_share_of_the_mean_s_gradient():
    """beta-NLL: the NLL times (std / scale)^(2 beta), the weight without gradient. beta 0 is the NLL;
    beta 1 moves the mean like MSE / scale^2 whatever the std, where the NLL's pull on a sample of std
    10 g is 100 times weaker than on one of 1 g."""
    y = torch.tensor([10.0, 10.0])
    std0 = torch.tensor([1.0, 10.0])
    for beta in (0.0, 0.5, 1.0):
        mean = torch.tensor([8.0, 8.0], requires_grad=True)
        std = std0.clone().requires_grad_(True)
        loss = beta_nll(y, mean, std, beta, scale_g=5.0)
        weight = (std0 / 5.0) ** (2 * beta)
        torch.testing.assert_close(loss.detach(), gaussian_nll(y, mean, std).detach() * weight)
        loss.sum().backward()
        assert mean.grad is not None and std.grad is not None
        torch.testing.assert_close(mean.grad, -2.0 / std0**2 * weight)  # d/dmean of the NLL, weighted
        torch.testing.assert_close(std.grad, (1 / std0 - 4.0 / std0**3) * weight)  # no d(weight)/dstd
    torch.testing.assert_close(mean.grad, torch.full((2,), -2.0 / 25.0))  # beta 1: the same pull on both
    assert torch.equal(beta_nll(y, y, std0, 0.0), gaussian_nll(y, y, std0))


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
    with pytest.raises(ConfigError, match="autoencoder.patch_size: must divide image_size 50, got 7"):
        AutoencoderConfig(image_size=50, patch_size=7)
    with pytest.raises(ConfigError, match="autoencoder.num_heads: must divide hidden_dim 64, got 5"):
        AutoencoderConfig(hidden_dim=64, num_heads=5)
    with pytest.raises(ConfigError, match="estimator.n_heads: must divide d_model 64, got 5"):
        EstimatorConfig(d_model=64, n_heads=5)
    with pytest.raises(ConfigError, match="preset"):
        autoencoder_preset("huge")
    with pytest.raises(ConfigError, match="estimator.n_code_tokens: must divide code_dim 1024, got 7"):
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


def _depth_token_estimator(isolate=True, seed=0, **kw):
    torch.manual_seed(seed)
    cfg = EstimatorConfig(
        d_model=32, n_heads=2, ff_dim=64, n_layers=2, dropout=0.0, label_scale_g=5.0, isolate_code_tokens=isolate, **kw
    )
    return Estimator(cfg)


def _inputs(n=8, seed=1):
    """Estimator inputs (n, 1024 + 7): a code and depth statistics of plausible scale (metres)."""
    g = torch.Generator().manual_seed(seed)
    code = torch.randn(n, 1024, generator=g)
    stats = torch.rand(n, N_DEPTH_STATS, generator=g) * 0.01
    stats[:, 0] += 0.45  # the median depth: ~0.45 m below the camera
    return append_depth_stats(code, stats)


@pytest.mark.parametrize("isolate", [True, False], ids=["isolated-code-tokens", "unmasked"])
def test_depth_token_score_equals_forward(isolate):
    est = _depth_token_estimator(isolate, depth_token=True)
    x = _inputs(16)
    est.set_code_stats(x)
    assert est.n_tokens == 1 + 16 + 1 and est.cfg.input_dim == 1024 + N_DEPTH_STATS
    a = torch.stack([torch.rand(16) * 50 + 30, torch.rand(16) * 0.0175 + 0.0025], dim=1)
    m1, s1 = est.score(x[3:4], a, batch_size=5)
    est.eval()
    with torch.no_grad():
        m2, s2 = est(x[3:4].expand(16, -1), a)
    torch.testing.assert_close(m1, m2, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(s1, s2, rtol=1e-5, atol=1e-5)


def test_depth_token_is_read_and_absent_without_the_option():
    est = _depth_token_estimator(depth_token=True).eval()
    x = _inputs(8)
    est.set_code_stats(x)
    a = torch.tensor([[50.0, 0.01]] * 8)
    shifted = x.clone()
    shifted[:, 1024] += 0.02  # only the median depth changes: 2 cm lower pile
    with torch.no_grad():
        m, _ = est(x, a)
        m_shifted, _ = est(shifted, a)
    assert (m - m_shifted).abs().min() > 1e-4  # the token is read
    # without the option the input is the code alone: the statistics cannot reach the model
    plain = _depth_token_estimator().eval()
    assert plain.n_tokens == 17 and plain.cfg.input_dim == 1024
    assert torch.equal(append_depth_stats(x[:, :1024], None), x[:, :1024])
    with torch.no_grad():
        plain(x[:, :1024], a)
    assert not any("stats" in k for k in plain.state_dict())


def test_depth_token_keeps_the_plain_initialisation():
    """The token's parameters are made last: with the same seed every shared parameter starts equal."""
    plain = _depth_token_estimator(seed=3).state_dict()
    with_token = _depth_token_estimator(seed=3, depth_token=True).state_dict()
    assert set(with_token) - set(plain) == {
        "stats_mlp.0.weight",
        "stats_mlp.0.bias",
        "stats_mlp.2.weight",
        "stats_mlp.2.bias",
        "stats_type",
        "stats_mean",
        "stats_std",
    }
    for k, v in plain.items():
        assert torch.equal(v, with_token[k]), k


def test_set_code_stats_standardises_the_depth_statistics():
    est = _depth_token_estimator(depth_token=True)
    x = _inputs(32)
    est.set_code_stats(x)
    torch.testing.assert_close(est.code_mean, x[:, :1024].mean(0))
    torch.testing.assert_close(est.stats_mean, x[:, 1024:].mean(0))
    torch.testing.assert_close(est.stats_std, x[:, 1024:].std(0) + 1e-6)


def test_estimator_input_of_the_wrong_width_is_refused():
    est = _depth_token_estimator(depth_token=True)
    a = torch.tensor([[50.0, 0.01]] * 2)
    with pytest.raises(ValueError, match=r"expected shape \(B, 1031\) \(code_dim 1024 \+ 7 depth stats"):
        est(torch.randn(2, 1024), a)
    with pytest.raises(ValueError, match=r"expected shape \(1, 1031\)"):
        est.score(torch.randn(1, 1024), a)
    with pytest.raises(ValueError, match=r"expected shape \(B, 1031\)"):
        est.set_code_stats(torch.randn(4, 1024))
    plain = _depth_token_estimator()
    with pytest.raises(ValueError, match=r"expected shape \(B, 1024\) \(code_dim 1024;"):
        plain(_inputs(2), a)
    with pytest.raises(ValueError, match=r"depth stats: expected shape \(2, 7\)"):
        append_depth_stats(torch.randn(2, 1024), torch.zeros(2, 6))


def test_estimator_input_encodes_and_appends_the_statistics():
    torch.manual_seed(0)
    ae = Autoencoder(TINY).eval()
    r, d = _batch(3)
    depth_m = 0.45 + 0.003 * torch.rand(3, 50, 50).numpy()
    stats = depth_stats_tensor(depth_m)
    assert stats.shape == (3, N_DEPTH_STATS) and stats.dtype == torch.float32
    np.testing.assert_allclose(stats.numpy(), depth_stats(depth_m), rtol=1e-6)
    with torch.no_grad():
        x = estimator_input(ae, r, d, stats)
        code = ae.encode(r, d)
        assert torch.equal(estimator_input(ae, r, d, None), code)
    assert x.shape == (3, 1024 + N_DEPTH_STATS)
    assert torch.equal(x[:, :1024], code) and torch.equal(x[:, 1024:], stats)


def test_an_estimator_saved_before_the_depth_token_loads_without_it():
    old = EstimatorConfig().to_dict()
    del old["depth_token"]
    assert EstimatorConfig.from_dict(old).depth_token is False
    assert EstimatorConfig.from_dict(EstimatorConfig(depth_token=True).to_dict()).depth_token is True
    assert EstimatorConfig().depth_token is False
    with pytest.raises(ConfigError, match="estimator.depth_token"):
        EstimatorConfig(depth_token=1)  # type: ignore[arg-type]  # deliberately not a bool


def test_depth_token_checkpoint_round_trip_restores_the_statistics(tmp_path):
    from learn import checkpoint

    est = _depth_token_estimator(depth_token=True)
    x = _inputs(16)
    est.set_code_stats(x)
    path = checkpoint.save(tmp_path / "c.safetensors", est)
    back = _depth_token_estimator(seed=9, depth_token=True)
    checkpoint.load(path, back)
    assert torch.equal(back.stats_mean, est.stats_mean) and torch.equal(back.stats_std, est.stats_std)
    a = torch.tensor([[40.0, 0.005], [70.0, 0.015]])
    torch.testing.assert_close(back.eval().score(x[:1], a), est.eval().score(x[:1], a), rtol=0, atol=0)
    with pytest.raises(RuntimeError, match="stats"):  # strict: a plain estimator has no such tensors
        checkpoint.load(path, _depth_token_estimator())


def test_an_end_to_end_checkpoint_leaves_out_the_unread_decoders_and_still_loads_older_ones(tmp_path):
    from safetensors import safe_open
    from safetensors.torch import save_file

    from learn import checkpoint
    from learn.models import EndToEnd

    def model(seed):
        torch.manual_seed(seed)
        est = Estimator(EstimatorConfig(d_model=32, n_heads=2, ff_dim=64, n_layers=1, dropout=0.0))
        return EndToEnd(Autoencoder(TINY), est)

    e2e = model(0)
    path = checkpoint.save(tmp_path / "e2e.safetensors", e2e, torch.optim.AdamW(e2e.parameters()))
    with safe_open(str(path), framework="pt") as f:
        keys = list(f.keys())
    assert keys and not any(k.startswith("model.autoencoder.dec_") for k in keys)
    assert any(k.startswith("model.autoencoder.enc_rgb.") for k in keys)
    back = model(1)
    checkpoint.load(path, back)
    r, d = _batch(3)
    a = torch.tensor([[40.0, 0.005], [55.0, 0.01], [70.0, 0.015]])
    with torch.no_grad():
        torch.testing.assert_close(back.eval()(r, d, a), e2e.eval()(r, d, a), rtol=0, atol=0)
    # a file written before, decoders and all, loads as it did; a missing encoder tensor is refused
    older = tmp_path / "older.safetensors"
    full = {f"model.{k}": v.contiguous() for k, v in e2e.state_dict().items()}
    save_file(full, str(older), metadata={"meta": "{}"})
    again = model(2)
    checkpoint.load(older, again)
    for name, value in e2e.state_dict().items():  # the decoders too
        assert torch.equal(again.state_dict()[name], value), name
    del full["model.autoencoder.enc_rgb.conv_proj.weight"]
    save_file(full, str(older), metadata={"meta": "{}"})
    with pytest.raises(RuntimeError, match="missing keys.*enc_rgb.conv_proj.weight"):
        checkpoint.load(older, model(3))


@pytest.mark.parametrize("side_px", [4, 7, 15, 16, 50, 51, 64])
def test_depth_stats_are_invariant_under_flips_and_turns_of_any_square_crop(side_px):
    rng = np.random.default_rng(side_px)
    depth_m = 0.45 + 0.01 * rng.random((3, side_px, side_px))
    stats = depth_stats(depth_m)
    for variant in (depth_m[:, ::-1], depth_m[:, :, ::-1], np.rot90(depth_m, 1, axes=(1, 2))):
        np.testing.assert_allclose(depth_stats(variant), stats, rtol=1e-12, atol=1e-15)


def test_the_central_window_is_centred_and_keeps_the_default_crops_pixels():
    from learn.normalize import centre_window

    assert centre_window(50) == slice(15, 35)  # 20 x 20 px of the 50 px crop, as 0.2 to 0.3 trained on
    for side_px in range(1, 65):
        w = centre_window(side_px)
        k = w.stop - w.start
        assert 1 <= k <= side_px and w.start == side_px - w.stop  # centred exactly
        widths = [n for n in range(1, side_px + 1) if (side_px - n) % 2 == 0]  # the centred ones
        assert k == min(widths, key=lambda n: (abs(n - 0.4 * side_px), -n)), side_px  # nearest 40%
    # a 16 px crop: the central 6 x 6 px (before: a slice from -2 that read two rows and no columns)
    depth_m = np.full((1, 16, 16), 0.45)
    depth_m[0, 5:11, 5:11] = 0.44  # 10 mm above the median over the central window only
    stats = dict(zip(DEPTH_STATS, depth_stats(depth_m)[0], strict=True))
    assert stats["centre_mean_height_m"] == pytest.approx(0.01) and stats["centre_p90_height_m"] == pytest.approx(0.01)


def test_depth_stats_read_rows_and_columns_of_a_non_square_crop_and_name_a_wrong_shape():
    depth_m = np.full((1, 10, 30), 0.45)
    depth_m[0, 3:7, 9:21] = 0.44  # the central window of 10 x 30 px: rows 3-6, columns 9-20
    stats = dict(zip(DEPTH_STATS, depth_stats(depth_m)[0], strict=True))
    assert stats["centre_mean_height_m"] == pytest.approx(0.01)
    with pytest.raises(ValueError, match=r"depth_m: expected shape \(N, H, W\)"):
        depth_stats(np.zeros((50, 50)))
