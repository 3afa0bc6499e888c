"""copad_dataset rows -> the numpy form of copad_msgs (ROS-free: numpy + copad_dataset only).

- :func:`track_ids_to_uint64`: the dataset's string track ids -> ``Track.id`` (uint64).
- :func:`seconds_to_ns` / :func:`ns_to_seconds`: exact conversion of dataset timestamps.
- :func:`view_to_track_arrays`: one view (``ViewTracks``) -> one :class:`TrackArrays` per timestamp.
- :func:`lights_by_timestamp`: traffic-light rows -> per-timestamp keyword arguments for
  :func:`copad_msgs_py.convert.lights_to_msg`.

Id mapping (the same everywhere, so a ground-truth row's ``car_side_id`` names the very uint64 id
the vehicle-side TrackArray carries):

- a decimal string of a non-negative integer below 2**63 (``'1002372'``, ``'007'``) -> that integer;
- any other string (``'veh12'``, ``'flow_0.3'``, ``'-5'``, huge numbers) -> a stable 63-bit hash
  (BLAKE2b of the UTF-8 text, first 8 bytes big-endian) with the top bit set, so hashed ids never
  collide with numeric ones and are the same in every process and run (unlike ``hash()``);
- provenance columns (``car_side_id`` / ``road_side_id``): ``''`` and ``'-1'`` mean "not seen" and
  map to ``Track.NO_TRACK``.
"""
from __future__ import annotations

import hashlib
from decimal import Decimal

import numpy as np

from copad_msgs_py import codes
from copad_msgs_py.arrays import NO_TRACK, TrackArrays

NS = 1_000_000_000
_TOP_BIT = 1 << 63

#: Strings that mean "no track" in the provenance columns.
NO_TRACK_STRINGS = ('', '-1')


def track_id_to_uint64(track_id: str) -> int:
    """One dataset id -> uint64 (see the module doc for the rule)."""
    s = str(track_id).strip()
    if s.isdecimal() and s.isascii():
        v = int(s)
        if v < _TOP_BIT:
            return v
    h = int.from_bytes(hashlib.blake2b(s.encode('utf-8'), digest_size=8).digest(), 'big')
    h |= _TOP_BIT
    return h - 1 if h == int(NO_TRACK) else h


def track_ids_to_uint64(ids, *, provenance: bool = False) -> np.ndarray:
    """Array of dataset ids -> uint64 array. With ``provenance``, '' and '-1' -> NO_TRACK."""
    ids = np.asarray(ids, dtype=str)
    uniq, inv = np.unique(ids, return_inverse=True)
    vals = np.array([int(NO_TRACK) if provenance and u.strip() in NO_TRACK_STRINGS
                     else track_id_to_uint64(u) for u in uniq.tolist()], dtype=np.uint64)
    return vals[inv].reshape(ids.shape)


def seconds_to_ns(t) -> int:
    """A dataset timestamp [s] (float) -> integer ns, rounded to the microsecond.

    The dataset's timestamps have at most 6 decimals, and a float64 near 1.6e9 s is within 0.12 us
    of its decimal text, so the rounding recovers that text exactly even after float arithmetic
    (1626247370.1 -> 1626247370100000000, while ``int(t * 1e9)`` is off by up to 128 ns).
    """
    return int((Decimal(repr(float(t))) * 1_000_000).to_integral_value()) * 1000


def ns_to_seconds(ns: int) -> float:
    """Inverse of :func:`seconds_to_ns` (the nearest float64, correctly rounded)."""
    return float(Decimal(int(ns)) / NS)


def _group_by_timestamp(timestamp: np.ndarray):
    """(unique timestamps, start index, stop index) of the rows of each timestamp, rows in a stable
    order sorted by timestamp (the returned ``order`` permutes the rows)."""
    order = np.argsort(timestamp, kind='stable')
    t = timestamp[order]
    uniq, start = np.unique(t, return_index=True)
    stop = np.append(start[1:], len(t))
    return order, uniq, start, stop


