"""Sanitising of one input frame (a :class:`TrackBatch`) before fusion.

Every problem is counted by reason, either ``dropped`` (the track is removed) or ``repaired``
(a field is replaced by a safe value); the node publishes the counts in /diagnostics.

Checks on every source:
- ``nonfinite_position`` (x or y NaN/inf): dropped. ``position_out_of_range`` (finite but
  |x| or |y| > ``caps.max_abs_position``, e.g. 1e39): dropped. ``nonfinite_z`` (z not finite or
  beyond that bound): z set to 0 (repaired).
- ``bad_type`` / ``bad_sub_type`` / ``bad_tag``: codes out of range set to UNKNOWN / OTHERS.
- ``nonfinite_velocity``: velocity set to 0 and its variance to ``_UNKNOWN_VEL_VAR`` (repaired);
  ``velocity_out_of_range`` (a component beyond ``caps.max_abs_velocity``): the same repair on
  trusted input, dropped as ``overspeed`` on untrusted input.
- ``nonfinite_heading`` (or |heading| > 100 rad): heading from the velocity direction, else 0
  (repaired); other headings are wrapped to [-pi, pi) without counting.
- ``bad_size``: non-finite, <= 0 or beyond the class limits -> the class's default box (repaired).
- ``bad_covariance``: non-finite, asymmetric, negative variance, a variance beyond
  ``caps.max_variance``, |cov_ij| > sqrt(var_i var_j) or not positive semi-definite -> all zeros
  (= unknown, the configured noise is used; repaired). Symmetrised otherwise.
- ``duplicate_id``: the second and later tracks of an id in the frame are dropped.
- ``truncated``: tracks beyond ``caps.max_tracks_per_frame`` are dropped (input order kept).

Plausibility checks of UNTRUSTED input (roadside by default, ``plausibility.check_*``):
- ``overspeed``: speed above the class's max_speed: dropped.
- ``outside_map``: position outside the lane-map bounding box + ``plausibility.map_margin``.
- with the previous (cleaned) frame of the same source, dt in (0, max_compare_dt]:
  ``teleport``: displacement > max_speed * dt + teleport_margin; ``overaccel``:
  |v - v_prev| > max_accel * dt + velocity_margin. Both dropped.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from copad_dataset.scene import OBJECT_TYPES, SUB_TYPES, HDMap

from .config import FusionConfig
from .tracks import TAG_AGENT, TrackBatch

_UNKNOWN_VEL_VAR = 1.0e4          # [m^2/s^2] "velocity unknown"
_MAX_ABS_HEADING = 100.0          # [rad] beyond this a heading is treated as not finite
_FIELDS = tuple(f.name for f in fields(TrackBatch))
DROP_REASONS = ('nonfinite_position', 'position_out_of_range', 'duplicate_id', 'truncated', 'overspeed', 'outside_map',
                'teleport', 'overaccel')
REPAIR_REASONS = ('nonfinite_z', 'bad_type', 'bad_sub_type', 'bad_tag', 'nonfinite_velocity',
                  'velocity_out_of_range', 'nonfinite_heading', 'bad_size', 'bad_covariance')


@dataclass
class ValidationReport:
    """Counts of one frame's problems by reason."""

    source: str = ''
    n_in: int = 0
    n_out: int = 0
    dropped: dict = field(default_factory=lambda: {r: 0 for r in DROP_REASONS})
    repaired: dict = field(default_factory=lambda: {r: 0 for r in REPAIR_REASONS})

    @property
    def n_dropped(self) -> int:
        return sum(self.dropped.values())

    @property
    def n_repaired(self) -> int:
        return sum(self.repaired.values())

    @property
    def ok(self) -> bool:
        return self.n_dropped == 0 and self.n_repaired == 0

    def as_dict(self) -> dict:
        return {'source': self.source, 'n_in': self.n_in, 'n_out': self.n_out,
                'dropped': dict(self.dropped), 'repaired': dict(self.repaired)}

    def accumulate(self, other: 'ValidationReport') -> None:
        self.n_in += other.n_in
        self.n_out += other.n_out
        for k, v in other.dropped.items():
            self.dropped[k] = self.dropped.get(k, 0) + v
        for k, v in other.repaired.items():
            self.repaired[k] = self.repaired.get(k, 0) + v


def map_bounds(hd_map: HDMap | None, margin: float = 0.0) -> np.ndarray | None:
    """(xmin, ymin, xmax, ymax) [m] of all lane centerlines, grown by ``margin``; None without lanes."""
    if hd_map is None or not hd_map.lanes:
        return None
    pts = np.concatenate([np.asarray(l.centerline, dtype=np.float64).reshape(-1, 2)
                          for l in hd_map.lanes.values()])
    if pts.size == 0:
        return None
    return np.concatenate([pts.min(axis=0) - margin, pts.max(axis=0) + margin])


