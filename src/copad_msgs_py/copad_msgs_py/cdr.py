"""Fast CDR encoding straight from numpy (no per-point message objects): PredictionArray and
LaneMap here, and :class:`CdrWriter` for other messages with long point sequences (the
predictor's RViz markers, ``copad_predictor.markers``).

A forecast of 64 agents is 64 x 6 x 50 = 19,200 points; building that many rclpy ``Point``
objects costs tens of milliseconds, more than the model. This encoder writes the same bytes
(XCDR1, little endian, as rmw_fastrtps publishes them) with one numpy copy per mode, and the
node publishes them as a serialized message (``Publisher.publish(bytes)``).

``test_cdr.py`` checks that rclpy and rosbags both decode the result to the same values as
:func:`copad_msgs_py.convert.arrays_to_prediction_array`, and that a LaneMap's bytes are those
rclpy serialises for :func:`copad_msgs_py.convert.lanes_to_lane_map`, so they cannot drift apart
silently.
"""
from __future__ import annotations

import struct

import numpy as np

from copad_msgs_py import codes
from copad_msgs_py.arrays import PredictionArrays

_HEADER = b'\x00\x01\x00\x00'      # CDR little endian encapsulation
NS = 1_000_000_000


class CdrWriter:
    """XCDR1 little-endian writer: each primitive aligned to its size, counted from the end of
    the 4-byte encapsulation header (as rmw_fastrtps serialises)."""

    def __init__(self):
        self.parts: list[bytes] = []
        self.pos = 0                 # offset from the end of the encapsulation header

    def align(self, n: int) -> None:
        pad = (-self.pos) % n
        if pad:
            self.parts.append(b'\x00' * pad)
            self.pos += pad

    def raw(self, b: bytes) -> None:
        self.parts.append(b)
        self.pos += len(b)

    def u32(self, v: int) -> None:
        self.align(4)
        self.raw(struct.pack('<I', v))

    def i32(self, v: int) -> None:
        self.align(4)
        self.raw(struct.pack('<i', v))

    def u8(self, v: int) -> None:
        self.raw(struct.pack('<B', v))

    def f32s(self, *v: float) -> None:
        self.align(4)
        self.raw(struct.pack(f'<{len(v)}f', *v))

    def f64s(self, *v: float) -> None:
        self.align(8)
        self.raw(struct.pack(f'<{len(v)}d', *v))

    def time(self, ns: int) -> None:
        sec, nsec = divmod(int(ns), NS)
        self.align(4)
        self.raw(struct.pack('<iI', sec, nsec))

    def string(self, s: str) -> None:
        data = s.encode() + b'\x00'
        self.u32(len(data))
        self.raw(data)

    def points(self, xy: np.ndarray) -> int:
        """A sequence of geometry_msgs/Point (or Vector3) from (T, 2) [z = 0]. Returns the stream
        offset of its first point (where :func:`repeat_record` fills in another record's)."""
        self.u32(len(xy))
        if len(xy):                  # a sequence's elements align only when there are some
            self.align(8)
        at = self.pos
        if len(xy):
            self.raw(_xyz(xy).tobytes())
        return at

    def bytes(self) -> bytes:
        """The serialized message: encapsulation header + everything written."""
        return _HEADER + b''.join(self.parts)


def repeat_record(w: CdrWriter, start: int, record_align: int, fills: list) -> bytes:
    """``w``'s bytes followed by copies of its last record, filled in by numpy.

    The record is what ``w`` wrote from offset ``start`` (the record's first field, aligned to
    ``record_align``, its own alignment) to its end: one element of a sequence whose elements
    all have the same layout (same string and sequence lengths). Each copy is followed by the
    padding that aligns the next element; that period must be a multiple of 8, so every copy
    has the record's alignment and hence its bytes. ``fills``: [(offset of a field in the
    record, as a stream offset of ``w``; (copies, nbytes) uint8 values of that field per copy)].
    Sequences of thousands of points are then one copy each instead of Python per field.
    """
    size = w.pos - start
    period = size + (-w.pos) % record_align
    if period % 8:
        raise ValueError(f'record period {period} is not a multiple of 8: copies would differ')
    count = len(fills[0][1]) if fills else 0
    head = w.bytes()
    if count == 0:
        return head
    template = np.zeros(period, np.uint8)
    template[:size] = np.frombuffer(head, np.uint8)[len(_HEADER) + start:]
    copies = np.tile(template, (count, 1))
    for offset, values in fills:
        at = offset - start
        copies[:, at:at + values.shape[1]] = values
    return head + bytes(period - size) + copies.tobytes()[:count * period - (period - size)]


