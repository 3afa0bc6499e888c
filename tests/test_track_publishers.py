"""Issue 25 item 3: the predictor accepts fused tracks only from the publishers it is told
(``allowed_track_publishers``), tested with two publishers on /v2x/fused/tracks."""
import time

import pytest
import rclpy

from copad_msgs.msg import PredictionArray, TrackArray
from copad_msgs_py.diagnostics import PREDICTION_STATUS, values_of
from copad_testing import publish_frames, start_predictor, straight_line_frames, wait_until
from copad_testing.assertions import stamp_ns
from copad_testing.ros import RELIABLE_QOS

pytestmark = pytest.mark.integration
T0 = 1_626_155_000 * 10**9


def _diag(diag, pred, timeout=15.0):
    msgs = diag.wait_for(1, timeout=timeout, predicate=lambda m: PREDICTION_STATUS in values_of(m)
                         and pred(values_of(m)[PREDICTION_STATUS]))
    return values_of(msgs[-1])[PREDICTION_STATUS]


def test_frames_are_dropped_while_a_publisher_not_allowed_is_on_the_topic(ros_isolation,
                                                                           ros_client):
    from diagnostic_msgs.msg import DiagnosticArray
    preds = ros_client.collect('/v2x/predictions', PredictionArray)
    diag = ros_client.collect('/diagnostics', DiagnosticArray)
    good_node = rclpy.create_node('good_fusion', context=ros_client.context)
    good = good_node.create_publisher(TrackArray, '/v2x/fused/tracks', RELIABLE_QOS)
    node = start_predictor(ros_isolation, {'checkpoint': 'none', 'diagnostics_period_s': 0.2,
                                           'allowed_track_publishers': '/good_fusion'})
    ros_client.wait_for_subscribers(good, timeout=30)
    v = _diag(diag, lambda v: True, timeout=30)
    assert v['allowed_track_publishers'] == '/good_fusion'

    # 1. only the allowed publisher: predicted
    frames = straight_line_frames(30, [1, 2], t0_ns=T0)
    publish_frames(good, frames[:5])
    preds.wait_for(1, timeout=15, predicate=lambda m: stamp_ns(m) == stamp_ns(frames[4]))

    # 2. a second publisher joins: every frame dropped (its own and the allowed one's), counted
    evil_node = rclpy.create_node('evil', context=ros_client.context)
    evil = evil_node.create_publisher(TrackArray, '/v2x/fused/tracks', RELIABLE_QOS)
    ros_client.wait_for_subscribers(evil, timeout=30)
    time.sleep(1.0)                               # its node name reaches the predictor's graph
    publish_frames(evil, frames[5:10])
    publish_frames(good, frames[10:15])
    v = _diag(diag, lambda v: int(v['unauthorised_frames']) >= 10)
    assert v['unauthorised_publishers'] == '/evil', v
    assert int(v['unauthorised_frames']) == 10, v
    assert 'not in allowed_track_publishers: /evil' in v['last_problem'], v
    late = {stamp_ns(f) for f in frames[5:15]}
    assert not [m for m in preds.messages if stamp_ns(m) in late]

    # 3. it leaves: the allowed publisher's frames are predicted again
    evil_node.destroy_publisher(evil)
    evil_node.destroy_node()
    assert wait_until(lambda: all(i.node_name != 'evil' for i in
                                  ros_client.node.get_publishers_info_by_topic(
                                      '/v2x/fused/tracks')), timeout=15)
    time.sleep(1.0)
    publish_frames(good, frames[15:25])
    preds.wait_for(1, timeout=15, predicate=lambda m: stamp_ns(m) == stamp_ns(frames[24]))
    v = _diag(diag, lambda v: int(v['predicted']) >= 2)
    # A frame that arrives while the predictor's own graph still lists /evil is dropped too (its
    # discovery of the leave can lag this client's by more than the second above: 11 once in a
    # clean-clone run on a quiet machine); what must hold is that the gate opens again and stays
    # open: the last frame is predicted and no intruder is left.
    assert 10 <= int(v['unauthorised_frames']) <= 13 and v['unauthorised_publishers'] == '', v
    good_node.destroy_node()
    assert ros_isolation.processes.stop(node) == 0
