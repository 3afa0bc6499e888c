"""Training loss, equation 7: L = L_cls + L_reg + alpha * L_anchor.

All terms are computed in each agent's frame relative to its last observed position (the
ground-truth future is rotated by R_i^T, as the model's outputs are).

- Best mode k*: smallest distance to the ground truth, ``best_mode_by``: 'path' = mean L2 over
  the valid future steps (HiVT), 'endpoint' = L2 at the last valid future step (LaneGCN), the
  criterion minFDE and the miss rate judge a forecast by.
- L_reg: Laplace negative log-likelihood of mode k*, summed over x/y and averaged over all valid
  (agent, future step) pairs: the 1/(N H) of equation 8.
- L_cls: cross entropy of the mode scores against either HiVT's soft target
  softmax(-distance_k) (``cls_target='soft'``, default; with 'path' that is HiVT's
  softmax(-L2sum_k / valid_steps)) or the one-hot best mode
  (``'hard'``). The soft target is detached.
- L_anchor: Huber loss (delta ``huber_delta``) between mode k*'s anchors and the ground truth at
  the anchor steps (where that step is valid), summed over x/y, averaged over valid anchors.

Agents that count: real agents with ``predict_mask`` and at least one valid future step. Each
term is a weighted mean over them: weight ``turn_loss_weight`` for an agent whose true future
turns (:func:`turning_agents`), 1 for the others (all 1 by default: the loss above exactly).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .config import CoPADConfig
from .data.batch import Batch
from .model.geometry import to_local


def local_targets(batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    """Ground truth in each agent's frame: (B, N, F, 2) and the valid mask (B, N, F)."""
    cos, sin = torch.cos(batch.frame_heading), torch.sin(batch.frame_heading)
    y = to_local(batch.target - batch.frame_pos[:, :, None], cos[:, :, None], sin[:, :, None])
    valid = batch.target_valid & (batch.agent_mask & batch.predict_mask)[:, :, None]
    return y, valid


def last_valid_step(valid: torch.Tensor) -> torch.Tensor:
    """valid (M, F) bool, each row with a valid step -> (M,) index of its last valid step."""
    return valid.shape[-1] - 1 - valid.flip(-1).to(torch.int8).argmax(dim=-1)


def best_mode(loc: torch.Tensor, y: torch.Tensor, valid: torch.Tensor, by: str = 'path'):
    """loc (M,K,F,2), y (M,F,2), valid (M,F) -> best index (M,), distance (M,K): the mean L2
    over the valid steps (``by='path'``) or the L2 at the last valid step (``'endpoint'``)."""
    l2 = (loc - y[:, None]).norm(dim=-1) * valid[:, None].to(loc.dtype)      # (M, K, F)
    if by == 'endpoint':
        last = last_valid_step(valid)                                          # (M,)
        dist = l2.gather(-1, last[:, None, None].expand(-1, l2.shape[1], 1)).squeeze(-1)
    else:
        dist = l2.sum(dim=-1) / valid.sum(dim=-1, keepdim=True).clamp(min=1).to(loc.dtype)
    return dist.argmin(dim=-1), dist


def turning_agents(y: torch.Tensor, valid: torch.Tensor, angle_deg: float,
                   min_path_m: float) -> torch.Tensor:
    """y (M,F,2) true future in each agent's frame (x = its heading), valid (M,F) -> (M,) bool:
    the endpoint (last valid step) lies more than ``angle_deg`` off the x axis and at least
    ``min_path_m`` from the origin (a left or right turn or a U-turn; a lane change or a curve
    of a few degrees is not)."""
    end = y[torch.arange(y.shape[0], device=y.device), last_valid_step(valid)]      # (M, 2)
    off = torch.atan2(end[:, 1], end[:, 0]).abs()
    return (off > torch.deg2rad(torch.tensor(float(angle_deg)))) & (end.norm(dim=-1) >= min_path_m)


def copad_loss(out: dict[str, torch.Tensor], batch: Batch, cfg: CoPADConfig) -> dict:
    """Returns dict(loss, reg, cls, anchor, endpoint) of scalars and ``num_agents`` (int)."""
    y, valid = local_targets(batch)
    has = valid.any(dim=-1)                                                    # (B, N)
    zero = out['loc'].sum() * 0.0                                              # keeps the graph
    if not bool(has.any()):
        return {'loss': zero, 'reg': zero.detach(), 'cls': zero.detach(),
                'anchor': zero.detach(), 'num_agents': 0}
    loc, scale = out['loc'][has], out['scale'][has]                           # (M, K, F, 2)
    logits = out['logits'][has]                                                # (M, K)
    y, valid = y[has], valid[has]                                              # (M, F, 2), (M, F)
    m = loc.shape[0]
    best, dist = best_mode(loc.detach(), y, valid, cfg.best_mode_by)
    ar = torch.arange(m, device=loc.device)
    loc_b, scale_b = loc[ar, best], scale[ar, best]                            # (M, F, 2)
    nll = (torch.log(2 * scale_b) + (y - loc_b).abs() / scale_b).sum(dim=-1)    # (M, F)
    w = torch.ones(m, dtype=nll.dtype, device=nll.device)                      # (M,)
    if cfg.turn_loss_weight != 1.0:
        turn = turning_agents(y, valid, cfg.turn_angle_deg, cfg.turn_min_path_m)
        w = torch.where(turn, torch.full_like(w, cfg.turn_loss_weight), w)
    vf = valid.to(nll.dtype) * w[:, None]
    reg = (nll * vf).sum() / vf.sum().clamp(min=1e-6)

    logp = F.log_softmax(logits, dim=-1)
    if cfg.cls_target == 'soft':
        target = F.softmax(-dist, dim=-1).detach()
        cls_i = -(target * logp).sum(dim=-1)                                   # (M,)
    else:
        cls_i = F.nll_loss(logp, best, reduction='none')
    cls = (cls_i * w).sum() / w.sum()

    anchor = zero
    if cfg.num_anchors:
        steps_idx = torch.tensor([s - 1 for s in cfg.anchor_steps], device=loc.device)
        anc = out['anchors'][has][ar, best]                                    # (M, A, 2)
        gt = y[:, steps_idx]                                                   # (M, A, 2)
        av = valid[:, steps_idx].to(anc.dtype) * w[:, None]                   # (M, A)
        hub = F.huber_loss(anc, gt, reduction='none', delta=cfg.huber_delta).sum(dim=-1)
        anchor = (hub * av).sum() / av.sum().clamp(min=1e-6)
    endpoint = zero
    if cfg.endpoint_loss_weight:
        # the winner's final trajectory (not its anchor) at each agent's last valid step
        last = last_valid_step(valid)                                          # (M,)
        end_pred, end_gt = loc_b[ar, last], y[ar, last]                        # (M, 2)
        endpoint = (F.huber_loss(end_pred, end_gt, reduction='none',
                                 delta=cfg.huber_delta).sum(dim=-1) * w).sum() / w.sum()
    loss = reg + cls + cfg.anchor_loss_weight * anchor + cfg.endpoint_loss_weight * endpoint
    return {'loss': loss, 'reg': reg.detach(), 'cls': cls.detach(),
            'anchor': anchor.detach(), 'endpoint': endpoint.detach(), 'num_agents': m}
