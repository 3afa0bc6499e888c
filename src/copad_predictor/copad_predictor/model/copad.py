"""CoPAD: PTA-based encoder -> (view fusion) -> scene interaction -> modes -> mode attention ->
anchor-oriented decoder. Joint over all agents: one forward pass per batch of scenes.

forward(batch) -> dict with, for B scenes, N agents, K modes, F future steps, A anchors:
    loc      (B, N, K, F, 2)  Laplace locations, agent frame, relative to last observed position
    scale    (B, N, K, F, 2)  Laplace scales (ELU + 1 + 1e-3)
    logits   (B, N, K)        mode scores (softmax over K gives the probabilities)
    anchors  (B, N, K, A, 2)  predicted anchors (agent frame)
"""
from __future__ import annotations

import torch
from torch import nn

from ..config import CoPADConfig
from ..data.batch import Batch
from .decoder import AnchorOrientedDecoder
from .global_interaction import GlobalInteraction
from .kinematic_prior import agent_frame_velocity, constant_velocity_future
from .layers import init_weights
from .local_encoder import LocalEncoder
from .mode_attention import ModeAttention, ModeExpansion
from .view_fusion import ViewFusion


class CoPAD(nn.Module):
    def __init__(self, cfg: CoPADConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        intermediate = cfg.fusion in ('ia', 'ic')
        n_enc = 2 if intermediate and not cfg.ic_shared_encoder else 1
        self.encoders = nn.ModuleList(LocalEncoder(cfg) for _ in range(n_enc))
        self.view_fusion = ViewFusion(cfg.fusion, cfg.hidden_dim) if intermediate else None
        self.global_interaction = GlobalInteraction(cfg)
        self.mode_expansion = ModeExpansion(cfg)
        self.mode_attention = ModeAttention(cfg) if cfg.mode_attention else None
        self.decoder = AnchorOrientedDecoder(cfg)
        self.apply(init_weights)

    def encode(self, batch: Batch, active: torch.Tensor | None = None) -> torch.Tensor:
        """Per-agent scene embeddings (B, N, hidden)."""
        cfg = self.cfg
        if batch.num_views != cfg.num_views:
            raise ValueError(f'fusion={cfg.fusion!r} expects {cfg.num_views} view(s) per agent, '
                             f'the batch has {batch.num_views}')
        cos, sin = torch.cos(batch.frame_heading), torch.sin(batch.frame_heading)
        hs = []
        for v in range(batch.num_views):
            enc = self.encoders[min(v, len(self.encoders) - 1)]
            hs.append(enc(batch.agent_pos[:, v], batch.agent_valid[:, v],
                          batch.agent_heading[:, v], batch.frame_pos, cos, sin,
                          batch.agent_type, batch.agent_mask, batch.lane_pos, batch.lane_vec,
                          batch.lane_attr, batch.lane_light, batch.lane_mask))
        h = hs[0] if self.view_fusion is None else self.view_fusion(torch.stack(hs, dim=1))
        mask = batch.agent_mask if active is None else active
        return self.global_interaction(h, batch.frame_pos, cos, sin, mask)

    def decode(self, h: torch.Tensor, agent_pos: torch.Tensor, agent_valid: torch.Tensor,
               frame_heading: torch.Tensor) -> dict[str, torch.Tensor]:
        """Scene embeddings (B, N, d) -> modes -> mode attention -> anchor-oriented decoder.
        agent_pos / agent_valid (B, V, N, T, .) feed the kinematic prior only."""
        m = self.mode_expansion(h)                                              # (B, N, K, d)
        if self.mode_attention is not None:
            m = self.mode_attention(m)
        base = None
        if self.cfg.kinematic_prior:
            cos, sin = torch.cos(frame_heading), torch.sin(frame_heading)
            # The window of the agent frame: the last history_steps (a longer kept history
            # only feeds the encoder's neighbours).
            t = self.cfg.history_steps
            vel, gap = agent_frame_velocity(agent_pos[..., -t:, :], agent_valid[..., -t:], cos,
                                            sin, self.cfg.prior_fit_steps)      # (B, N, 2)
            base = constant_velocity_future(vel, self.cfg.future_steps, gap)    # (B, N, F, 2)
        return self.decoder(m, base)

    def forward(self, batch: Batch, active: torch.Tensor | None = None
                ) -> dict[str, torch.Tensor]:
        """``active`` (B, N) bool: the agents that take part in the scene interaction (default
        ``agent_mask``); the others only act as per-step neighbours in the history (the live
        node's agents that are not in the newest frame)."""
        h = self.encode(batch, active)                                          # (B, N, d)
        return self.decode(h, batch.agent_pos, batch.agent_valid, batch.frame_heading)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def parameter_breakdown(model: nn.Module) -> dict[str, int]:
    """Trainable parameters per top-level submodule."""
    return {name: count_parameters(child) for name, child in model.named_children()}
