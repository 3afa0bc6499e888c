"""Issue 12: a claimed sequence length is bounded before anything is allocated; strings and
counts bounded in the conversions (strict and lenient)."""
import struct
import tracemalloc

import numpy as np
import pytest

from copad_msgs_py import convert
from copad_msgs_py.arrays import TrackArrays
from copad_msgs_py.cdr_read import (Limits, Reader, check_lane_map, decode_track_array,
                                    encode_track_array, scan_lane_map)
from copad_msgs_py.errors import MessageConversionError


def _lanes(n=3, rng=None):
    from copad_dataset.scene import LaneSegmentData
    rng = rng or np.random.default_rng(0)
    return [LaneSegmentData(lane_id=f'l{i}', centerline=rng.normal(size=(i + 2, 2)) * 100,
                            is_intersection=bool(i % 2), turn_direction='LEFT',
                            has_traffic_control=False, lane_type='CITY_DRIVING',
                            l_neighbor_id=None, r_neighbor_id='x',
                            predecessors=['a', 'bb'][:i], successors=[''])
            for i in range(n)]


def _arrays(n, rng, frame_id='map'):
    a = TrackArrays.empty(n, stamp_ns=1_626_155_000_123_456_789, frame_id=frame_id)
    a.id[:] = rng.integers(0, 2**63, n, dtype=np.uint64)
    a.source[:], a.type[:], a.sub_type[:], a.tag[:], a.agent_index[:] = 1, 2, 3, 3, 7
    a.position[:] = rng.normal(size=(n, 3)) * 1e5
    a.heading[:] = rng.normal(size=n)
    a.velocity[:], a.size[:] = rng.normal(size=(n, 3)), rng.random((n, 3))
    a.covariance[:] = rng.normal(size=(n, 4, 4))
    a.vehicle_track_id[:], a.roadside_track_id[:] = 5, 2**64 - 1
    return a


def _lanes_offset(buf) -> int:
    r = Reader(buf)
    r.header()
    r.string('map_id')
    return r.pos + (-(r.pos - 4)) % 4


@pytest.mark.parametrize('n,frame_id', [(0, 'map'), (1, 'ab'), (7, 'a-longer-frame')])
def test_track_array_bytes_match_rclpy(n, frame_id):
    from rclpy.serialization import deserialize_message, serialize_message

    from copad_msgs.msg import TrackArray
    a = _arrays(n, np.random.default_rng(n), frame_id)
    ref = serialize_message(convert.arrays_to_track_array(a, strict=False))
    assert decode_track_array(ref).equals(a)
    back = convert.track_array_to_arrays(deserialize_message(encode_track_array(a), TrackArray),
                                         strict=False)
    assert back.equals(a)


def test_track_array_claiming_more_than_is_there_is_refused():
    a = _arrays(2, np.random.default_rng(1))
    buf = bytearray(encode_track_array(a))
    off = 4 + 12 + 4                                         # stamp, frame_id 'map\0'
    struct.pack_into('<I', buf, off, 2**22)
    with pytest.raises(MessageConversionError, match='tracks: claims 4194304'):
        decode_track_array(bytes(buf))
    struct.pack_into('<I', buf, off, 3)                      # one more than the bytes hold
    with pytest.raises(MessageConversionError, match='only 484 bytes left'):
        decode_track_array(bytes(buf))
    with pytest.raises(MessageConversionError, match='string of'):
        decode_track_array(encode_track_array(_arrays(1, np.random.default_rng(2), 'x' * 300)))
    for cut in (0, 3, 10, 21, 100):
        with pytest.raises(MessageConversionError):
            decode_track_array(bytes(buf[:cut]))
    with pytest.raises(MessageConversionError, match='encapsulation'):
        decode_track_array(b'\x00\x0a\x00\x00' + bytes(buf[4:]))


