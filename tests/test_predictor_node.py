"""copad-predictor-node as a separate process, fed hand-made fused frames."""
import numpy as np
import pytest

from copad_testing import pid_exists

pytestmark = pytest.mark.integration
STEP = 100_000_000
T0 = 1_626_155_000 * 10**9


def fused_frame(k, ids, *, frame_id='map', x0=419000.0):
    from copad_msgs_py.arrays import TrackArrays
    from copad_msgs_py.convert import arrays_to_track_array
    ids = np.asarray(ids, np.uint64)
    a = TrackArrays.empty(len(ids), stamp_ns=T0 + k * STEP, frame_id=frame_id)
    a.id[:] = ids
    a.source[:] = 3
    a.type[:] = 1
    a.sub_type[:] = 1
    a.position[:, 0] = x0 + 1.0 * k          # 10 m/s along x
    a.position[:, 1] = 4730000.0 + 4.0 * np.arange(len(ids))
    a.velocity[:, 0] = 10.0
    a.size[:] = (4.5, 1.9, 1.6)
    return arrays_to_track_array(a)


def start_predictor(ros_isolation, *extra):
    return ros_isolation.processes.start(
        'predictor', ['copad-predictor-node', '--ros-args', '-p', 'checkpoint:=none', *extra])


def test_cv_fallback_predicts_every_agent_and_stops_on_sigterm(ros_isolation, ros_client):
    from copad_msgs.msg import PredictionArray, TrackArray
    from visualization_msgs.msg import MarkerArray
    preds = ros_client.collect('/v2x/predictions', PredictionArray)
    markers = ros_client.collect('/v2x/predictions/markers', MarkerArray)
    pub = ros_client.publisher('/v2x/fused/tracks', TrackArray)
    node = start_predictor(ros_isolation)
    ros_client.wait_for_subscribers(pub, timeout=20)
    for k in range(5):
        pub.publish(fused_frame(k, [11, 12, 13]))
        import time
        time.sleep(0.1)
    got = preds.wait_for(1, timeout=10, predicate=lambda m: len(m.agents) == 3)
    last = got[-1]
    assert sorted(a.track_id for a in last.agents) == [11, 12, 13]
    for agent in last.agents:
        assert len(agent.modes) == 6
        assert all(len(m.positions) == 50 for m in agent.modes)
        assert abs(sum(m.probability for m in agent.modes) - 1.0) < 1e-5
    # constant velocity: 10 m/s -> 5 s later 50 m ahead of the last observed position
    stamps = {(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) for m in preds.messages}
    assert stamps <= {T0 + k * STEP for k in range(5)}
    markers.wait_for(1, timeout=5)
    assert ros_isolation.processes.stop(node) == 0, node.output()
    assert not pid_exists(node.pid)
