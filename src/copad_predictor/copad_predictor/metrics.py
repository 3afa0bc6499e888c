"""Displacement metrics at K modes (plain numpy): minADE, minFDE, miss rate.

Protocol (DAIR-V2X-Seq / Argoverse): for each evaluated agent the best of the K modes is the one
with the smallest *final* displacement; minADE and minFDE are that mode's average and final L2
errors; a miss is a final error > ``miss_threshold`` (2.0 m). ADE averages over the valid future
steps; agents whose final step is not valid are not evaluated.

Two agent sets are reported: the dataset's TARGET_AGENT (official) and all predicted agents with a
full future ("all agents").
"""
from __future__ import annotations

import numpy as np

MISS_THRESHOLD = 2.0


def per_agent_errors(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None):
    """pred (M,K,T,2), gt (M,T,2), valid (M,T) bool with valid[:, -1] True.

    Returns (ade (M,), fde (M,), best (M,) int): errors of the mode with the smallest final
    displacement.
    """
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    m, k, t, _ = pred.shape
    valid = np.ones((m, t), bool) if valid is None else np.asarray(valid, bool)
    if m and not valid[:, -1].all():
        raise ValueError('per_agent_errors needs the final future step valid for every agent')
    err = np.linalg.norm(pred - gt[:, None], axis=-1)                         # (M, K, T)
    best = np.argmin(err[:, :, -1], axis=1) if m else np.zeros(0, int)
    e = err[np.arange(m), best]                                               # (M, T)
    ade = (e * valid).sum(axis=1) / np.maximum(valid.sum(axis=1), 1)
    return ade, e[:, -1] if m else np.zeros(0), best


class MetricAccumulator:
    """Sums over batches/processes; ``sums`` is a flat vector that can be all-reduced."""

    def __init__(self, miss_threshold: float = MISS_THRESHOLD):
        self.miss_threshold = miss_threshold
        self.ade = self.fde = self.miss = 0.0
        self.count = 0

    def update(self, pred, gt, valid=None) -> None:
        ade, fde, _ = per_agent_errors(pred, gt, valid)
        self.ade += float(ade.sum())
        self.fde += float(fde.sum())
        self.miss += float((fde > self.miss_threshold).sum())
        self.count += int(len(ade))

    @property
    def sums(self) -> np.ndarray:
        return np.array([self.ade, self.fde, self.miss, self.count], np.float64)

    def load_sums(self, sums) -> None:
        self.ade, self.fde, self.miss, self.count = (float(sums[0]), float(sums[1]),
                                                     float(sums[2]), int(round(sums[3])))

    def result(self) -> dict:
        n = max(self.count, 1)
        nan = float('nan')
        return {'minADE': self.ade / n if self.count else nan,
                'minFDE': self.fde / n if self.count else nan,
                'MR': self.miss / n if self.count else nan, 'count': self.count}


def displacement_metrics(pred, gt, valid=None, miss_threshold: float = MISS_THRESHOLD) -> dict:
    """minADE / minFDE / MR (and count) of M agents."""
    acc = MetricAccumulator(miss_threshold)
    acc.update(pred, gt, valid)
    return acc.result()


def evaluation_masks(target_valid: np.ndarray, predict_mask: np.ndarray,
                     is_target_agent: np.ndarray) -> dict[str, np.ndarray]:
    """Agent selections of one scene: 'target' (TARGET_AGENT, predicted, final step valid) and
    'all' (predicted agents with every future step valid). Inputs (N, F), (N,), (N,)."""
    target_valid = np.asarray(target_valid, bool)
    pm = np.asarray(predict_mask, bool)
    return {'target': np.asarray(is_target_agent, bool) & pm & target_valid[:, -1],
            'all': pm & target_valid.all(axis=1)}