def test_big_endian_cdr_is_read():
    a = _arrays(3, np.random.default_rng(3))
    le = encode_track_array(a)
    # rebuild the same message big endian (header fields and the records swapped)
    from copad_msgs_py.cdr_read import _DTYPES, TRACK_SIZE
    rec = np.frombuffer(le, dtype=_DTYPES['<'], count=3, offset=len(le) - 3 * TRACK_SIZE)
    head = bytearray(le[:len(le) - 3 * TRACK_SIZE])
    head[0:2] = b'\x00\x00'
    sec, nsec, ln = struct.unpack_from('<iII', head, 4)
    struct.pack_into('>iII', head, 4, sec, nsec, ln)
    struct.pack_into('>I', head, 20, 3)
    be = bytes(head) + rec.astype(_DTYPES['>']).tobytes()
    assert decode_track_array(be).equals(a)


def test_lane_map_scan_matches_the_message_and_refuses_a_false_length_before_allocating():
    from rclpy.serialization import serialize_message
    lanes = _lanes(4)
    buf = serialize_message(convert.lanes_to_lane_map(lanes, 'hdmap1'))
    s = scan_lane_map(buf)
    assert (s.map_id, s.n_lanes, s.lane_points.tolist()) == ('hdmap1', 4, [2, 3, 4, 5])
    np.testing.assert_allclose(s.points, np.concatenate([l.centerline for l in lanes]))
    assert check_lane_map(buf) == 4
    # the case: a 4 MiB LaneMap whose lanes length field says 2^22
    bad = bytearray(buf) + bytes(4 * 2**20)
    struct.pack_into('<I', bad, _lanes_offset(buf), 2**22)
    tracemalloc.start()
    try:
        with pytest.raises(MessageConversionError, match='lanes: claims 4194304 elements'):
            scan_lane_map(bytes(bad))
        # within the cap but more than the bytes can hold
        with pytest.raises(MessageConversionError, match='only'):
            scan_lane_map(bytes(bad), Limits(max_lanes=2**23))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20                               # the bytes copy, nothing per lane
    with pytest.raises(MessageConversionError, match=r'lanes\[0\].id: string of'):
        from copad_dataset.scene import LaneSegmentData
        big = _lanes(1)
        big[0] = LaneSegmentData(**{**big[0].__dict__, 'lane_id': 'L' * 2**20})
        scan_lane_map(serialize_message(convert.lanes_to_lane_map(big, 'm')))
    with pytest.raises(MessageConversionError, match='centerline'):
        scan_lane_map(buf, Limits(max_lane_points=3))


def test_lane_map_conversion_bounds_strings_strict_and_lenient():
    from copad_dataset.scene import LaneSegmentData
    lanes = _lanes(3)
    lanes[1] = LaneSegmentData(**{**lanes[1].__dict__, 'lane_id': 'L' * 2**20})
    msg = convert.lanes_to_lane_map(lanes, 'm')
    with pytest.raises(MessageConversionError, match=r'lanes\[1\].id: string of 1048576'):
        convert.lane_map_to_lanes(msg)
    report = {}
    out = convert.lane_map_to_lanes(msg, strict=False, report=report)
    assert [l.lane_id for l in out] == ['l0', 'l2'] and report == {'string_too_long': 1}
    with pytest.raises(MessageConversionError, match='lanes: 3 elements, at most 2'):
        convert.lane_map_to_lanes(msg, strict=False, limits=Limits(max_lanes=2))


def test_track_and_prediction_conversions_bound_counts_and_strings():
    a = _arrays(5, np.random.default_rng(4), frame_id='f' * 300)
    msg = convert.arrays_to_track_array(a, strict=False)
    for strict in (True, False):
        with pytest.raises(MessageConversionError, match='header.frame_id'):
            convert.track_array_to_arrays(msg, strict=strict)
        with pytest.raises(MessageConversionError, match='tracks: 5 elements, at most 4'):
            convert.track_array_to_arrays(msg, strict=strict, limits=Limits(max_tracks=4,
                                                                           max_string=400))
