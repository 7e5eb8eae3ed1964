"""The RGB-D autoencoder (paper section 2.1) and the Transformer weight estimator (section 2.2).

``Autoencoder``: one torchvision ``VisionTransformer`` per modality (RGB: 3 input channels; depth: the
patch projection takes 1 channel), each mapping its crop (bilinearly resized to ``image_size``) to
``code_dim // 2``; the two codes concatenated are the ``code_dim`` (1024) vector. The ``paper`` preset
is exactly ``torchvision.models.vit_b_16(weights=None)``'s architecture (depth's first convolution
takes 1 channel instead of 3); the ``fast`` preset is the same class with patch 10 at 50 x 50 px.
Decoder per modality: FC(1024 -> C*8*8) + GELU -> 3 x [ConvTranspose2d(k=3, stride 2) + GELU] to 64 x 64
-> Conv2d(k=3) -> centre crop ``crop_px`` x ``crop_px`` (50 x 50 by default). RGB output through a
sigmoid (targets in [0, 1]), depth through tanh (targets in [-1, 1]). Loss: MSE(RGB) + MSE(depth).

``Estimator``: tokens = [action token] + ``n_code_tokens`` pieces of the code (standardised per
dimension with the training codes' statistics) [+ one depth-statistics token, ``depth_token``]; a
pre-norm ``nn.TransformerEncoder`` in which the code-side tokens do not attend to the action token
(``isolate_code_tokens``); (mean, std) in grams read from the action token. Its input is what
:func:`estimator_input` builds from a crop: the code, followed by the crop's 7 depth statistics
(:func:`learn.normalize.depth_stats`, metres) with ``depth_token``.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models import VisionTransformer

from learn.config import AutoencoderConfig, EstimatorConfig
from learn.normalize import N_DEPTH_STATS, depth_stats


def vit_encoder(cfg: AutoencoderConfig, in_channels: int) -> VisionTransformer:
    """A torchvision ``VisionTransformer`` of ``cfg``: (B, in_channels, image_size, image_size) ->
    (B, code_dim // 2). For ``in_channels`` other than 3 the patch projection is replaced by a freshly
    initialised one of that many input channels (torchvision's initialisation)."""
    vit = VisionTransformer(
        image_size=cfg.image_size,
        patch_size=cfg.patch_size,
        num_layers=cfg.num_layers,
        num_heads=cfg.num_heads,
        hidden_dim=cfg.hidden_dim,
        mlp_dim=cfg.mlp_dim,
        dropout=cfg.dropout,
        attention_dropout=cfg.dropout,
        num_classes=cfg.code_dim // 2,
    )
    if in_channels != 3:
        old = vit.conv_proj
        vit.conv_proj = nn.Conv2d(in_channels, cfg.hidden_dim, kernel_size=cfg.patch_size, stride=cfg.patch_size)
        # torchvision's own initialisation of conv_proj (fan-in normal), for the new channel count
        fan_in = in_channels * cfg.patch_size**2
        nn.init.trunc_normal_(vit.conv_proj.weight, std=math.sqrt(1 / fan_in))
        nn.init.zeros_(vit.conv_proj.bias)
        del old
    return vit


class Decoder(nn.Module):
    """One modality's decoder: FC(code_dim -> channels * 8 * 8) + GELU, three stride-2 transposed
    convolutions + GELU (8 -> 16 -> 32 -> 64 px), a kernel-3 convolution to ``out_channels``, then the
    centre ``crop_px`` x ``crop_px`` of the 64 x 64 output. No output activation (:meth:`Autoencoder.decode`)."""

    def __init__(self, code_dim: int, channels: int, out_channels: int, crop_px: int):
        super().__init__()
        c = channels
        self.c = c
        self.crop_px = crop_px
        self.fc = nn.Sequential(nn.Linear(code_dim, c * 8 * 8), nn.GELU())
        ups = []
        for cin, cout in ((c, c // 2), (c // 2, c // 4), (c // 4, c // 4)):
            ups += [nn.ConvTranspose2d(cin, cout, 3, stride=2, padding=1, output_padding=1), nn.GELU()]
        self.up = nn.Sequential(*ups)  # 8 -> 16 -> 32 -> 64
        self.out = nn.Conv2d(c // 4, out_channels, 3, padding=1)

    def forward(self, code: torch.Tensor) -> torch.Tensor:
        """(B, code_dim) -> (B, out_channels, crop_px, crop_px), before any output activation."""
        x = self.fc(code).view(-1, self.c, 8, 8)
        x = self.out(self.up(x))  # (B, out, 64, 64)
        o = (64 - self.crop_px) // 2
        return x[:, :, o : o + self.crop_px, o : o + self.crop_px]


class Autoencoder(nn.Module):
    """The RGB-D autoencoder (module docstring): a ViT encoder per modality (:func:`vit_encoder`), codes
    concatenated to ``code_dim``, and a :class:`Decoder` per modality reading the whole code."""

    def __init__(self, cfg: AutoencoderConfig):
        super().__init__()
        self.cfg = cfg
        self.enc_rgb = vit_encoder(cfg, 3)
        self.enc_depth = vit_encoder(cfg, 1)
        self.dec_rgb = Decoder(cfg.code_dim, cfg.dec_channels, 3, cfg.crop_px)
        self.dec_depth = Decoder(cfg.code_dim, cfg.dec_channels, 1, cfg.crop_px)

    def _resize(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] == self.cfg.image_size and x.shape[-2] == self.cfg.image_size:
            return x
        return F.interpolate(x, size=(self.cfg.image_size,) * 2, mode="bilinear", align_corners=False)

    def encode(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1], (B, 1, H, W) normalised (H = W = ``crop_px``, 50 by default; resized to
        ``image_size``) -> (B, code_dim)."""
        return torch.cat([self.enc_rgb(self._resize(rgb)), self.enc_depth(self._resize(depth))], dim=1)

    def decode(self, code: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, code_dim) -> rgb (B, 3, crop_px, crop_px) in [0, 1] (sigmoid), depth (B, 1, crop_px,
        crop_px) in [-1, 1] (tanh)."""
        return torch.sigmoid(self.dec_rgb(code)), torch.tanh(self.dec_depth(code))

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor):
        """Crops as for :meth:`encode` -> (code (B, code_dim), rgb_hat, depth_hat) (:meth:`decode`)."""
        code = self.encode(rgb, depth)
        rgb_hat, depth_hat = self.decode(code)
        return code, rgb_hat, depth_hat

    @staticmethod
    def loss(rgb, depth, rgb_hat, depth_hat) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Paper eq. (1): MSE(RGB) + MSE(depth), each the mean over all elements. Returns (total, rgb
        part, depth part), scalar tensors."""
        lr = F.mse_loss(rgb_hat, rgb)
        ld = F.mse_loss(depth_hat, depth)
        return lr + ld, lr, ld


def gaussian_nll(y: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Per-sample negative log-likelihood of y under N(mean, std^2):
    0.5 * log(2 pi std^2) + (y - mean)^2 / (2 std^2), elementwise: (B,) -> (B,) nats."""
    return 0.5 * torch.log(2 * math.pi * std**2) + (y - mean) ** 2 / (2 * std**2)


def beta_nll(y: torch.Tensor, mean: torch.Tensor, std: torch.Tensor, beta: float, scale_g: float = 1.0) -> torch.Tensor:
    """Per-sample beta-NLL (Seitzer et al., ICLR 2022, "On the pitfalls of heteroscedastic uncertainty
    estimation"): :func:`gaussian_nll` times ``(std / scale_g)^(2 beta)``, the weight held constant
    (no gradient). Plain NLL scales the mean's gradient by 1 / std^2, so where the model predicts a wide
    std (the rare, heavy grasps) it barely fits the mean; the weight gives those samples back a share of
    the mean's gradient. ``beta=0`` is plain NLL; 1 fits the mean like MSE. ``scale_g`` (the training
    labels' std) keeps the loss near the plain NLL's size. Shapes (B,) -> (B,)."""
    return gaussian_nll(y, mean, std) * beta_nll_weight(std, beta, scale_g)


def beta_nll_weight(std: torch.Tensor, beta: float, scale_g: float = 1.0) -> torch.Tensor:
    """The weight of :func:`beta_nll`, ``(std / scale_g)^(2 beta)`` without gradient (1 at beta 0), of
    ``std``'s shape."""
    if beta == 0:
        return torch.ones_like(std)
    return (std.detach() / scale_g) ** (2 * beta)


def depth_stats_tensor(depth_m: np.ndarray) -> torch.Tensor:
    """Raw metric depth crops (N, H, W) -> their depth statistics (N, 7) float32
    (:func:`learn.normalize.depth_stats`), the input of the estimator's depth token."""
    return torch.from_numpy(depth_stats(depth_m).astype(np.float32))


def append_depth_stats(code: torch.Tensor, stats: torch.Tensor | None) -> torch.Tensor:
    """The estimator input of codes (B, code_dim) and their crops' depth statistics (B, 7) or None:
    (B, code_dim + 7), or the code itself for an estimator without ``depth_token``."""
    if stats is None:
        return code
    if stats.dim() != 2 or stats.shape != (code.shape[0], N_DEPTH_STATS):
        raise ValueError(f"depth stats: expected shape ({code.shape[0]}, {N_DEPTH_STATS}), got {tuple(stats.shape)}")
    return torch.cat([code, stats.to(device=code.device, dtype=code.dtype)], dim=1)


def estimator_input(
    autoencoder: Autoencoder, rgb: torch.Tensor, depth: torch.Tensor, stats: torch.Tensor | None
) -> torch.Tensor:
    """The estimator's input of a batch of crops, the one place its layout is made: rgb (B, 3, 50, 50) in
    [0, 1] and depth (B, 1, 50, 50) normalised (:mod:`learn.normalize`) are encoded to (B, code_dim);
    ``stats`` (B, 7), the raw crops' :func:`depth_stats_tensor` (metres), follow for an estimator with
    ``depth_token`` (None without): (B, ``EstimatorConfig.input_dim``)."""
    return append_depth_stats(autoencoder.encode(rgb, depth), stats)


class Estimator(nn.Module):
    """The Transformer weight estimator (module docstring, :class:`EstimatorConfig`): inputs (B,
    input_dim) and raw actions -> the lifted mass's Gaussian, mean and std (B,) in g."""

    # buffers registered in __init__ (register_buffer); declared here for the type checker
    code_mean: torch.Tensor
    code_std: torch.Tensor
    stats_mean: torch.Tensor
    stats_std: torch.Tensor

    def __init__(self, cfg: EstimatorConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.piece = cfg.code_dim // cfg.n_code_tokens
        self.code_proj = nn.Linear(self.piece, d)
        self.code_pos = nn.Parameter(torch.zeros(1, cfg.n_code_tokens, d))
        nn.init.normal_(self.code_pos, std=0.02)
        self.action_mlp = nn.Sequential(nn.Linear(cfg.action_dim, d), nn.GELU(), nn.Linear(d, d))
        self.action_type = nn.Parameter(torch.zeros(1, 1, d))
        layer = nn.TransformerEncoderLayer(
            d, cfg.n_heads, cfg.ff_dim, cfg.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, cfg.n_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, 2)
        # Per-dimension standardisation of the code with the training codes' mean and std (set by
        # set_code_stats before training, saved in the checkpoint): a briefly trained autoencoder's
        # code varies little across crops around a large common offset.
        self.register_buffer("code_mean", torch.zeros(cfg.code_dim))
        self.register_buffer("code_std", torch.ones(cfg.code_dim))
        self._ranges = {
            k: getattr(cfg, k)
            for k in ("width_min_mm", "width_max_mm", "depth_min_m", "depth_max_m", "x_half_m", "y_half_m")
        }
        if cfg.depth_token:
            # Created last, so the other parameters are initialised as without the token (same seed,
            # same draws); without it the module and its state dict are exactly the plain estimator's.
            self.stats_mlp = nn.Sequential(nn.Linear(N_DEPTH_STATS, d), nn.GELU(), nn.Linear(d, d))
            self.stats_type = nn.Parameter(torch.zeros(1, 1, d))
            nn.init.normal_(self.stats_type, std=0.02)
            # standardisation of the 7 statistics (metres and a share), set with the code's
            self.register_buffer("stats_mean", torch.zeros(N_DEPTH_STATS))
            self.register_buffer("stats_std", torch.ones(N_DEPTH_STATS))

    @property
    def n_tokens(self) -> int:
        """Tokens per sample: the action token, the code tokens and the depth token if any."""
        return 1 + self.cfg.n_code_tokens + int(self.cfg.depth_token)

    def _input_shape(self, batch: int | str = "B") -> str:
        what = f"code_dim {self.cfg.code_dim}" + (f" + {N_DEPTH_STATS} depth stats" if self.cfg.depth_token else "")
        return f"({batch}, {self.cfg.input_dim}) ({what}; learn.models.estimator_input)"

    def _check_input(self, code: torch.Tensor) -> None:
        if code.dim() != 2 or code.shape[1] != self.cfg.input_dim:
            raise ValueError(f"code: expected shape {self._input_shape()}, got {tuple(code.shape)}")

    def normalize_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """Raw actions (N, >=action_dim): width_mm, depth_m[, x_m, y_m] -> (N, action_dim) float32,
        [-1, 1] within the config's ranges (:func:`learn.normalize.normalize_actions`). ValueError for
        another shape."""
        from learn.normalize import normalize_actions

        if actions.dim() != 2 or actions.shape[1] < self.cfg.action_dim:
            cols = "width_mm, depth_m, x_m, y_m" if self.cfg.use_xy else "width_mm, depth_m"
            raise ValueError(
                f"actions: expected shape (N, >={self.cfg.action_dim}) with columns {cols}, got {tuple(actions.shape)}"
            )
        return normalize_actions(actions.float(), self._ranges, self.cfg.use_xy)

    def _mask(self, device) -> torch.Tensor | None:
        if not self.cfg.isolate_code_tokens:
            return None
        n = self.n_tokens
        mask = torch.zeros(n, n, dtype=torch.bool, device=device)
        mask[1:, 0] = True  # code-side tokens do not attend to the action token
        return mask

    @torch.no_grad()
    def set_code_stats(self, inputs: torch.Tensor) -> None:
        """The estimator inputs (N, input_dim) of the training samples -> the standardisation buffers of
        the code and, with ``depth_token``, of the depth statistics (per column: mean, std + 1e-6)."""
        self._check_input(inputs)
        bufs, widths = [(self.code_mean, self.code_std)], [self.cfg.code_dim]
        if self.cfg.depth_token:
            bufs.append((self.stats_mean, self.stats_std))
            widths.append(N_DEPTH_STATS)
        for (mean, std), x in zip(bufs, inputs.split(widths, dim=1)):
            mean.copy_(x.mean(0))
            std.copy_(x.std(0) + 1e-6 if len(x) > 1 else torch.ones_like(std))

    def _code_tokens(self, code: torch.Tensor) -> torch.Tensor:
        """Inputs (B, input_dim) -> the code-side tokens (B, n_tokens - 1, d_model)."""
        c = code[:, : self.cfg.code_dim]
        c = (c - self.code_mean) / self.code_std
        tokens = self.code_proj(c.reshape(c.shape[0], self.cfg.n_code_tokens, self.piece)) + self.code_pos
        if not self.cfg.depth_token:
            return tokens
        stats = (code[:, self.cfg.code_dim :] - self.stats_mean) / self.stats_std
        return torch.cat([tokens, self.stats_mlp(stats).unsqueeze(1) + self.stats_type], dim=1)

    def _action_token(self, actions: torch.Tensor) -> torch.Tensor:
        return self.action_mlp(self.normalize_actions(actions)).unsqueeze(1) + self.action_type

    def _gaussian(self, h0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.head(self.norm(h0))
        mean = self.cfg.label_mean_g + self.cfg.label_scale_g * out[:, 0]
        std = self.cfg.label_scale_g * F.softplus(out[:, 1]) + self.cfg.std_floor_g
        return mean, std

    def forward(self, code: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """code (B, input_dim): the :func:`estimator_input` (the code, then the depth statistics with
        ``depth_token``); raw actions (B, >=2): width_mm, depth_m[, x_m, y_m] -> mean, std (B,) in g.
        ValueError for an input of another width."""
        self._check_input(code)
        x = torch.cat([self._action_token(actions), self._code_tokens(code)], dim=1)
        h = self.encoder(x, mask=self._mask(x.device))
        return self._gaussian(h[:, 0])

    def _score_isolated(self, code: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Eval-mode forward for one code and N actions with the code-side tokens' states computed once:
        per layer, only the action token's query attends to [itself, the fixed code-side tokens]."""
        c = self._code_tokens(code)  # (1, T, d)
        a = self._action_token(actions)[:, 0]  # (N, d)
        d, nh = self.cfg.d_model, self.cfg.n_heads
        dh = d // nh
        for layer in self.encoder.layers:
            att = layer.self_attn
            w, b = att.in_proj_weight, att.in_proj_bias
            cn = layer.norm1(c[0])  # (T, d)
            kc = F.linear(cn, w[d : 2 * d], b[d : 2 * d]).view(-1, nh, dh)  # (T, h, dh)
            vc = F.linear(cn, w[2 * d :], b[2 * d :]).view(-1, nh, dh)
            an = layer.norm1(a)
            qkv = F.linear(an, w, b).view(-1, 3, nh, dh)
            q, ka, va = qkv[:, 0], qkv[:, 1], qkv[:, 2]  # (N, h, dh)
            scale = 1.0 / math.sqrt(dh)
            s_self = (q * ka).sum(-1, keepdim=True) * scale  # (N, h, 1)
            s_code = torch.einsum("nhd,thd->nht", q, kc) * scale  # (N, h, T)
            p = torch.softmax(torch.cat([s_self, s_code], dim=-1), dim=-1)
            o = p[..., :1] * va + torch.einsum("nht,thd->nhd", p[..., 1:], vc)
            a = a + att.out_proj(o.reshape(-1, d))
            a = a + layer.linear2(layer.activation(layer.linear1(layer.norm2(a))))
            # the code tokens' own update (they attend only to each other)
            c = layer(c)
        if self.encoder.norm is not None:
            a = self.encoder.norm(a)
        return self._gaussian(a)

    @torch.no_grad()
    def score(self, code: torch.Tensor, actions: torch.Tensor, batch_size: int = 4096):
        """One crop's input (1, input_dim) against N candidate actions (N, >=2) -> mean (N,), std (N,) in g.

        Eval mode (no dropout), in batches of ``batch_size``. With ``isolate_code_tokens`` the code-side
        tokens are run once and only the action token per candidate (same result as ``forward``)."""
        if code.dim() == 1:
            code = code.unsqueeze(0)
        if code.dim() != 2 or code.shape[0] != 1 or code.shape[1] != self.cfg.input_dim:
            raise ValueError(f"code: expected shape {self._input_shape(1)}, got {tuple(code.shape)}")
        was_training = self.training
        self.eval()
        means, stds = [], []
        for k in range(0, actions.shape[0], batch_size):
            a = actions[k : k + batch_size]
            if self.cfg.isolate_code_tokens:
                m, s = self._score_isolated(code, a)
            else:
                m, s = self(code.expand(a.shape[0], -1), a)
            means.append(m)
            stds.append(s)
        self.train(was_training)
        return torch.cat(means), torch.cat(stds)


class EndToEnd(nn.Module):
    """Encoder + estimator trained together (the paper trains the estimator on frozen codes).

    The autoencoder's decoders are never read here (no gradient reaches them), and they are 87% of the
    ``fast`` autoencoder's weights: its checkpoints leave them out (``UNSAVED_PREFIXES``,
    :mod:`learn.checkpoint`), 6 instead of 39 MiB a run."""

    UNSAVED_PREFIXES = ("autoencoder.dec_rgb.", "autoencoder.dec_depth.")

    def __init__(self, autoencoder: Autoencoder, estimator: Estimator):
        super().__init__()
        self.autoencoder = autoencoder
        self.estimator = estimator

    def forward(self, rgb, depth, actions, stats: torch.Tensor | None = None):
        """Crops as for :func:`estimator_input` (``stats``: the raw crops' depth statistics (B, 7), for
        an estimator with ``depth_token``), raw actions (B, >=2) -> mean, std (B,) in g."""
        return self.estimator(estimator_input(self.autoencoder, rgb, depth, stats), actions)
