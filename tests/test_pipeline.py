"""The sample bag through both nodes (separate processes, isolated domain), as a user runs them."""
import time

import pytest

from copad_msgs_py.diagnostics import FUSION_STATUS
from copad_testing import (assert_every_agent_predicted, assert_probabilities_sum_to_one,
                           pid_exists, play_bag, start_fusion, start_predictor)
from copad_testing.assertions import stamp_ns

pytestmark = [pytest.mark.integration, pytest.mark.slow]
VEHICLE, ROADSIDE = '/v2x/vehicle/tracks', '/v2x/infrastructure/tracks'


def test_sample_bag_cooperative_then_roadside_silenced(ros_isolation, ros_client):
    from copad_msgs.msg import PredictionArray, TrackArray
    from diagnostic_msgs.msg import DiagnosticArray
    from visualization_msgs.msg import MarkerArray
    preds = ros_client.collect('/v2x/predictions', PredictionArray)
    fused = ros_client.collect('/v2x/fused/tracks', TrackArray)
    markers = ros_client.collect('/v2x/predictions/markers', MarkerArray)
    diag = ros_client.collect('/diagnostics', DiagnosticArray)
    fusion = start_fusion(ros_isolation, {'diagnostics_period_s': 0.25})
    predictor = start_predictor(ros_isolation)          # the shipped checkpoint
    ros_client.wait_for_publishers('/v2x/predictions', timeout=30)
    ros_client.wait_for_publishers('/v2x/fused/tracks', timeout=30)
    time.sleep(1.0)

    # 12 s of the bag with both sources, then the rest with the roadside stream silenced
    first = play_bag(ros_isolation, rate=2.0, duration=12.0)
    assert first.popen.wait(60) == 0, first.output()
    n_coop = len(preds.messages)
    assert n_coop > 0
    silent = play_bag(ros_isolation, rate=2.0, start=12.0,
                      topics=[VEHICLE, '/v2x/map', '/v2x/traffic_lights'], name='play_vehicle_only')
    degraded = diag.wait_for(1, timeout=30, predicate=lambda m: any(
        s.name == FUSION_STATUS and 'roadside silent' in s.message for s in m.status),
        what='degraded mode reported by copad_fusion')
    assert degraded
    assert silent.popen.wait(60) == 0, silent.output()
    time.sleep(1.0)
    assert len(preds.messages) > n_coop + 50          # predictions kept coming without roadside

    p, f = preds.messages, fused.messages
    checked = assert_every_agent_predicted(p, f)
    assert checked == len(p)
    assert_probabilities_sum_to_one(p)
    fused_stamps = {stamp_ns(m) for m in f}
    assert {stamp_ns(m) for m in p} <= fused_stamps
    fused_ids = {t.id for m in f for t in m.tracks}
    assert {a.track_id for m in p for a in m.agents} <= fused_ids
    assert any(len(m.agents) > 5 for m in p)
    assert markers.messages and len(markers.messages[-1].markers) > 1
    model = p[-1].model
    assert model.startswith('copad:') or model == 'constant_velocity'
    for proc in (fusion, predictor):
        assert ros_isolation.processes.stop(proc) == 0, proc.output()
        assert not pid_exists(proc.pid)
