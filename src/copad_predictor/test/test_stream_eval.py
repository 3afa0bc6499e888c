"""stream_eval: recorded predictions vs a bag's ground truth, on a hand-made stream."""
import numpy as np

from copad_msgs_py.arrays import NO_TRACK, PredictionArrays, TrackArrays
from copad_predictor.stream_eval import GroundTruth, evaluate

S = 100_000_000
T0 = 10**18


def gt_stream(n_steps=100, t0=T0):
    frames = []
    for k in range(n_steps):
        a = TrackArrays.empty(2, stamp_ns=t0 + k * S)
        a.id[:] = [100, 200]                        # true agent ids
        a.position[:, 0] = [k * 1.0, 50.0]          # agent 100 moves 10 m/s, 200 stands
        a.tag[:] = [2, 0]                           # 100 is the TARGET_AGENT
        a.vehicle_track_id[:] = [7, NO_TRACK]       # 200 only seen by the roadside
        a.roadside_track_id[:] = [NO_TRACK, 31]
        frames.append(a)
    return frames


def fused_stream(n_steps=100, t0=T0):
    frames = []
    for k in range(n_steps):
        a = TrackArrays.empty(2, stamp_ns=t0 + k * S)
        a.id[:] = [1, 2]
        a.vehicle_track_id[:] = [7, NO_TRACK]
        a.roadside_track_id[:] = [NO_TRACK, 31]
        frames.append(a)
    return frames


def prediction(stamp, err):
    traj = np.zeros((2, 6, 50, 2))
    k49 = (stamp - T0) // S
    traj[0, :, :, 0] = k49 + np.arange(1, 51)      # perfect for agent 1 ...
    traj[0, 1:, :, 1] = 10.0                        # ... except modes 1-5, 10 m off
    traj[1, :, :, 0] = 50.0 + err                   # agent 2: all modes err m off
    return PredictionArrays(stamp, 'map', S, 'test', np.array([1, 2], np.uint64),
                            np.ones(2, np.uint8), np.ones(2, np.uint8),
                            np.full((2, 6), 1 / 6, np.float32), traj)


def test_official_stamp_and_metrics_by_hand():
    gt = GroundTruth(gt_stream() + gt_stream(t0=T0 + 20 * 10**9))   # two scenes
    assert gt.official_stamps() == [T0 + 49 * S, T0 + 20 * 10**9 + 49 * S]
    preds = [prediction(T0 + 49 * S, err=3.0), prediction(T0 + 10 * S, err=99.0)]
    res = evaluate(preds, fused_stream(), gt_stream())
    assert res['frames'] == 1                                    # only the official stamp counts
    assert res['target'] == {'minADE': 0.0, 'minFDE': 0.0, 'MR': 0.0, 'count': 1}
    assert res['all']['count'] == 2
    assert np.isclose(res['all']['minFDE'], 1.5) and np.isclose(res['all']['MR'], 0.5)


def test_future_does_not_cross_a_scene_boundary():
    stream = gt_stream(60)                                        # scene cut after 6 s
    gt = GroundTruth(stream)
    pos, valid = gt.future(T0 + 49 * S, 100)
    assert valid.sum() == 10 and gt.official_stamps() == []
    res = evaluate([prediction(T0 + 49 * S, 0.0)], fused_stream(60), stream, stamps='all')
    assert res['all']['count'] == 0
