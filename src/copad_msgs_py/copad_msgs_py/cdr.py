"""Fast CDR encoding of PredictionArray straight from numpy (no per-point message objects).

A forecast of 64 agents is 64 x 6 x 50 = 19,200 points; building that many rclpy ``Point``
objects costs tens of milliseconds, more than the model. This encoder writes the same bytes
(XCDR1, little endian, as rmw_fastrtps publishes them) with one numpy copy per mode, and the
node publishes them as a serialized message (``Publisher.publish(bytes)``).

``test_cdr.py`` checks that rclpy and rosbags both decode the result to the same values as
:func:`copad_msgs_py.convert.arrays_to_prediction_array`, so the two cannot drift apart silently.
"""
from __future__ import annotations

import struct

import numpy as np

from copad_msgs_py.arrays import PredictionArrays

_HEADER = b'\x00\x01\x00\x00'      # CDR little endian encapsulation
NS = 1_000_000_000


class _Writer:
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

    def time(self, ns: int) -> None:
        sec, nsec = divmod(int(ns), NS)
        self.align(4)
        self.raw(struct.pack('<iI', sec, nsec))

    def string(self, s: str) -> None:
        data = s.encode() + b'\x00'
        self.u32(len(data))
        self.raw(data)

    def points(self, xy: np.ndarray) -> None:
        """A sequence of geometry_msgs/Point (or Vector3) from (T, 2) [z = 0]."""
        self.u32(len(xy))
        if len(xy):
            self.align(8)
            block = np.zeros((len(xy), 3), '<f8')
            block[:, :2] = xy
            self.raw(block.tobytes())


def encode_prediction_array(p: PredictionArrays) -> bytes:
    """PredictionArrays -> serialized copad_msgs/msg/PredictionArray (CDR bytes)."""
    w = _Writer()
    w.time(p.stamp_ns)
    w.string(p.frame_id)
    w.time(p.time_step_ns)           # builtin_interfaces/Duration has Time's layout
    w.string(p.model)
    n, k = p.probability.shape
    w.u32(n)
    prob = p.probability.astype('<f4')
    pos = np.ascontiguousarray(p.positions, '<f8')
    scales = None if p.scales is None else np.ascontiguousarray(p.scales, '<f8')
    for i in range(n):
        w.align(8)
        w.raw(struct.pack('<QBB', int(p.track_id[i]), int(p.type[i]), int(p.sub_type[i])))
        w.u32(k)
        for j in range(k):
            w.align(4)
            w.raw(prob[i, j].tobytes())
            w.points(pos[i, j])
            w.points(scales[i, j] if scales is not None else np.zeros((0, 2)))
    return _HEADER + b''.join(w.parts)
