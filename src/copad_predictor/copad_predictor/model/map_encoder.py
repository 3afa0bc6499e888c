"""Lane-vector nodes and agent-lane edge attributes.

A lane node is one centerline vector (start -> end, ~``lane_vector_length`` m). Its node features
are rotation invariant (length and categorical attributes); everything geometric is put on the
agent-lane edges, in the centre agent's frame, together with the lane's categorical attributes
including its traffic-light state (so the light acts on the edge, as the paper describes).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..vocab import LANE_ATTRS, LANE_ONEHOT_DIM
from .geometry import to_local
from .layers import mlp


#: One-hot width of the static lane attributes (all of ``LANE_ATTRS`` but the light).
STATIC_ONEHOT_DIM = sum(n for _, n in LANE_ATTRS[:-1])


def lane_onehot(attr: torch.Tensor) -> torch.Tensor:
    """(..., A) long lane attributes (the first A of ``LANE_ATTRS``) -> (..., sum n) one-hot."""
    parts = [F.one_hot(attr[..., i].clamp(0, n - 1), n)
             for i, (_, n) in enumerate(LANE_ATTRS[:attr.shape[-1]])]
    return torch.cat(parts, dim=-1).float()


class LaneNodeEmbedding(nn.Module):
    """(B, L) lanes -> (B*L, d) node features from [length, one-hot static attributes].

    The traffic-light state is not a node feature: it changes over time and acts on the
    agent-lane edges of each step instead (with the state at that step), so a lane node is the
    same at every step and every frame."""

    def __init__(self, dim: int):
        super().__init__()
        self.net = mlp(1 + STATIC_ONEHOT_DIM, dim, dim)

    def forward(self, lane_vec: torch.Tensor, lane_attr: torch.Tensor) -> torch.Tensor:
        length = lane_vec.norm(dim=-1, keepdim=True)                       # (B, L, 1)
        feat = torch.cat((length, lane_onehot(lane_attr[..., :-1])), dim=-1)  # (B, L, 1 + 8)
        return self.net(feat).flatten(0, 1)                                 # (B*L, d)


#: Input width of the agent-lane edge attributes: rel. position (2), lane vector (2), one-hot.
LANE_EDGE_IN = 4 + LANE_ONEHOT_DIM


def lane_edge_attributes(rel: torch.Tensor, vec: torch.Tensor, attr: torch.Tensor,
                         cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Agent-lane edge attributes in the centre agent's frame.

    rel: (..., 2) lane midpoint minus agent position (scene frame); vec: (..., 2) lane vector;
    attr: (..., 4) long (static attributes + the light state at the edge's step); cos/sin: the
    centre agent's frame at that step, broadcastable to (...).
    Returns (..., LANE_EDGE_IN).
    """
    return torch.cat((to_local(rel, cos, sin), to_local(vec, cos, sin), lane_onehot(attr)), -1)
