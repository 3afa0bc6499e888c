"""Bounded reading of serialized copad_msgs (CDR bytes as a raw subscription delivers them).

rclpy deserializes a message before any callback sees it, and the C typesupport allocates every
sequence at the length the message *claims*: a 4 MiB LaneMap whose ``lanes`` length field says
2^22 costs ~1.2 GB before the read fails. A node that subscribes with ``raw=True`` gets the bytes
instead and can check every claimed length here first, against the bytes that are really there
and against caps, before anything is allocated:

- :func:`decode_track_array`: a TrackArray straight into :class:`~copad_msgs_py.arrays.TrackArrays`
  with one numpy view (Track is fixed-size, 240 bytes in CDR), no message objects at all;
- :func:`scan_lane_map`: walks a LaneMap without building it; returns the lane count, all
  centreline points (numpy) and the lane ids' sizes, or raises naming the field;
- :func:`check_lane_map`: the same walk, for a node that then deserializes the map normally.

Both endiannesses of plain CDR (XCDR1, as rmw_fastrtps writes) are read; other encapsulations
are refused. Every problem raises :class:`~copad_msgs_py.errors.MessageConversionError` with the
field and the reason (``lanes: claims 4194304 elements, at most 100000 allowed``).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from copad_msgs_py.arrays import TrackArrays
from copad_msgs_py.errors import MessageConversionError

NS = 1_000_000_000
#: CDR size of one copad_msgs/Track (all fields fixed-size, 8-aligned).
TRACK_SIZE = 240
#: Smallest CDR size of one LaneSegment (5 empty strings, 3 empty sequences, 3 bytes).
_MIN_LANE_SIZE = 4 * 8 + 3


@dataclass
class Limits:
    """Caps on what one message may claim (defaults: the fusion node's ``caps.*``)."""

    max_tracks: int = 65536
    max_lanes: int = 100000
    max_lane_points: int = 10000
    max_points: int = 2000000
    max_string: int = 256
    max_lane_refs: int = 1024          # predecessors / successors of one lane


def _track_dtype(order: str) -> np.dtype:
    f8, u8 = order + 'f8', order + 'u8'
    return np.dtype({'names': ['id', 'small', 'position', 'heading', 'velocity', 'size',
                               'covariance', 'vehicle_track_id', 'roadside_track_id'],
                     'formats': [u8, ('u1', 5), (f8, 3), f8, (f8, 3), (f8, 3), (f8, 16), u8, u8],
                     'offsets': [0, 8, 16, 40, 48, 72, 96, 224, 232], 'itemsize': TRACK_SIZE})


_DTYPES = {'<': _track_dtype('<'), '>': _track_dtype('>')}


class Reader:
    """A bounds-checked CDR reader over ``buf`` (alignment relative to the encapsulation end)."""

    def __init__(self, buf, max_string: int = 256):
        self.buf = memoryview(buf).cast('B') if not isinstance(buf, (bytes, bytearray)) else buf
        if len(self.buf) < 4:
            raise MessageConversionError('<encapsulation>', f'{len(self.buf)} bytes, need 4')
        kind = bytes(self.buf[0:2])
        if kind == b'\x00\x01':
            self.order = '<'
        elif kind == b'\x00\x00':
            self.order = '>'
        else:
            raise MessageConversionError('<encapsulation>',
                                         f'unsupported CDR encapsulation {kind.hex()}')
        self.pos = 4
        self.max_string = max_string

    @property
    def left(self) -> int:
        return len(self.buf) - self.pos

    def align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def need(self, n: int, field: str) -> None:
        if n > self.left:
            raise MessageConversionError(field, f'needs {n} bytes, {max(self.left, 0)} left '
                                                '(truncated or a false length)')

    def u32(self, field: str) -> int:
        self.align(4)
        self.need(4, field)
        v = struct.unpack_from(self.order + 'I', self.buf, self.pos)[0]
        self.pos += 4
        return v

    def i32(self, field: str) -> int:
        self.align(4)
        self.need(4, field)
        v = struct.unpack_from(self.order + 'i', self.buf, self.pos)[0]
        self.pos += 4
        return v

    def skip(self, n: int, field: str) -> None:
        self.need(n, field)
        self.pos += n

    def string_size(self, field: str, max_len: int | None = None) -> int:
        """Skip a string; returns its length in bytes (without the terminating NUL)."""
        n = self.u32(field)
        cap = self.max_string if max_len is None else max_len
        if n > cap + 1:
            raise MessageConversionError(field, f'string of {n - 1} bytes, at most {cap} allowed')
        self.skip(n, field)
        return max(n - 1, 0)

    def string(self, field: str, max_len: int | None = None) -> str:
        start = self.pos + 4 + (-(self.pos - 4)) % 4
        n = self.string_size(field, max_len)
        return bytes(self.buf[start:start + n]).decode('utf-8', errors='replace')

    def seq_count(self, field: str, cap: int, min_elem: int) -> int:
        """A sequence length, checked against ``cap`` and the bytes left before any allocation."""
        n = self.u32(field)
        if n > cap:
            raise MessageConversionError(field, f'claims {n} elements, at most {cap} allowed')
        if n * min_elem > self.left:
            raise MessageConversionError(field, f'claims {n} elements of >= {min_elem} bytes, '
                                                f'only {self.left} bytes left')
        return n

    def header(self) -> tuple[int, str]:
        sec = self.i32('header.stamp.sec')
        nsec = self.u32('header.stamp.nanosec')
        frame_id = self.string('header.frame_id')
        return sec * NS + nsec, frame_id


def decode_track_array(buf, limits: Limits | None = None) -> TrackArrays:
    """Serialized copad_msgs/TrackArray -> :class:`TrackArrays` (values unchecked, as
    ``convert.track_array_to_arrays(strict=False)``; the caller sanitises them)."""
    lim = limits or Limits()
    r = Reader(buf, lim.max_string)
    stamp, frame_id = r.header()
    n = r.seq_count('tracks', lim.max_tracks, TRACK_SIZE)
    out = TrackArrays.empty(0, stamp_ns=stamp, frame_id=frame_id)
    if n == 0:
        return TrackArrays.empty(0, stamp_ns=stamp, frame_id=frame_id)
    r.align(8)
    r.need(n * TRACK_SIZE, 'tracks')
    rec = np.frombuffer(r.buf, dtype=_DTYPES[r.order], count=n, offset=r.pos)
    small = rec['small']
    out.id = rec['id'].astype(np.uint64)
    out.source, out.type, out.sub_type, out.tag, out.agent_index = (
        np.ascontiguousarray(small[:, k]) for k in range(5))
    out.position = rec['position'].astype(np.float64)
    out.heading = rec['heading'].astype(np.float64)
    out.velocity = rec['velocity'].astype(np.float64)
    out.size = rec['size'].astype(np.float64)
    out.covariance = rec['covariance'].astype(np.float64).reshape(n, 4, 4)
    out.vehicle_track_id = rec['vehicle_track_id'].astype(np.uint64)
    out.roadside_track_id = rec['roadside_track_id'].astype(np.uint64)
    return out


@dataclass
class LaneMapScan:
    """What :func:`scan_lane_map` found (nothing of the message was built)."""

    stamp_ns: int
    frame_id: str
    map_id: str
    n_lanes: int
    points: np.ndarray                 # (P, 2) all centreline x, y [m]
    lane_points: np.ndarray            # (n_lanes,) points per lane


def _walk_lane_map(buf, lim: Limits, collect: bool) -> LaneMapScan:
    r = Reader(buf, lim.max_string)
    stamp, frame_id = r.header()
    map_id = r.string('map_id')
    n = r.seq_count('lanes', lim.max_lanes, _MIN_LANE_SIZE)
    counts = np.zeros(n, np.int64)
    blocks = []
    total = 0
    for i in range(n):
        r.string_size(f'lanes[{i}].id')
        k = r.seq_count(f'lanes[{i}].centerline', lim.max_lane_points, 24)
        total += k
        if total > lim.max_points:
            raise MessageConversionError(f'lanes[{i}].centerline',
                                         f'{total} points in the map so far, at most '
                                         f'{lim.max_points} allowed')
        if k:
            r.align(8)
            r.need(24 * k, f'lanes[{i}].centerline')
            if collect:
                blocks.append(np.frombuffer(r.buf, dtype=r.order + 'f8', count=3 * k,
                                            offset=r.pos).reshape(k, 3)[:, :2])
            r.pos += 24 * k
        counts[i] = k
        r.skip(3, f'lanes[{i}].flags')
        r.string_size(f'lanes[{i}].lane_type')
        for name in ('predecessors', 'successors'):
            m = r.seq_count(f'lanes[{i}].{name}', lim.max_lane_refs, 4)
            for j in range(m):
                r.string_size(f'lanes[{i}].{name}[{j}]')
        r.string_size(f'lanes[{i}].left_neighbor_id')
        r.string_size(f'lanes[{i}].right_neighbor_id')
    pts = np.concatenate(blocks).astype(np.float64) if blocks else np.zeros((0, 2))
    return LaneMapScan(stamp, frame_id, map_id, n, pts, counts)


def scan_lane_map(buf, limits: Limits | None = None) -> LaneMapScan:
    """Walk a serialized copad_msgs/LaneMap: every claimed length is checked against the bytes
    left and the caps of ``limits`` before it is used; returns the centreline points."""
    return _walk_lane_map(buf, limits or Limits(), True)


def check_lane_map(buf, limits: Limits | None = None) -> int:
    """Raise :class:`MessageConversionError` unless the serialized LaneMap is within ``limits``
    (then ``rclpy.serialization.deserialize_message`` allocates at most what the bytes hold).
    Returns the number of lanes."""
    return _walk_lane_map(buf, limits or Limits(), False).n_lanes


def encode_track_array(a: TrackArrays) -> bytes:
    """:class:`TrackArrays` -> serialized copad_msgs/TrackArray (CDR little endian, the bytes
    rclpy's ``serialize_message`` writes; publish them with ``Publisher.publish(bytes)``)."""
    sec, nsec = divmod(int(a.stamp_ns), NS)
    fid = str(a.frame_id).encode('utf-8') + b'\x00'
    head = b'\x00\x01\x00\x00' + struct.pack('<iII', sec, nsec, len(fid)) + fid
    head += b'\x00' * ((-(len(head) - 4)) % 4)
    n = len(a)
    head += struct.pack('<I', n)
    if n == 0:
        return head
    head += b'\x00' * ((-(len(head) - 4)) % 8)
    rec = np.zeros(n, dtype=_DTYPES['<'])
    rec['id'] = a.id
    rec['small'] = np.stack([a.source, a.type, a.sub_type, a.tag, a.agent_index], axis=1)
    rec['position'], rec['heading'], rec['velocity'], rec['size'] = (a.position, a.heading,
                                                                     a.velocity, a.size)
    rec['covariance'] = a.covariance.reshape(n, 16)
    rec['vehicle_track_id'], rec['roadside_track_id'] = a.vehicle_track_id, a.roadside_track_id
    return head + rec.tobytes()
