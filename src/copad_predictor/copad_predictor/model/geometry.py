"""Frame conversions and neighbour selection (plain torch, batched, no loops).

Angles are radians counter-clockwise from +x. An agent's local frame has its origin at the
agent's last observed position and its x axis along its frame heading; ``to_local`` applies
R^T (world -> local), ``to_world`` applies R.
"""
from __future__ import annotations

import torch


def to_local(vec: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """R(theta)^T vec for vec (..., 2) and cos/sin broadcastable to (...)."""
    x, y = vec[..., 0], vec[..., 1]
    return torch.stack((cos * x + sin * y, -sin * x + cos * y), dim=-1)


def to_world(vec: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """R(theta) vec for vec (..., 2)."""
    x, y = vec[..., 0], vec[..., 1]
    return torch.stack((cos * x - sin * y, sin * x + cos * y), dim=-1)


def knn(dist: torch.Tensor, mask: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Nearest ``k`` candidates along the last dim among those where ``mask``.

    dist, mask: (..., S). Returns index (..., k') long and valid (..., k') bool, k' = min(k, S).
    Distances are rotation/translation invariant, so the selection is too.
    """
    s = dist.shape[-1]
    k = min(k, s)
    if k == 0:
        shape = dist.shape[:-1] + (0,)
        return (torch.zeros(shape, dtype=torch.long, device=dist.device),
                torch.zeros(shape, dtype=torch.bool, device=dist.device))
    d = dist.masked_fill(~mask, float('inf'))
    if k == s:
        # Everything fits: keep the natural order (cheaper than topk, same set).
        idx = torch.arange(s, device=dist.device).expand(d.shape).contiguous()
        return idx, mask.clone()
    val, idx = torch.topk(d, k, dim=-1, largest=False, sorted=False)
    return idx, torch.isfinite(val)
