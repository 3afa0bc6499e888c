"""Simulated scenes: plausible ground truth, view ids, correspondence, tags, cooperative oracle."""
import numpy as np
import pytest

from copad_dataset.scene import HISTORY_STEPS, SUB_TYPES, OBJECT_TYPES

#: Class limits: (max speed [m/s], max |acceleration| [m/s^2], max |yaw rate| [rad/s]).
LIMITS = {'CAR': (17.5, 10.0, 1.5), 'VAN': (16.0, 10.0, 1.5), 'TRUCK': (14.5, 10.0, 1.5),
          'BUS': (14.5, 10.0, 1.5), 'CYCLIST': (6.0, 10.0, 2.0), 'PEDESTRIAN': (2.6, 5.0, 3.2)}


def _tracks(view):
    """(id, row indices sorted by time) per track."""
    for tid in np.unique(view.track_id):
        idx = np.nonzero(view.track_id == tid)[0]
        yield tid, idx[np.argsort(view.timestamp[idx])]


def test_scene_shape_and_labels(scenes):
    assert len(scenes) == 4
    assert [s.split for s in scenes] == ['train'] * 3 + ['val']
    assert len({s.scene_id for s in scenes}) == 4 and all(s.scene_id.isdigit() for s in scenes)
    # Runs cycle over the junctions (a round of 3 train scenes spreads over 3 runs).
    assert len({s.intersect_id.split('#')[0] for s in scenes}) >= 2
    for s in scenes:
        for view in (s.vehicle, s.infrastructure, s.cooperative, s.ground_truth):
            stamps = np.unique(view.timestamp)
            assert len(stamps) <= 100
            assert set(view.obj_type) <= set(OBJECT_TYPES)
            assert set(view.sub_type) <= set(SUB_TYPES)
            # On the 0.1 s grid and exactly its rounded value.
            assert np.all(np.round(view.timestamp, 1) == view.timestamp)
            # Sorted by (timestamp, id).
            order = np.lexsort((view.track_id, view.timestamp))
            assert np.array_equal(order, np.arange(len(view)))
            # Projected coordinates like the real data.
            assert view.position[:, 0].min() > 4e5 and view.position[:, 1].min() > 4.7e6
        assert len(np.unique(s.ground_truth.timestamp)) == 100
        # Light runs (demand factor 0.5) at the quiet unsignalised junctions after the tiny 40 s
        # warm-up have about a dozen agents.
        assert 8 <= len(np.unique(s.ground_truth.track_id)) <= 90


def test_ground_truth_is_physically_plausible(scenes, dense_scenes):
    checked = 0
    for s in scenes + dense_scenes:
        gt = s.ground_truth
        for tid, idx in _tracks(gt):
            if len(idx) < 3:
                continue
            sub = gt.sub_type[idx[0]]
            vmax, amax, wmax = LIMITS[sub]
            t = gt.timestamp[idx]
            assert np.allclose(np.diff(t), 0.1)   # an agent is present in one block of steps
            xy = gt.position[idx, :2]
            v = np.diff(xy, axis=0) / 0.1
            a = np.diff(v, axis=0) / 0.1
            yaw = np.angle(np.exp(1j * np.diff(gt.heading[idx]))) / 0.1
            assert np.linalg.norm(v, axis=1).max() < vmax, (tid, sub)
            assert np.linalg.norm(a, axis=1).max() < amax, (tid, sub)
            assert np.abs(yaw).max() < wmax, (tid, sub)
            # The stored velocity agrees with the motion (within what 0.5 s smoothing allows).
            vel_mid = 0.5 * (gt.velocity[idx[1:], :2] + gt.velocity[idx[:-1], :2])
            assert np.median(np.linalg.norm(vel_mid - v, axis=1)) < 0.3, (tid, sub)
            checked += 1
    assert checked > 100


