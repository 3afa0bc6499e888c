"""copad_testing.prediction_metrics: scored against the bag's ground truth and scene table."""
import json

import numpy as np

STEP = 100_000_000
T0 = 1_626_155_000 * 10**9
ORIGIN = np.array([419000.0, 4730000.0])


def _truth_xy(k: int) -> np.ndarray:
    """Agent 70 (vehicle id 7, the target) at step k: 1 m per step; in the second scene
    (k >= 100) it is another agent, 500 m away."""
    return ORIGIN + [(0.0 if k < 100 else 500.0) + (k % 100), 0.0]


def _two_scene_bag(path):
    """Ground truth of two 10 s scenes back to back in stamps (consecutive windows of one
    recording: no stamp jump between them) and the scene table copad-bag convert writes."""
    from copad_bag import topics as T
    from copad_bag.bagio import atomic_bag_writer
    from copad_msgs_py import codes, convert
    from copad_msgs_py.arrays import TrackArrays
    from copad_msgs_py.typestore import typestore
    store = typestore()
    f = convert.rosbags_factory(store)
    scenes = [dict(scene_id=sid, split='val', stamp_start_ns=T0 + k0 * STEP,
                   stamp_end_ns=T0 + (k0 + 99) * STEP, bag_start_ns=T0 + k0 * STEP,
                   bag_end_ns=T0 + (k0 + 99) * STEP, bag_minus_stamp_ns=0,
                   has_ground_truth=True) for sid, k0 in (('a', 0), ('b', 100))]
    frames = []
    with atomic_bag_writer(path) as w:
        conn = w.add_connection(T.GROUND_TRUTH_TRACKS, T.TRACK_ARRAY, typestore=store)
        for k in range(200):
            a = TrackArrays.empty(1, stamp_ns=T0 + k * STEP)
            a.id[:], a.vehicle_track_id[:] = 70, 7
            a.source[:], a.type[:], a.tag[:] = codes.SOURCE_GROUND_TRUTH, 1, codes.TAG_TARGET_AGENT
            a.position[0, :2] = _truth_xy(k)
            a.size[:] = (4.5, 1.9, 1.6)
            frames.append(a)
            w.write(conn, a.stamp_ns, store.serialize_cdr(convert.arrays_to_track_array(a, f),
                                                          T.TRACK_ARRAY))
        w.set_custom_data('copad_bag.scenes', json.dumps(scenes))
    return frames


def test_prediction_metrics_keeps_the_bags_scenes_apart(tmp_path):
    from copad_msgs_py import convert
    from copad_msgs_py.arrays import PredictionArrays
    from copad_predictor.stream_eval import evaluate
    from copad_testing import prediction_metrics
    from copad_testing.frames import make_tracks
    bag = tmp_path / 'two'
    truth = _two_scene_bag(bag)
    fused = [make_tracks(T0 + k * STEP, [7], [_truth_xy(k)]) for k in range(200)]
    # Perfect predictions at the last history step (49) of each scene.
    preds = []
    for k in (49, 149):
        future = np.array([_truth_xy(k + i) for i in range(1, 51)])
        preds.append(convert.arrays_to_prediction_array(PredictionArrays(
            stamp_ns=T0 + k * STEP, frame_id='map', time_step_ns=STEP, model='test',
            track_id=np.array([7], np.uint64), type=np.array([1], np.uint8),
            sub_type=np.array([1], np.uint8), probability=np.full((1, 6), 1 / 6, np.float32),
            positions=np.broadcast_to(future, (1, 6, 50, 2)).copy())))

    res = prediction_metrics(preds, fused, bag)
    assert res['scene_source'] == 'bag metadata (copad_bag.scenes)' and res['scenes'] == 2
    assert res['frames'] == 2
    assert res['target']['count'] == 2 and res['target']['minADE'] == 0.0
    assert res['all']['count'] == 2 and res['all']['MR'] == 0.0
    # Without the scene table the stamps show no boundary: one 20 s scene, one official frame.
    jumps = evaluate([convert.prediction_array_to_arrays(p) for p in preds],
                     [convert.track_array_to_arrays(f, strict=False) for f in fused], truth)
    assert jumps['scenes'] == 1 and jumps['frames'] == 1 and jumps['target']['count'] == 1
