"""PTA-based scene encoder of one view: per-step heterogeneous graph attention + PTA + pooling.

For every history step t a graph is built over the agents observed at t (agent-agent edges within
``agent_radius``, nearest ``max_agent_neighbors``) and between those agents and the lane vectors
(within ``lane_radius``, nearest ``max_lane_neighbors``). Everything is expressed in the centre
agent's own frame (origin at its last observed position, x axis along its frame heading), so the
encoding is invariant to rotating / translating the whole scene:

- node input of agent i at step t: displacement p_t - p_{t-1} and position p_t - p_frame, both
  rotated by R_i^T (zeros where unobserved) + agent-type and step embeddings;
- agent-agent edge i<-j at t: R_i^T (p_j,t - p_i,t) and (cos, sin) of theta_j - theta_i;
- agent-lane edge i<-l at t: R_i^T (mid_l - p_i,t), R_i^T vec_l and the lane's one-hot attributes
  (intersection, turn direction, traffic control, traffic-light state).

The per-step encodings d_t then go through PTA (``pta.py``) and a masked attention pooling over the
observed steps, giving one embedding per agent.
"""
from __future__ import annotations

import torch
from torch import nn

from ..config import CoPADConfig
from ..vocab import AGENT_TYPES
from .geometry import knn, to_local
from .graph_attention import EdgeEmbedding, GraphAttention
from .layers import FeedForward, masked_softmax, mlp
from .map_encoder import LANE_EDGE_IN, LaneNodeEmbedding, lane_edge_attributes
from .pta import PastTimeAttention

#: Per-step agent input: displacement (2), position relative to the frame (2), displacement valid.
STEP_INPUT_DIM = 5


