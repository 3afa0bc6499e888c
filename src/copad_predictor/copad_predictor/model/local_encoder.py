"""PTA-based scene encoder of one view: per-step heterogeneous graph attention + PTA + pooling.

Step-centric frames (what makes the per-step encodings cacheable). Every history step s of agent
i is encoded in the agent's own pose *at that step*: origin p_i,s, x axis theta_i,s (the causal
per-step heading of :func:`~copad_predictor.model.geometry.step_headings`). So the encoding of
step s depends only on what was observed up to s, never on the frame in which it is later used,
and a live predictor can encode each step once and cache it (``streaming.py``; the paper: "the
data from all past time steps are first cached"). Rotation/translation invariance is kept:
everything a step sees is expressed relative to a pose of the scene itself.

- node input of agent i at step s: R_i,s^T (p_s - p_{s-1}) and whether p_{s-1} is observed,
  + agent-type embedding;
- agent-agent edge i<-j at s (agents observed at s, within ``agent_radius``, nearest
  ``max_agent_neighbors``): R_i,s^T (p_j,s - p_i,s) and (cos, sin) of theta_j,s - theta_i,s;
- agent-lane edge i<-l at s (the ``max_lane_neighbors`` lane vectors nearest p_i,s within
  ``lane_radius``): R_i,s^T (mid_l - p_i,s), R_i,s^T vec_l and the lane's one-hot attributes
  with its traffic-light state *at step s*.

The per-step encodings d_s then go through PTA (``pta.py``, windows that only look back). The
relation of step s to the current frame enters only in the temporal pooling, through a
relative-pose encoding (as query-centric forecasters such as QCNet do): R_f^T (p_s - p_f),
(cos, sin)(theta_s - theta_f) and the age of the step, in the agent frame f (origin = last
observed position, x axis = ``frame_heading``), added to the pooling's keys and values.

Shapes: B scenes, N agents, T history steps (T may exceed ``history_steps``: the extra oldest
steps only serve as PTA / heading look-back, the pooling takes the last ``history_steps``),
L lane vectors, k neighbours, d = step_dim.
"""
from __future__ import annotations

import torch
from torch import nn

from ..config import CoPADConfig
from ..vocab import AGENT_TYPES
from .geometry import knn, step_headings, to_local
from .graph_attention import EdgeEmbedding, GraphAttention
from .layers import FeedForward, masked_softmax, mlp
from .map_encoder import LANE_EDGE_IN, LaneNodeEmbedding, lane_edge_attributes
from .pta import PastTimeAttention

#: Per-step agent input: displacement since the previous step (2, own frame at s), its validity.
STEP_INPUT_DIM = 3
#: Relative pose of a history step in the current agent frame: position (2), heading (2), age.
REL_POSE_DIM = 5
#: Metres / seconds -> network units of the relative-pose encoding.
REL_POSITION_SCALE = 0.1
REL_AGE_SCALE = 0.2


def relative_pose(pos: torch.Tensor, theta: torch.Tensor, frame_pos: torch.Tensor,
                  frame_cos: torch.Tensor, frame_sin: torch.Tensor, age_s: torch.Tensor):
    """Pose of each history step in the current agent frame.

    pos (A, T, 2), theta (A, T), frame_pos (A, 2), frame_cos/sin (A,), age_s (T,) or (A, T)
    seconds before the current frame -> (A, T, REL_POSE_DIM)."""
    c, s = frame_cos[:, None], frame_sin[:, None]
    rel = to_local(pos - frame_pos[:, None], c, s) * REL_POSITION_SCALE
    ct, st = torch.cos(theta), torch.sin(theta)
    dcos, dsin = ct * c + st * s, st * c - ct * s                               # theta_s - theta_f
    age = (age_s if age_s.dim() == 2 else age_s.expand(pos.shape[0], -1)) * REL_AGE_SCALE
    return torch.cat((rel, dcos[..., None], dsin[..., None], age[..., None].to(pos.dtype)), -1)


