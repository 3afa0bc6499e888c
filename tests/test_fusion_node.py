"""copad-fusion-node as a separate process: fused output, degraded mode, bad and hostile input."""
import time

import numpy as np
import pytest

from copad_msgs_py.diagnostics import FUSION_STATUS
from copad_testing import pid_exists
from copad_testing.ros import latest_status_values

pytestmark = pytest.mark.integration
STEP = 100_000_000
T0 = 1_626_155_000 * 10**9


def tracks(k, ids, *, source, dx=0.0, frame_id='map', n=None):
    from copad_msgs_py.arrays import TrackArrays
    from copad_msgs_py.convert import arrays_to_track_array
    ids = np.asarray(ids, np.uint64)
    a = TrackArrays.empty(len(ids), stamp_ns=T0 + k * STEP, frame_id=frame_id)
    a.id[:] = ids
    a.source[:] = source
    a.type[:] = 1
    a.sub_type[:] = 1
    a.position[:, 0] = 419000.0 + 1.0 * k + dx
    a.position[:, 1] = 4730000.0 + 8.0 * np.arange(len(ids))
    a.velocity[:, 0] = 10.0
    a.size[:] = (4.5, 1.9, 1.6)
    return arrays_to_track_array(a, strict=False)


@pytest.fixture
def fusion(ros_isolation, ros_client):
    from copad_msgs.msg import TrackArray
    from diagnostic_msgs.msg import DiagnosticArray
    out = ros_client.collect('/v2x/fused/tracks', TrackArray)
    diag = ros_client.collect('/diagnostics', DiagnosticArray)
    veh = ros_client.publisher('/v2x/vehicle/tracks', TrackArray)
    road = ros_client.publisher('/v2x/infrastructure/tracks', TrackArray)
    node = ros_isolation.processes.start('fusion', ['copad-fusion-node', '--ros-args', '-p',
                                                    'diagnostics_period_s:=0.2'])
    ros_client.wait_for_subscribers(veh, timeout=20)
    ros_client.wait_for_subscribers(road, timeout=20)
    ros_client.wait_for_publishers('/v2x/fused/tracks', timeout=20)
    time.sleep(0.5)   # let the node's publisher match our subscription too
    return dict(out=out, diag=diag, veh=veh, road=road, node=node, iso=ros_isolation)


def stamp_of(m):
    return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec


