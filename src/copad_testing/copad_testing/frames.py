"""Hand-made TrackArray frames for tests, and publishing them frame by frame."""
from __future__ import annotations

import time

import numpy as np

from copad_msgs_py import codes
from copad_msgs_py.arrays import TrackArrays

STEP_NS = 100_000_000


def make_tracks(stamp_ns: int, ids, positions, *, velocities=None, headings=None,
                source: int = codes.SOURCE_VEHICLE, obj_type: int = 1, sub_type: int = 1,
                size=(4.5, 1.9, 1.6), frame_id: str = 'map'):
    """A TrackArray (rclpy) of M tracks: ``positions`` (M, 2) or (M, 3) world frame [m]."""
    from copad_msgs_py.convert import arrays_to_track_array
    ids = np.asarray(ids, np.uint64).reshape(-1)
    pos = np.asarray(positions, np.float64).reshape(len(ids), -1)
    a = TrackArrays.empty(len(ids), stamp_ns=int(stamp_ns), frame_id=frame_id)
    a.id[:] = ids
    a.source[:] = source
    a.type[:] = obj_type
    a.sub_type[:] = sub_type
    a.position[:, :pos.shape[1]] = pos
    if velocities is not None:
        a.velocity[:, :2] = np.asarray(velocities, np.float64).reshape(len(ids), 2)
    a.heading[:] = (np.arctan2(a.velocity[:, 1], a.velocity[:, 0]) if headings is None
                    else np.asarray(headings, np.float64))
    a.size[:] = size
    if source == codes.SOURCE_VEHICLE:
        a.vehicle_track_id[:] = ids
    elif source == codes.SOURCE_ROADSIDE:
        a.roadside_track_id[:] = ids
    return arrays_to_track_array(a, strict=False)


def straight_line_frames(n_frames: int, ids, *, t0_ns: int = 1_626_155_000 * 10**9,
                         start=(419000.0, 4730000.0), velocity=(10.0, 0.0), spacing=8.0,
                         **kwargs) -> list:
    """``n_frames`` frames at 10 Hz of agents driving in parallel lines (handy for tests)."""
    ids = list(ids)
    v = np.asarray(velocity, np.float64)
    out = []
    for k in range(n_frames):
        base = np.asarray(start) + v * 0.1 * k
        pos = base + np.stack([np.zeros(len(ids)), spacing * np.arange(len(ids))], 1)
        out.append(make_tracks(t0_ns + k * STEP_NS, ids, pos,
                               velocities=np.tile(v, (len(ids), 1)), **kwargs))
    return out


def publish_frames(publisher, frames, period_s: float = 0.1) -> None:
    """Publish ``frames`` one by one on absolute deadlines ``period_s`` apart."""
    t0 = time.monotonic()
    for k, msg in enumerate(frames):
        delay = t0 + k * period_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        publisher.publish(msg)
