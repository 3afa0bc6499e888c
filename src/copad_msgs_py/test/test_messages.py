"""copad_msgs: the built interfaces, their rosbags twin and the numpy conversions."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from copad_msgs.msg import AgentPrediction, LaneMap, PredictionArray, Track, TrackArray
from copad_msgs_py import codes, convert
from copad_msgs_py.arrays import PredictionArrays, TrackArrays
from copad_msgs_py.errors import MessageConversionError
from copad_msgs_py.typestore import msg_definitions, typestore


def sample_tracks(n=5, seed=0) -> TrackArrays:
    rng = np.random.default_rng(seed)
    a = TrackArrays.empty(n, stamp_ns=1_626_155_123_400_000_000, frame_id='map')
    a.id[:] = rng.integers(0, 2**63, n, dtype=np.uint64)
    a.source[:] = codes.SOURCE_FUSED
    a.type[:] = rng.integers(0, len(codes.OBJECT_TYPES), n)
    a.sub_type[:] = rng.integers(0, len(codes.SUB_TYPES), n)
    a.tag[:] = rng.integers(0, 4, n)
    a.agent_index[:] = np.where(a.tag == codes.TAG_AGENT, 3, 0)
    # Large projected coordinates, as in the dataset: float64 must survive exactly.
    a.position[:] = rng.normal([419849.37, 4730993.75, 1.0], 30.0, (n, 3))
    a.heading[:] = rng.uniform(-np.pi, np.pi, n)
    a.velocity[:, :2] = rng.normal(0, 5, (n, 2))
    a.size[:] = rng.uniform(0.5, 12.0, (n, 3))
    a.covariance[:] = np.eye(4) * rng.uniform(0.01, 1.0, (n, 1, 1))
    a.vehicle_track_id[:] = rng.integers(0, 1000, n).astype(np.uint64)
    a.roadside_track_id[::2] = rng.integers(0, 1000, (n + 1) // 2).astype(np.uint64)
    return a


def test_interfaces_import_and_constants_match_codes():
    assert (Track.SOURCE_VEHICLE, Track.SOURCE_ROADSIDE, Track.SOURCE_FUSED) == (
        codes.SOURCE_VEHICLE, codes.SOURCE_ROADSIDE, codes.SOURCE_FUSED)
    for i, name in enumerate(codes.OBJECT_TYPES):
        assert getattr(Track, f'TYPE_{name}') == i
    for i, name in enumerate(codes.SUB_TYPES):
        assert getattr(Track, f'SUB_TYPE_{name}') == i
    assert (Track.TAG_OTHERS, Track.TAG_AV, Track.TAG_TARGET_AGENT, Track.TAG_AGENT) == (0, 1, 2, 3)
    assert LaneMap and PredictionArray and AgentPrediction


def test_typestore_registers_the_same_files():
    names = set(msg_definitions())
    assert {'copad_msgs/msg/Track', 'copad_msgs/msg/TrackArray', 'copad_msgs/msg/LaneMap',
            'copad_msgs/msg/PredictionArray', 'copad_msgs/msg/TrafficLightArray'} <= names
    store = typestore()
    assert names <= set(store.types)


def test_rclpy_to_rosbags_and_back_is_identical():
    arrays = sample_tracks()
    msg = convert.arrays_to_track_array(arrays)
    raw = serialize_message(msg)
    store = typestore()
    bag_msg = store.deserialize_cdr(raw, 'copad_msgs/msg/TrackArray')
    assert convert.track_array_to_arrays(bag_msg).equals(arrays)
    # Reverse: a rosbags-built message serialises to bytes rclpy reads to the same values.
    bag_built = convert.arrays_to_track_array(arrays, convert.rosbags_factory())
    raw2 = store.serialize_cdr(bag_built, 'copad_msgs/msg/TrackArray')
    # (Bytes may differ only in padding, which Fast CDR leaves uninitialised; values must not.)
    assert len(bytes(raw2)) == len(bytes(raw))
    back = deserialize_message(bytes(raw2), TrackArray)
    assert convert.track_array_to_arrays(back).equals(arrays)


def test_numpy_round_trip_is_exact():
    arrays = sample_tracks(50, seed=3)
    back = convert.track_array_to_arrays(convert.arrays_to_track_array(arrays))
    assert back.equals(arrays)
    assert back.position.dtype == np.float64 and back.id.dtype == np.uint64
    empty = TrackArrays.empty(0, stamp_ns=5)
    assert convert.track_array_to_arrays(convert.arrays_to_track_array(empty)).equals(empty)


def test_prediction_round_trip_rclpy_and_rosbags():
    rng = np.random.default_rng(1)
    n, k, t = 3, 6, 50
    p = PredictionArrays(stamp_ns=10**18, frame_id='map', time_step_ns=100_000_000, model='copad:x',
                         track_id=np.arange(n, dtype=np.uint64), type=np.ones(n, np.uint8),
                         sub_type=np.ones(n, np.uint8),
                         probability=np.full((n, k), 1 / k, np.float32),
                         positions=rng.normal(419000, 10, (n, k, t, 2)),
                         scales=rng.uniform(0.1, 2, (n, k, t, 2)))
    for factory in (None, convert.rosbags_factory()):
        back = convert.prediction_array_to_arrays(convert.arrays_to_prediction_array(p, factory))
        np.testing.assert_array_equal(back.positions, p.positions)
        np.testing.assert_array_equal(back.scales, p.scales)
        np.testing.assert_array_equal(back.probability, p.probability)
        assert back.time_step_ns == p.time_step_ns and back.model == 'copad:x'
    p.scales = None
    back = convert.prediction_array_to_arrays(convert.arrays_to_prediction_array(p))
    assert back.scales is None


def test_lane_map_round_trip():
    from copad_dataset.scene import LaneSegmentData
    lanes = [LaneSegmentData('a', np.array([[1.0, 2.0], [3.0, 4.5]]), True, 'LEFT', True,
                             'CITY_DRIVING', 'b', None, ['x'], ['y', 'z'])]
    back = convert.lane_map_to_lanes(convert.lanes_to_lane_map(lanes, 'hdmap4'))
    assert back[0].lane_id == 'a' and back[0].turn_direction == 'LEFT'
    np.testing.assert_array_equal(back[0].centerline, lanes[0].centerline)
    assert back[0].l_neighbor_id == 'b' and back[0].r_neighbor_id is None
    assert back[0].successors == ['y', 'z']
    lanes[0].turn_direction = 'SIDEWAYS'
    with pytest.raises(MessageConversionError, match='turn_direction'):
        convert.lanes_to_lane_map(lanes, 'hdmap4')


def test_traffic_lights_round_trip():
    msg = convert.lights_to_msg(7, [[1.0, 2.0]], [0.5], ['lane1'], [['RED', 'GREEN', '']],
                                [[3.0, 30.0, -1.0]])
    d = convert.lights_msg_to_arrays(msg)
    assert d['color'].tolist() == [['RED', 'GREEN', 'UNKNOWN']]
    np.testing.assert_array_equal(d['remaining'], [[3.0, 30.0, -1.0]])
    with pytest.raises(ValueError, match='colour'):
        convert.lights_to_msg(7, [[1.0, 2.0]], [0.5], ['l'], [['PURPLE', '', '']], [[0, 0, 0]])


@pytest.mark.parametrize('field,value,expected', [
    ('position', ('x', float('nan')), r'tracks\[2\]\.position\.x: not finite'),
    ('velocity', ('y', float('inf')), r'tracks\[2\]\.velocity\.y: not finite'),
    ('heading', None, r'tracks\[2\]\.heading: not finite'),
    ('type', 77, r'tracks\[2\]\.type: unknown value 77'),
    ('tag', 9, r'tracks\[2\]\.tag: unknown value 9'),
])
def test_bad_input_names_the_field(field, value, expected):
    msg = convert.arrays_to_track_array(sample_tracks())
    t = msg.tracks[2]
    if field == 'heading':
        t.heading = float('nan')
    elif isinstance(value, tuple):
        setattr(getattr(t, field), value[0], value[1])
    else:
        setattr(t, field, value)
    with pytest.raises(MessageConversionError, match=expected):
        convert.track_array_to_arrays(msg)
    # Lenient mode passes the value through for the node's sanitiser to repair or drop.
    lenient = convert.track_array_to_arrays(msg, strict=False)
    assert len(lenient) == 5


def test_wrong_covariance_length_is_an_error_in_the_rosbags_world():
    store = typestore()
    msg = convert.arrays_to_track_array(sample_tracks(), convert.rosbags_factory())
    msg.tracks[1].covariance = np.zeros(9)
    with pytest.raises(MessageConversionError, match=r'tracks\[1\]\.covariance: has 9 values'):
        convert.track_array_to_arrays(msg)
    assert store


def test_prediction_with_ragged_modes_is_rejected():
    p = PredictionArrays(0, 'map', 100_000_000, 'cv', np.zeros(1, np.uint64), np.zeros(1, np.uint8),
                         np.zeros(1, np.uint8), np.full((1, 2), 0.5, np.float32),
                         np.zeros((1, 2, 4, 2)))
    msg = convert.arrays_to_prediction_array(p)
    msg.agents[0].modes[1].positions = msg.agents[0].modes[1].positions[:3]
    with pytest.raises(MessageConversionError, match=r'agents\[0\]\.modes\[1\]\.positions: 3 points'):
        convert.prediction_array_to_arrays(msg)


def test_track_arrays_to_view_inverts_view_to_track_arrays():
    from copad_dataset.scene import ViewTracks
    from copad_msgs_py.dataset import track_arrays_to_view, view_to_track_arrays
    view = ViewTracks(
        timestamp=np.array([10.0, 10.0, 10.1]), track_id=np.array(['5', '7', '5']),
        obj_type=np.array(['VEHICLE', 'PEDESTRIAN', 'VEHICLE']),
        sub_type=np.array(['CAR', 'PEDESTRIAN', 'CAR']), tag=np.array(['AV', 'AGENT_3', 'AV']),
        position=np.array([[419000.1, 4730000.2, 1.0], [419001.0, 4730001.0, 0.5],
                           [419001.1, 4730000.2, 1.0]]),
        size=np.ones((3, 3)), heading=np.array([0.1, 0.2, 0.3]), velocity=np.ones((3, 2)))
    back = track_arrays_to_view(view_to_track_arrays(view, codes.SOURCE_VEHICLE))
    np.testing.assert_array_equal(back.position, view.position)
    assert back.track_id.tolist() == ['5', '7', '5'] and back.tag.tolist() == ['AV', 'AGENT_3', 'AV']
    assert back.obj_type.tolist() == view.obj_type.tolist()
    assert back.car_side_id.tolist() == ['5', '7', '5'] and back.road_side_id.tolist() == ['', '', '']
