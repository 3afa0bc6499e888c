"""Offline scene fusion (the paper's early fusion) on small hand-made scenes with known answers."""
import numpy as np

from copad_dataset.scene import Scene
from copad_fusion import kalman as kf
from copad_fusion.config import FusionConfig
from copad_fusion.offline import (fuse_scene, fusion_matches, kalman_fuse_pairs,
                                  roadside_output_ids, smooth_pairs)
from copad_fusion.synthetic import make_scene, make_view

T0 = 1626158000.0
O = np.array([419800.0, 4730900.0])          # dataset-like map coordinates


def _track(i, steps, start, vel, offset=(0.0, 0.0)):
    steps = np.asarray(steps)
    pos = O + np.asarray(start) + np.outer(0.1 * steps, vel) + np.asarray(offset)
    return [i] * len(steps), steps, pos


def _view(tracks, **kw):
    ids, steps, pos = (np.concatenate(x) for x in zip(*tracks))
    return ids, steps, pos


def _scene(veh, inf, veh_kw=None, inf_kw=None):
    vi, vs, vp = veh
    v = make_view(vi, vs, vp, t0=T0, **(veh_kw or {}))
    i = None
    if inf is not None:
        ii, is_, ip = inf
        i = make_view(ii, is_, ip, t0=T0, **(inf_kw or {}))
    return Scene(scene_id='1', split='val', vehicle=v, infrastructure=i, origin=O.copy())


ALL = np.arange(100)
HIST = np.arange(50)


def _basic_scene():
    car1 = dict(start=(0.0, 0.0), vel=(5.0, 0.0))
    car2 = dict(start=(0.0, 20.0), vel=(3.0, 0.0))
    steps_v1 = np.setdiff1d(ALL, np.arange(10, 20))             # vehicle loses car1 for 1 s
    veh = _view([_track('v1', steps_v1, offset=(0.3, 0.0), **car1),
                 _track('v2', ALL, offset=(0.0, 0.3), **car2),
                 _track('v3', ALL, start=(-40.0, 0.0), vel=(0.0, 0.0))])
    inf = _view([_track('r7', HIST, offset=(-0.3, 0.0), **car1),
                 _track('r8', HIST, offset=(0.0, -0.3), **car2),
                 _track('r9', HIST, start=(80.0, 80.0), vel=(0.0, 4.0))])
    n_v = len(veh[0])
    tags = np.where(veh[0] == 'v1', 'AV', np.where(veh[0] == 'v2', 'TARGET_AGENT', 'OTHERS'))
    vel_v = np.where(veh[0][:, None] == 'v1', [5.0, 0.0], np.where(veh[0][:, None] == 'v2', [3.0, 0.0], 0.0))
    vel_i = np.where(inf[0][:, None] == 'r7', [5.0, 0.0], np.where(inf[0][:, None] == 'r8', [3.0, 0.0], [0.0, 4.0]))
    # r9 moves north (heading pi/2) but is reported flipped by pi
    head_i = np.where(inf[0] == 'r9', -np.pi / 2, 0.0)
    assert n_v == len(tags)
    return _scene(veh, inf, veh_kw=dict(tag=tags, velocity=vel_v),
                  inf_kw=dict(velocity=vel_i, heading=head_i))


def _rows(view, track_id):
    sel = view.track_id == track_id
    return view.take(sel)


def test_matches_and_unmatched_sets():
    m = fusion_matches(_basic_scene())
    assert sorted(zip(m.vehicle_ids.tolist(), m.roadside_ids.tolist())) == [('v1', 'r7'), ('v2', 'r8')]
    assert m.unmatched_vehicle.tolist() == ['v3']
    assert m.unmatched_roadside.tolist() == ['r9']
    assert np.all(m.cost < 2.0)


