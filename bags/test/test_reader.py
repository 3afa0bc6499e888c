"""copad_bag.reader: ROS-free access to bags (used by the evaluation tools)."""
import numpy as np
import pytest

from copad_bag import topics as T
from copad_bag.bagio import BagError, atomic_bag_writer
from copad_bag.reader import (Bag, read_predictions, read_track_arrays, track_table)
from copad_msgs_py import convert
from copad_msgs_py.arrays import PredictionArrays
from copad_msgs_py.typestore import typestore


def test_track_table_is_one_row_per_track_and_frame(tiny_bag):
    frames = read_track_arrays(tiny_bag, T.VEHICLE_TRACKS)
    table = track_table(tiny_bag, T.VEHICLE_TRACKS)
    n = sum(len(a) for _, a in frames)
    assert n > 0 and all(len(v) == n for v in table.values())
    assert table['position'].shape == (n, 3) and table['covariance'].shape == (n, 4, 4)
    k = len(frames[0][1])
    np.testing.assert_array_equal(table['position'][:k], frames[0][1].position)
    assert (table['stamp_ns'][:k] == frames[0][1].stamp_ns).all()
    assert (np.diff(table['bag_ns']) >= 0).all() and table['frame'][-1] == len(frames) - 1


def test_single_storage_file_and_errors(tiny_bag, tmp_path):
    with Bag(tiny_bag / 'tiny_0.mcap') as bag:        # the storage file alone also opens
        assert bag.topics[T.VEHICLE_TRACKS].count == 60
    with pytest.raises(BagError, match='bag not found'):
        Bag(tmp_path / 'nothing')
    junk = tmp_path / 'junk'
    junk.mkdir()
    with pytest.raises(BagError, match=r'junk: cannot open as a rosbag2 bag'):
        Bag(junk)
    with Bag(tiny_bag) as bag, pytest.raises(BagError, match=r'no topic\(s\) /v2x/nope'):
        list(bag.messages(['/v2x/nope']))


def test_predictions_read_back(tmp_path):
    """A recorded /v2x/predictions topic reads back to the same PredictionArrays."""
    rng = np.random.default_rng(0)
    store = typestore()
    f = convert.rosbags_factory(store)
    sent = []
    for k in range(3):
        n, modes, t = 2, 6, 30
        p = PredictionArrays(
            stamp_ns=1_626_247_374_900_000_000 + k * 100_000_000, frame_id='map',
            time_step_ns=100_000_000, model='copad:test', track_id=np.array([5, 2**63 + 9],
                                                                            np.uint64),
            type=np.array([1, 3], np.uint8), sub_type=np.array([1, 5], np.uint8),
            probability=np.full((n, modes), 1 / modes, np.float32),
            positions=rng.normal([419849.0, 4730993.0], 10, (n, modes, t, 2)),
            scales=rng.uniform(0.1, 2, (n, modes, t, 2)))
        sent.append(p)
    out = tmp_path / 'pred'
    with atomic_bag_writer(out) as w:
        conn = w.add_connection(T.PREDICTIONS, T.PREDICTION_ARRAY, typestore=store)
        for i, p in enumerate(sent):
            w.write(conn, p.stamp_ns + 20_000_000, store.serialize_cdr(
                convert.arrays_to_prediction_array(p, f), T.PREDICTION_ARRAY))
    assert sorted(p.name for p in out.iterdir()) == ['metadata.yaml', 'pred_0.mcap']
    got = read_predictions(out)
    assert [ts for ts, _ in got] == [p.stamp_ns + 20_000_000 for p in sent]
    for (_, g), p in zip(got, sent):
        assert g.stamp_ns == p.stamp_ns and g.model == 'copad:test'
        np.testing.assert_array_equal(g.track_id, p.track_id)
        np.testing.assert_array_equal(g.positions, p.positions)
        np.testing.assert_array_equal(g.scales, p.scales)


def test_qos_translation_for_replay():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    latched = T.to_rclpy_qos([T.LATCHED_QOS])
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL and latched.depth == 1
    assert latched.reliability == ReliabilityPolicy.RELIABLE
    default = T.to_rclpy_qos([])
    assert default.reliability == ReliabilityPolicy.RELIABLE
    assert default.durability == DurabilityPolicy.VOLATILE and default.depth == T.PLAY_DEPTH
    mixed = T.to_rclpy_qos([T.LATCHED_QOS, T.make_qos(reliable=False, depth=5)])
    assert mixed.reliability == ReliabilityPolicy.BEST_EFFORT
    assert mixed.durability == DurabilityPolicy.VOLATILE
    # Round trip through rclpy's profile (what the recorder stores for a discovered publisher).
    assert T.from_rclpy_qos(latched) == T.LATCHED_QOS
