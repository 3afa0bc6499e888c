"""Kinematic prior of the decoder: each agent's constant-velocity future in its own frame.

The anchors (and, with 0 anchors, the whole trajectory) are predicted as offsets from this
prior, so an untrained decoder starts at a constant-velocity forecast and training learns the
corrections (turns, stops, speed changes) instead of the whole metres-scale displacement. This
is our choice where the paper is silent (``CoPADConfig.kinematic_prior``); it adds no parameters.

The estimator is :func:`copad_predictor.baseline.constant_velocity`'s: a least-squares line fit
of position over the last ``fit_steps`` *observed* history steps (a step counts when any view
observed it), computed in the scene frame and rotated into the agent frame, so the prior is
rotation/translation invariant like the rest of the network; the extrapolation starts at the
last observed position and counts the steps from there, so an agent last seen g steps before the
final history step is placed at future step k as k + g steps of motion (the decoder's locations
are relative to the last observed position, the future steps to the final history step). An
agent seen once, or never, has no velocity.
"""
from __future__ import annotations

import torch


def recent_fit_weights(agent_valid: torch.Tensor, fit_steps: int
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """agent_valid (B, V, N, T) -> weights (B, V, N, T) of the (view, step) observations that
    belong to the last ``fit_steps`` observed steps, and gap (B, N): steps between the last
    observed step and the final history step (0 if never observed)."""
    t = agent_valid.shape[-1]
    observed = agent_valid.any(dim=1)                                          # (B, N, T)
    at_or_after = observed.flip(-1).cumsum(-1).flip(-1)                        # observed >= t
    keep = observed & (at_or_after <= fit_steps)
    w = agent_valid & keep[:, None]
    steps = torch.arange(t, device=agent_valid.device)
    last = torch.where(observed, steps, -1).amax(dim=-1)                       # (B, N)
    gap = torch.where(last >= 0, t - 1 - last, 0)
    return w, gap


def agent_frame_velocity(agent_pos: torch.Tensor, agent_valid: torch.Tensor, cos: torch.Tensor,
                         sin: torch.Tensor, fit_steps: int
                         ) -> tuple[torch.Tensor, torch.Tensor]:
    """agent_pos (B, V, N, T, 2) scene frame, agent_valid (B, V, N, T), cos/sin (B, N) of the
    agent frame heading -> velocity (B, N, 2) [m per step] in the agent frame (0 if < 2 observed
    steps) and gap (B, N) (see :func:`recent_fit_weights`)."""
    wb, gap = recent_fit_weights(agent_valid, fit_steps)
    w = wb.to(agent_pos.dtype)                                                 # (B, V, N, T)
    p = torch.where(wb[..., None], agent_pos, torch.zeros_like(agent_pos))
    t = torch.arange(p.shape[-2], dtype=p.dtype, device=p.device)              # (T,)
    sw = w.sum(dim=(1, 3)).clamp(min=1.0)                                      # (B, N)
    tm = (w * t).sum(dim=(1, 3)) / sw                                          # (B, N)
    pm = (w[..., None] * p).sum(dim=(1, 3)) / sw[..., None]                    # (B, N, 2)
    dt = (t - tm[:, None, :, None]) * w                                        # (B, V, N, T)
    num = (dt[..., None] * (p - pm[:, None, :, None, :])).sum(dim=(1, 3))      # (B, N, 2)
    den = (dt * (t - tm[:, None, :, None])).sum(dim=(1, 3))                    # (B, N)
    v = torch.where(den[..., None] > 1e-6, num / den.clamp(min=1e-6)[..., None],
                    torch.zeros_like(num))
    return torch.stack((cos * v[..., 0] + sin * v[..., 1],
                        -sin * v[..., 0] + cos * v[..., 1]), dim=-1), gap


def constant_velocity_future(velocity: torch.Tensor, future_steps: int,
                             gap: torch.Tensor | None = None) -> torch.Tensor:
    """velocity (B, N, 2) per step, gap (B, N) steps since the last observation (None: 0) ->
    (B, N, F, 2) positions at future steps 1..F relative to the last observed position."""
    steps = torch.arange(1, future_steps + 1, dtype=velocity.dtype, device=velocity.device)
    if gap is not None:
        steps = steps + gap[..., None].to(velocity.dtype)                     # (B, N, F)
    return velocity[..., None, :] * steps[..., None]
