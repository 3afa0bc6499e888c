"""Past Time Attention (PTA), equations 4-5 of the paper.

    E_t = MHCA(C(d_t, k_p), R(d_t))    for t >= k_p
    E_t = MLP(d_t)                     otherwise
    C(d_t, k_p) = concat(d_{t-k_p}, ..., d_{t-1})

R(d_t) repeats d_t k_p times so that it lines up with the k_p past encodings. Every copy of the
query attends to the same k_p keys, so all k_p outputs are identical; we compute one query per
step, which is the same result (``test_pta_matches_literal_equation`` checks this against a
literal loop with the repeated query). All steps are processed at once (a band mask selects each
step's window, see :meth:`PastTimeAttention.attend`): no loop over time.
Past steps where the agent is unobserved are masked out of the window.

With ``enabled=False`` (the "no PTA" ablation) every step takes the MLP branch, i.e. each step's
encoding is transformed independently, with no attention to the past.
Both branches are residual (E_t = d_t + branch(LN(d_t))), followed by a shared feed-forward.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from .layers import FeedForward, masked_softmax


class PastTimeAttention(nn.Module):
    """forward(x (A, T, d), valid (A, T) bool) -> (A, T, d)."""

    def __init__(self, dim: int, num_heads: int, kp: int, dropout: float, ffn_ratio: int,
                 enabled: bool = True):
        super().__init__()
        self.dim, self.heads, self.head_dim, self.kp = dim, num_heads, dim // num_heads, kp
        self.enabled = enabled
        self.norm = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
        if enabled:
            self.q = nn.Linear(dim, dim)
            self.kv = nn.Linear(dim, 2 * dim)
            self.out = nn.Linear(dim, dim)
            self.attn_drop = nn.Dropout(dropout)
        self.drop = nn.Dropout(dropout)
        self.ffn = FeedForward(dim, ffn_ratio, dropout)

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        a, t, d = x.shape
        kp = min(self.kp, t)
        xn = self.norm(x)
        if not self.enabled:
            upd = self.mlp(xn)
        else:
            upd = torch.cat((self.mlp(xn[:, :kp]), self.attend(xn, valid)[:, kp:]), dim=1)
        x = x + self.drop(upd)
        return self.ffn(x)

    def attend(self, xn: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """MHCA of every step against its k_p predecessors: (A, T, d) -> (A, T, d).

        One batched product q_t . k_s over all (t, s) pairs, restricted by a band mask to
        s in [t - k_p, t - 1] (and observed s): the same as attending over the unfolded window
        concat(d_{t-k_p}, ..., d_{t-1}), without materialising k_p copies of every key.
        """
        a, t, d = xn.shape
        h, c = self.heads, self.head_dim
        q = self.q(xn).view(a, t, h, c).transpose(1, 2) * c ** -0.5             # (A, h, T, c)
        k, v = self.kv(xn).view(a, t, 2, h, c).permute(2, 0, 3, 1, 4)           # 2 x (A, h, T, c)
        score = q @ k.transpose(-1, -2)                                         # (A, h, T, T)
        mask = self.band(t, xn.device)[None] & valid[:, None, :]                # (A, T, T)
        attn = self.attn_drop(masked_softmax(score, mask[:, None]))             # (A, h, T, T)
        msg = (attn @ v).transpose(1, 2).reshape(a, t, d)                       # (A, T, d)
        return self.out(msg)

    def band(self, t: int, device) -> torch.Tensor:
        """(T, T) bool: step s is in the PTA window of step t (t - k_p <= s <= t - 1)."""
        tt = torch.arange(t, device=device)
        lag = tt[:, None] - tt[None, :]
        return (lag >= 1) & (lag <= self.kp)