def test_fuses_pairs_degrades_on_silent_roadside_and_survives_bad_input(fusion):
    from copad_msgs.msg import Track
    out, veh, road, node = fusion['out'], fusion['veh'], fusion['road'], fusion['node']
    for k in range(10):
        road.publish(tracks(k, [501, 502, 503], source=2, dx=0.4))
        veh.publish(tracks(k, [1, 2, 3], source=1))
        time.sleep(0.1)
    msgs = out.wait_for(10, timeout=10)
    last = msgs[-1]
    assert stamp_of(last) == T0 + 9 * STEP
    fused = [t for t in last.tracks if t.source == Track.SOURCE_FUSED]
    assert len(fused) == 3
    pairs = {(t.vehicle_track_id, t.roadside_track_id) for t in fused}
    assert pairs == {(1, 501), (2, 502), (3, 503)}
    # fused position lies between the two sources (vehicle x, roadside x + 0.4)
    x = sorted(t.position.x for t in fused)
    assert all(419009.0 < v < 419009.4 for v in x)
    # fused ids are stable across frames
    ids_first = {t.id for t in msgs[5].tracks}
    assert ids_first == {t.id for t in last.tracks}

    # roadside goes silent: fusion continues on the vehicle side and reports degraded mode
    out.clear()
    for k in range(10, 30):
        veh.publish(tracks(k, [1, 2, 3], source=1))
        time.sleep(0.1)
    got = out.wait_for(15, timeout=10)
    assert all(len(m.tracks) == 3 for m in got[-5:])
    assert all(t.source == Track.SOURCE_VEHICLE for t in got[-1].tracks)
    v = fusion['diag'].wait_for(1, timeout=5, predicate=lambda m: any(
        s.name == FUSION_STATUS and 'roadside silent' in s.message for s in m.status))
    assert v

    # bad and hostile input: NaN, absurd sizes, duplicates, empty, wrong frame, future stamp,
    # 10,000 tracks, a flood; the node keeps running and says why
    bad = tracks(30, [1, 2, 3], source=1)
    bad.tracks[0].position.x = float('nan')
    bad.tracks[1].size.x = -3.0
    # (spaced by 50 ms: the flood guard would otherwise drop them before they are inspected)
    for msg, pub in ((bad, veh), (tracks(31, [7, 7, 8], source=1), veh), (tracks(32, [], source=1), veh),
                     (tracks(33, [1], source=1, frame_id='odom'), veh),
                     (tracks(33 + 10**4, [1], source=1), veh),
                     (tracks(34, np.arange(10_000), source=2), road),
                     (tracks(35, [501, 502], source=2), road),
                     (tracks(36, [501, 502], source=2, dx=300.0), road)):   # roadside teleport
        pub.publish(msg)
        time.sleep(0.05)
    for i in range(300):                       # ~1 kHz flood on the vehicle topic
        veh.publish(tracks(35, [1, 2, 3], source=1))
        time.sleep(0.001)
    time.sleep(1.0)
    for k in range(40, 45):
        veh.publish(tracks(k, [1, 2, 3], source=1))
        time.sleep(0.1)
    out.wait_for(1, timeout=10, predicate=lambda m: stamp_of(m) == T0 + 44 * STEP)
    assert node.alive(), node.output()
    fusion['diag'].wait_for(1, timeout=5, predicate=lambda m: any(
        kv.key == 'rate_limited' and int(kv.value) > 0 for s in m.status for kv in s.values))
    values = latest_status_values(fusion['diag'], FUSION_STATUS)
    assert int(values['dropped_messages']) >= 2          # wrong frame id, future stamp
    assert int(values['dropped_tracks']) >= 2            # NaN, negative size, duplicates, cap
    assert int(values['rate_limited']) > 0
    assert int(values['reason.truncated']) >= 10_000 - 512       # bounded work: capped, reported
    assert int(values['reason.nonfinite_position']) >= 1
    assert int(values['reason.duplicate_id']) >= 1
    assert int(values['reason.bad_size']) >= 1                   # repaired, not dropped
    assert int(values.get('reason.teleport', 0)) + int(values.get('reason.overspeed', 0)) >= 2  # untrusted

    # stamps going backwards (a bag loop) reset the state; fused output goes on
    out.clear()
    for k in range(3):
        veh.publish(tracks(k, [1, 2, 3], source=1))
        time.sleep(0.1)
    out.wait_for(1, timeout=10, predicate=lambda m: stamp_of(m) == T0 + 2 * STEP)
    fusion['diag'].wait_for(1, timeout=10, what='the reset counted', predicate=lambda m: any(
        kv.key == 'resets' and int(kv.value) >= 1 for s in m.status for kv in s.values))
    assert fusion['iso'].processes.stop(node) == 0
    assert not pid_exists(node.pid)


