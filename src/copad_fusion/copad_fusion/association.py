"""Gated vehicle-side <-> roadside track association (global nearest neighbour).

Cost of pairing vehicle track i with roadside track j at a common time::

    d_ij = ||p_i - p_j||                                   (metric 'euclidean', metres)
    d_ij = sqrt(dp^T (P_i + P_j)^-1 dp)                    (metric 'mahalanobis', summed 2x2
                                                            position covariances)
    c_ij = d_ij + w_h * |theta_i - theta_j| mod pi         (the roadside pi ambiguity, in [0, pi/2])

A pair is feasible when the classes are compatible (equal type, or either is UNKNOWN), d_ij is
inside the distance gate (and, for 'mahalanobis', also inside the Euclidean gate, which caps the
search radius when covariances are large), and the heading difference is inside its gate.
Headings of pedestrians are not compared (their box orientation carries no information).
Infeasible cells get a large finite cost, the assignment is solved with
``scipy.optimize.linear_sum_assignment`` (Jonker-Volgenant / Crouse 2016), and assigned pairs
that are infeasible are dropped (Blackman & Popoli 1999, ch. 6: gating + GNN).

Everything is vectorised over the (N, M) pairs; rows and columns without any feasible cell are
removed before the assignment, which then works on the (usually much smaller) rest.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from copad_dataset.scene import OBJECT_TYPES

from .angles import heading_diff_mod_pi
from .config import FusionConfig

_UNKNOWN = 0
_PEDESTRIAN = OBJECT_TYPES.index('PEDESTRIAN')


def type_codes(types) -> np.ndarray:
    """OBJECT_TYPES strings or integer codes -> int codes."""
    types = np.asarray(types)
    if types.dtype.kind in 'iu':
        return types.astype(np.int64)
    uniq, inv = np.unique(types, return_inverse=True)
    table = np.array([OBJECT_TYPES.index(u) if u in OBJECT_TYPES else _UNKNOWN for u in uniq.tolist()],
                     dtype=np.int64)
    return table[inv].reshape(types.shape)


def class_compatible(type_a, type_b) -> np.ndarray:
    """(N,) x (M,) types -> (N, M) bool: equal types, or either one UNKNOWN."""
    a = type_codes(type_a)[:, None]
    b = type_codes(type_b)[None, :]
    return (a == b) | (a == _UNKNOWN) | (b == _UNKNOWN)


def distance_matrix(pos_a, pos_b, cov_a=None, cov_b=None):
    """Euclidean distances (N, M) [m] and, with covariances, Mahalanobis distances (N, M).

    pos_a (N, 2), pos_b (M, 2); cov_a (N, 2, 2), cov_b (M, 2, 2) position covariances [m^2].
    The 2x2 inverse of S = P_a + P_b is written out (no per-pair linalg call).
    """
    pos_a = np.asarray(pos_a, dtype=np.float64)[:, :2]
    pos_b = np.asarray(pos_b, dtype=np.float64)[:, :2]
    dx = pos_a[:, None, 0] - pos_b[None, :, 0]                   # (N, M)
    dy = pos_a[:, None, 1] - pos_b[None, :, 1]
    eucl = np.sqrt(dx * dx + dy * dy)
    if cov_a is None or cov_b is None:
        return eucl, None
    sxx = cov_a[:, None, 0, 0] + cov_b[None, :, 0, 0]
    syy = cov_a[:, None, 1, 1] + cov_b[None, :, 1, 1]
    sxy = 0.5 * (cov_a[:, None, 0, 1] + cov_a[:, None, 1, 0]
                 + cov_b[None, :, 0, 1] + cov_b[None, :, 1, 0])
    det = sxx * syy - sxy * sxy
    det = np.where(det > 1e-12, det, 1e-12)
    d2 = (syy * dx * dx - 2.0 * sxy * dx * dy + sxx * dy * dy) / det
    return eucl, np.sqrt(np.maximum(d2, 0.0))


def gated_cost(eucl, compatible, *, dh=None, use_heading=None, mahal=None,
               config: FusionConfig | None = None, gate_scale: float = 1.0):
    """Cost and feasibility from precomputed pair quantities (any common shape S).

    eucl: Euclidean distance [m]; compatible: class compatibility (bool); dh: heading difference
    mod pi [rad] (None = no heading term); use_heading: where dh is meaningful (bool, None = all);
    mahal: Mahalanobis distance (used as the distance when given). Returns (cost, feasible), with
    infeasible cells set to ``cost.infeasible``.
    """
    cfg = config or FusionConfig()
    feasible = compatible & (eucl <= cfg.gate.max_distance * gate_scale)
    dist = eucl
    if mahal is not None:
        feasible = feasible & (mahal <= cfg.gate.max_mahalanobis * gate_scale)
        dist = mahal
    cost = dist
    if dh is not None:
        if use_heading is not None:
            dh = np.where(use_heading, dh, 0.0)
        feasible = feasible & (dh <= cfg.gate.max_heading_diff + 1e-12)
        if cfg.cost.heading_weight:
            cost = cost + cfg.cost.heading_weight * dh
    return np.where(feasible, cost, cfg.cost.infeasible), feasible


def heading_usable(type_a, type_b, speed_a=None, speed_b=None, min_speed: float = 0.0):
    """(N, M) bool: compare headings of this pair (no pedestrian; both fast enough, if speeds)."""
    use = (type_codes(type_a)[:, None] != _PEDESTRIAN) & (type_codes(type_b)[None, :] != _PEDESTRIAN)
    if speed_a is not None and speed_b is not None and min_speed > 0:
        use = use & (np.asarray(speed_a)[:, None] >= min_speed) \
            & (np.asarray(speed_b)[None, :] >= min_speed)
    return use


def cost_matrix(pos_a, pos_b, type_a, type_b, *, heading_a=None, heading_b=None, speed_a=None,
                speed_b=None, cov_a=None, cov_b=None, config: FusionConfig | None = None,
                gate_scale: float = 1.0):
    """Gated association cost between N tracks (a) and M tracks (b).

    pos_* (., 2|3) [m]; type_* (.,) codes or strings; heading_* (.,) [rad]; speed_* (.,) [m/s]
    (headings are compared only where both speeds >= gate.heading_min_speed, when given);
    cov_* (., 2, 2) [m^2], used with cost.metric == 'mahalanobis'. ``gate_scale`` multiplies the
    distance gates (hysteresis). Returns ``cost`` (N, M) with infeasible cells set to
    ``cost.infeasible``, and ``feasible`` (N, M) bool.
    """
    cfg = config or FusionConfig()
    n, m = len(pos_a), len(pos_b)
    if n == 0 or m == 0:
        return np.zeros((n, m)), np.zeros((n, m), dtype=bool)
    use_m = cfg.cost.metric == 'mahalanobis' and cov_a is not None and cov_b is not None
    eucl, md = distance_matrix(pos_a, pos_b, cov_a, cov_b) if use_m else \
        distance_matrix(pos_a, pos_b)
    dh = use = None
    if heading_a is not None and heading_b is not None:
        dh = heading_diff_mod_pi(np.asarray(heading_a)[:, None], np.asarray(heading_b)[None, :])
        use = heading_usable(type_a, type_b, speed_a, speed_b, cfg.gate.heading_min_speed)
    return gated_cost(eucl, class_compatible(type_a, type_b), dh=dh, use_heading=use, mahal=md,
                      config=cfg, gate_scale=gate_scale)


@dataclass
class Association:
    """Result of :func:`solve`: K matched pairs and the unmatched indices of each side."""

    matches: np.ndarray       # (K, 2) int64: (index in a, index in b)
    unmatched_a: np.ndarray   # (N - K,) int64, ascending
    unmatched_b: np.ndarray   # (M - K,) int64, ascending


def solve(cost, feasible) -> Association:
    """Minimum-cost assignment of the feasible cells (linear_sum_assignment), gated pairs dropped.

    Rows / columns with no feasible cell cannot be matched and are removed before the solve.
    """
    cost = np.asarray(cost, dtype=np.float64)
    feasible = np.asarray(feasible, dtype=bool)
    n, m = cost.shape
    rows = np.flatnonzero(feasible.any(axis=1))
    cols = np.flatnonzero(feasible.any(axis=0))
    if rows.size and cols.size:
        sub_f = feasible[np.ix_(rows, cols)]
        r, c = linear_sum_assignment(cost[np.ix_(rows, cols)])
        keep = sub_f[r, c]
        matches = np.stack([rows[r[keep]], cols[c[keep]]], axis=1).astype(np.int64)
    else:
        matches = np.zeros((0, 2), np.int64)
    ua = np.ones(n, bool)
    ua[matches[:, 0]] = False
    ub = np.ones(m, bool)
    ub[matches[:, 1]] = False
    return Association(matches, np.flatnonzero(ua), np.flatnonzero(ub))


def associate(pos_a, pos_b, type_a, type_b, **kwargs) -> Association:
    """:func:`cost_matrix` then :func:`solve` (same keyword arguments as ``cost_matrix``)."""
    cost, feasible = cost_matrix(pos_a, pos_b, type_a, type_b, **kwargs)
    return solve(cost, feasible)