class TemporalPooling(nn.Module):
    """Masked multi-head attention pooling of (A, T, d) with a learned query -> (A, d)."""

    def __init__(self, dim: int, num_heads: int, dropout: float, ffn_ratio: int):
        super().__init__()
        self.heads, self.head_dim = num_heads, dim // num_heads
        self.query = nn.Parameter(torch.zeros(dim))
        self.norm = nn.LayerNorm(dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.q = nn.Linear(dim, dim)
        self.out = nn.Linear(dim, dim)
        self.ffn = FeedForward(dim, ffn_ratio, dropout)

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        a, t, d = x.shape
        h, c = self.heads, self.head_dim
        k, v = self.kv(self.norm(x)).view(a, t, 2, h, c).unbind(2)            # (A, T, h, c)
        q = self.q(self.query).view(h, c) * c ** -0.5
        score = torch.einsum('hc,athc->aht', q, k)                              # (A, h, T)
        attn = masked_softmax(score, valid[:, None, :])
        pooled = torch.einsum('aht,athc->ahc', attn, v).reshape(a, d)
        return self.ffn(self.out(pooled))


class LocalEncoder(nn.Module):
    """Encoder of one view.

    forward(pos (B,N,T,2), valid (B,N,T), frame_pos (B,N,2), cos, sin (B,N), agent_type (B,N),
            agent_mask (B,N), lane_pos (B,L,2), lane_vec (B,L,2), lane_attr (B,L,4),
            lane_mask (B,L)) -> (B, N, hidden_dim), zero for agents unobserved in this view.
    """

    def __init__(self, cfg: CoPADConfig):
        super().__init__()
        d, e = cfg.step_dim, cfg.edge_dim
        self.cfg = cfg
        self.input = mlp(STEP_INPUT_DIM, d, d)
        self.type_emb = nn.Embedding(len(AGENT_TYPES), d)
        self.step_emb = nn.Parameter(torch.zeros(cfg.history_steps, d))
        self.lane_nodes = LaneNodeEmbedding(d)
        self.aa_edge = EdgeEmbedding(4, e)
        self.al_edge = EdgeEmbedding(LANE_EDGE_IN, e)
        self.aa_layers = nn.ModuleList(GraphAttention(d, cfg.num_heads, e, cfg.dropout, cfg.ffn_ratio)
                                       for _ in range(cfg.num_graph_layers))
        self.al_layers = nn.ModuleList(GraphAttention(d, cfg.num_heads, e, cfg.dropout, cfg.ffn_ratio)
                                       for _ in range(cfg.num_graph_layers))
        self.pta_layers = nn.ModuleList(
            PastTimeAttention(d, cfg.num_heads, cfg.pta_kp, cfg.dropout, cfg.ffn_ratio,
                              enabled=cfg.pta) for _ in range(cfg.num_pta_layers))
        self.pool = TemporalPooling(d, cfg.num_heads, cfg.dropout, cfg.ffn_ratio)
        self.out = nn.Sequential(nn.Linear(d, cfg.hidden_dim), nn.LayerNorm(cfg.hidden_dim))

    # ------------------------------------------------------------------------------ inputs
    def step_inputs(self, pos, valid, frame_pos, cos, sin):
        """(B,N,T,STEP_INPUT_DIM) rotation/translation invariant per-step agent features."""
        c, s = cos[:, :, None], sin[:, :, None]                                # (B, N, 1)
        disp = torch.zeros_like(pos)
        disp[:, :, 1:] = pos[:, :, 1:] - pos[:, :, :-1]
        dvalid = torch.zeros_like(valid)
        dvalid[:, :, 1:] = valid[:, :, 1:] & valid[:, :, :-1]
        disp = to_local(disp, c, s) * dvalid[..., None]
        rel = to_local(pos - frame_pos[:, :, None], c, s) * valid[..., None]
        return torch.cat((disp, rel, dvalid[..., None].to(pos.dtype)), dim=-1)

    def agent_edges(self, pos_t, valid_t, cos, sin):
        """Per-step agent-agent neighbourhoods, groups = (scene, step).

        pos_t (B,T,N,2), valid_t (B,T,N) -> index (B*T, N, k) local to the group (None when all
        N agents are candidates), mask (B*T, N, k), edge attributes (B*T, N, k, 4).
        """
        b, t, n, _ = pos_t.shape
        diff = pos_t[:, :, None, :, :] - pos_t[:, :, :, None, :]               # (B,T,N_i,N_j,2)
        dist = diff.norm(dim=-1)                                               # (B,T,N,N)
        eye = torch.eye(n, dtype=torch.bool, device=pos_t.device)
        cand = valid_t[:, :, :, None] & valid_t[:, :, None, :] & ~eye \
            & (dist <= self.cfg.agent_radius)
        idx, mask = knn(dist, cand, self.cfg.max_agent_neighbors)              # (B,T,N,k)
        k = idx.shape[-1]
        rel = torch.gather(diff, 3, idx[..., None].expand(b, t, n, k, 2))      # (B,T,N,k,2)
        ci, si = cos[:, None, :, None], sin[:, None, :, None]                  # (B,1,N,1)
        cj = torch.gather(cos[:, None, None, :].expand(b, t, n, n), 3, idx)    # (B,T,N,k)
        sj = torch.gather(sin[:, None, None, :].expand(b, t, n, n), 3, idx)
        attr = torch.cat((to_local(rel, ci, si),
                          torch.stack((cj * ci + sj * si, sj * ci - cj * si), dim=-1)), -1)
        index = None if k == n else idx.reshape(b * t, n, k)
        return index, mask.reshape(b * t, n, k), attr.reshape(b * t, n, k, 4)

    def lane_edges(self, pos, valid, cos, sin, lane_pos, lane_vec, lane_attr, lane_mask):
        """Agent-lane neighbourhoods, groups = agents, queries = history steps.

        Each agent keeps the ``max_lane_neighbors`` lane vectors closest to its observed
        history (within ``lane_radius``); at step t an edge exists when the agent is observed and
        the lane lies within ``lane_radius`` of its position at t.
        pos (B,N,T,2), valid (B,N,T) -> lane index (B, N, k) into the scene's lanes, mask
        (B*N, T, k), edge attributes (B*N, T, k, LANE_EDGE_IN).
        """
        b, n, t, _ = pos.shape
        lanes = lane_pos.shape[1]
        r = self.cfg.lane_radius
        dist = torch.cdist(pos.reshape(b, n * t, 2), lane_pos).view(b, n, t, lanes)
        dist = dist.masked_fill(~(valid[..., None] & lane_mask[:, None, None, :]), float('inf'))
        near = dist.amin(dim=2)                                                # (B,N,L)
        idx, sel = knn(near, near <= r, self.cfg.max_lane_neighbors)           # (B,N,k)
        k = idx.shape[-1]
        step_dist = torch.gather(dist, 3, idx[:, :, None, :].expand(b, n, t, k))
        mask = sel[:, :, None, :] & (step_dist <= r)                           # (B,N,T,k)
        flat = idx + (torch.arange(b, device=pos.device) * lanes).view(b, 1, 1)
        lp = lane_pos.reshape(-1, 2)[flat]                                     # (B,N,k,2)
        vec = lane_vec.reshape(-1, 2)[flat]
        attr = lane_attr.reshape(-1, lane_attr.shape[-1])[flat]                # (B,N,k,4)
        c, s = cos[:, :, None, None], sin[:, :, None, None]                    # (B,N,1,1)
        rel = lp[:, :, None] - pos[:, :, :, None]                              # (B,N,T,k,2)
        edge = lane_edge_attributes(rel, vec[:, :, None].expand(b, n, t, k, 2),
                                    attr[:, :, None].expand(b, n, t, k, attr.shape[-1]), c, s)
        return flat, mask.reshape(b * n, t, k), edge.reshape(b * n, t, k, LANE_EDGE_IN)

    # ------------------------------------------------------------------------------ forward
    def forward(self, pos, valid, frame_pos, cos, sin, agent_type, agent_mask,
                lane_pos, lane_vec, lane_attr, lane_mask) -> torch.Tensor:
        b, n, t, _ = pos.shape
        d = self.cfg.step_dim
        valid = valid & agent_mask[:, :, None]
        x = self.input(self.step_inputs(pos, valid, frame_pos, cos, sin))       # (B,N,T,d)
        x = x + self.type_emb(agent_type)[:, :, None] + self.step_emb[:t]
        # ---- per-step graphs: agent-agent in groups (B*T, N), agent-lane in groups (B*N, T)
        pos_t, valid_t = pos.transpose(1, 2), valid.transpose(1, 2)             # (B,T,N,.)
        aa_idx, aa_mask, aa_attr = self.agent_edges(pos_t, valid_t, cos, sin)
        lane_idx, al_mask, al_attr = self.lane_edges(pos, valid, cos, sin, lane_pos, lane_vec,
                                                     lane_attr, lane_mask)
        aa_e = self.aa_edge(aa_attr)                                            # (BT, N, k, e)
        al_e = self.al_edge(al_attr)                                            # (BN, T, k, e)
        lane_x = self.lane_nodes(lane_vec, lane_attr)                           # (B*L, d)
        x = x.reshape(b * n, t, d)
        for aa, al in zip(self.aa_layers, self.al_layers):
            x = x.view(b, n, t, d).transpose(1, 2).reshape(b * t, n, d)
            x = aa(x, x, aa_mask, aa_e, aa_idx)
            x = x.view(b, t, n, d).transpose(1, 2).reshape(b * n, t, d)
            lane_kv = al.project_src(lane_x)[lane_idx].flatten(0, 1)            # (BN, k, 2, h, c)
            x = al(x, None, al_mask, al_e, src_kv=lane_kv)
        # ---- PTA over time, groups (B*N, T)
        v = valid.reshape(b * n, t)
        for layer in self.pta_layers:
            x = layer(x, v)
        h = self.out(self.pool(x, v)).view(b, n, -1)                            # (B,N,hidden)
        return h * valid.any(dim=-1, keepdim=True).to(h.dtype)