def _set_params(ros_client, node_name, **values):
    """SetParameters service call; returns the list of SetParametersResult."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    cli = ros_client.node.create_client(SetParameters, f'/{node_name}/set_parameters')
    assert cli.wait_for_service(timeout_sec=10)
    params = []
    for name, v in values.items():
        pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v) \
            if isinstance(v, str) else ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                      double_value=float(v))
        params.append(Parameter(name=name, value=pv))
    fut = cli.call_async(SetParameters.Request(parameters=params))
    deadline = time.monotonic() + 10
    while not fut.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert fut.done(), 'set_parameters did not answer'
    ros_client.node.destroy_client(cli)
    return fut.result().results


def _peak_rss_mb(pid):
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmHWM:'):
                return int(line.split()[1]) / 1024
    return float('nan')


def _assert_valid_output(msgs):
    bad = []
    for m in msgs:
        for t in m.tracks:
            nums = [t.position.x, t.position.y, t.position.z, t.heading, t.velocity.x,
                    t.velocity.y, t.size.x, t.size.y, t.size.z, *t.covariance]
            c = np.asarray(t.covariance, np.float64).reshape(4, 4)
            if not np.isfinite(nums).all() or not np.allclose(c, c.T) \
                    or np.linalg.eigvalsh(c)[0] < -1e-9 * (1 + np.abs(c).max()):
                bad.append((stamp_of(m), t.id, nums))
    assert not bad, f'{len(bad)} invalid fused tracks, first: {bad[0]}'


def test_parameters_huge_values_and_claimed_lengths(fusion, ros_client):
    """Issue 12 rows: rate/frame parameters over the network, finite but huge values, a LaneMap
    and a TrackArray whose sequence length fields claim 2^22 elements."""
    import struct

    from rclpy.serialization import serialize_message

    from copad_msgs.msg import LaneMap
    from copad_msgs_py.convert import lanes_to_lane_map
    from copad_testing.ros import LATCHED_QOS
    out, veh, road, node = fusion['out'], fusion['veh'], fusion['road'], fusion['node']
    # 1. parameters over the network: refused with a one-line reason, the node keeps its value
    for value in (0.0, -1.0, float('nan'), float('inf'), 1e308, 1e-300):
        (res,) = _set_params(ros_client, 'copad_fusion', max_vehicle_rate_hz=value)
        assert not res.successful, value
        assert 'max_vehicle_rate_hz' in res.reason and '[1, 10000] Hz' in res.reason
        assert '\n' not in res.reason
    (res,) = _set_params(ros_client, 'copad_fusion', frame_id='')
    assert not res.successful and 'frame_id' in res.reason and 'non-empty' in res.reason
    (res,) = _set_params(ros_client, 'copad_fusion', max_vehicle_rate_hz=40.0)
    assert res.successful

    # 2. finite but huge values on both inputs
    for k in range(8):
        v = tracks(k, [1, 2, 3, 4], source=1)
        r = tracks(k, [501, 502, 503, 504], source=2, dx=0.4)
        for msg in (v, r):
            msg.tracks[1].position.x = 1e39
            msg.tracks[2].velocity.x = 1e308
            msg.tracks[3].covariance = np.full(16, 1e308)
        road.publish(r)
        veh.publish(v)
        time.sleep(0.1)
    msgs = out.wait_for(8, timeout=10)
    _assert_valid_output(msgs)
    assert any(len(m.tracks) >= 2 for m in msgs)

    # 3. a 4 MiB LaneMap whose lanes length field says 2^22; 4. a TrackArray claiming 2^22 tracks
    hwm0 = _peak_rss_mb(node.pid)
    lm = serialize_message(lanes_to_lane_map([], 'hostile'))
    lm = bytearray(lm[:-4]) + struct.pack('<I', 2**22) + bytes(4 * 2**20)
    map_pub = ros_client.publisher('/v2x/map', LaneMap, LATCHED_QOS)
    ros_client.wait_for_subscribers(map_pub, timeout=20)
    map_pub.publish(bytes(lm))
    ta = bytearray(serialize_message(tracks(9, [1], source=1)))
    struct.pack_into('<I', ta, 20, 2**22)
    veh.publish(bytes(ta) + bytes(2**20))
    time.sleep(0.5)

    # valid input after all of it: valid fused output again
    out.clear()
    for k in range(20, 25):
        road.publish(tracks(k, [501, 502], source=2, dx=0.4))
        veh.publish(tracks(k, [1, 2], source=1))
        time.sleep(0.1)
    # (a roadside frame of a stamp may first give a roadside-only frame while the vehicle side
    # counts as silent; the vehicle frame of the same stamp then gives the fused pairs)
    got = out.wait_for(1, timeout=10, predicate=lambda m: stamp_of(m) == T0 + 24 * STEP and
                       {t.source for t in m.tracks} == {3}, what='fused pairs again')
    _assert_valid_output(got)
    assert node.alive(), node.output()
    # the 4 MiB map travels (and is refused) on its own subscription: wait for both counts,
    # not only the track one (CI run of stop 17 read the diagnostics before the map's)
    fusion['diag'].wait_for(1, timeout=15, predicate=lambda m: {
        'reason.too_many_tracks', 'reason.bad_map'} <= {
        kv.key for s in m.status for kv in s.values})
    values = latest_status_values(fusion['diag'], FUSION_STATUS)
    assert int(values['reason.position_out_of_range']) >= 8
    assert int(values['reason.velocity_out_of_range']) + int(values['reason.overspeed']) >= 8
    assert int(values['reason.bad_covariance']) >= 8
    assert int(values['reason.parameter_refused']) == 7
    assert int(values['reason.bad_map']) >= 1 and int(values['reason.too_many_tracks']) >= 1
    assert int(values.get('reason.output_invalid', 0)) == 0      # the input checks caught all
    assert _peak_rss_mb(node.pid) - hwm0 < 100                 # was ~1.2 GB for that map
    log = node.output()
    assert 'lanes: claims 4194304 elements, at most 100000 allowed' in log
    assert 'tracks: claims 4194304 elements' in log
    assert 'position_out_of_range=1' in log and 'bad_covariance=1' in log   # said why


def test_bad_parameter_at_start_up_is_one_line_without_traceback(ros_isolation):
    for arg, expect in (('gate.max_distance:=.nan',
                         'parameter gate.max_distance = nan refused: must be a finite number in '
                         '(0, 1000] m'),
                        ('max_vehicle_rate_hz:=1e-300', 'max_vehicle_rate_hz'),
                        ("frame_id:=''", 'frame_id'),
                        ('caps.max_tracks_per_frame:=0', 'caps.max_tracks_per_frame')):
        p = ros_isolation.processes.start('bad_' + arg.split(':')[0],
                                          ['copad-fusion-node', '--ros-args', '-p', arg])
        assert p.popen.wait(30) == 2, p.output()
        text = p.output().strip()
        assert 'Traceback' not in text and expect in text, text
        assert len(text.splitlines()) == 1, text
