"""Past Time Attention (PTA), equations 4-5 of the paper.

    E_t = MHCA(C(d_t, k_p), R(d_t))    when step t has observed steps in its window
    E_t = MLP(d_t)                     otherwise
    C(d_t, k_p) = concat(d_{t-k_p}, ..., d_{t-1})

R(d_t) repeats d_t k_p times so that it lines up with the k_p past encodings. Every copy of the
query attends to the same k_p keys, so all k_p outputs are identical; we compute one query per
step, which is the same result (``test_pta_matches_literal_equation`` checks this against a
literal loop with the repeated query). Past steps where the agent is unobserved are masked out of
the window.

The paper takes the MLP branch for t < k_p, i.e. by the step's index in the 50-step window. That
index changes from frame to frame as the window slides, so we take the MLP branch where the
window holds no observed step instead (the first step of a track, or after a gap of k_p steps):
the same rule for a track that starts with the scene, and one that does not depend on the frame,
so a step's PTA output can be computed once and cached (``streaming.py``).

Two ways to evaluate the same layer:
- :meth:`PastTimeAttention.forward`: all steps of a history at once (training, evaluation, the
  full recompute), a band mask selects each step's window;
- :meth:`PastTimeAttention.step`: the newest step only, against cached keys/values of its window
  (the streaming node): O(k_p) per agent instead of O(T^2).
Both use the same parameters and the same arithmetic.

With ``enabled=False`` (the "no PTA" ablation) every step takes the MLP branch, i.e. each step's
encoding is transformed independently, with no attention to the past.
Both branches are residual (E_t = d_t + branch(LN(d_t))), followed by a shared feed-forward.
"""
from __future__ import annotations

import torch
from torch import nn

from .layers import FeedForward, masked_softmax


class PastTimeAttention(nn.Module):
    """forward(x (A, T, d), valid (A, T) bool) -> (A, T, d) [, keys/values (A, T, 2, h, c)]."""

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

    def keys_values(self, xn: torch.Tensor) -> torch.Tensor:
        """(..., d) normalised inputs -> (..., 2, h, c): what a later step attends to."""
        return self.kv(xn).unflatten(-1, (2, self.heads, self.head_dim))

    def forward(self, x: torch.Tensor, valid: torch.Tensor, return_kv: bool = False):
        a, t, d = x.shape
        xn = self.norm(x)
        kv = None
        if not self.enabled:
            upd = self.mlp(xn)
        else:
            kv = self.keys_values(xn)                                           # (A, T, 2, h, c)
            att, has = self.attend(xn, kv, valid)
            upd = torch.where(has[..., None], att, self.mlp(xn))
        out = self.ffn(x + self.drop(upd))
        return (out, kv) if return_kv else out

    def attend(self, xn: torch.Tensor, kv: torch.Tensor, valid: torch.Tensor):
        """MHCA of every step against its k_p predecessors: (A, T, d) -> (A, T, d), and whether
        the step's window holds an observed step (A, T).

        One batched product q_t . k_s over all (t, s) pairs, restricted by a band mask to
        s in [t - k_p, t - 1] (and observed s): the same as attending over the unfolded window
        concat(d_{t-k_p}, ..., d_{t-1}), without materialising k_p copies of every key.
        """
        a, t, d = xn.shape
        h, c = self.heads, self.head_dim
        q = self.q(xn).view(a, t, h, c).transpose(1, 2) * c ** -0.5             # (A, h, T, c)
        k, v = kv.permute(2, 0, 3, 1, 4)                                        # 2 x (A, h, T, c)
        score = q @ k.transpose(-1, -2)                                         # (A, h, T, T)
        mask = self.band(t, xn.device)[None] & valid[:, None, :]                # (A, T, T)
        attn = self.attn_drop(masked_softmax(score, mask[:, None]))             # (A, h, T, T)
        msg = (attn @ v).transpose(1, 2).reshape(a, t, d)                       # (A, T, d)
        return self.out(msg), mask.any(dim=-1)

    def step(self, x: torch.Tensor, past_kv: torch.Tensor, past_valid: torch.Tensor):
        """The newest step only: x (A, d), the keys/values of its window past_kv (A, k_p, 2, h,
        c) (oldest first) and their validity (A, k_p) -> (output (A, d), own keys/values
        (A, 2, h, c) for the steps after it)."""
        a, d = x.shape
        xn = self.norm(x)
        kv = None
        if not self.enabled:
            upd = self.mlp(xn)
        else:
            h, c = self.heads, self.head_dim
            kv = self.keys_values(xn)                                           # (A, 2, h, c)
            q = self.q(xn).view(a, h, 1, c) * c ** -0.5                          # (A, h, 1, c)
            k, v = past_kv.permute(2, 0, 3, 1, 4)                               # 2 x (A, h, kp, c)
            score = q @ k.transpose(-1, -2)                                     # (A, h, 1, kp)
            attn = masked_softmax(score, past_valid[:, None, None, :])
            att = self.out((attn @ v).reshape(a, d))
            upd = torch.where(past_valid.any(dim=-1, keepdim=True), att, self.mlp(xn))
        return self.ffn(x + self.drop(upd)), kv

    def band(self, t: int, device) -> torch.Tensor:
        """(T, T) bool: step s is in the PTA window of step t (t - k_p <= s <= t - 1)."""
        tt = torch.arange(t, device=device)
        lag = tt[:, None] - tt[None, :]
        return (lag >= 1) & (lag <= self.kp)
