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


def step_headings(pos: torch.Tensor, valid: torch.Tensor, theta: torch.Tensor, lookback: int,
                  min_motion: float, mode: str = 'auto', last: int | None = None) -> torch.Tensor:
    """Heading of every agent at every step, from that step and its past only (causal).

    Direction of motion from the latest earlier observed step at most ``lookback`` steps back
    that is at least ``min_motion`` away ('motion'; 0 where there is none), the recorded heading
    ``theta`` ('theta'), or motion with ``theta`` as fallback ('auto', robust to the roadside
    heading flips of the dataset). Causal, so the heading of step s is the same whichever later
    frame uses it: the per-step encodings that depend on it can be cached (``streaming.py``).

    pos (..., T, 2), valid (..., T) bool, theta (..., T) -> (..., T) [rad]; with ``last`` = q
    only the headings of the last q steps (..., q), each the same as in the whole output (the
    streaming encoder needs the newest step's only).
    """
    t = pos.shape[-2]
    start = 0 if last is None else t - min(int(last), t)
    theta = theta[..., start:]                                                 # (..., T')
    h = min(int(lookback), t - 1)
    if mode == 'theta' or h <= 0:
        return theta if mode != 'motion' else torch.zeros_like(theta)
    padp = torch.nn.functional.pad(pos, (0, 0, h, 0))                          # (..., h+T, 2)
    padv = torch.nn.functional.pad(valid, (h, 0))                              # (..., h+T)
    # lag l = 1..h: position / validity of step s - l (s = start..T-1), stacked on a new
    # last-but-one dim.
    past = torch.stack([padp[..., h - lag + start:h - lag + t, :] for lag in range(1, h + 1)],
                       dim=-2)
    pval = torch.stack([padv[..., h - lag + start:h - lag + t] for lag in range(1, h + 1)], dim=-1)
    d = pos[..., start:, None, :] - past                                       # (..., T', h, 2)
    ok = valid[..., start:, None] & pval & (d.norm(dim=-1) >= min_motion)     # (..., T', h)
    first = torch.argmax(ok.to(torch.uint8), dim=-1, keepdim=True)            # smallest lag
    dsel = torch.gather(d, -2, first[..., None].expand(*first.shape, 2)).squeeze(-2)
    motion = torch.atan2(dsel[..., 1], dsel[..., 0])
    fallback = theta if mode == 'auto' else torch.zeros_like(theta)
    return torch.where(ok.any(dim=-1), motion, fallback)
