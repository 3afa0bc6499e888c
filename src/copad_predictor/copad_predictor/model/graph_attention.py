"""Graph attention over index-based neighbourhoods (no torch_geometric).

Every centre token attends to at most ``k`` source tokens given by a flat index. Keys and values
are HiVT-style linear functions of the neighbour's features and the edge attributes,

    k_ij = W_k x_j + W_ke e_ij,      v_ij = W_v x_j + W_ve e_ij,

computed in a factorised form: the node terms are projected once per source token and gathered,
the edge terms never leave the small edge width (q_i W_ke . e_ij per head for the score, and
W_ve (sum_j a_ij e_ij) for the message). This is exactly the linear form above but costs
O(heads * edge_dim) per edge instead of O(dim^2).
"""
from __future__ import annotations

import math

import torch
from torch import nn

from .layers import FeedForward, masked_softmax


class GraphAttention(nn.Module):
    """One pre-norm graph attention layer + feed-forward, with residuals.

    forward(x (M, d), src (S, d_src), index (M, k) long into S, mask (M, k) bool,
            edge (M, k, d_e) or None) -> (M, d)
    """

    def __init__(self, dim: int, num_heads: int, edge_dim: int, dropout: float, ffn_ratio: int,
                 src_dim: int | None = None):
        super().__init__()
        src_dim = dim if src_dim is None else src_dim
        self.dim, self.heads, self.head_dim = dim, num_heads, dim // num_heads
        self.edge_dim = edge_dim
        self.norm_q = nn.LayerNorm(dim)
        self.norm_src = nn.LayerNorm(src_dim)
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(src_dim, 2 * dim)
        if edge_dim:
            # Per-head edge projections W_ke, W_ve: (heads, head_dim, edge_dim).
            self.k_edge = nn.Parameter(torch.empty(num_heads, self.head_dim, edge_dim))
            self.v_edge = nn.Parameter(torch.empty(num_heads, self.head_dim, edge_dim))
            bound = math.sqrt(6.0 / (dim + edge_dim))
            nn.init.uniform_(self.k_edge, -bound, bound)
            nn.init.uniform_(self.v_edge, -bound, bound)
        self.out = nn.Linear(dim, dim)
        self.attn_drop = nn.Dropout(dropout)
        self.drop = nn.Dropout(dropout)
        self.ffn = FeedForward(dim, ffn_ratio, dropout)

    def forward(self, x: torch.Tensor, src: torch.Tensor, index: torch.Tensor,
                mask: torch.Tensor, edge: torch.Tensor | None = None,
                src_kv: torch.Tensor | None = None) -> torch.Tensor:
        m, k = index.shape
        h, c = self.heads, self.head_dim
        q = self.q(self.norm_q(x)).view(m, h, c)                               # (M, h, c)
        if src_kv is None:
            src_kv = self.project_src(src)                                       # (S, 2, h, c)
        kv = src_kv[index]                                                       # (M, k, 2, h, c)
        score = torch.einsum('mhc,mkhc->mhk', q, kv[:, :, 0])                    # (M, h, k)
        if edge is not None and self.edge_dim:
            q_e = torch.einsum('mhc,hce->mhe', q, self.k_edge)                   # (M, h, d_e)
            score = score + torch.einsum('mhe,mke->mhk', q_e, edge)
        attn = masked_softmax(score / math.sqrt(c), mask[:, None, :])            # (M, h, k)
        attn = self.attn_drop(attn)
        msg = torch.einsum('mhk,mkhc->mhc', attn, kv[:, :, 1])                   # (M, h, c)
        if edge is not None and self.edge_dim:
            agg_e = torch.einsum('mhk,mke->mhe', attn, edge)                     # (M, h, d_e)
            msg = msg + torch.einsum('mhe,hce->mhc', agg_e, self.v_edge)
        x = x + self.drop(self.out(msg.reshape(m, h * c)))
        return self.ffn(x)

    def project_src(self, src: torch.Tensor) -> torch.Tensor:
        """Node terms of keys and values for every source token: (S, 2, h, c)."""
        return self.kv(self.norm_src(src)).view(src.shape[0], 2, self.heads, self.head_dim)


class EdgeEmbedding(nn.Module):
    """Edge attributes (..., in_dim) -> (..., edge_dim): Linear -> LayerNorm -> ReLU -> Linear."""

    def __init__(self, in_dim: int, edge_dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, edge_dim), nn.LayerNorm(edge_dim),
                                 nn.ReLU(inplace=True), nn.Linear(edge_dim, edge_dim))

    def forward(self, attr: torch.Tensor) -> torch.Tensor:
        return self.net(attr)
