"""Training-time augmentation of batches (never applied in evaluation or in the node).

``drop_map_attributes``: a real map may not label its lanes the way our exporter does (issue 22
item 2c: stage 8c, trained on the exporter's labels only, is 1.64x worse with the turn and
intersection labels left out and 1.24x with them recomputed from the geometry, model card). With
probability ``p`` per scene, every lane of the scene loses its ``is_intersection`` and
``turn_direction`` labels (0 = false / NONE, what a map without them gives), so the model also
learns to pick the exit from the lane geometry. Traffic control and the light states are kept
(the control flag changed nothing; lights are the V2X signal stream, not a map attribute).
"""
from __future__ import annotations

import torch

from .vocab import LANE_ATTRS
from .data.batch import Batch

#: Columns of ``lane_attr`` that :func:`drop_map_attributes` clears.
DROPPED_COLUMNS = tuple(i for i, (name, _) in enumerate(LANE_ATTRS)
                        if name in ('is_intersection', 'turn_direction'))


def drop_map_attributes(batch: Batch, p: float, generator: torch.Generator) -> int:
    """Clear the turn / intersection labels of all lanes of each scene with probability ``p``
    (in place on a copy of ``batch.lane_attr``); returns how many scenes were cleared.
    ``generator`` (CPU) makes the draws reproducible (e.g. seeded by epoch and step)."""
    if p <= 0.0:
        return 0
    b = batch.lane_attr.shape[0]
    drop = torch.rand(b, generator=generator) < p                                  # (B,)
    if not bool(drop.any()):
        return 0
    attr = batch.lane_attr.clone()                                                 # (B, L, 4)
    sel = drop.to(attr.device)
    for col in DROPPED_COLUMNS:
        attr[sel, :, col] = 0
    batch.lane_attr = attr
    return int(drop.sum())
