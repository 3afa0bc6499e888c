"""Rotated-box IoU and the PP-VIC baseline on a hand-made case."""
import numpy as np
import pytest

from copad_dataset.scene import Scene
from copad_fusion.boxes import box_corners, iou_matrix, iou_pairs, polygon_area
from copad_fusion.ppvic import ppvic_fuse, ppvic_matches
from copad_fusion.synthetic import make_view

T0 = 1626158000.0
O = np.array([419800.0, 4730900.0])


def test_box_corners_and_area():
    c = box_corners(np.array([[1.0, 2.0]]), np.array([4.0]), np.array([2.0]), np.array([np.pi / 2]))
    np.testing.assert_allclose(sorted(map(tuple, np.round(c[0], 9))),
                               sorted([(2.0, 4.0), (0.0, 4.0), (0.0, 0.0), (2.0, 0.0)]), atol=1e-9)
    assert polygon_area(c)[0] == pytest.approx(8.0)


@pytest.mark.parametrize('dx, expected', [(0.0, 1.0), (2.0, 1 / 3), (4.0, 0.0), (10.0, 0.0)])
def test_iou_shifted_boxes(dx, expected):
    c = np.array([[0.0, 0.0]]) + O
    s = np.array([[4.0, 2.0]])
    assert iou_pairs(c, s, np.zeros(1), c + [dx, 0.0], s, np.zeros(1))[0] == pytest.approx(expected)


def test_iou_rotated_and_flipped_boxes():
    c = np.zeros((1, 2))
    sq = np.array([[2.0, 2.0]])
    octagon = 8 * (np.sqrt(2) - 1)                       # square and its 45-degree rotation
    assert iou_pairs(c, sq, np.zeros(1), c, sq, np.array([np.pi / 4]))[0] == \
        pytest.approx(octagon / (8 - octagon))
    box = np.array([[4.0, 2.0]])                          # a pi flip does not change a box
    assert iou_pairs(c, box, np.array([0.3]), c, box, np.array([0.3 + np.pi]))[0] == pytest.approx(1.0)
    # contained box
    assert iou_pairs(c, np.array([[4.0, 4.0]]), np.zeros(1), c, sq, np.array([0.7]))[0] == \
        pytest.approx(4 / 16)


def test_iou_matrix_against_pairwise():
    rng = np.random.default_rng(0)
    ca, cb = rng.uniform(0, 10, (6, 2)), rng.uniform(0, 10, (5, 2))
    sa, sb = rng.uniform(1, 5, (6, 2)), rng.uniform(1, 5, (5, 2))
    ha, hb = rng.uniform(-3, 3, 6), rng.uniform(-3, 3, 5)
    m = iou_matrix(ca, sa, ha, cb, sb, hb)
    for i in range(6):
        for j in range(5):
            ref = iou_pairs(ca[i:i + 1], sa[i:i + 1], ha[i:i + 1], cb[j:j + 1], sb[j:j + 1], hb[j:j + 1])
            assert m[i, j] == pytest.approx(ref[0], abs=1e-12)
    assert np.all((m >= 0) & (m <= 1))


def _track(tid, steps, start, vel=(0.0, 0.0)):
    steps = np.asarray(steps)
    return [tid] * len(steps), steps, O + np.asarray(start) + np.outer(0.1 * steps, vel)


def _view(tracks, **kw):
    ids, steps, pos = (np.concatenate(x) for x in zip(*tracks))
    return make_view(ids, steps, pos, t0=T0, **kw)


def _scene():
    H = np.arange(50)
    gap = np.setdiff1d(np.arange(100), np.arange(10, 20))
    veh = [_track('v0', np.arange(100), (-30.0, 0.0)),            # the ego (AV)
           _track('v1', gap, (0.0, 0.0), (5.0, 0.0)),
           _track('v2', np.arange(100), (0.0, 20.0), (3.0, 0.0)),
           _track('v3', H, (0.0, -20.0)),
           _track('v4', H, (40.0, -40.0))]
    inf = [_track('r0', H, (-30.0, 4.0)),                        # ego seen 4 m off: no IoU
           _track('r1', H, (0.5, 0.0), (5.0, 0.0)),
           _track('r2', H, (0.3, 20.0), (3.0, 0.0)),
           _track('r3', [0, 1], (0.2, -20.0)),                   # only 2 frames: too few
           _track('r4', np.arange(5), (40.2, -40.0)),            # 5 of 40 common frames...
           _track('r4', np.arange(5, 40), (40.0, -46.0)),        # ... then 6 m away: < 25 %
           _track('r9', H, (80.0, 80.0))]
    ids = np.concatenate([t[0] for t in veh])
    v = _view(veh, tag=np.where(ids == 'v0', 'AV', 'OTHERS'))
    return Scene(scene_id='1', split='val', vehicle=v, infrastructure=_view(inf), origin=O.copy())


def test_ppvic_pairs_consistency_and_ego():
    m = ppvic_matches(_scene())
    assert sorted(zip(m.vehicle_ids.tolist(), m.roadside_ids.tolist())) == \
        [('v0', 'r0'), ('v1', 'r1'), ('v2', 'r2')]
    assert sorted(m.unmatched_vehicle.tolist()) == ['v3', 'v4']
    assert sorted(m.unmatched_roadside.tolist()) == ['r3', 'r4', 'r9']
    assert -m.cost[m.vehicle_ids == 'v2'][0] == 50                # matched in all 50 frames


def test_ppvic_output_rows():
    sc = _scene()
    out = ppvic_fuse(sc)
    hist = out.timestamp < T0 + 4.95
    v1 = out.take(hist & (out.track_id == 'v1'))
    assert len(v1) == 50 and np.all(v1.from_side == 'fused')
    steps = np.rint((v1.timestamp - T0) / 0.1).astype(int)
    gap = np.isin(steps, np.arange(10, 20))
    # vehicle rows kept as they are; the roadside rows fill the gap unfiltered
    np.testing.assert_allclose(v1.position[~gap, 0], O[0] + 0.5 * steps[~gap])
    np.testing.assert_allclose(v1.position[gap, 0], O[0] + 0.5 + 0.5 * steps[gap])
    assert set(np.unique(out.track_id[hist])) == {'v0', 'v1', 'v2', 'v3', 'v4', 'inf-r3', 'inf-r4',
                                                   'inf-r9'}
    assert np.all(out.from_side[out.track_id == 'inf-r9'] == 'inf')
    fut = out.take(~hist)
    assert np.all(fut.from_side == 'veh') and len(fut) == 3 * 50       # v0, v1, v2 have a future
