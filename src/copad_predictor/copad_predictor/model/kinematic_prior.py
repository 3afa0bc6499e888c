"""Kinematic prior of the decoder: each agent's constant-velocity future in its own frame.

The anchors (and, with 0 anchors, the whole trajectory) are predicted as offsets from this
prior, so an untrained decoder starts at a constant-velocity forecast and training learns the
corrections (turns, stops, speed changes) instead of the whole metres-scale displacement. This
is our choice where the paper is silent (``CoPADConfig.kinematic_prior``); it adds no parameters.

The velocity is a least-squares line fit over the last ``fit_steps`` observed history steps of
all views (the same estimator as :func:`copad_predictor.baseline.constant_velocity`), computed
in the scene frame and rotated into the agent frame, so the prior is rotation/translation
invariant like the rest of the network.
"""
from __future__ import annotations

import torch


def agent_frame_velocity(agent_pos: torch.Tensor, agent_valid: torch.Tensor, cos: torch.Tensor,
                         sin: torch.Tensor, fit_steps: int) -> torch.Tensor:
    """agent_pos (B, V, N, T, 2) scene frame, agent_valid (B, V, N, T), cos/sin (B, N) of the
    agent frame heading -> velocity (B, N, 2) [m per step] in the agent frame (0 if < 2 steps)."""
    p = agent_pos[..., -fit_steps:, :]
    w = agent_valid[..., -fit_steps:].to(p.dtype)                              # (B, V, N, S)
    p = torch.where(w[..., None] > 0, p, torch.zeros_like(p))
    t = torch.arange(p.shape[-2], dtype=p.dtype, device=p.device)              # (S,)
    sw = w.sum(dim=(1, 3)).clamp(min=1.0)                                      # (B, N)
    tm = (w * t).sum(dim=(1, 3)) / sw                                          # (B, N)
    pm = (w[..., None] * p).sum(dim=(1, 3)) / sw[..., None]                    # (B, N, 2)
    dt = (t - tm[:, None, :, None]) * w                                        # (B, V, N, S)
    num = (dt[..., None] * (p - pm[:, None, :, None, :])).sum(dim=(1, 3))      # (B, N, 2)
    den = (dt * (t - tm[:, None, :, None])).sum(dim=(1, 3))                    # (B, N)
    v = torch.where(den[..., None] > 1e-6, num / den.clamp(min=1e-6)[..., None],
                    torch.zeros_like(num))
    return torch.stack((cos * v[..., 0] + sin * v[..., 1],
                        -sin * v[..., 0] + cos * v[..., 1]), dim=-1)


def constant_velocity_future(velocity: torch.Tensor, future_steps: int) -> torch.Tensor:
    """velocity (B, N, 2) per step -> (B, N, F, 2) positions at steps 1..F (agent frame)."""
    steps = torch.arange(1, future_steps + 1, dtype=velocity.dtype, device=velocity.device)
    return velocity[..., None, :] * steps[:, None]
