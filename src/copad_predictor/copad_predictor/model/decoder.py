"""Anchor-oriented decoder (AoD): sparse anchors per mode + an MLP-Mixer over future patches.

1. Anchors: an MLP predicts, for every mode, ``num_anchors`` positions at the anchor steps
   (2 anchors: midpoint step 25 and endpoint step 50), in the agent's frame relative to its last
   observed position. They are supervised by the ground truth (Huber, ``loss.py``).
   With ``kinematic_prior`` the anchor head predicts offsets from the agent's constant-velocity
   future at the anchor steps (``kinematic_prior.py``), so an untrained decoder starts from CV.
2. Prior: the anchors (and the origin at step 0) are joined piecewise linearly into a rough
   50-step trajectory (held constant after the last anchor; with 0 anchors: the kinematic
   prior itself, or zeros without it).
3. MLP-Mixer: the future is cut into P = future_steps / decoder_patch tokens; token p starts as
   a projection of the mode embedding + a learned patch embedding + an embedding of the prior's
   positions in patch p and of all anchors. Mixer blocks alternate token mixing (across the P
   patches) and channel mixing. Each token outputs its patch's residual to the prior (Laplace
   location) and Laplace scale (ELU + 1 + 1e-3); the mean token gives the mode's logit.
4. Smoothness (our addition, ``smooth_basis``): the locations (prior + residuals) are projected,
   per mode and axis, onto a cubic B-spline basis of ``smooth_basis`` control points that starts
   at the last observed position: a least-squares fit (one fixed (F, F) matrix), so every mode
   is a C2 curve. Per-step residuals are free to zig-zag from one 0.1 s step to the next, which
   no vehicle or pedestrian does (the unsmoothed decoder's best mode had 200x the jerk of the
   true futures); the piecewise-linear anchor prior has velocity kinks at the anchors, which the
   fit rounds off. The anchors themselves stay as they are (and are supervised as in the paper).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..config import CoPADConfig
from .layers import mlp

#: Metres -> network units for positions fed back into the decoder.
POSITION_SCALE = 0.1


def interpolation_matrix(anchor_steps: tuple[int, ...], future_steps: int) -> torch.Tensor:
    """(F, A) weights: prior[t] = sum_a W[t, a] anchor[a], piecewise linear from the origin
    (step 0) through the anchors, constant after the last one."""
    a = len(anchor_steps)
    w = torch.zeros(future_steps, a)
    if a == 0:
        return w
    knots = [0, *anchor_steps]
    for t in range(1, future_steps + 1):
        if t >= knots[-1]:
            w[t - 1, a - 1] = 1.0
            continue
        seg = next(i for i in range(1, len(knots)) if t <= knots[i])
        lo, hi = knots[seg - 1], knots[seg]
        frac = (t - lo) / (hi - lo)
        w[t - 1, seg - 1] += frac                 # anchor index seg-1 is knot seg
        if seg - 2 >= 0:
            w[t - 1, seg - 2] += 1.0 - frac       # previous anchor (knot 0 is the origin)
    return w


def bspline_basis(num_ctrl: int, future_steps: int) -> torch.Tensor:
    """(F, num_ctrl - 1) clamped uniform cubic B-spline basis on [0, F] evaluated at t = 1..F,
    without the one basis function that is non-zero at t = 0 (so every curve of the span starts
    at 0, the last observed position). Cox-de Boor recursion."""
    deg = 3
    inner = num_ctrl - deg - 1
    knots = [0.0] * (deg + 1) + [future_steps * (i + 1) / (inner + 1) for i in range(inner)] \
        + [float(future_steps)] * (deg + 1)
    t = torch.arange(1, future_steps + 1, dtype=torch.float64)
    # degree 0; the last step (t = F) belongs to the last non-empty interval
    b = torch.zeros(future_steps, len(knots) - 1, dtype=torch.float64)
    for i in range(len(knots) - 1):
        lo, hi = knots[i], knots[i + 1]
        if hi > lo:
            b[:, i] = ((t >= lo) & ((t < hi) | ((hi == future_steps) & (t == hi)))).double()
    for p in range(1, deg + 1):
        nb = torch.zeros(future_steps, len(knots) - 1 - p, dtype=torch.float64)
        for i in range(len(knots) - 1 - p):
            left = knots[i + p] - knots[i]
            right = knots[i + p + 1] - knots[i + 1]
            if left > 0:
                nb[:, i] += (t - knots[i]) / left * b[:, i]
            if right > 0:
                nb[:, i] += (knots[i + p + 1] - t) / right * b[:, i + 1]
        b = nb
    return b[:, 1:]                                                           # (F, num_ctrl-1)


def smoothing_matrix(num_ctrl: int, future_steps: int) -> torch.Tensor:
    """(F, F) least-squares projection onto :func:`bspline_basis` (identity if num_ctrl = 0)."""
    if not num_ctrl:
        return torch.eye(future_steps)
    b = bspline_basis(num_ctrl, future_steps)
    return (b @ torch.linalg.solve(b.T @ b, b.T)).float()


class MixerBlock(nn.Module):
    """x (..., P, d) -> (..., P, d): token-mixing MLP across P, then channel-mixing MLP."""

    def __init__(self, tokens: int, dim: int, token_ratio: int, channel_ratio: int,
                 dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.token_mlp = nn.Sequential(nn.Linear(tokens, tokens * token_ratio), nn.GELU(),
                                       nn.Dropout(dropout), nn.Linear(tokens * token_ratio, tokens))
        self.norm2 = nn.LayerNorm(dim)
        self.channel_mlp = nn.Sequential(nn.Linear(dim, dim * channel_ratio), nn.GELU(),
                                         nn.Dropout(dropout), nn.Linear(dim * channel_ratio, dim))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.drop(self.mix_tokens(self.norm1(x)))
        return x + self.drop(self.channel_mlp(self.norm2(x)))

    def mix_tokens(self, z: torch.Tensor) -> torch.Tensor:
        """The token-mixing MLP (across P) of z (..., P, d), as two (P', P) @ (P, M*d) products
        on a token-major copy of z (M = prod(...)): a linear over the transposed view would copy
        the tokens twice per layer and multiply M*d tiny (P x P') blocks. Same weights, same
        result as ``token_mlp(z.transpose(-1, -2)).transpose(-1, -2)``."""
        shape = z.shape
        p, d = shape[-2], shape[-1]
        first, _, drop, second = self.token_mlp
        zt = z.reshape(-1, p, d).transpose(0, 1).reshape(p, -1)                 # (P, M*d)
        hid = drop(F.gelu(torch.addmm(first.bias[:, None], first.weight, zt)))  # (P', M*d)
        y = torch.addmm(second.bias[:, None], second.weight, hid)               # (P, M*d)
        return y.view(p, -1, d).transpose(0, 1).reshape(shape)


class AnchorOrientedDecoder(nn.Module):
    """forward(m (B, N, K, d)) -> dict(loc (B,N,K,F,2), scale (B,N,K,F,2), logits (B,N,K),
    anchors (B,N,K,A,2)); locations in the agent frame relative to its last observed position."""

    def __init__(self, cfg: CoPADConfig):
        super().__init__()
        d, f, a = cfg.hidden_dim, cfg.future_steps, cfg.num_anchors
        self.f, self.a, self.patch = f, a, cfg.decoder_patch
        self.anchor_steps = tuple(cfg.anchor_steps)
        self.p = f // cfg.decoder_patch
        self.register_buffer('interp', interpolation_matrix(cfg.anchor_steps, f),
                             persistent=False)                               # (F, A)
        self.smooth = bool(cfg.smooth_basis)
        self.register_buffer('smoother', smoothing_matrix(cfg.smooth_basis, f),
                             persistent=False)                               # (F, F)
        self.anchor_head = mlp(d, d, a * 2) if a else None
        self.token_in = nn.Linear(d, d)
        self.patch_emb = nn.Parameter(torch.zeros(self.p, d))
        self.prior_in = nn.Linear(self.patch * 2 + a * 2, d) if a else None
        self.mixer = nn.ModuleList(
            MixerBlock(self.p, d, cfg.mixer_token_ratio, cfg.mixer_channel_ratio, cfg.dropout)
            for _ in range(cfg.num_mixer_layers))
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, self.patch * 4)
        self.prob = mlp(d, d, 1)

    def forward(self, m: torch.Tensor, base: torch.Tensor | None = None
                ) -> dict[str, torch.Tensor]:
        """``base`` (B, N, F, 2): the kinematic prior the anchors are offsets from (agent frame),
        or None (zero: offsets from the last observed position)."""
        b, n, k, d = m.shape
        tokens = self.token_in(m)[..., None, :] + self.patch_emb                 # (B,N,K,P,d)
        if base is None:
            base = m.new_zeros(b, n, self.f, 2)
        base = base[:, :, None]                                                  # (B,N,1,F,2)
        if self.a:
            steps = torch.tensor(self.anchor_steps, device=m.device) - 1
            anchors = self.anchor_head(m).view(b, n, k, self.a, 2) \
                + base[:, :, :, steps]                                           # (B,N,K,A,2)
            prior = torch.einsum('fa,bnkac->bnkfc', self.interp, anchors)        # (B,N,K,F,2)
            prior_tok = prior.reshape(b, n, k, self.p, self.patch * 2)
            anc_tok = anchors.reshape(b, n, k, 1, self.a * 2).expand(-1, -1, -1, self.p, -1)
            tokens = tokens + self.prior_in(torch.cat((prior_tok, anc_tok), -1) * POSITION_SCALE)
        else:
            anchors = m.new_zeros(b, n, k, 0, 2)
            prior = base.expand(b, n, k, self.f, 2)
        for block in self.mixer:
            tokens = block(tokens)
        tokens = self.norm(tokens)
        out = self.head(tokens).view(b, n, k, self.p, self.patch, 4)            # (B,N,K,P,patch,4)
        out = out.reshape(b, n, k, self.f, 4)
        loc = prior + out[..., :2]
        if self.smooth:
            loc = torch.einsum('fg,bnkgc->bnkfc', self.smoother, loc)
        # ELU of the strided slice runs element by element (~3x the time of the copy + the
        # vectorised ELU of a contiguous tensor, measured at 64 agents).
        scale = F.elu(out[..., 2:].contiguous()) + (1.0 + 1e-3)
        logits = self.prob(tokens.mean(dim=-2)).squeeze(-1)                     # (B,N,K)
        return {'loc': loc, 'scale': scale, 'logits': logits, 'anchors': anchors}
