"""copad-predictor-node as a separate process, fed hand-made fused frames (copad_testing)."""
import time

import numpy as np
import pytest

from copad_msgs_py.diagnostics import PREDICTION_STATUS
from copad_testing.assertions import stamp_ns
from copad_testing import (predictor_topics, wait_predictor_ready,
                           assert_every_agent_predicted, assert_probabilities_sum_to_one,
                           make_tracks, pid_exists, publish_frames, start_predictor,
                           straight_line_frames)

pytestmark = pytest.mark.integration
STEP = 100_000_000
T0 = 1_626_155_000 * 10**9


def test_cv_fallback_predicts_every_agent_then_stops_on_sigterm(ros_isolation, ros_client):
    t = predictor_topics(ros_client, markers=True)
    node = start_predictor(ros_isolation, {'checkpoint': 'none', 'marker_rate_hz': 100.0})
    wait_predictor_ready(ros_client, t)
    frames = straight_line_frames(6, [11, 12, 13], source=3)
    publish_frames(t['pub'], frames)
    # the prediction of the last frame (a fixed 0.3 s wait for it failed once under CI load)
    t['preds'].wait_for(1, timeout=10, predicate=lambda m: len(m.agents) == 3
                        and stamp_ns(m) == stamp_ns(frames[-1]))
    preds = t['preds'].messages
    assert_every_agent_predicted(preds, frames)
    assert_probabilities_sum_to_one(preds)
    last = preds[-1]
    assert stamp_ns(last) == stamp_ns(frames[-1])
    assert last.model == 'constant_velocity'
    # 10 m/s along x: the 50th point (5 s) lies 50 m ahead of the last observed position
    end = last.agents[0].modes[0].positions[-1]
    assert abs(end.x - (frames[-1].tracks[0].position.x + 50.0)) < 1e-6
    t['markers'].wait_for(1, timeout=5)
    m = t['markers'].messages[-1].markers
    assert m[0].action == m[0].DELETEALL and len(m) == 1 + 3 * 6
    assert ros_isolation.processes.stop(node) == 0, node.output()
    assert not pid_exists(node.pid)


def test_bad_messages_on_every_input_do_not_stop_the_node(ros_isolation, ros_client):
    from copad_msgs.msg import LaneMap, TrafficLightArray
    from copad_msgs_py.diagnostics import values_of
    t = predictor_topics(ros_client, markers=True)
    from copad_testing.ros import LATCHED_QOS
    map_pub = ros_client.publisher('/v2x/map', LaneMap, LATCHED_QOS)
    light_pub = ros_client.publisher('/v2x/traffic_lights', TrafficLightArray)
    node = start_predictor(ros_isolation, {'checkpoint': 'none', 'diagnostics_period_s': 0.2,
                                           'max_agents': 512})
    wait_predictor_ready(ros_client, t)
    ros_client.wait_for_subscribers(map_pub, timeout=10)
    ros_client.wait_for_subscribers(light_pub, timeout=10)
    good = straight_line_frames(20, [1, 2], source=3)
    publish_frames(t['pub'], good[:5])
    nan = make_tracks(T0 + 5 * STEP, [1, 2], [[np.nan, 0.0], [419000.5, 4730008.0]], source=3)
    publish_frames(t['pub'], [nan])
    huge = make_tracks(T0 + 6 * STEP, np.arange(10_000), np.zeros((10_000, 2)) + 419000.0, source=3)
    publish_frames(t['pub'], [huge])
    t['pub'].publish(b'\x00\x01 definitely not a TrackArray')   # malformed bytes on the wire
    bad_map = LaneMap()
    from copad_msgs.msg import LaneSegment
    bad_map.lanes = [LaneSegment(id='x', turn_direction=99)]
    map_pub.publish(bad_map)
    lights = TrafficLightArray()
    from copad_msgs.msg import TrafficLight
    lights.lights = [TrafficLight(colors=[9, 9, 9])]
    light_pub.publish(lights)
    publish_frames(t['pub'], good[7:])
    t['preds'].wait_for(1, timeout=10, predicate=lambda m: stamp_ns(m) == T0 + 19 * STEP
                        and len(m.agents) == 2)
    assert node.alive(), node.output()
    # the map and the lights are refused on their own subscriptions, maybe after the last frame
    name = PREDICTION_STATUS
    t['diag'].wait_for(1, timeout=10, what='both refusals counted', predicate=lambda m: (
        name in values_of(m) and int(values_of(m)[name].get('bad_map', 0)) >= 1
        and int(values_of(m)[name].get('bad_lights', 0)) >= 1))
    time.sleep(0.3)           # one more diagnostics period: a second refusal would show now
    values = values_of(t['diag'].messages[-1])[name]
    assert int(values['dropped_tracks']) >= 1 + (10_000 - 512)   # the NaN track and the cap
    assert int(values['bad_map']) == 1 and int(values['bad_lights']) == 1
    # the node's own Fast DDS profile (dds_profile.py): large predictions over shared memory
    assert values['dds_profile'].startswith('fastdds_large_messages.xml'), values['dds_profile']
    assert ros_isolation.processes.stop(node) == 0


def test_parameters_change_behaviour(ros_isolation, ros_client, tmp_path):
    t = predictor_topics(ros_client, markers=True)
    params = tmp_path / 'predictor.yaml'
    params.write_text('copad_predictor:\n  ros__parameters:\n    publish_markers: false\n'
                      '    checkpoint: none\n')
    node = start_predictor(ros_isolation, {'min_history_steps': 8}, params_file=params)
    wait_predictor_ready(ros_client, t)
    frames = straight_line_frames(12, [5], source=3)
    publish_frames(t['pub'], frames)
    got = t['preds'].wait_for(1, timeout=10, predicate=lambda m: len(m.agents) == 1)
    first = min(got, key=stamp_ns)
    # -p min_history_steps:=8: nothing predicted before the 8th frame
    early = [len(m.agents) for m in t['preds'].messages if stamp_ns(m) < stamp_ns(frames[7])]
    assert early and not any(early), early
    assert stamp_ns(first) == stamp_ns(frames[7])
    # params file: publish_markers false
    assert t['markers'].messages == []
    assert ros_isolation.processes.stop(node) == 0
