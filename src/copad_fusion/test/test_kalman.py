"""Batched Kalman filter vs filterpy.kalman.KalmanFilter, step by step."""
import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from copad_fusion import kalman as kf


def _random_spd(rng, b, m, scale=1.0):
    a = rng.normal(size=(b, m, m))
    return scale * (a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(m))


def _filterpy(x, P, accel_std):
    f = KalmanFilter(dim_x=4, dim_z=4)
    f.x = x.copy()
    f.P = P.copy()
    return f


def _fp_set_dt(f, dt, accel_std):
    f.F = kf.cv_transition([dt])[0]
    q = Q_discrete_white_noise(dim=2, dt=dt, var=accel_std ** 2)       # per axis, [p, v]
    Q = np.zeros((4, 4))
    Q[np.ix_([0, 2], [0, 2])] = q
    Q[np.ix_([1, 3], [1, 3])] = q
    f.Q = Q


def test_process_noise_matches_filterpy_per_axis():
    dt, s = 0.37, 1.7
    Q = kf.cv_process_noise([dt], s)[0]
    q = Q_discrete_white_noise(dim=2, dt=dt, var=s ** 2)
    np.testing.assert_allclose(Q[np.ix_([0, 2], [0, 2])], q, atol=1e-15)
    np.testing.assert_allclose(Q[np.ix_([1, 3], [1, 3])], q, atol=1e-15)
    assert np.all(Q[np.ix_([0, 2], [1, 3])] == 0)


@pytest.mark.parametrize('model', ['position', 'position_velocity'])
def test_batched_filter_equals_filterpy_step_by_step(model):
    rng = np.random.default_rng(3)
    b, steps, accel = 7, 25, 2.0
    x = rng.normal(size=(b, 4)) * [20, 20, 5, 5]
    P = _random_spd(rng, b, 4)
    ref = [_filterpy(x[i], P[i], accel) for i in range(b)]
    H = kf.H_POSITION if model == 'position' else kf.H_POSITION_VELOCITY
    m = H.shape[0]
    for _ in range(steps):
        dt = rng.uniform(0.02, 0.5, b)                                 # per-track dt
        x, P = kf.predict_cv(x, P, dt, accel)
        z = rng.normal(size=(b, m)) * 10
        R = _random_spd(rng, b, m, 0.3)
        if model == 'position':
            x, P = kf.update_position(x, P, z, R)
        else:
            x, P = kf.update_position_velocity(x, P, z, R)
        for i, f in enumerate(ref):
            _fp_set_dt(f, dt[i], accel)
            f.predict()
            f.update(z[i], R=R[i], H=H)
            np.testing.assert_allclose(x[i], f.x, rtol=0, atol=1e-9)
            np.testing.assert_allclose(P[i], f.P, rtol=0, atol=1e-9)


def test_generic_predict_equals_block_predict():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5, 4))
    P = _random_spd(rng, 5, 4)
    dt = rng.uniform(0.0, 1.0, 5)
    a = kf.predict(x, P, kf.cv_transition(dt), kf.cv_process_noise(dt, 1.5))
    b = kf.predict_cv(x, P, dt, 1.5)
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], atol=1e-12)
    # a scalar dt (one frame) gives the same as that dt per track
    c = kf.predict_cv(x, P, 0.3, 1.5)
    d = kf.predict_cv(x, P, np.full(5, 0.3), 1.5)
    np.testing.assert_allclose(c[0], d[0], atol=1e-12)
    np.testing.assert_allclose(c[1], d[1], atol=1e-12)


def test_shared_covariance_fast_path_equals_general_path():
    rng = np.random.default_rng(2)
    b = 6
    x = rng.normal(size=(b, 4))
    z = rng.normal(size=(b, 4))
    P0 = _random_spd(rng, 1, 4)[0]
    R0 = _random_spd(rng, 1, 4, 0.5)[0]
    P = np.broadcast_to(P0, (b, 4, 4))
    R = np.broadcast_to(R0, (b, 4, 4))
    xs, Ps = kf.update(x, P, z, R, None)
    assert Ps.strides[0] == 0                                          # still one matrix
    xg, Pg = kf.update(x, np.ascontiguousarray(P), z, np.ascontiguousarray(R), None)
    np.testing.assert_allclose(xs, xg, atol=1e-12)
    np.testing.assert_allclose(Ps, Pg, atol=1e-12)
    xp, Pp = kf.predict_cv(x, P, 0.2, 2.0)
    assert Pp.strides[0] == 0
    np.testing.assert_allclose(Pp, kf.predict_cv(x, np.ascontiguousarray(P), 0.2, 2.0)[1], atol=1e-12)


def test_update_masked_only_touches_masked_rows():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(4, 4))
    P = _random_spd(rng, 4, 4)
    z = rng.normal(size=(4, 2))
    R = _random_spd(rng, 4, 2)
    mask = np.array([True, False, True, False])
    xm, Pm = kf.update_masked(x, P, z, R, kf.H_POSITION, mask)
    xa, Pa = kf.update(x, P, z, R, kf.H_POSITION)
    np.testing.assert_array_equal(xm[~mask], x[~mask])
    np.testing.assert_array_equal(Pm[~mask], P[~mask])
    np.testing.assert_allclose(xm[mask], xa[mask])
    np.testing.assert_allclose(Pm[mask], Pa[mask])


def test_update_moves_towards_measurement_and_shrinks_covariance():
    x = np.zeros((1, 4))
    P = np.eye(4)[None] * 4.0
    R = np.eye(2)[None]
    x1, P1 = kf.update_position(x, P, np.array([[5.0, 0.0]]), R)
    assert x1[0, 0] == pytest.approx(4.0)                               # 4 / (4 + 1) * 5
    assert P1[0, 0, 0] == pytest.approx(0.8)
    assert np.all(np.linalg.eigvalsh(P1[0]) > 0)
