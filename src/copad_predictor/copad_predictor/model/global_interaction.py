"""Agent-agent graph attention at the last observed step (scene-level interaction).

Edges i<-j between agents whose frame origins lie within ``global_radius`` (nearest
``max_global_neighbors``), with attributes R_i^T (o_j - o_i) and (cos, sin)(theta_j - theta_i)
(o = frame origin = last observed position).
"""
from __future__ import annotations

import torch
from torch import nn

from ..config import CoPADConfig
from .geometry import knn, to_local
from .graph_attention import EdgeEmbedding, GraphAttention


def pose_edges(frame_pos, cos, sin, agent_mask, radius: float, k: int):
    """Neighbourhoods among agents (groups = scenes): index (B, N, k) or None (all), mask
    (B, N, k), attributes (B, N, k, 4)."""
    b, n, _ = frame_pos.shape
    diff = frame_pos[:, None, :, :] - frame_pos[:, :, None, :]                 # (B,N_i,N_j,2)
    dist = diff.norm(dim=-1)
    eye = torch.eye(n, dtype=torch.bool, device=frame_pos.device)
    cand = agent_mask[:, :, None] & agent_mask[:, None, :] & ~eye & (dist <= radius)
    idx, mask = knn(dist, cand, k)                                              # (B,N,k)
    kk = idx.shape[-1]
    rel = torch.gather(diff, 2, idx[..., None].expand(b, n, kk, 2))
    ci, si = cos[:, :, None], sin[:, :, None]
    cj = torch.gather(cos[:, None, :].expand(b, n, n), 2, idx)
    sj = torch.gather(sin[:, None, :].expand(b, n, n), 2, idx)
    attr = torch.cat((to_local(rel, ci, si),
                      torch.stack((cj * ci + sj * si, sj * ci - cj * si), dim=-1)), -1)
    return (None if kk == n else idx), mask, attr


class GlobalInteraction(nn.Module):
    """forward(h (B,N,d), frame_pos (B,N,2), cos, sin (B,N), agent_mask (B,N)) -> (B,N,d)."""

    def __init__(self, cfg: CoPADConfig):
        super().__init__()
        self.cfg = cfg
        self.edge = EdgeEmbedding(4, cfg.edge_dim)
        self.layers = nn.ModuleList(
            GraphAttention(cfg.hidden_dim, cfg.num_heads, cfg.edge_dim, cfg.dropout, cfg.ffn_ratio)
            for _ in range(cfg.num_global_layers))

    def forward(self, h, frame_pos, cos, sin, agent_mask):
        if not len(self.layers):
            return h
        b, n, d = h.shape
        idx, mask, attr = pose_edges(frame_pos, cos, sin, agent_mask, self.cfg.global_radius,
                                     self.cfg.max_global_neighbors)
        e = self.edge(attr)
        x = h
        for layer in self.layers:
            x = layer(x, x, mask, e, idx)
        return x
