"""copad-bag record: play -> record round trip, atomic output, --duration / --type."""
import time

import pytest

from copad_bag import topics as T
from copad_bag.reader import Bag
from copad_testing.isolation import wait_until

pytestmark = pytest.mark.integration

RECORDED = (T.MAP, T.CLOCK, T.VEHICLE_TRACKS, T.ROADSIDE_TRACKS, T.GROUND_TRUTH_TRACKS)


def test_play_record_round_trip(ros_isolation, tiny_bag, tmp_path):
    out = tmp_path / 'rec' / 'round'
    rec = ros_isolation.processes.python('recorder', ['-m', 'copad_bag.cli', 'record', *RECORDED,
                                                      '-o', str(out)])
    assert wait_until(lambda: 'waiting for' in rec.output(), 20), rec.output()
    player = ros_isolation.processes.python('player', [
        '-m', 'copad_bag.cli', 'play', str(tiny_bag), '--rate', '5', '--topics', *RECORDED,
        '--wait-for-subscribers', '1'])
    assert player.popen.wait(timeout=40) == 0, player.output()
    assert 'still fewer than' not in player.output(), player.output()
    with Bag(tiny_bag) as bag:
        expected = {t: [r.data for r in bag.raw([t])] for t in RECORDED}
    time.sleep(0.3)
    assert not out.exists()                  # still being written: only under the temp name
    assert any(p.name.startswith('.round.partial-') for p in out.parent.iterdir())
    assert ros_isolation.processes.stop(rec) == 0, rec.output()      # SIGTERM: finish the bag
    assert 'recorded' in rec.output() and 'Traceback' not in rec.output()
    assert [p.name for p in out.parent.iterdir()] == ['round']
    assert sorted(p.name for p in out.iterdir()) == ['metadata.yaml', 'round_0.mcap']
    with Bag(out) as bag:
        got = {t: [r.data for r in bag.raw([t])] for t in RECORDED}
        times = [r.bag_ns for r in bag.raw()]
        types = {t: m.msgtype for t, m in bag.topics.items()}
        map_qos = bag.topics[T.MAP].qos
    for topic in RECORDED:
        assert len(got[topic]) == len(expected[topic]), topic
        for g, e in zip(got[topic], expected[topic]):
            # The same bytes, in order; Fast DDS pads the CDR payload to a multiple of 4.
            assert g[:len(e)] == e and g[len(e):] == bytes(len(g) - len(e)), topic
            assert len(g) == len(e) + (-len(e)) % 4, topic
    assert types == {t: T.TOPIC_TYPES[t] for t in RECORDED}
    # Receive time as bag time (system clock, now-ish), in order.
    assert times == sorted(times) and abs(times[-1] - time.time_ns()) < 60e9
    # The latched map was recorded as latched, so playing the recording latches it again.
    assert map_qos and all(q.durability.name == 'TRANSIENT_LOCAL' for q in map_qos)


def test_record_duration_type_and_errors(ros_isolation, tmp_path, cli):
    out = tmp_path / 'rec' / 'quiet'
    t0 = time.monotonic()
    r = cli('record', '/nobody', '/typed', '--type', '/typed=std_msgs/msg/String',
            '--duration', '1', '-o', out.parent / 'quiet.mcap')
    assert r.returncode == 0, r.stderr
    assert 1.0 <= time.monotonic() - t0 < 20
    assert 'recording /typed [std_msgs/msg/String]' in r.stderr
    assert 'never subscribed' in r.stdout and '/nobody' in r.stdout
    # rosbag2 naming, as convert: -o quiet.mcap is the folder quiet/ holding quiet_0.mcap
    assert f'into {out} ' in r.stdout
    assert sorted(p.name for p in out.parent.iterdir()) == ['quiet']
    assert sorted(p.name for p in out.iterdir()) == ['metadata.yaml', 'quiet_0.mcap']
    with Bag(out) as bag:
        assert bag.topics['/typed'].count == 0 and bag.message_count == 0
    r = cli('record', '/typed', '-o', out, '--duration', '1')
    assert r.returncode == 1 and 'exists already' in r.stderr
    r = cli('record', '/x', '--type', 'x=std_msgs', '-o', tmp_path / 'y')
    assert r.returncode != 0 and "bad --type 'x=std_msgs'" in r.stderr
    r = cli('record', '/x', '--type', '/x=nope_msgs/msg/Nothing', '-o', tmp_path / 'y')
    assert r.returncode == 1 and 'nope_msgs/msg/Nothing' in r.stderr
    assert not (tmp_path / 'y').exists()
