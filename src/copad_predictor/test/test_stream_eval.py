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


# --- scenes from the bag metadata, same frames for every method, counts ----------------------

from copad_predictor.stream_eval import (R_INCOMPLETE, R_NO_AGENT, R_NO_VEH_ID,  # noqa: E402
                                         R_NOT_PREDICTED, assign_scenes, compare)


def scene_meta(t0, steps=100, sid='s'):
    return {'scene_id': sid, 'stamp_start_ns': t0, 'stamp_end_ns': t0 + (steps - 1) * S}


def test_overlapping_scenes_come_from_the_metadata():
    # Two 10 s windows of one recording, the second starting 5 s into the first, played one after
    # the other: the stamps go back at the boundary. In the second window agent 100 is 1 km away,
    # so a future read from the wrong window is obvious.
    a = gt_stream(100, T0)
    b = gt_stream(100, T0 + 50 * S)
    for f in b:
        f.position[0, 0] += 1000.0
    scenes = [scene_meta(T0, sid='A'), scene_meta(T0 + 50 * S, sid='B')]
    gt = GroundTruth(a + b, scenes)
    assert gt.scene_source.startswith('bag metadata')
    assert gt.official() == [(0, T0 + 49 * S), (1, T0 + 99 * S)]
    pos, valid = gt.future(T0 + 99 * S, 100, scene=1)
    assert valid.all() and pos[0, 0] == 1000.0 + 50       # B's agent (B's step 50)
    pos, valid = gt.future(T0 + 90 * S, 100, scene=0)
    assert valid.sum() == 9 and pos[0, 0] == 91.0         # A ends; B's frames are not A's
    # back-to-back scenes without a stamp jump: only the metadata separates them
    c = gt_stream(200, T0)
    assert len(GroundTruth(c).official()) == 1
    two = GroundTruth(c, [scene_meta(T0, sid='C'), scene_meta(T0 + 100 * S, sid='D')])
    assert two.official() == [(0, T0 + 49 * S), (1, T0 + 149 * S)]


def test_assign_scenes_in_recorded_order():
    scenes = [scene_meta(T0, sid='A'), scene_meta(T0 + 50 * S, sid='B')]
    stamps = [T0 + k * S for k in (0, 60, 99, 50, 60, 149)] + [T0 + 500 * S]
    assert assign_scenes(stamps, scenes) == [0, 0, 0, 1, 1, 1, -1]


def test_compare_scores_every_method_on_the_same_frames():
    gt = gt_stream() + gt_stream(t0=T0 + 20 * 10**9)
    fused = fused_stream() + fused_stream(t0=T0 + 20 * 10**9)
    t1, t2 = T0 + 49 * S, T0 + 20 * 10**9 + 49 * S
    good = [prediction(t1, err=0.0), prediction(t2, err=0.0)]
    node = [prediction(t1, err=3.0)]                     # the node skipped the second scene
    res = compare({'node': node, 'cv': good}, fused, gt)
    fr = res['evaluation_frames']
    assert fr == {'wanted': 2, 'no_fused_frame': 0, 'left_out': 1,
                  'skipped_by': {'node': 1, 'cv': 0}, 'scored': 1}
    assert res['methods']['node']['all']['count'] == res['methods']['cv']['all']['count'] == 2
    assert res['methods']['cv']['all']['minFDE'] == 0.0
    assert np.isclose(res['methods']['node']['all']['minFDE'], 1.5)
    # alone, the cv stream would have been scored on both scenes
    assert compare({'cv': good}, fused, gt)['methods']['cv']['all']['count'] == 4
    for g in ('target', 'all'):
        assert res['scored'][g] + sum(res['dropped'][g].values()) == res['candidates'][g]


def test_agents_not_predicted_by_every_method_are_dropped_and_counted():
    t = T0 + 49 * S
    full = prediction(t, 0.0)
    only_one = PredictionArrays(t, 'map', S, 'node', full.track_id[:1], full.type[:1],
                                full.sub_type[:1], full.probability[:1], full.positions[:1])
    res = compare({'node': [only_one], 'cv': [full]},
                  fused_stream(), gt_stream())
    assert res['candidates'] == {'target': 1, 'all': 2}
    assert res['scored'] == {'target': 1, 'all': 1}
    assert res['dropped']['all'] == {R_NOT_PREDICTED: 1}


def test_vehicle_side_truth_and_drop_reasons():
    # vehicle view: track 7 (the TARGET_AGENT), lost at steps 80-89; roadside-only 31 unseen
    veh = []
    for k in range(100):
        seen = not 80 <= k < 90
        a = TrackArrays.empty(1 if seen else 0, stamp_ns=T0 + k * S)
        if seen:
            a.id[:] = [7]
            a.position[:, 0] = [k * 1.0 + 0.5]             # vehicle-side: 0.5 m off the truth
            a.tag[:] = [2]
        veh.append(a)
    res = compare({'m': [prediction(T0 + 49 * S, 0.0)]}, fused_stream(), veh,
                  truth='vehicle-side')
    assert res['truth'] == 'vehicle-side' and 'vehicle-side' in res['ground_truth']
    assert res['candidates'] == {'target': 1, 'all': 2}
    assert res['dropped']['all'] == {R_NO_VEH_ID: 1, R_INCOMPLETE: 1}
    m = res['methods']['m']['target']
    assert m['count'] == 1 and np.isclose(m['minADE'], 0.5)   # over the 40 known future steps
    assert res['dropped']['target'] == {}
    gtres = compare({'m': [prediction(T0 + 49 * S, 0.0)]}, fused_stream(), gt_stream())
    assert R_NO_AGENT not in gtres['dropped']['all'] and gtres['scored']['all'] == 2


def test_per_class_rows_use_the_truth_type():
    gt = gt_stream()
    for f in gt:
        f.type[:] = [1, 3]                                 # VEHICLE, PEDESTRIAN
    res = compare({'m': [prediction(T0 + 49 * S, 3.0)]}, fused_stream(), gt)
    pc = res['methods']['m']['per_class']['all']
    assert pc['vehicles']['count'] == 1 and pc['pedestrians']['count'] == 1
    assert pc['pedestrians']['minFDE'] == 3.0 and pc['vehicles']['minFDE'] == 0.0
    d = res['methods']['m']['details']['all']
    assert d['stationary_count'] == 1                      # agent 200 stands still
    assert d['stationary_median_best_fd'] == 3.0


def test_demo_prints_paths_outside_the_repository(tmp_path):
    from pathlib import Path

    from copad_testing import load_module
    root = Path(__file__).resolve().parents[3]
    demo = load_module(root / 'tools' / 'demo.py', 'copad_demo')
    assert demo.shown(tmp_path / 'x.log') == (tmp_path / 'x.log').resolve()
    assert demo.shown(root / 'build' / 'demo') == Path('build/demo')
