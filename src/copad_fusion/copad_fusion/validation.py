"""Sanitising of one input frame (a :class:`TrackBatch`) before fusion.

Every problem is counted by reason, either ``dropped`` (the track is removed) or ``repaired``
(a field is replaced by a safe value); the node publishes the counts in /diagnostics.

Checks on every source:
- ``nonfinite_position`` (x or y NaN/inf): dropped. ``nonfinite_z``: z set to 0 (repaired).
- ``bad_type`` / ``bad_sub_type`` / ``bad_tag``: codes out of range set to UNKNOWN / OTHERS.
- ``nonfinite_velocity``: velocity set to 0 and its variance to ``_UNKNOWN_VEL_VAR`` (repaired).
- ``nonfinite_heading``: heading from the velocity direction, else 0 (repaired); finite headings
  are wrapped to [-pi, pi) without counting.
- ``bad_size``: non-finite, <= 0 or beyond the class limits -> the class's default box (repaired).
- ``bad_covariance``: non-finite, negative variance or |cov_ij| > sqrt(var_i var_j) -> all zeros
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

from dataclasses import dataclass, field

import numpy as np

from copad_dataset.scene import OBJECT_TYPES, SUB_TYPES, HDMap

from .config import FusionConfig
from .tracks import TAG_AGENT, TrackBatch

_UNKNOWN_VEL_VAR = 1.0e4          # [m^2/s^2] "velocity unknown"
DROP_REASONS = ('nonfinite_position', 'duplicate_id', 'truncated', 'overspeed', 'outside_map',
                'teleport', 'overaccel')
REPAIR_REASONS = ('nonfinite_z', 'bad_type', 'bad_sub_type', 'bad_tag', 'nonfinite_velocity',
                  'nonfinite_heading', 'bad_size', 'bad_covariance')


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


def _class_tables(cfg: FusionConfig):
    """Per-TYPE_* code limit arrays (5,)."""
    lims = [cfg.plausibility.limits(t) for t in OBJECT_TYPES]
    get = lambda name: np.array([getattr(l, name) for l in lims])  # noqa: E731
    return {n: get(n) for n in ('max_speed', 'max_accel', 'max_length', 'max_width',
                                 'max_height', 'default_length', 'default_width',
                                 'default_height')}


def sanitize(batch: TrackBatch, *, source: str = 'vehicle', config: FusionConfig | None = None,
             stamp: float | None = None, previous: TrackBatch | None = None,
             previous_stamp: float | None = None, bounds: np.ndarray | None = None
             ) -> tuple[TrackBatch, ValidationReport]:
    """Clean one frame of ``source`` ('vehicle' or 'roadside'); see the module docstring.

    ``previous`` / ``previous_stamp``: the previous cleaned frame of the same source (teleport and
    acceleration checks); ``bounds``: :func:`map_bounds` output (grown by the margin already).
    Returns (cleaned copy, report); the input is not modified.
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
    b = TrackBatch(ids=batch.ids.astype(np.uint64, copy=True),
                   obj_type=batch.obj_type.astype(np.uint8, copy=True),
                   sub_type=batch.sub_type.astype(np.uint8, copy=True),
                   position=np.array(batch.position, dtype=np.float64).reshape(m, 3),
                   heading=np.array(batch.heading, dtype=np.float64).reshape(m),
                   velocity=np.array(batch.velocity, dtype=np.float64).reshape(m, 2),
                   size=np.array(batch.size, dtype=np.float64).reshape(m, 3),
                   covariance=np.array(batch.covariance, dtype=np.float64).reshape(m, 4, 4),
                   tag=batch.tag.astype(np.uint8, copy=True),
                   agent_index=batch.agent_index.astype(np.uint8, copy=True))
    keep = np.ones(m, bool)

    def drop(reason, mask):
        mask = mask & keep
        rep.dropped[reason] += int(mask.sum())
        keep[mask] = False

    # --- fields
    drop('nonfinite_position', ~np.isfinite(b.position[:, :2]).all(axis=1))
    bad = ~np.isfinite(b.position[:, 2])
    if bad.any():
        b.position[bad, 2] = 0.0
    rep.repaired['nonfinite_z'] = int((bad & keep).sum())
    bad = b.obj_type >= len(OBJECT_TYPES)
    b.obj_type[bad] = 0
    rep.repaired['bad_type'] = int((bad & keep).sum())
    bad = b.sub_type >= len(SUB_TYPES)
    b.sub_type[bad] = 0
    rep.repaired['bad_sub_type'] = int((bad & keep).sum())
    bad = b.tag > TAG_AGENT
    b.tag[bad] = 0
    b.agent_index[bad] = 0
    rep.repaired['bad_tag'] = int((bad & keep).sum())
    bad_v = ~np.isfinite(b.velocity).all(axis=1)
    if bad_v.any():
        b.velocity[bad_v] = 0.0
    bad = ~np.isfinite(b.heading)
    if bad.any():
        fast = np.hypot(b.velocity[:, 0], b.velocity[:, 1]) > 0.5
        b.heading[bad] = np.where(fast[bad], np.arctan2(b.velocity[bad, 1], b.velocity[bad, 0]), 0.0)
    rep.repaired['nonfinite_heading'] = int((bad & keep).sum())
    b.heading = (b.heading + np.pi) % (2 * np.pi) - np.pi
    tab = _class_tables(cfg)
    t = b.obj_type.astype(np.intp)
    lim = np.stack([tab['max_length'][t], tab['max_width'][t], tab['max_height'][t]], axis=1)
    bad = ~(np.isfinite(b.size) & (b.size > 0.0) & (b.size <= lim)).all(axis=1)
    if bad.any():
        b.size[bad] = np.stack([tab['default_length'][t[bad]], tab['default_width'][t[bad]],
                                tab['default_height'][t[bad]]], axis=1)
    rep.repaired['bad_size'] = int((bad & keep).sum())
    c = b.covariance
    d = np.diagonal(c, axis1=1, axis2=2)                                  # (M, 4)
    finite = np.isfinite(c).all(axis=(1, 2))
    cs = 0.5 * (c + np.swapaxes(c, 1, 2))
    with np.errstate(invalid='ignore'):
        bound = np.sqrt(np.abs(d[:, :, None] * d[:, None, :])) * (1 + 1e-9) + 1e-12
        good = finite & (d >= 0).all(axis=1) & (np.abs(cs) <= bound).all(axis=(1, 2)) \
            & (np.abs(c - np.swapaxes(c, 1, 2)) <= 1e-6 * (1 + np.abs(c))).all(axis=(1, 2))
    b.covariance = np.where(good[:, None, None], cs, 0.0)
    rep.repaired['bad_covariance'] = int((~good & keep).sum())
    if bad_v.any():                 # velocity unknown: keep position noise, huge velocity variance
        noise = cfg.noise.roadside if source == 'roadside' else cfg.noise.vehicle
        cv = b.covariance[bad_v]
        unknown = ~cv.any(axis=(1, 2))
        cv[unknown, 0, 0] = cv[unknown, 1, 1] = noise.position_std ** 2
        cv[:, 2:, :] = 0.0
        cv[:, :, 2:] = 0.0
        cv[:, 2, 2] = cv[:, 3, 3] = _UNKNOWN_VEL_VAR
        b.covariance[bad_v] = cv
    rep.repaired['nonfinite_velocity'] = int((bad_v & keep).sum())

    # --- plausibility of untrusted input
    check = cfg.plausibility.check_roadside if source == 'roadside' else \
        cfg.plausibility.check_vehicle
    if check:
        speed = np.hypot(b.velocity[:, 0], b.velocity[:, 1])
        drop('overspeed', speed > tab['max_speed'][t])
        if bounds is not None:
            x, y = b.position[:, 0], b.position[:, 1]
            drop('outside_map', (x < bounds[0]) | (y < bounds[1]) | (x > bounds[2]) | (y > bounds[3]))
        if previous is not None and len(previous) and stamp is not None and previous_stamp is not None:
            dt = float(stamp - previous_stamp)
            if 0.0 < dt <= cfg.plausibility.max_compare_dt:
                order = np.argsort(previous.ids, kind='stable')
                sid = previous.ids[order]
                pos = np.clip(np.searchsorted(sid, b.ids), 0, len(sid) - 1)
                found = sid[pos] == b.ids
                j = order[pos]
                jump = np.hypot(*(b.position[:, :2] - previous.position[j, :2]).T)
                drop('teleport', found & (jump > tab['max_speed'][t] * dt
                                          + cfg.plausibility.teleport_margin))
                dv = np.hypot(*(b.velocity - previous.velocity[j]).T)
                drop('overaccel', found & ~bad_v & (dv > tab['max_accel'][t] * dt
                                                    + cfg.plausibility.velocity_margin))

    # --- duplicates and the cap (on what is left, input order kept)
    idx = np.flatnonzero(keep)
    _, first = np.unique(b.ids[idx], return_index=True)
    dup = np.ones(len(idx), bool)
    dup[first] = False
    dmask = np.zeros(m, bool)
    dmask[idx[dup]] = True
    drop('duplicate_id', dmask)
    idx = np.flatnonzero(keep)
    cap = cfg.caps.max_tracks_per_frame
    if len(idx) > cap:
        rep.dropped['truncated'] += len(idx) - cap
        keep[idx[cap:]] = False
    out = b if keep.all() else b.take(keep)
    rep.n_out = len(out)
    return out, rep
