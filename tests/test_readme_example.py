"""Example: my stack publishes vehicle tracks; CoPAD must predict every agent."""
from copad_testing import (assert_every_agent_predicted, assert_probabilities_sum_to_one,
                           publish_frames, start_fusion, start_predictor, straight_line_frames)


def test_copad_predicts_my_vehicle_tracks(ros_isolation, ros_client):
    from copad_msgs.msg import PredictionArray, TrackArray
    predictions = ros_client.collect('/v2x/predictions', PredictionArray)
    fused = ros_client.collect('/v2x/fused/tracks', TrackArray)
    tracks = ros_client.publisher('/v2x/vehicle/tracks', TrackArray)
    start_fusion(ros_isolation)
    start_predictor(ros_isolation)               # the shipped checkpoint
    ros_client.wait_for_subscribers(tracks, timeout=20)
    ros_client.wait_for_publishers('/v2x/predictions', timeout=20)
    ros_client.wait_for_subscriptions('/v2x/fused/tracks', count=2, timeout=20)  # predictor + us
    ros_client.wait_for_diagnostics('copad_fusion', 'copad_predictor')  # both nodes spinning

    publish_frames(tracks, straight_line_frames(30, ids=[1, 2, 3]))

    predictions.wait_for(1, timeout=15, predicate=lambda m: len(m.agents) == 3)
    assert_every_agent_predicted(predictions.messages, fused.messages)
    assert_probabilities_sum_to_one(predictions.messages)
