"""Scoring a recorded prediction stream against the ground truth of a bag (ROS-free).

Used by ``make demo``, ``copad_testing`` metric helpers and the latency/quality benchmarks.

Inputs are the numpy forms of three recorded topics: the predictions (fused ids), the fused
tracks they were made from (whose provenance ``vehicle_track_id`` / ``roadside_track_id`` says
which source tracks fed each fused id at that stamp), and ``/v2x/ground_truth/tracks`` (the
synthesizer's noise-free agents; each row carries the id the agent had in each view at that
stamp). A predicted fused id is resolved to a ground-truth agent through its vehicle-side id,
else its roadside id; its future is that agent's true positions over the next 5 s.

Note the target: the synthesizer's *noise-free truth*, not the vehicle-side future the official
benchmark uses (the bag carries both; the truth is the fairer reference for a live stream).
Evaluation stamps: ``'official'`` = the last history step (index 49) of every 10 s scene (scene
boundaries are jumps in the ground-truth stamps), or ``'all'`` = every stamp with a full future.
"""
from __future__ import annotations

import numpy as np

from copad_msgs_py.arrays import NO_TRACK, PredictionArrays, TrackArrays
from copad_msgs_py.codes import TAG_TARGET_AGENT
from copad_predictor.metrics import displacement_metrics

STEP_NS = 100_000_000
FUTURE = 50
HISTORY = 50


def _rows(frames: list[TrackArrays]) -> dict[str, np.ndarray]:
    if not frames:
        return {k: np.zeros(0) for k in ('stamp', 'id', 'pos', 'tag', 'veh', 'road')}
    return {'stamp': np.concatenate([np.full(len(f), f.stamp_ns, np.int64) for f in frames]),
            'id': np.concatenate([f.id for f in frames]),
            'pos': np.concatenate([f.position[:, :2] for f in frames]),
            'tag': np.concatenate([f.tag for f in frames]),
            'veh': np.concatenate([f.vehicle_track_id for f in frames]),
            'road': np.concatenate([f.roadside_track_id for f in frames])}


def scene_segments(stamps_ns: np.ndarray) -> list[np.ndarray]:
    """Sorted unique stamps split where they jump (> 1.5 steps forward, or backwards)."""
    s = np.unique(np.asarray(stamps_ns, np.int64))
    if s.size == 0:
        return []
    cut = np.flatnonzero(np.diff(s) > 1.5 * STEP_NS) + 1
    return np.split(s, cut)


class GroundTruth:
    """Index over recorded ground-truth frames: future lookup and view-id resolution."""

    def __init__(self, gt_frames: list[TrackArrays]):
        r = _rows(gt_frames)
        self.segments = scene_segments(r['stamp'])
        self._scene_of = {int(t): k for k, seg in enumerate(self.segments) for t in seg.tolist()}
        self._pos = {(int(t), int(i)): p for t, i, p in zip(r['stamp'].tolist(), r['id'].tolist(),
                                                             r['pos'])}
        self._tag = {(int(t), int(i)): int(g) for t, i, g in zip(r['stamp'].tolist(),
                                                                 r['id'].tolist(), r['tag'].tolist())}
        self._by_veh, self._by_road = {}, {}
        for t, i, v, d in zip(r['stamp'].tolist(), r['id'].tolist(), r['veh'].tolist(),
                              r['road'].tolist()):
            if v != int(NO_TRACK):
                self._by_veh[(t, v)] = i
            if d != int(NO_TRACK):
                self._by_road[(t, d)] = i

    def official_stamps(self) -> list[int]:
        """The last history step of every complete (100-step) scene."""
        return [int(seg[HISTORY - 1]) for seg in self.segments if len(seg) >= HISTORY + FUTURE]

    def resolve(self, stamp: int, vehicle_id: int, roadside_id: int) -> int | None:
        if vehicle_id != int(NO_TRACK) and (stamp, vehicle_id) in self._by_veh:
            return self._by_veh[(stamp, vehicle_id)]
        if roadside_id != int(NO_TRACK) and (stamp, roadside_id) in self._by_road:
            return self._by_road[(stamp, roadside_id)]
        return None

    def future(self, stamp: int, agent: int) -> tuple[np.ndarray, np.ndarray]:
        """(positions (F, 2), valid (F,)) of ``agent`` after ``stamp``, within its scene."""
        scene = self._scene_of.get(stamp)
        pos = np.zeros((FUTURE, 2))
        valid = np.zeros(FUTURE, bool)
        for k in range(FUTURE):
            t = stamp + (k + 1) * STEP_NS
            p = self._pos.get((t, agent))
            if p is not None and self._scene_of.get(t) == scene:
                pos[k], valid[k] = p, True
        return pos, valid

    def is_target(self, stamp: int, agent: int) -> bool:
        return self._tag.get((stamp, agent)) == TAG_TARGET_AGENT


def evaluate(predictions: list[PredictionArrays], fused_frames: list[TrackArrays],
             gt_frames: list[TrackArrays], *, stamps: str = 'official') -> dict:
    """minADE / minFDE / MR of a recorded stream: {'target': ..., 'all': ..., 'frames': n}."""
    gt = GroundTruth(gt_frames)
    fused = {f.stamp_ns: f for f in fused_frames}
    wanted = set(gt.official_stamps()) if stamps == 'official' else None
    sel = {'target': ([], [], []), 'all': ([], [], [])}
    frames = 0
    for p in predictions:
        if (wanted is not None and p.stamp_ns not in wanted) or p.stamp_ns not in fused:
            continue
        f = fused[p.stamp_ns]
        prov = {int(i): (int(v), int(r)) for i, v, r in zip(f.id.tolist(),
                                                             f.vehicle_track_id.tolist(),
                                                             f.roadside_track_id.tolist())}
        frames += 1
        for n, fid in enumerate(p.track_id.tolist()):
            if fid not in prov:
                continue
            agent = gt.resolve(p.stamp_ns, *prov[fid])
            if agent is None:
                continue
            fut, valid = gt.future(p.stamp_ns, agent)
            if valid.all():
                for key in ('all',) + (('target',) if gt.is_target(p.stamp_ns, agent) else ()):
                    sel[key][0].append(p.positions[n])
                    sel[key][1].append(fut)
                    sel[key][2].append(valid)
    out = {'frames': frames, 'stamps': stamps}
    for key, (pr, fu, va) in sel.items():
        if pr:
            out[key] = displacement_metrics(np.stack(pr), np.stack(fu), np.stack(va))
        else:
            out[key] = {'minADE': float('nan'), 'minFDE': float('nan'), 'MR': float('nan'),
                        'count': 0}
    return out