class TemporalPooling(nn.Module):
    """Masked multi-head attention pooling over the history steps with a learned query.

    Keys / values = the step's own term (``project``: frame-independent, cacheable) + a term of
    its relative pose to the current frame (``relative``). forward(kv (A,T,2,h,c), rel (A,T,
    REL_POSE_DIM), valid (A,T)) -> (A, d)."""

    def __init__(self, dim: int, num_heads: int, dropout: float, ffn_ratio: int):
        super().__init__()
        self.heads, self.head_dim = num_heads, dim // num_heads
        self.query = nn.Parameter(torch.zeros(dim))
        self.norm = nn.LayerNorm(dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.rel = mlp(REL_POSE_DIM, dim, 2 * dim)
        self.q = nn.Linear(dim, dim)
        self.out = nn.Linear(dim, dim)
        self.ffn = FeedForward(dim, ffn_ratio, dropout)

    def project(self, x: torch.Tensor) -> torch.Tensor:
        """(..., d) step encodings -> (..., 2, h, c), independent of the frame."""
        return self.kv(self.norm(x)).unflatten(-1, (2, self.heads, self.head_dim))

    def forward(self, kv: torch.Tensor, rel: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        a, t = valid.shape
        h, c = self.heads, self.head_dim
        kv = kv + self.rel(rel).view(a, t, 2, h, c)
        k, v = kv.unbind(2)                                                     # (A, T, h, c)
        q = self.q(self.query).view(h, c) * c ** -0.5
        score = torch.einsum('hc,athc->aht', q, k)                              # (A, h, T)
        attn = masked_softmax(score, valid[:, None, :])
        pooled = torch.einsum('aht,athc->ahc', attn, v).reshape(a, h * c)
        return self.ffn(self.out(pooled))


class LocalEncoder(nn.Module):
    """Encoder of one view.

    forward(pos (B,N,T,2), valid (B,N,T), heading (B,N,T) recorded, frame_pos (B,N,2), cos, sin
            (B,N), agent_type (B,N), agent_mask (B,N), lane_pos (B,L,2), lane_vec (B,L,2),
            lane_attr (B,L,4), lane_light (B,L,T), lane_mask (B,L))
      -> (B, N, hidden_dim), zero for agents unobserved in this view
      [, with ``return_cache``: the per-step intermediates the streaming encoder caches].
    """

    def __init__(self, cfg: CoPADConfig):
        super().__init__()
        d, e = cfg.step_dim, cfg.edge_dim
        self.cfg = cfg
        self.input = mlp(STEP_INPUT_DIM, d, d)
        self.type_emb = nn.Embedding(len(AGENT_TYPES), d)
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

    # ------------------------------------------------------------------------------ headings
    def headings(self, pos, valid, heading, last: int | None = None):
        """Causal per-step headings (B,N,T), or of the last ``last`` steps only (B,N,last)
        (see ``geometry.step_headings``)."""
        cfg = self.cfg
        theta = step_headings(pos, valid, heading, cfg.heading_lookback,
                              cfg.min_motion_for_heading, cfg.frame_heading, last)
        return theta * valid[..., valid.shape[-1] - theta.shape[-1]:]

    # ------------------------------------------------------------------------------ edges
    def agent_edges(self, pos_t, valid_t, cos_t, sin_t):
        """Per-step agent-agent neighbourhoods, groups = (scene, step).

        pos_t (B,T,N,2), valid_t, cos_t, sin_t (B,T,N) (each agent's own heading at that step)
        -> index (B*T, N, k) local to the group (None when all N agents are candidates), mask
        (B*T, N, k), edge attributes (B*T, N, k, 4).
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
        ci, si = cos_t[..., None], sin_t[..., None]                            # (B,T,N,1)
        cj = torch.gather(cos_t[:, :, None, :].expand(b, t, n, n), 3, idx)     # (B,T,N,k)
        sj = torch.gather(sin_t[:, :, None, :].expand(b, t, n, n), 3, idx)
        attr = torch.cat((to_local(rel, ci, si),
                          torch.stack((cj * ci + sj * si, sj * ci - cj * si), dim=-1)), -1)
        index = None if k == n else idx.reshape(b * t, n, k)
        return index, mask.reshape(b * t, n, k), attr.reshape(b * t, n, k, 4)

    def lane_edges(self, pos, valid, cos_s, sin_s, lane_pos, lane_vec, lane_attr, lane_light,
                   lane_mask):
        """Per-step agent-lane neighbourhoods: at step s, agent i's ``max_lane_neighbors``
        nearest lane vectors within ``lane_radius`` of p_i,s.

        pos (B,N,T,2), valid / cos_s / sin_s (B,N,T), lane_light (B,L,T) -> lane index
        (B,N,T,k) into the flattened (B*L) lanes, mask (B,N,T,k), attributes (B,N,T,k,E).
        """
        b, n, t, _ = pos.shape
        lanes = lane_pos.shape[1]
        dist = torch.cdist(pos.reshape(b, n * t, 2), lane_pos).view(b, n, t, lanes)
        cand = valid[..., None] & lane_mask[:, None, None, :] & (dist <= self.cfg.lane_radius)
        idx, mask = knn(dist, cand, self.cfg.max_lane_neighbors)               # (B,N,T,k)
        k = idx.shape[-1]
        flat = idx + (torch.arange(b, device=pos.device) * lanes).view(b, 1, 1, 1)
        mid = lane_pos.reshape(-1, 2)[flat]                                    # (B,N,T,k,2)
        vec = lane_vec.reshape(-1, 2)[flat]
        static = lane_attr[..., :-1].reshape(-1, lane_attr.shape[-1] - 1)[flat]  # (B,N,T,k,3)
        # light state of each neighbour lane at the edge's own step
        steps = torch.arange(t, device=pos.device).view(1, 1, t, 1).expand(b, n, t, k)
        light = lane_light.reshape(b * lanes, -1)[flat, steps + (lane_light.shape[-1] - t)]
        attr = torch.cat((static, light[..., None]), dim=-1)
        c, s = cos_s[..., None], sin_s[..., None]                              # (B,N,T,1)
        edge = lane_edge_attributes(mid - pos[:, :, :, None], vec, attr, c, s)
        return flat, mask, edge

    # ------------------------------------------------------------------------------ stages
    def encode_steps(self, pos, prev_pos, valid, prev_valid, theta, agent_type, lane_pos,
                     lane_vec, lane_attr, lane_light, lane_mask) -> torch.Tensor:
        """Per-step graph encodings d_s (B,N,T,d) of the given steps, each in its own pose.

        The same code encodes a whole history (training, full recompute) and the newest step of
        a live stream (T = 1, ``streaming.py``): a step only uses its own positions, its
        predecessor's, its heading and the lanes / lights of its time."""
        b, n, t, _ = pos.shape
        d = self.cfg.step_dim
        cos_s, sin_s = torch.cos(theta), torch.sin(theta)                       # (B,N,T)
        dvalid = valid & prev_valid
        disp = to_local(pos - prev_pos, cos_s, sin_s) * dvalid[..., None]
        x = self.input(torch.cat((disp, dvalid[..., None].to(pos.dtype)), dim=-1))
        x = x + self.type_emb(agent_type)[:, :, None]                           # (B,N,T,d)
        tr = lambda z: z.transpose(1, 2)                                         # noqa: E731
        aa_idx, aa_mask, aa_attr = self.agent_edges(tr(pos), tr(valid), tr(cos_s), tr(sin_s))
        lane_idx, al_mask, al_attr = self.lane_edges(pos, valid, cos_s, sin_s, lane_pos,
                                                     lane_vec, lane_attr, lane_light, lane_mask)
        aa_e = self.aa_edge(aa_attr)                                            # (BT, N, k, e)
        # Agent-lane attention only for the observed agent-steps (one query, k lanes each).
        rows = valid.reshape(-1).nonzero().squeeze(-1)                          # (G,)
        k = lane_idx.shape[-1]
        al_e = self.al_edge(al_attr.reshape(b * n * t, k, -1)[rows])[:, None]   # (G, 1, k, e)
        al_mask = al_mask.reshape(b * n * t, k)[rows][:, None]                  # (G, 1, k)
        lane_rows = lane_idx.reshape(b * n * t, k)[rows]                        # (G, k)
        lane_x = self.lane_nodes(lane_vec, lane_attr)                           # (B*L, d)
        for aa, al in zip(self.aa_layers, self.al_layers):
            x = tr(x).reshape(b * t, n, d)
            x = aa(x, x, aa_mask, aa_e, aa_idx)
            x = tr(x.view(b, t, n, d)).reshape(b * n * t, d)
            lane_kv = al.project_src(lane_x)[lane_rows]                         # (G, k, 2, h, c)
            upd = al(x[rows][:, None], None, al_mask, al_e, src_kv=lane_kv)[:, 0]
            x = x.index_copy(0, rows, upd).view(b, n, t, d)
        return x

    def pooled(self, kv, rel, valid):
        """Agent embeddings (A, hidden) from the pooled steps' cached terms."""
        return self.out(self.pool(kv, rel, valid))

    # ------------------------------------------------------------------------------ forward
    def forward(self, pos, valid, heading, frame_pos, cos, sin, agent_type, agent_mask,
                lane_pos, lane_vec, lane_attr, lane_light, lane_mask, return_cache: bool = False):
        b, n, t, _ = pos.shape
        d = self.cfg.step_dim
        valid = valid & agent_mask[:, :, None]
        theta = self.headings(pos, valid, heading)                              # (B,N,T)
        prev_pos = torch.cat((pos[:, :, :1], pos[:, :, :-1]), dim=2)
        prev_valid = torch.cat((torch.zeros_like(valid[:, :, :1]), valid[:, :, :-1]), dim=2)
        x = self.encode_steps(pos, prev_pos, valid, prev_valid, theta, agent_type, lane_pos,
                              lane_vec, lane_attr, lane_light, lane_mask)
        # ---- PTA over time, groups (B*N, T)
        x = x.reshape(b * n, t, d)
        v = valid.reshape(b * n, t)
        pta_kv = []
        for layer in self.pta_layers:
            x, kv = layer(x, v, return_kv=True)
            pta_kv.append(kv)
        # ---- pooling over the last history_steps steps, relative to the current frame
        tp = min(t, self.cfg.history_steps)
        step_s = 0.1
        age = torch.arange(tp - 1, -1, -1, device=pos.device, dtype=pos.dtype) * step_s
        kvx = self.pool.project(x[:, -tp:])                                     # (BN,Tp,2,h,c)
        rel = relative_pose(pos[:, :, -tp:].reshape(b * n, tp, 2), theta[:, :, -tp:].reshape(
            b * n, tp), frame_pos.reshape(b * n, 2), cos.reshape(-1), sin.reshape(-1), age)
        vp = v[:, -tp:]
        h = self.pooled(kvx, rel, vp).view(b, n, -1)                            # (B,N,hidden)
        h = h * vp.view(b, n, tp).any(dim=-1, keepdim=True).to(h.dtype)
        if not return_cache:
            return h
        return h, {'theta': theta, 'pta_kv': pta_kv, 'pool_kv': kvx, 'valid': valid}
