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


def test_stray_storage_file_is_not_part_of_the_bag(tiny_bag, tmp_path, cli):
    """A bag folder holding a copy of ANOTHER bag's .mcap (same topic, other messages): only the
    files metadata.yaml lists are read (Bag, copad-bag info, repair); a listed file that is
    missing is an error naming it; without metadata.yaml every storage file is (repair)."""
    import shutil

    from copad_bag import mcapio
    from copad_bag.repair import find_storage
    store = typestore()
    own = read_track_arrays(tiny_bag, T.VEHICLE_TRACKS)
    other = tmp_path / 'other'                        # another bag: same topic, later bag times
    with Bag(tiny_bag) as bag, atomic_bag_writer(other) as w:
        conn = w.add_connection(T.VEHICLE_TRACKS, T.TRACK_ARRAY, typestore=store)
        for r in list(bag.raw([T.VEHICLE_TRACKS]))[:5]:
            w.write(conn, r.bag_ns + 10**12, r.data)
    bag_dir = tmp_path / 'tiny'
    shutil.copytree(tiny_bag, bag_dir)
    stray = bag_dir / 'another_0.mcap'                # sorts before tiny_0.mcap
    shutil.copy(other / 'other_0.mcap', stray)
    assert mcapio.storage_files(bag_dir) == [stray, bag_dir / 'tiny_0.mcap']

    with Bag(bag_dir) as bag:
        assert bag.ignored_files == [stray]
        assert [p.name for p in bag._storage_files()] == ['tiny_0.mcap']
        assert sum(1 for _ in bag.raw()) == bag.message_count
    got = read_track_arrays(bag_dir, T.VEHICLE_TRACKS)
    assert [ts for ts, _ in got] == [ts for ts, _ in own] and len(got) == 60
    assert find_storage(bag_dir) == [bag_dir / 'tiny_0.mcap']

    quiet = cli('info', bag_dir, '--check')
    assert quiet.returncode == 0, quiet.stderr
    assert 'another_0' not in quiet.stdout and 'all' in quiet.stdout
    loud = cli('info', bag_dir, '--verbose')
    assert loud.returncode == 0 and 'ignored another_0.mcap: not listed in metadata.yaml' in \
        loud.stdout

    (bag_dir / 'tiny_0.mcap').unlink()                # the listed file gone, the stray kept
    with pytest.raises(BagError, match=r'storage file tiny_0\.mcap, listed in its metadata\.yaml '
                                       r'\(relative_file_paths\), is missing'):
        Bag(bag_dir)
    with pytest.raises(BagError, match=r'tiny_0\.mcap, listed .* is missing'):
        find_storage(bag_dir)

    (bag_dir / 'metadata.yaml').unlink()              # a crashed recording: all files it holds
    assert find_storage(bag_dir) == [stray]
    with pytest.raises(mcapio.IncompleteBag, match='no metadata.yaml'):
        Bag(bag_dir)


def test_split_bag_files_with_their_own_channel_ids(tiny_bag, tmp_path):
    """A bag of two storage files (rosbag2 splits, both listed in metadata.yaml) whose channel ids
    differ: each file's messages are read with its own channel table (each file's reader once
    looked its ids up in the last file's table: KeyError or messages under the wrong topic)."""
    import shutil

    from ruamel.yaml import YAML
    store = typestore()
    other = tmp_path / 'other'                        # one topic only: its channel id is 1
    with Bag(tiny_bag) as bag, atomic_bag_writer(other) as w:
        conn = w.add_connection(T.VEHICLE_TRACKS, T.TRACK_ARRAY, typestore=store)
        for r in list(bag.raw([T.VEHICLE_TRACKS]))[:5]:
            w.write(conn, r.bag_ns + 10**12, r.data)
        counts = {t: m.count for t, m in bag.topics.items()}
    bag_dir = tmp_path / 'tiny'
    shutil.copytree(tiny_bag, bag_dir)
    shutil.copy(other / 'other_0.mcap', bag_dir / 'tiny_1.mcap')
    yaml = YAML(typ='safe')
    meta = yaml.load((bag_dir / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    info['relative_file_paths'] = ['tiny_0.mcap', 'tiny_1.mcap']
    info['message_count'] += 5
    info['duration']['nanoseconds'] += 10**12
    for t in info['topics_with_message_count']:
        if t['topic_metadata']['name'] == T.VEHICLE_TRACKS:
            t['message_count'] += 5
    with open(bag_dir / 'metadata.yaml', 'w') as f:
        yaml.dump(meta, f)

    with Bag(bag_dir) as bag:
        assert [s.path for s in bag._mcap] == [str(bag_dir / 'tiny_0.mcap'),
                                               str(bag_dir / 'tiny_1.mcap')]
        assert {ch.topic for ch in bag._mcap[1].channels.values()} == {T.VEHICLE_TRACKS}
        got = {}
        for r in bag.raw():
            got[r.topic] = got.get(r.topic, 0) + 1
        assert got == {**counts, T.VEHICLE_TRACKS: counts[T.VEHICLE_TRACKS] + 5}
    frames = read_track_arrays(bag_dir, T.VEHICLE_TRACKS)
    assert len(frames) == counts[T.VEHICLE_TRACKS] + 5
    assert (np.diff([ts for ts, _ in frames]) >= 0).all()