def class_tables(cfg: FusionConfig) -> dict:
    """Per-TYPE_* code limit arrays (5,) of the configuration (pass to :func:`sanitize` to reuse)."""
    lims = [cfg.plausibility.limits(t) for t in OBJECT_TYPES]
    tab = {n: np.array([getattr(l, n) for l in lims])
           for n in ('max_speed', 'max_accel', 'max_length', 'max_width', 'max_height')}
    tab['max_size'] = np.stack([tab['max_length'], tab['max_width'], tab['max_height']], axis=1)
    tab['default_size'] = np.array([[l.default_length, l.default_width, l.default_height]
                                    for l in lims])
    return tab


def sanitize(batch: TrackBatch, *, source: str = 'vehicle', config: FusionConfig | None = None,
             stamp: float | None = None, previous: TrackBatch | None = None,
             previous_stamp: float | None = None, bounds: np.ndarray | None = None,
             tables: dict | None = None) -> tuple[TrackBatch, ValidationReport]:
    """Clean one frame of ``source`` ('vehicle' or 'roadside'); see the module docstring.

    ``previous`` / ``previous_stamp``: the previous cleaned frame of the same source (teleport and
    acceleration checks); ``bounds``: :func:`map_bounds` output (grown by the margin already);
    ``tables``: :func:`class_tables` of ``config`` (computed when not given).
    Returns (cleaned batch, report). The input is never modified; a clean frame is returned as is
    (fields are copied only where something is repaired).
    """
    cfg = config or FusionConfig()
    rep = ValidationReport(source=source, n_in=len(batch))
    m = len(batch)
    if m == 0:
        return batch, rep
    lengths = {len(batch.obj_type), len(batch.sub_type), len(batch.position), len(batch.heading),
               len(batch.velocity), len(batch.size), len(batch.covariance), len(batch.tag),
               len(batch.agent_index)}
    if lengths != {m}:
        raise ValueError(f'inconsistent TrackBatch field lengths: {sorted(lengths)} vs {m} ids')
    tab = tables if tables is not None else class_tables(cfg)
    b = TrackBatch(**{f: getattr(batch, f) for f in _FIELDS})     # fields replaced on repair
    keep = np.ones(m, bool)

    def drop(reason, mask):
        if mask.any():
            mask = mask & keep
            rep.dropped[reason] += int(mask.sum())
            keep[mask] = False

    def count(reason, mask):
        rep.repaired[reason] += int((mask & keep).sum())

    # --- fields
    caps = cfg.caps
    check = cfg.plausibility.check_roadside if source == 'roadside' else \
        cfg.plausibility.check_vehicle
    pos = b.position
    with np.errstate(invalid='ignore'):
        fin = np.isfinite(pos)
        big = fin & (np.abs(pos) > caps.max_abs_position)
    if not fin.all() or big.any():
        drop('nonfinite_position', ~fin[:, :2].all(axis=1))
        drop('position_out_of_range', big[:, :2].any(axis=1))
        bad = ~fin[:, 2] | big[:, 2]
        if bad.any():
            b.position = pos = pos.copy()
            pos[bad, 2] = 0.0
            count('nonfinite_z', bad)
    if b.obj_type.max() >= len(OBJECT_TYPES):
        bad = b.obj_type >= len(OBJECT_TYPES)
        b.obj_type = np.where(bad, 0, b.obj_type).astype(np.uint8)
        count('bad_type', bad)
    if b.sub_type.max() >= len(SUB_TYPES):
        bad = b.sub_type >= len(SUB_TYPES)
        b.sub_type = np.where(bad, 0, b.sub_type).astype(np.uint8)
        count('bad_sub_type', bad)
    if b.tag.max() > TAG_AGENT:
        bad = b.tag > TAG_AGENT
        b.tag = np.where(bad, 0, b.tag).astype(np.uint8)
        b.agent_index = np.where(bad, 0, b.agent_index).astype(np.uint8)
        count('bad_tag', bad)
    bad_v = None
    with np.errstate(invalid='ignore'):
        fin = np.isfinite(b.velocity).all(axis=1)
        huge = fin & (np.abs(b.velocity) > caps.max_abs_velocity).any(axis=1)
    if check:                       # untrusted: an absurd speed is a reason to drop, not repair
        drop('overspeed', huge)
        huge = np.zeros(m, bool)
    if not fin.all() or huge.any():
        bad_v = ~fin | huge
        b.velocity = np.where(bad_v[:, None], 0.0, b.velocity)
    h = b.heading
    with np.errstate(invalid='ignore'):
        bad = ~(np.abs(h) <= _MAX_ABS_HEADING)                              # NaN, inf, 1e308
    if bad.any():
        v = b.velocity
        fast = np.hypot(v[:, 0], v[:, 1]) > 0.5
        h = np.where(bad, np.where(fast, np.arctan2(v[:, 1], v[:, 0]), 0.0), h)
        count('nonfinite_heading', bad)
    if (h < -np.pi).any() or (h >= np.pi).any():
        h = (h + np.pi) % (2 * np.pi) - np.pi
    b.heading = h
    t = b.obj_type.astype(np.intp)
    sz = b.size
    with np.errstate(invalid='ignore'):
        ok = (sz > 0.0) & (sz <= tab['max_size'][t])                       # False for NaN
    if not ok.all():
        bad = ~ok.all(axis=1)
        b.size = np.where(bad[:, None], tab['default_size'][t], sz)
        count('bad_size', bad)
    c = b.covariance
    if c.any():
        flat = c.reshape(m, 16)
        known = flat.any(axis=1)
        with np.errstate(invalid='ignore', over='ignore'):
            d = flat[:, ::5]                                                 # (M, 4) diagonal
            ct = np.swapaxes(c, 1, 2)
            sym = np.abs(c - ct) <= 1e-6 * (1.0 + np.abs(c))
            bound = np.sqrt(np.abs(d[:, :, None] * d[:, None, :])) * (1 + 1e-9) + 1e-12
            good = ((d >= 0).all(axis=1) & (d <= caps.max_variance).all(axis=1)
                    & (sym & (np.abs(c) <= bound)).all(axis=(1, 2)))
        good &= known
        if good.any():                   # positive semi-definite (the bounds above are not enough)
            g = np.flatnonzero(good)
            cs = 0.5 * c[g] + 0.5 * ct[g]
            ev = np.linalg.eigvalsh(cs)
            good[g] = ev[:, 0] >= -1e-9 * (1.0 + ev[:, -1])
        good |= ~known
        out_c = np.zeros_like(c)
        out_c[good] = 0.5 * c[good] + 0.5 * ct[good]                     # finite rows only
        b.covariance = out_c
        count('bad_covariance', ~good)
    if bad_v is not None:           # velocity unknown: keep position noise, huge velocity variance
        count('nonfinite_velocity', bad_v & ~fin)
        count('velocity_out_of_range', bad_v & fin)
        noise = cfg.noise.roadside if source == 'roadside' else cfg.noise.vehicle
        cv = b.covariance[bad_v].copy()
        unknown = ~cv.reshape(len(cv), 16).any(axis=1)
        cv[unknown, 0, 0] = cv[unknown, 1, 1] = noise.position_std ** 2
        cv[:, 2:, :] = 0.0
        cv[:, :, 2:] = 0.0
        cv[:, 2, 2] = cv[:, 3, 3] = _UNKNOWN_VEL_VAR
        b.covariance = b.covariance.copy()
        b.covariance[bad_v] = cv

    # --- plausibility of untrusted input
    if check:
        v = b.velocity
        drop('overspeed', np.hypot(v[:, 0], v[:, 1]) > tab['max_speed'][t])
        if bounds is not None:
            x, y = b.position[:, 0], b.position[:, 1]
            drop('outside_map', (x < bounds[0]) | (y < bounds[1]) | (x > bounds[2]) | (y > bounds[3]))
        if previous is not None and len(previous) and stamp is not None and previous_stamp is not None:
            dt = float(stamp - previous_stamp)
            if 0.0 < dt <= cfg.plausibility.max_compare_dt:
                order = np.argsort(previous.ids, kind='stable')
                sid = previous.ids[order]
                j = order[np.minimum(np.searchsorted(sid, b.ids), len(sid) - 1)]
                found = previous.ids[j] == b.ids
                dp = b.position[:, :2] - previous.position[j, :2]
                jump = np.hypot(dp[:, 0], dp[:, 1])
                drop('teleport', found & (jump > tab['max_speed'][t] * dt
                                          + cfg.plausibility.teleport_margin))
                dv = b.velocity - previous.velocity[j]
                dv = np.hypot(dv[:, 0], dv[:, 1])
                if bad_v is not None:
                    found &= ~bad_v
                drop('overaccel', found & (dv > tab['max_accel'][t] * dt
                                           + cfg.plausibility.velocity_margin))

    # --- duplicates and the cap (on what is left, input order kept)
    ids = b.ids
    srt = np.sort(ids)
    if (srt[1:] == srt[:-1]).any():
        idx = np.flatnonzero(keep)
        _, first = np.unique(ids[idx], return_index=True)
        dmask = np.zeros(m, bool)
        dmask[idx] = True
        dmask[idx[first]] = False
        drop('duplicate_id', dmask)
    n_keep = int(keep.sum())
    cap = cfg.caps.max_tracks_per_frame
    if n_keep > cap:
        rep.dropped['truncated'] += n_keep - cap
        keep[np.flatnonzero(keep)[cap:]] = False
        n_keep = cap
    out = b if n_keep == m else b.take(keep)
    rep.n_out = n_keep
    return out, rep
