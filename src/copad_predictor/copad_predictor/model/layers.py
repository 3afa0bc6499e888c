"""Small building blocks shared by the model modules."""
from __future__ import annotations

import torch
from torch import nn


def mlp(in_dim: int, hidden: int, out_dim: int, *, norm: bool = True) -> nn.Sequential:
    """Linear -> (LayerNorm) -> ReLU -> Linear."""
    layers: list[nn.Module] = [nn.Linear(in_dim, hidden)]
    if norm:
        layers.append(nn.LayerNorm(hidden))
    layers += [nn.ReLU(inplace=True), nn.Linear(hidden, out_dim)]
    return nn.Sequential(*layers)


class FeedForward(nn.Module):
    """Pre-norm transformer feed-forward with residual: x + Dropout(W2 ReLU(W1 LN(x)))."""

    def __init__(self, dim: int, ratio: int, dropout: float):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.net = nn.Sequential(nn.Linear(dim, dim * ratio), nn.ReLU(inplace=True),
                                 nn.Dropout(dropout), nn.Linear(dim * ratio, dim))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.drop(self.net(self.norm(x)))


def masked_softmax(score: torch.Tensor, mask: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Softmax over ``dim`` restricted to ``mask``; rows without any True give all zeros (and
    finite gradients, unlike a softmax over -inf)."""
    score = score.masked_fill(~mask, -1e9)
    # Masked entries of rows with any True get exp(-1e9 - max) = 0 already; only the rows without
    # any True (uniform after the fill) need zeroing, which is a small broadcast.
    return torch.softmax(score, dim=dim) * mask.any(dim=dim, keepdim=True).to(score.dtype)


def init_weights(module: nn.Module) -> None:
    """Xavier-uniform linear weights, zero biases, unit LayerNorms, small embeddings."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LayerNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Embedding):
            nn.init.normal_(m.weight, std=0.02)
