"""The model's input: one or several scenes, padded to common sizes, as torch tensors.

A *sample* is one scene as a dict of tensors without the batch dimension (what the preprocessing
caches); :func:`collate` pads samples into a :class:`Batch`. All positions are float32 metres in
the scene's AV-centred frame (world minus ``meta['origin']``, which stays float64 in ``meta``).

Shapes (B scenes, V views, N agents, T = history steps, F = future steps, L lane vectors):

================  ==================  ==========================================================
agent_pos         (B, V, N, T, 2)     history positions per view (0 where not observed)
agent_valid       (B, V, N, T) bool   observed at that step in that view
agent_heading     (B, V, N, T)        recorded heading [rad] per step and view (0 where not observed)
agent_type        (B, N) long         index into ``vocab.AGENT_TYPES``
agent_mask        (B, N) bool         a real agent (False = padding)
predict_mask      (B, N) bool         >= 2 observed history steps: predicted and scored
frame_pos         (B, N, 2)           origin of the agent's frame (last observed position)
frame_heading     (B, N)              x axis of the agent's frame [rad]
lane_pos          (B, L, 2)           lane vector midpoints
lane_vec          (B, L, 2)           lane vectors (end - start)
lane_attr         (B, L, 4) long      is_intersection, turn_direction, traffic control, light
lane_light        (B, L, T) long      traffic-light state of the lane at every history step
lane_mask         (B, L) bool         a real lane vector
target            (B, N, F, 2)        future positions (0 where unknown)
target_valid      (B, N, F) bool      future step known (no target at all: all False)
is_target_agent   (B, N) bool         the dataset's TARGET_AGENT
is_av             (B, N) bool         the AV
================  ==================  ==========================================================

``meta`` is a list (one dict per scene): scene_id, agent_ids, origin (float64 (2,)), fusion,
target_source, num_agents, num_lanes.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import torch

#: Tensor fields of a sample / batch and the dims that are padded (sample dims, without B).
TENSOR_FIELDS = {
    'agent_pos': ('V', 'N', None, None),
    'agent_valid': ('V', 'N', None),
    'agent_heading': ('V', 'N', None),
    'agent_type': ('N',),
    'agent_mask': ('N',),
    'predict_mask': ('N',),
    'frame_pos': ('N', None),
    'frame_heading': ('N',),
    'lane_pos': ('L', None),
    'lane_vec': ('L', None),
    'lane_attr': ('L', None),
    'lane_light': ('L', None),
    'lane_mask': ('L',),
    'target': ('N', None, None),
    'target_valid': ('N', None),
    'is_target_agent': ('N',),
    'is_av': ('N',),
}


@dataclass
class Batch:
    agent_pos: torch.Tensor
    agent_valid: torch.Tensor
    agent_heading: torch.Tensor
    agent_type: torch.Tensor
    agent_mask: torch.Tensor
    predict_mask: torch.Tensor
    frame_pos: torch.Tensor
    frame_heading: torch.Tensor
    lane_pos: torch.Tensor
    lane_vec: torch.Tensor
    lane_attr: torch.Tensor
    lane_light: torch.Tensor
    lane_mask: torch.Tensor
    target: torch.Tensor
    target_valid: torch.Tensor
    is_target_agent: torch.Tensor
    is_av: torch.Tensor
    meta: list = field(default_factory=list)

    @property
    def num_scenes(self) -> int:
        return int(self.agent_pos.shape[0])

    @property
    def num_views(self) -> int:
        return int(self.agent_pos.shape[1])

    def to(self, device) -> 'Batch':
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        for k in TENSOR_FIELDS:
            kw[k] = kw[k].to(device, non_blocking=True)
        return Batch(**kw)

    def tensors(self) -> dict[str, torch.Tensor]:
        return {k: getattr(self, k) for k in TENSOR_FIELDS}


def collate(samples: list[dict]) -> Batch:
    """Pad a list of samples (dicts of tensors + 'meta') into a Batch.

    At least one (masked) lane vector is kept so that empty maps need no special case.
    """
    if not samples:
        raise ValueError('collate needs at least one sample')
    sizes = {'V': max(s['agent_pos'].shape[0] for s in samples),
             'N': max(1, max(s['agent_pos'].shape[1] for s in samples)),
             'L': max(1, max(s['lane_pos'].shape[0] for s in samples))}
    out = {}
    for name, dims in TENSOR_FIELDS.items():
        first = samples[0][name]
        shape = [sizes[d] if d else first.shape[i] for i, d in enumerate(dims)]
        buf = first.new_zeros((len(samples), *shape))
        for b, s in enumerate(samples):
            t = s[name]
            buf[(b, *[slice(0, n) for n in t.shape])] = t
        out[name] = buf
    return Batch(**out, meta=[s.get('meta', {}) for s in samples])
