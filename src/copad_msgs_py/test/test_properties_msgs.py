"""Property-based tests (hypothesis) of the message conversions: random track arrays, random
strings, random and mutated bytes. Invariants: round trips are exact, hostile bytes raise only
MessageConversionError (never anything else, never an allocation beyond what the bytes hold).

Profiles ``ci`` (default, derandomized) and ``long`` (``COPAD_HYPOTHESIS_PROFILE=long``).
"""
import os
import struct

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from copad_msgs_py import convert
from copad_msgs_py.arrays import TrackArrays
from copad_msgs_py.cdr_read import (TRACK_SIZE, Limits, decode_track_array, encode_track_array,
                                    scan_lane_map)
from copad_msgs_py.errors import MessageConversionError

settings.register_profile('ci', max_examples=40, derandomize=True, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile('long', max_examples=400, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get('COPAD_HYPOTHESIS_PROFILE', 'ci'))

LIM = Limits(max_tracks=64, max_lanes=32, max_lane_points=64, max_points=512, max_string=40)
FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([1e39, -1e308, 0.0, -0.0]))
TEXT = st.text(max_size=40)


@st.composite
def track_arrays(draw, max_n=20):
    n = draw(st.integers(0, max_n))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    a = TrackArrays.empty(n, stamp_ns=draw(st.integers(-2**31 * 10**9, (2**31 - 1) * 10**9)),
                          frame_id=draw(st.text(max_size=10).filter(lambda s: '\x00' not in s)))
    a.id[:] = rng.integers(0, 2**64 - 1, n, dtype=np.uint64, endpoint=True)
    for name in ('source', 'type', 'sub_type', 'tag', 'agent_index'):
        getattr(a, name)[:] = rng.integers(0, 256, n)
    vals = np.array(draw(st.lists(FLOATS, min_size=1, max_size=8)))
    for name in ('position', 'heading', 'velocity', 'size', 'covariance'):
        arr = getattr(a, name).reshape(-1)
        arr[:] = rng.normal(size=arr.size) * 1e5
        hit = rng.random(arr.size) < 0.1
        arr[hit] = vals[rng.integers(0, len(vals), int(hit.sum()))]
    a.vehicle_track_id[:] = rng.integers(0, 2**64 - 1, n, dtype=np.uint64, endpoint=True)
    a.roadside_track_id[:] = rng.integers(0, 2**64 - 1, n, dtype=np.uint64, endpoint=True)
    return a


@given(track_arrays())
def test_track_array_bytes_round_trip_exactly(a):
    buf = encode_track_array(a)
    back = decode_track_array(buf, LIM)
    assert back.equals(a)
    msg = convert.arrays_to_track_array(a, strict=False)          # the message world agrees
    assert convert.track_array_to_arrays(msg, strict=False, limits=LIM).equals(a)


@given(track_arrays(max_n=6), st.data())
def test_mutated_track_bytes_raise_only_conversion_errors(a, data):
    buf = bytearray(encode_track_array(a))
    for _ in range(data.draw(st.integers(1, 6))):
        op = data.draw(st.sampled_from(['flip', 'cut', 'count', 'strlen', 'grow']))
        if op == 'flip' and buf:
            i = data.draw(st.integers(0, len(buf) - 1))
            buf[i] = data.draw(st.integers(0, 255))
        elif op == 'cut':
            del buf[data.draw(st.integers(0, len(buf))):]
        elif op in ('count', 'strlen') and len(buf) >= 24:
            off = 16 if op == 'strlen' else min(len(buf) - 4, 20)
            struct.pack_into('<I', buf, off, data.draw(st.sampled_from(
                [2**22, 2**32 - 1, 65, 3, 0, 1 << 31])))
        elif op == 'grow':
            buf += bytes(data.draw(st.integers(0, 600)))
    try:
        out = decode_track_array(bytes(buf), LIM)
    except MessageConversionError:
        return
    assert len(out) <= min(LIM.max_tracks, len(buf) // TRACK_SIZE)
    assert len(out.frame_id.encode('utf-8', 'surrogatepass')) <= 4 * LIM.max_string


def _lane_map_bytes(draw):
    from rclpy.serialization import serialize_message

    from copad_dataset.scene import LaneSegmentData
    n = draw(st.integers(0, 6))
    lanes = []
    for i in range(n):
        k = draw(st.integers(0, 8))
        lanes.append(LaneSegmentData(
            lane_id=draw(st.text(max_size=10).filter(lambda s: '\x00' not in s)) or f'l{i}',
            centerline=np.asarray(draw(st.lists(st.tuples(FLOATS, FLOATS), min_size=k,
                                                max_size=k)), np.float64).reshape(k, 2),
            is_intersection=draw(st.booleans()), turn_direction='NONE', has_traffic_control=False,
            lane_type='CITY_DRIVING', l_neighbor_id=None, r_neighbor_id=None,
            predecessors=draw(st.lists(st.text(max_size=5).filter(lambda s: '\x00' not in s),
                                       max_size=3)),
            successors=[]))
    return lanes, serialize_message(convert.lanes_to_lane_map(lanes, 'm'))


@given(st.data())
def test_lane_map_scan_agrees_with_the_message_and_survives_mutation(data):
    lanes, buf = _lane_map_bytes(data.draw)
    s = scan_lane_map(buf, LIM)
    assert s.n_lanes == len(lanes)
    assert s.lane_points.tolist() == [len(l.centerline) for l in lanes]
    np.testing.assert_array_equal(s.points, np.concatenate(
        [l.centerline for l in lanes]) if lanes else np.zeros((0, 2)))
    bad = bytearray(buf)
    for _ in range(data.draw(st.integers(1, 4))):
        if data.draw(st.booleans()) and bad:
            i = data.draw(st.integers(0, len(bad) - 1))
            bad[i] = data.draw(st.sampled_from([0, 1, 0x40, 0xff]))
        else:
            del bad[data.draw(st.integers(0, len(bad))):]
    try:
        s = scan_lane_map(bytes(bad), LIM)
    except MessageConversionError:
        return
    assert s.n_lanes <= LIM.max_lanes and len(s.points) <= min(LIM.max_points, len(bad) // 24)


@given(st.integers(0, 3), st.integers(0, 120), st.booleans())
def test_lane_conversion_strings_bounded_in_both_modes(n_bad, length, strict):
    from rclpy.serialization import deserialize_message, serialize_message

    from copad_dataset.scene import LaneSegmentData
    from copad_msgs.msg import LaneMap
    lanes = [LaneSegmentData(lane_id=('L' * length if i < n_bad else f'l{i}'),
                             centerline=np.zeros((2, 2)), is_intersection=False,
                             turn_direction='NONE', has_traffic_control=False, lane_type='',
                             l_neighbor_id=None, r_neighbor_id=None, predecessors=[],
                             successors=[]) for i in range(4)]
    msg = deserialize_message(serialize_message(convert.lanes_to_lane_map(lanes, 'm')), LaneMap)
    too_long = n_bad > 0 and length > LIM.max_string
    report = {}
    try:
        out = convert.lane_map_to_lanes(msg, strict=strict, limits=LIM, report=report)
    except MessageConversionError as exc:
        assert strict and too_long and 'string of' in str(exc)
        return
    assert not (strict and too_long)
    assert len(out) == 4 - (n_bad if too_long else 0)
    assert report == ({'string_too_long': n_bad} if too_long else {})
    assert all(len(l.lane_id) <= LIM.max_string for l in out)
