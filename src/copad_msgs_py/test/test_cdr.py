"""The fast PredictionArray encoder writes what rclpy and rosbags read back exactly."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from copad_msgs.msg import PredictionArray
from copad_msgs_py import convert
from copad_msgs_py.arrays import PredictionArrays
from copad_msgs_py.cdr import encode_prediction_array
from copad_msgs_py.typestore import typestore


def sample(n=4, k=6, t=50, scales=True, seed=0):
    rng = np.random.default_rng(seed)
    return PredictionArrays(
        stamp_ns=1_646_000_061_800_000_000, frame_id='map', time_step_ns=100_000_000,
        model='copad:copad_sim.safetensors', track_id=rng.integers(0, 2**63, n, dtype=np.uint64),
        type=rng.integers(0, 5, n).astype(np.uint8), sub_type=rng.integers(0, 11, n).astype(np.uint8),
        probability=rng.dirichlet(np.ones(k), n).astype(np.float32),
        positions=rng.normal(419000.0, 50.0, (n, k, t, 2)),
        scales=rng.uniform(0.1, 3.0, (n, k, t, 2)) if scales else None)


# Agents 1.. are copies of agent 0 with their fields filled in (repeat_record): 0, 1, 2 and
# more agents, one mode, one point, with and without scales.
@pytest.mark.parametrize('n,scales,k,t', [(4, True, 6, 50), (3, False, 6, 50), (0, False, 6, 50),
                                          (1, True, 6, 50), (2, False, 1, 1), (2, True, 1, 1),
                                          (5, True, 3, 7), (6, False, 2, 3)])
def test_fast_encoding_decodes_to_the_same_values(n, scales, k, t):
    p = sample(n, k=k, t=t, scales=scales, seed=n + k + t)
    raw = encode_prediction_array(p)
    for msg in (deserialize_message(raw, PredictionArray),
                typestore().deserialize_cdr(raw, 'copad_msgs/msg/PredictionArray')):
        back = convert.prediction_array_to_arrays(msg)
        if n == 0:                       # no agents: K and T are not in the message
            assert len(back) == 0 and back.stamp_ns == p.stamp_ns
            continue
        np.testing.assert_array_equal(back.positions, p.positions)
        np.testing.assert_array_equal(back.probability, p.probability)
        np.testing.assert_array_equal(back.track_id, p.track_id)
        np.testing.assert_array_equal(back.type, p.type)
        assert (back.scales is None) == (p.scales is None)
        if scales:
            np.testing.assert_array_equal(back.scales, p.scales)
        assert (back.stamp_ns, back.model, back.time_step_ns) == (p.stamp_ns, p.model, 100_000_000)
    # same length as what rclpy itself serialises (padding aside, the layout is identical)
    assert len(raw) == len(serialize_message(convert.arrays_to_prediction_array(p)))


def test_lane_map_encoding_decodes_to_what_rclpy_builds():
    """encode_lane_map (numpy, for city maps) against the same lanes built as messages
    (convert.lanes_to_lane_map): rclpy and rosbags read its bytes back to the same header, map id
    and lanes, and rclpy's own serialisation has the same length (the layout is identical; its
    padding bytes are not zeroed). Empty and one-point centerlines, no lane type, references, a
    non-ASCII id, zero lanes."""
    from copad_dataset.scene import LaneSegmentData

    from copad_msgs.msg import LaneMap
    from copad_msgs_py.cdr import encode_lane_map
    rng = np.random.default_rng(3)
    lanes = [LaneSegmentData(lane_id='a', centerline=np.zeros((0, 2)), lane_type=None),
             LaneSegmentData(lane_id='b\u00e9', centerline=np.array([[1.5, 2.5]]),
                             turn_direction='left', is_intersection=True, r_neighbor_id='a',
                             predecessors=['a', 'x'], successors=[]),
             LaneSegmentData(lane_id='c', centerline=rng.normal(419000.0, 50.0, (7, 2)),
                             has_traffic_control=True, l_neighbor_id='b\u00e9',
                             successors=['a'])]
    stamp = 1_646_000_061_800_000_123
    for some, frame in ((lanes, 'map'), (lanes[1:], ''), ([], 'utm_50n')):
        raw = encode_lane_map('m1', some, frame_id=frame, stamp_ns=stamp)
        built = convert.lanes_to_lane_map(some, 'm1', stamp, frame_id=frame)
        assert len(raw) == len(serialize_message(built))
        want = convert.lane_map_to_lanes(built)
        for msg in (deserialize_message(raw, LaneMap),
                    typestore().deserialize_cdr(raw, 'copad_msgs/msg/LaneMap')):
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp, 10**9)
            assert (msg.header.frame_id, msg.map_id) == (frame, 'm1')
            got = convert.lane_map_to_lanes(msg)
            assert len(got) == len(want) == len(some)
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g.centerline, w.centerline)
                assert {**vars(g), 'centerline': None} == {**vars(w), 'centerline': None}
