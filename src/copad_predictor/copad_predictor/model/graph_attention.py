"""Graph attention over grouped, masked neighbourhoods (plain torch, no torch_geometric).

Tokens are arranged in G independent groups (e.g. the N agents of one scene at one history step):
centre tokens x (G, Q, d) attend to source tokens src (G, S, d_s) of the same group. A centre
token's neighbourhood is either all S sources (``index=None``) or k of them given by a local
``index`` (G, Q, k); ``mask`` (G, Q, k) removes the absent edges (radius, unobserved, padding).

Keys and values are HiVT-style linear functions of the neighbour and the edge attributes,

    k_ij = W_k x_j + W_ke e_ij,      v_ij = W_v x_j + W_ve e_ij,

computed in a factorised form: node terms with one dense (Q x S) product per group and head
(then gathered at ``index``), edge terms inside the small edge width (q_i W_ke . e_ij for the
score, W_ve sum_j a_ij e_ij for the message). This is exactly the linear form above without ever
materialising a (Q, k, d) tensor of per-edge keys.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from .layers import FeedForward, masked_softmax


class GraphAttention(nn.Module):
    """One pre-norm graph attention layer + feed-forward, with residuals.

    forward(x (G,Q,d), src (G,S,d_src) | None, mask (G,Q,k), edge (G,Q,k,d_e) | (Q,k,d_e) |
            None, index (G,Q,k) | None, src_kv (G,S,2,h,c) | None) -> (G,Q,d); a 3-dim
            ``edge`` is shared by all G groups (mode attention: the same (k, k') pair
            embeddings for every agent), which costs Q products instead of G*Q.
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

    def project_src(self, src: torch.Tensor) -> torch.Tensor:
        """Node terms of keys and values: (..., d_src) -> (..., 2, h, c)."""
        return self.kv(self.norm_src(src)).unflatten(-1, (2, self.heads, self.head_dim))

    def forward(self, x: torch.Tensor, src: torch.Tensor | None, mask: torch.Tensor,
                edge: torch.Tensor | None = None, index: torch.Tensor | None = None,
                src_kv: torch.Tensor | None = None) -> torch.Tensor:
        g, q_len, d = x.shape
        h, c = self.heads, self.head_dim
        if src_kv is None:
            src_kv = self.project_src(src)                                      # (G, S, 2, h, c)
        s_len = src_kv.shape[1]
        keys = src_kv[:, :, 0].permute(0, 2, 3, 1)                              # (G, h, c, S)
        values = src_kv[:, :, 1].transpose(1, 2)                                # (G, h, S, c)
        q = self.q(self.norm_q(x)).view(g, q_len, h, c) * c ** -0.5            # (G, Q, h, c)
        score = q.transpose(1, 2) @ keys                                        # (G, h, Q, S)
        if index is not None:
            gidx = index[:, None].expand(g, h, q_len, index.shape[-1])          # (G, h, Q, k)
            score = score.gather(-1, gidx)
        use_edge = edge is not None and self.edge_dim > 0
        shared = use_edge and edge.dim() == 3          # (Q, k, d_e): the same edges in every group
        if use_edge:
            q_e = torch.einsum('gqhc,hce->gqhe', q, self.k_edge)                # (G, Q, h, d_e)
            if shared:
                score = score + torch.einsum('gqhe,qke->ghqk', q_e, edge)
            else:
                score = score + (q_e @ edge.transpose(-1, -2)).transpose(1, 2)  # (G, h, Q, k)
        attn = masked_softmax(score, mask[:, None])                             # (G, h, Q, k)
        attn = self.attn_drop(attn)
        dense = attn if index is None else \
            attn.new_zeros(g, h, q_len, s_len).scatter_(-1, gidx, attn)         # (G, h, Q, S)
        msg = (dense @ values).transpose(1, 2)                                  # (G, Q, h, c)
        if use_edge:
            agg_e = torch.einsum('ghqk,qke->gqhe', attn, edge) if shared \
                else attn.transpose(1, 2) @ edge                                # (G, Q, h, d_e)
            msg = msg + torch.einsum('gqhe,hce->gqhc', agg_e, self.v_edge)
        x = x + self.drop(self.out(msg.reshape(g, q_len, d)))
        return self.ffn(x)


class EdgeEmbedding(nn.Module):
    """Edge attributes (..., in_dim) -> (..., edge_dim): Linear -> ReLU -> Linear.

    (No LayerNorm: it would run over every edge of every step, the largest tensor of the model;
    the attention layers normalise their inputs.)"""

    def __init__(self, in_dim: int, edge_dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, edge_dim), nn.ReLU(inplace=True),
                                 nn.Linear(edge_dim, edge_dim))

    def forward(self, attr: torch.Tensor) -> torch.Tensor:
        return self.net(attr)