def view_to_track_arrays(view, source: int, *, frame_id: str = 'map',
                         stamp_offset_ns: int = 0) -> list[TrackArrays]:
    """Rows of one view -> one :class:`TrackArrays` per timestamp (ascending), tracks in row order.

    ``source``: ``codes.SOURCE_*``. Fields: id (mapped, see the module doc), type/sub_type codes,
    tag + agent_index from the ``tag`` column, position (x, y, z) float64 as in the data, heading,
    velocity (v_x, v_y, 0), size (l, w, h), covariance zeros (unknown). Provenance: a VEHICLE track
    carries its own id in ``vehicle_track_id``, a ROADSIDE track in ``roadside_track_id``; a
    GROUND_TRUTH row carries the ids the agent had in each view (``car_side_id`` /
    ``road_side_id`` columns, NO_TRACK where unseen); other sources get NO_TRACK on both sides.
    ``stamp_ns`` = the row timestamp in ns (+ ``stamp_offset_ns``). Bad labels raise ValueError.
    """
    r = len(view)
    if r == 0:
        return []
    ids = track_ids_to_uint64(view.track_id)
    type_ = codes.type_codes(view.obj_type)
    sub = codes.sub_type_codes(view.sub_type)
    tag, agent_index = codes.tag_codes(view.tag)
    veh = np.full(r, NO_TRACK, np.uint64)
    road = np.full(r, NO_TRACK, np.uint64)
    if source == codes.SOURCE_VEHICLE:
        veh = ids.copy()
    elif source == codes.SOURCE_ROADSIDE:
        road = ids.copy()
    elif source == codes.SOURCE_GROUND_TRUTH:
        veh = track_ids_to_uint64(view.column('car_side_id'), provenance=True)
        road = track_ids_to_uint64(view.column('road_side_id'), provenance=True)
    position = np.asarray(view.position, dtype=np.float64).reshape(r, 3)
    velocity = np.zeros((r, 3))
    velocity[:, :2] = np.asarray(view.velocity, dtype=np.float64).reshape(r, 2)
    size = np.asarray(view.size, dtype=np.float64).reshape(r, 3)
    heading = np.asarray(view.heading, dtype=np.float64)

    order, stamps, start, stop = _group_by_timestamp(np.asarray(view.timestamp, dtype=np.float64))
    out = []
    for t, a, b in zip(stamps.tolist(), start.tolist(), stop.tolist()):
        idx = order[a:b]
        m = len(idx)
        out.append(TrackArrays(
            stamp_ns=seconds_to_ns(t) + int(stamp_offset_ns), frame_id=frame_id,
            id=ids[idx], source=np.full(m, source, np.uint8), type=type_[idx], sub_type=sub[idx],
            tag=tag[idx], agent_index=agent_index[idx], position=position[idx],
            heading=heading[idx], velocity=velocity[idx], size=size[idx],
            covariance=np.zeros((m, 4, 4)), vehicle_track_id=veh[idx],
            roadside_track_id=road[idx]))
    return out


def lights_by_timestamp(lights, *, unknown_remaining: float = -1.0) -> list[dict]:
    """Traffic-light rows -> one dict per timestamp (ascending) with the keyword arguments of
    :func:`copad_msgs_py.convert.lights_to_msg`: ``stamp_ns_``, position (R, 2), direction (R,),
    lane_id (R,), color (R, 3) str, remain (R, 3). A NaN remaining time (unknown) becomes
    ``unknown_remaining`` (the message says: negative when unknown)."""
    if lights is None or len(lights) == 0:
        return []
    order, stamps, start, stop = _group_by_timestamp(np.asarray(lights.timestamp, np.float64))
    remain = np.asarray(lights.remain, dtype=np.float64).reshape(-1, 3)
    remain = np.where(np.isfinite(remain), remain, unknown_remaining)
    out = []
    for t, a, b in zip(stamps.tolist(), start.tolist(), stop.tolist()):
        idx = order[a:b]
        out.append(dict(stamp_ns_=seconds_to_ns(t),
                        position=np.asarray(lights.position)[idx].reshape(-1, 2),
                        direction=np.asarray(lights.direction, np.float64)[idx],
                        lane_id=np.asarray(lights.lane_id)[idx],
                        color=np.asarray(lights.color)[idx].reshape(-1, 3),
                        remain=remain[idx]))
    return out


def track_arrays_to_view(frames: list[TrackArrays]):
    """The inverse of :func:`view_to_track_arrays`: frames -> one ``ViewTracks`` (rows sorted by
    (timestamp, id)); ids as decimal strings, provenance in ``car_side_id`` / ``road_side_id``
    ('' where NO_TRACK). Used to score recorded streams with the dataset tools."""
    from copad_dataset.scene import ViewTracks
    frames = [f for f in frames if len(f)]
    if not frames:
        return ViewTracks()
    cat = {name: np.concatenate([getattr(f, name) for f in frames]) for name in TrackArrays.PER_TRACK}
    stamps = np.concatenate([np.full(len(f), ns_to_seconds(f.stamp_ns)) for f in frames])

    def ids(a):
        s = a.astype(str)
        return np.where(a == NO_TRACK, '', s)
    view = ViewTracks(
        timestamp=stamps, track_id=cat['id'].astype(str),
        obj_type=codes.type_names(cat['type']), sub_type=codes.sub_type_names(cat['sub_type']),
        tag=codes.tag_names(cat['tag'], cat['agent_index']), position=cat['position'],
        size=cat['size'], heading=cat['heading'], velocity=cat['velocity'][:, :2].copy(),
        vic_tag=np.full(len(stamps), '', '<U24'), from_side=np.full(len(stamps), '', '<U8'),
        car_side_id=ids(cat['vehicle_track_id']), road_side_id=ids(cat['roadside_track_id']))
    return view.sorted()