def test_view_ids_differ_and_match_the_ground_truth(scenes):
    for s in scenes:
        veh_ids, inf_ids = set(s.vehicle.track_id), set(s.infrastructure.track_id)
        assert veh_ids.isdisjoint(inf_ids)
        assert all(x.isdigit() for x in veh_ids | inf_ids)
        gt = s.ground_truth
        # Every view row is some ground-truth row: same time, id listed in the truth.
        for view, col, tol in ((s.vehicle, gt.car_side_id, 1.5), (s.infrastructure,
                                                                    gt.road_side_id, 2.0)):
            key = {(t, i): r for r, (t, i) in enumerate(zip(view.timestamp.tolist(),
                                                            view.track_id.tolist()))}
            seen = np.nonzero(col != '')[0]
            assert len(seen) == len(view)   # one truth row per view row, none missing
            rows = np.array([key[(gt.timestamp[r], col[r])] for r in seen])
            err = np.linalg.norm(view.position[rows, :2] - gt.position[seen, :2], axis=1)
            assert err.max() < tol
            assert np.median(err) < 0.4
            # Same class in the view and the truth.
            assert np.array_equal(view.sub_type[rows], gt.sub_type[seen])
        # The truth's own ids are SUMO's, disjoint from the views'.
        assert set(gt.track_id).isdisjoint(veh_ids | inf_ids)


def test_tags_av_and_target(scenes):
    for s in scenes:
        v = s.vehicle
        stamps = np.unique(s.ground_truth.timestamp)
        av_rows = v.tag == 'AV'
        assert av_rows.sum() == 100 and len(set(v.track_id[av_rows])) == 1
        tgt = v.tag == 'TARGET_AGENT'
        assert len(set(v.track_id[tgt])) == 1
        t = v.timestamp[tgt]
        # Seen at the last history step and through the whole future.
        assert set(stamps[HISTORY_STEPS - 1:]) <= set(t)
        assert set(v.tag) <= {'AV', 'TARGET_AGENT', 'OTHERS', 'AGENT_2', 'AGENT_3', 'AGENT_4',
                              'AGENT_5'}
        # The ground truth carries the same target, per agent.
        gt_t = s.ground_truth.tag == 'TARGET_AGENT'
        assert len(set(s.ground_truth.track_id[gt_t])) == 1
        assert set(s.ground_truth.car_side_id[gt_t]) >= set(v.track_id[tgt])
        # The origin is the AV at the last history step.
        av_h = av_rows & (v.timestamp == stamps[HISTORY_STEPS - 1])
        assert np.allclose(s.origin, v.position[av_h, :2][0])


def test_cooperative_oracle(scenes):
    for s in scenes:
        c, v, inf = s.cooperative, s.vehicle, s.infrastructure
        veh = c.from_side == 'veh'
        # All vehicle rows are kept as they are.
        vk = sorted(zip(v.timestamp.tolist(), v.track_id.tolist(), v.position[:, 0].tolist()))
        ck = sorted(zip(c.timestamp[veh].tolist(), c.track_id[veh].tolist(),
                        c.position[veh, 0].tolist()))
        assert vk == ck
        # Appended roadside rows: their agent was not seen by the vehicle at that time.
        ir = np.nonzero(c.from_side == 'inf')[0]
        assert len(ir) > 0
        assert (c.car_side_id[ir] == '').all() and (c.road_side_id[ir] != '').all()
        inf_keys = set(zip(inf.timestamp.tolist(), inf.track_id.tolist()))
        assert all((c.timestamp[r], c.road_side_id[r]) in inf_keys for r in ir)
        # No duplicate (timestamp, id) in the fused view.
        keys = list(zip(c.timestamp.tolist(), c.track_id.tolist()))
        assert len(keys) == len(set(keys))
        # Roadside tracks fused with a vehicle track carry the vehicle id.
        renamed = ir[c.track_id[ir] != c.road_side_id[ir]]
        assert set(c.track_id[renamed]) <= set(v.track_id)
        assert set(c.vic_tag) <= set(c.tag) | {''}


@pytest.mark.parametrize('field', ['vehicle', 'infrastructure'])
def test_views_are_noisy_but_close(scenes, field):
    s = scenes[0]
    view = getattr(s, field)
    assert len(view) > 100
    # Noise exists: sizes differ from the class sizes of the truth.
    gt_sizes = {tuple(x) for x in s.ground_truth.size.tolist()}
    assert sum(tuple(x) not in gt_sizes for x in view.size.tolist()) > 0.5 * len(view)
