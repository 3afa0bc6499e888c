"""Peers with other QoS: a best-effort tracker and a volatile map publisher, as many AV stacks
have them. By default they cannot connect to the suite's reliable / latched subscriptions: the
node must say so (count, log, /diagnostics, the parameter that fixes it); with the override from
the params file they connect and the frames are fused and predicted. A bad override value stops
the node at start-up with one line."""
import time

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from copad_msgs_py.diagnostics import FUSION_STATUS
from copad_testing import (publish_frames, start_fusion, start_predictor,
                           straight_line_frames, wait_until)
from copad_testing.ros import latest_status_values

pytestmark = pytest.mark.integration
BEST_EFFORT = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
VOLATILE_MAP = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


def test_incompatible_peers_are_reported_and_the_override_connects_them(ros_isolation,
                                                                       ros_client, tmp_path):
    from copad_msgs.msg import LaneMap, PredictionArray, TrackArray
    from copad_msgs_py.convert import lanes_to_lane_map
    from diagnostic_msgs.msg import DiagnosticArray
    diag = ros_client.collect('/diagnostics', DiagnosticArray)
    fused = ros_client.collect('/v2x/fused/tracks', TrackArray)
    preds = ros_client.collect('/v2x/predictions', PredictionArray)
    tracker = ros_client.publisher('/v2x/vehicle/tracks', TrackArray, BEST_EFFORT)
    ros_client.publisher('/v2x/map', LaneMap, VOLATILE_MAP).publish(lanes_to_lane_map([], 'peer'))

    # 1. defaults: both peers are refused by DDS, and the nodes say which parameter fixes it
    fusion = start_fusion(ros_isolation, {'diagnostics_period_s': 0.2}, name='fusion_default')
    ros_client.wait_for_diagnostics('copad_fusion')
    assert wait_until(lambda: int((latest_status_values(diag, FUSION_STATUS) or {})
                      .get('reason.incompatible_qos', '0')) >= 2, 20), \
        latest_status_values(diag, FUSION_STATUS)
    v = latest_status_values(diag, FUSION_STATUS)
    assert 'qos_overrides./v2x/' in v['last_problem'] and 'not connected' in v['last_problem']
    publish_frames(tracker, straight_line_frames(5, ids=[0, 1, 2]), period_s=0.05)
    time.sleep(0.5)
    assert fused.messages == [], 'a reliable subscription took best-effort frames'
    ros_isolation.processes.stop(fusion)

    # 2. the override from the command line / params file: the tracker connects, frames flow
    #    through both nodes (the predictor's fused-tracks input overridden too, for the record)
    params = tmp_path / 'fusion.yaml'             # the form README and fusion.yaml show
    params.write_text('copad_fusion:\n  ros__parameters:\n    qos_overrides:\n'
                      '      /v2x/vehicle/tracks: {subscription: {reliability: best_effort}}\n'
                      '      /v2x/map: {subscription: {durability: volatile}}\n')
    fusion = start_fusion(ros_isolation, {'diagnostics_period_s': 0.2}, params_file=params,
                          name='fusion_override')
    predictor = start_predictor(ros_isolation, {
        'checkpoint': 'none', 'min_history_steps': 2,
        'qos_overrides./v2x/fused/tracks.subscription.depth': 5})
    ros_client.wait_for_subscribers(tracker, timeout=30)
    ros_client.wait_for_diagnostics('copad_fusion', 'copad_predictor', timeout=60)
    fused.clear()
    publish_frames(tracker, straight_line_frames(20, ids=[0, 1, 2]))
    assert wait_until(lambda: len(fused.messages) >= 10, 10), len(fused.messages)
    assert wait_until(lambda: len(preds.messages) >= 1, 20), 'no prediction'
    assert len(preds.messages[-1].agents) == 3
    assert fusion.alive() and predictor.alive()
    v = latest_status_values(diag, FUSION_STATUS)     # both peers connected this time
    assert int(v.get('reason.incompatible_qos', '0')) == 0, v
    ros_isolation.processes.stop(fusion)
    ros_isolation.processes.stop(predictor)


@pytest.mark.parametrize('node', ['copad-fusion-node', 'copad-predictor-node'])
def test_bad_qos_override_is_one_line_at_start_up(ros_isolation, node):
    arg = 'qos_overrides./v2x/map.subscription.reliability:=sometimes'
    extra = ['-p', 'checkpoint:=none'] if 'predictor' in node else []
    p = ros_isolation.processes.start('bad_qos_' + node, [node, '--ros-args', '-p', arg, *extra])
    assert p.popen.wait(60) == 2, p.output()
    text = p.output().strip()
    assert 'Traceback' not in text and '/v2x/map' in text and 'sometimes' in text, text
    assert len(text.splitlines()) == 1, text
