"""Mode expansion and mode attention (equation 6).

Each agent embedding is expanded into K mode embeddings (a linear map, as HiVT's multi-head
projection). Mode attention treats the K modes of one agent as a small fully connected graph
(self-loops included) with a learned embedding of the (k, k') pair as edge attribute, and runs
graph attention over the flattened (B*N*K) mode tokens in one batched call.
"""
from __future__ import annotations

import torch
from torch import nn

from ..config import CoPADConfig
from .graph_attention import GraphAttention


class ModeExpansion(nn.Module):
    """(B, N, d) -> (B, N, K, d)."""

    def __init__(self, cfg: CoPADConfig):
        super().__init__()
        self.k = cfg.num_modes
        self.proj = nn.Linear(cfg.hidden_dim, cfg.num_modes * cfg.hidden_dim)
        self.norm = nn.LayerNorm(cfg.hidden_dim)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        b, n, d = h.shape
        return self.norm(self.proj(h).view(b, n, self.k, d))


class ModeAttention(nn.Module):
    """forward(m (B, N, K, d)) -> (B, N, K, d): GAT among the modes of each agent."""

    def __init__(self, cfg: CoPADConfig):
        super().__init__()
        k = cfg.num_modes
        self.k = k
        self.pair = nn.Embedding(k * k, cfg.edge_dim)                   # edge attribute D
        self.layers = nn.ModuleList(
            GraphAttention(cfg.hidden_dim, cfg.num_heads, cfg.edge_dim, cfg.dropout, cfg.ffn_ratio)
            for _ in range(cfg.num_mode_layers))

    def forward(self, m: torch.Tensor) -> torch.Tensor:
        b, n, k, d = m.shape
        # Adjacency A: every mode of an agent sees every mode of the same agent (groups = agents).
        mask = m.new_ones(b * n, k, k, dtype=torch.bool)
        pair = torch.arange(k * k, device=m.device).view(k, k)
        e = self.pair(pair)                                    # (K, K, e), shared by every agent
        x = m.reshape(b * n, k, d)
        for layer in self.layers:
            x = layer(x, x, mask, e)
        return x.view(b, n, k, d)