def test_fused_positions_lie_between_the_sources_and_closer_to_truth():
    sc = _basic_scene()
    out = fuse_scene(sc, FusionConfig.from_dict({'offline': {'smooth': False}}))   # the filter alone
    f = _rows(out, 'v1')
    hist = f.timestamp < T0 + 4.95
    assert np.all(f.from_side[hist] == 'fused')
    steps = np.rint((f.timestamp[hist] - T0) / 0.1).astype(int)
    truth_x = O[0] + 0.5 * steps
    err = f.position[hist, 0] - truth_x
    # vehicle is +0.3 m off, roadside -0.3 m: the fused estimate is strictly between them and,
    # weighted towards the vehicle (sigma 0.3 vs 0.6), closer to truth than either source.
    assert np.all(err < 0.3) and np.all(err > -0.3)
    assert np.all(np.abs(err) < 0.3 - 1e-3)
    # With both sources and a known velocity the filter settles on the information-weighted mean
    # (before the gap, and again some time after it: the gap pulled it towards the roadside).
    steady = (steps < 10) | (steps > 40)
    expected = 0.3 * (1 / 0.09 - 1 / 0.36) / (1 / 0.09 + 1 / 0.36)
    np.testing.assert_allclose(err[steady], expected, atol=0.02)
    gap = np.isin(steps, np.arange(10, 20))
    assert np.all(np.diff(err[gap]) < 0)                      # roadside-only: drifts to -0.3
    v = f.velocity[hist]
    np.testing.assert_allclose(v[steady], [[5.0, 0.0]] * steady.sum(), atol=0.05)
    np.testing.assert_allclose(v, [[5.0, 0.0]] * len(v), atol=1.0)


def test_gaps_are_filled_from_the_other_view_with_provenance():
    out = fuse_scene(_basic_scene())
    f = _rows(out, 'v1')
    steps = np.rint((f.timestamp - T0) / 0.1).astype(int)
    gap = np.isin(steps, np.arange(10, 20))
    assert gap.sum() == 10                                    # the roadside filled the 1 s gap
    assert np.all(f.car_side_id[gap] == '') and np.all(f.road_side_id[gap] == 'r7')
    assert np.all(f.car_side_id[~gap & (steps < 50)] == 'v1')
    assert np.all(f.road_side_id[(steps < 50) & ~gap] == 'r7')
    assert np.all(f.tag == 'AV')                               # tags from the vehicle side


def test_unmatched_tracks_kept_unchanged_and_roadside_ids_prefixed():
    sc = _basic_scene()
    out = fuse_scene(sc)
    v3 = _rows(out, 'v3')
    src = _rows(sc.vehicle, 'v3')
    np.testing.assert_array_equal(v3.position, src.position)
    assert np.all(v3.from_side == 'veh') and np.all(v3.road_side_id == '')
    r9 = _rows(out, 'inf-r9')
    assert len(r9) == 50 and np.all(r9.from_side == 'inf') and np.all(r9.tag == 'OTHERS')
    np.testing.assert_array_equal(r9.position, _rows(sc.infrastructure, 'r9').position)
    np.testing.assert_allclose(r9.heading, np.pi / 2)         # un-flipped against its velocity
    assert np.all(r9.road_side_id == 'r9') and np.all(r9.car_side_id == '')
    assert set(np.unique(out.track_id)) == {'v1', 'v2', 'v3', 'inf-r9'}


def test_future_is_the_vehicle_future_unchanged():
    sc = _basic_scene()
    out = fuse_scene(sc)
    fut = out.take(out.timestamp > T0 + 4.95)
    src = sc.vehicle.take(sc.vehicle.timestamp > T0 + 4.95)
    assert np.all(fut.from_side == 'veh')
    np.testing.assert_array_equal(fut.track_id, src.track_id)
    np.testing.assert_array_equal(fut.position, src.position)
    cfg = FusionConfig()
    cfg.offline.include_future = False
    assert fuse_scene(sc, cfg).timestamp.max() < T0 + 4.95


def test_output_sorted_by_time_then_id():
    out = fuse_scene(_basic_scene())
    s = out.sorted()
    np.testing.assert_array_equal(out.timestamp, s.timestamp)
    np.testing.assert_array_equal(out.track_id, s.track_id)


def test_roadside_id_prefix_never_collides():
    ids = roadside_output_ids(np.array(['5', '6']), np.array(['inf-5', '7']))
    assert ids.tolist() == ['inf-inf-5', 'inf-inf-6']
    assert roadside_output_ids(np.array(['5']), np.array(['1'])).tolist() == ['inf-5']


def test_no_roadside_view_gives_the_vehicle_view():
    sc = _basic_scene()
    sc.infrastructure = None
    out = fuse_scene(sc)
    assert np.all(out.from_side == 'veh')
    assert len(out) == len(sc.vehicle)


def test_pair_without_a_common_anchor_scene_vs_strict():
    car = dict(start=(0.0, 0.0), vel=(5.0, 0.0))
    veh = _view([_track('v1', np.arange(5, 45), **car)])       # seen neither at 0 nor at 49
    inf = _view([_track('r1', np.arange(10, 40), offset=(0.2, 0.0), **car)])
    sc = _scene(veh, inf, veh_kw=dict(velocity=(5.0, 0.0)), inf_kw=dict(velocity=(5.0, 0.0)))
    cfg = FusionConfig()
    cfg.offline.anchor_mode = 'scene_strict'
    assert len(fusion_matches(sc, cfg).vehicle_ids) == 0       # the paper's rule alone
    cfg.offline.anchor_mode = 'scene'
    assert fusion_matches(sc, cfg).vehicle_ids.tolist() == ['v1']   # falls back to common steps


