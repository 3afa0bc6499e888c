"""Intermediate (feature-level) fusion of the vehicle and roadside views: Table II rows IA / IC.

Each view is encoded by its own :class:`LocalEncoder` (the paper: "feature-level intermediate
fusion brings double training parameters"); the per-agent embeddings of the aligned agents are
then added (IA) or concatenated and projected (IC). An agent missing from a view contributes a
zero embedding from that view.
"""
from __future__ import annotations

import torch
from torch import nn


class ViewFusion(nn.Module):
    """forward(h (B, V, N, d)) -> (B, N, d)."""

    def __init__(self, mode: str, dim: int, num_views: int = 2):
        super().__init__()
        if mode not in ('ia', 'ic'):
            raise ValueError(f'ViewFusion mode must be ia or ic, got {mode!r}')
        self.mode = mode
        if mode == 'ic':
            self.proj = nn.Sequential(nn.Linear(num_views * dim, dim), nn.LayerNorm(dim),
                                      nn.ReLU(inplace=True), nn.Linear(dim, dim))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        if self.mode == 'ia':
            return h.sum(dim=1)
        b, v, n, d = h.shape
        return self.proj(h.permute(0, 2, 1, 3).reshape(b, n, v * d))