def as_bytes(a: np.ndarray, dtype: str) -> np.ndarray:
    """(count, ...) values -> (count, nbytes) uint8, little endian."""
    a = np.ascontiguousarray(a, dtype)
    return a.view(np.uint8).reshape(len(a), a.itemsize * int(np.prod(a.shape[1:])))


def _xyz(xy: np.ndarray) -> np.ndarray:
    """(..., 2) -> (..., 3) little-endian float64 with z = 0: geometry_msgs/Point's layout."""
    block = np.zeros((*np.shape(xy)[:-1], 3), '<f8')
    block[..., :2] = xy
    return block


def points_bytes(xy: np.ndarray) -> np.ndarray:
    """(count, T, 2) -> the (count, T * 24) bytes of T geometry_msgs/Point (z = 0) each."""
    return as_bytes(_xyz(xy), '<f8')


def encode_prediction_array(p: PredictionArrays) -> bytes:
    """PredictionArrays -> serialized copad_msgs/msg/PredictionArray (CDR bytes).

    Agent 0 is written field by field; the others (every agent has K modes of T points) are
    copies of it with their id, types, probabilities, points and scales filled in
    (:func:`repeat_record`): ~0.3 ms instead of ~4 ms at 64 agents."""
    w = CdrWriter()
    w.time(p.stamp_ns)
    w.string(p.frame_id)
    w.time(p.time_step_ns)           # builtin_interfaces/Duration has Time's layout
    w.string(p.model)
    n, k = p.probability.shape
    w.u32(n)
    if n == 0:
        return w.bytes()
    prob = np.ascontiguousarray(p.probability, '<f4')
    pos = np.ascontiguousarray(p.positions, '<f8')
    scales = None if p.scales is None else np.ascontiguousarray(p.scales, '<f8')
    w.align(8)                       # AgentPrediction starts with a uint64
    start = w.pos
    w.raw(struct.pack('<QBB', int(p.track_id[0]), int(p.type[0]), int(p.sub_type[0])))
    w.u32(k)
    at_prob, at_pos, at_scales = [], [], []
    no_scales = np.zeros((0, 2))
    for j in range(k):
        w.align(4)
        at_prob.append(w.pos)
        w.raw(prob[0, j].tobytes())
        at_pos.append(w.points(pos[0, j]))
        at_scales.append(w.points(scales[0, j] if scales is not None else no_scales))
    rest = slice(1, n)
    ids = np.zeros((n - 1, 10), np.uint8)
    ids[:, :8] = as_bytes(p.track_id[rest], '<u8')
    ids[:, 8] = p.type[rest]
    ids[:, 9] = p.sub_type[rest]
    fills = [(start, ids)]
    for j in range(k):
        fills.append((at_prob[j], as_bytes(prob[rest, j], '<f4')))
        fills.append((at_pos[j], points_bytes(pos[rest, j])))
        if scales is not None:
            fills.append((at_scales[j], points_bytes(scales[rest, j])))
    return repeat_record(w, start, 8, fills)


def encode_lane_map(map_id: str, lanes, frame_id: str = 'map', stamp_ns: int = 0) -> bytes:
    """copad_msgs/LaneMap CDR bytes of ``lanes`` (copad_dataset.scene.LaneSegmentData), built
    from numpy (a city map as rclpy objects would be 10^6 Point objects)."""
    turn = {name: i for i, name in enumerate(codes.TURN_DIRECTIONS)}
    w = CdrWriter()
    w.time(stamp_ns)
    w.string(frame_id)
    w.string(map_id)
    w.u32(len(lanes))
    for lane in lanes:
        w.string(str(lane.lane_id))
        w.points(np.asarray(lane.centerline, np.float64).reshape(-1, 2))
        w.raw(bytes((int(bool(lane.is_intersection)), turn[str(lane.turn_direction).upper()],
                     int(bool(lane.has_traffic_control)))))
        w.string(str(lane.lane_type or ''))
        for refs in (lane.predecessors, lane.successors):
            w.u32(len(refs))
            for r in refs:
                w.string(str(r))
        w.string(str(lane.l_neighbor_id or ''))
        w.string(str(lane.r_neighbor_id or ''))
    return w.bytes()