def test_stitching_absorbs_a_vehicle_id_switch():
    car = dict(start=(0.0, 0.0), vel=(5.0, 0.0))
    veh = _view([_track('v1', np.arange(0, 25), **car), _track('v5', np.arange(25, 50), **car)])
    inf = _view([_track('r1', HIST, offset=(0.2, 0.0), **car)])
    sc = _scene(veh, inf, veh_kw=dict(velocity=(5.0, 0.0)), inf_kw=dict(velocity=(5.0, 0.0)))
    out = fuse_scene(sc)
    per_step = np.unique(np.rint((out.timestamp - T0) / 0.1), return_counts=True)[1]
    assert np.all(per_step == 1)                                # one track per step: no duplicate
    assert set(out.track_id) == {'v1', 'v5'} and np.all(out.from_side == 'fused')
    cfg = FusionConfig()
    cfg.offline.stitch = False
    out = fuse_scene(sc, cfg)
    assert np.unique(np.rint((out.timestamp - T0) / 0.1), return_counts=True)[1].max() == 2


def test_class_mismatch_is_not_fused():
    veh = _view([_track('v1', HIST, start=(0.0, 0.0), vel=(1.0, 0.0))])
    inf = _view([_track('r1', HIST, start=(0.0, 0.0), vel=(1.0, 0.0))])
    sc = _scene(veh, inf, inf_kw=dict(obj_type='PEDESTRIAN', sub_type='PEDESTRIAN'))
    assert len(fusion_matches(sc).vehicle_ids) == 0
    assert set(fuse_scene(sc).from_side) == {'veh', 'inf'}


def test_kalman_fuse_pairs_equals_the_generic_filter():
    rng = np.random.default_rng(5)
    k, t = 6, 50
    cfg = FusionConfig()
    mv = rng.random((k, t)) < 0.7
    mi = rng.random((k, t)) < 0.6
    mv[0, :7] = mi[0, :7] = False                                 # starts late
    zv = rng.normal(size=(k, t, 4)) * [30, 30, 3, 3]
    zi = rng.normal(size=(k, t, 4)) * [30, 30, 3, 3]
    xs, P2 = kalman_fuse_pairs(zv, mv, zi, mi, cfg)
    nv, ni = cfg.noise.vehicle, cfg.noise.roadside
    Rv = kf.measurement_noise(nv.position_std, nv.velocity_std, k)
    Ri = kf.measurement_noise(ni.position_std, ni.velocity_std, k)
    x = np.zeros((k, 4))
    P = np.broadcast_to(np.eye(4), (k, 4, 4)).copy()
    started = np.zeros(k, bool)
    for s in range(t):
        x, P = kf.predict_cv(x, P, np.full(k, 0.1), cfg.noise.process_accel_std)
        # first measurement of a track: both sources fused statically as the initial state
        new = (mv[:, s] | mi[:, s]) & ~started
        for m, z, R in ((mv[:, s], zv[:, s], Rv), (mi[:, s], zi[:, s], Ri)):
            init = new & m & ~started
            x[init], P[init] = z[init], R[init]
            started |= init
            upd = m & started & ~init
            x, P = kf.update_masked(x, P, z, R, None, upd)
        ok = started
        np.testing.assert_allclose(xs[ok, s], x[ok], atol=1e-9)
        np.testing.assert_allclose(P2[ok, s], P[ok][:, ::2, ::2], atol=1e-9)


def test_synthetic_scene_fusion_improves_completeness_without_wrong_merges():
    sc = make_scene(7)
    m = fusion_matches(sc)
    gt = sc.ground_truth
    # every matched pair is one true agent
    for v, r in zip(m.vehicle_ids, m.roadside_ids):
        agents_v = set(gt.track_id[gt.car_side_id == v])
        agents_r = set(gt.track_id[gt.road_side_id == r])
        assert agents_v & agents_r
    assert len(m.vehicle_ids) > 10


def test_smoothing_keeps_the_last_step_and_never_makes_a_lone_measurement_worse():
    """Issue 12: at steps only one view saw, the filter alone lagged (fused RMSE worse than that
    view's raw rows in 7 of 30 copad-sim scenes); the RTS smoother uses the whole history."""
    sc = _basic_scene()
    filt = _rows(fuse_scene(sc, FusionConfig.from_dict({'offline': {'smooth': False}})), 'v1')
    smooth = _rows(fuse_scene(sc), 'v1')
    hist = smooth.timestamp < T0 + 4.95
    steps = np.rint((smooth.timestamp[hist] - T0) / 0.1).astype(int)
    err_s = smooth.position[hist, 0] - (O[0] + 0.5 * steps)
    err_f = filt.position[hist, 0] - (O[0] + 0.5 * steps)
    last = np.argmax(steps)
    np.testing.assert_allclose(smooth.position[hist][last], filt.position[hist][last], atol=1e-9)
    gap = np.isin(steps, np.arange(10, 20))                  # roadside only (raw error -0.3 m)
    assert np.all(np.abs(err_s[gap]) < 0.3 - 1e-3)
    assert np.sqrt(np.mean(err_s[gap] ** 2)) < np.sqrt(np.mean(err_f[gap] ** 2))
    assert np.all(np.abs(err_s) < 0.3)


def test_filter_unmatched_filters_one_view_tracks_like_the_fused_pairs():
    """offline.filter_unmatched: a track only one view saw goes through the same filter and
    smoother with that view alone (for a vehicle-only baseline filtered as the fused tracks);
    matched tracks, the future, ids, headings and sizes are unchanged; default off = raw."""
    rng = np.random.default_rng(4)
    noisy = _view([_track('v3', ALL, start=(-40.0, 0.0), vel=(4.0, 1.0))])
    truth = noisy[2].copy()
    noisy[2][:50] += rng.normal(scale=0.3, size=(50, 2))       # history only
    sc = _basic_scene()
    extra = make_view(*noisy, t0=T0, velocity=(4.0, 1.0))
    sc.vehicle = type(sc.vehicle).concatenate([sc.vehicle.take(sc.vehicle.track_id != 'v3'), extra])
    raw = fuse_scene(sc)
    cfg = FusionConfig.from_dict({'offline': {'filter_unmatched': True}})
    out = fuse_scene(sc, cfg)
    assert FusionConfig().offline.filter_unmatched is False
    np.testing.assert_array_equal(_rows(raw, 'v3').position, _rows(sc.vehicle, 'v3').position)
    for tid in ('v1', 'v2'):                                   # fused pairs: the same either way
        np.testing.assert_array_equal(_rows(out, tid).position, _rows(raw, tid).position)
    np.testing.assert_array_equal(out.track_id, raw.track_id)
    np.testing.assert_array_equal(out.timestamp, raw.timestamp)
    np.testing.assert_array_equal(out.heading, raw.heading)
    np.testing.assert_array_equal(out.size, raw.size)
    f3, r3 = _rows(out, 'v3'), _rows(raw, 'v3')
    hist = f3.timestamp < T0 + 4.95
    np.testing.assert_array_equal(f3.position[~hist], r3.position[~hist])   # the future: raw
    np.testing.assert_array_equal(f3.position[hist, 2], r3.position[hist, 2])
    # = kalman_fuse_pairs + smooth_pairs with the vehicle measurements alone
    g = sc.vehicle.take(sc.vehicle.track_id == 'v3').to_grid(sc.timestamps()[:50])
    z = np.concatenate([g.position[..., :2] - O, g.velocity], axis=-1)
    xs, ps = kalman_fuse_pairs(z, g.valid, np.zeros_like(z), np.zeros_like(g.valid), cfg)
    xs = smooth_pairs(xs, ps, cfg)
    np.testing.assert_allclose(f3.position[hist, :2], xs[0, :, :2] + O, atol=1e-9)
    np.testing.assert_allclose(f3.velocity[hist], xs[0, :, 2:], atol=1e-9)
    err_raw = np.sqrt(np.mean(np.sum((r3.position[hist, :2] - truth[:50]) ** 2, axis=1)))
    err_f = np.sqrt(np.mean(np.sum((f3.position[hist, :2] - truth[:50]) ** 2, axis=1)))
    assert err_f < 0.7 * err_raw
    # roadside-only: filtered too, its heading still un-flipped, its id prefixed
    r9 = _rows(out, 'inf-r9')
    assert len(r9) == 50 and np.all(r9.from_side == 'inf')
    np.testing.assert_allclose(r9.heading, np.pi / 2)
    np.testing.assert_allclose(r9.position[:, :2], _rows(raw, 'inf-r9').position[:, :2],
                               atol=1e-6)                      # noise-free constant velocity
