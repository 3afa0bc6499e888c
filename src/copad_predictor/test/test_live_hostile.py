"""LivePredictor input sanitising and the output check (issue 12: finite but huge values must
never reach an output; every published number finite, every probability set sums to 1)."""
import warnings

import numpy as np
import pytest

from copad_msgs_py.arrays import PredictionArrays, TrackArrays
from copad_predictor.inference import Forecaster
from copad_predictor.live import LivePredictor, check_prediction

S = 100_000_000
T0 = 1_626_155_000 * 10**9


def frame(k, ids, x0=419000.0, y0=4730000.0):
    ids = np.asarray(ids, np.uint64)
    a = TrackArrays.empty(len(ids), stamp_ns=T0 + k * S)
    a.id = ids
    a.position[:, 0] = x0 + k * 1.0
    a.position[:, 1] = y0 + ids.astype(float) * 4.0
    a.velocity[:, 0] = 10.0
    a.type[:] = 1
    return a


def assert_valid(p):
    assert np.isfinite(p.positions).all() and np.isfinite(p.probability).all()
    assert p.scales is None or np.isfinite(p.scales).all()
    np.testing.assert_allclose(p.probability.astype(np.float64).sum(1), 1.0, atol=1e-5)


@pytest.fixture(scope='module', params=['none', ''])
def forecaster(request):
    """Constant velocity and the shipped checkpoint."""
    f = Forecaster(request.param)
    assert f.is_fallback == (request.param == 'none'), f.problem
    return f


@pytest.mark.parametrize('field,value,reason', [
    ('position', 1e39, 'position_out_of_range'),
    ('position', 1e308, 'position_out_of_range'),
    ('velocity', 1e39, 'speed_out_of_range'),
    ('velocity', 1e308, 'speed_out_of_range'),
    ('position', np.inf, 'non_finite'),
    ('heading', np.nan, 'non_finite'),
])
def test_huge_values_never_reach_the_output(forecaster, field, value, reason):
    live = LivePredictor(forecaster, max_agents=16)
    for k in range(10):
        f = frame(k, [1, 2, 3])
        if k in (5, 6):                               # two hostile frames mid-stream
            if field == 'heading':
                f.heading[1] = value
            else:
                getattr(f, field)[1, :2] = value
            f.covariance[:] = 1e308                   # unused by the predictor: harmless
        with warnings.catch_warnings():
            warnings.simplefilter('error', RuntimeWarning)   # no overflow anywhere
            report = live.add_frame(f)
            p, fallback = live.predict()
        if k in (5, 6):
            assert report.reasons == {reason: 1} and report.dropped_tracks == 1, report
            assert reason in report.problem
        assert fallback == '', fallback
        assert_valid(p)
        checked, removed = check_prediction(p)
        assert removed == {} and len(checked) == len(p)
    assert sorted(p.track_id.tolist()) == [1, 2, 3]


def test_duplicates_and_cap_are_counted_by_reason():
    live = LivePredictor(Forecaster('none'), max_agents=2)
    f = frame(0, [1, 1, 2, 3])
    r = live.add_frame(f)
    assert r.reasons == {'duplicate_id': 1, 'over_max_agents': 1} and r.dropped_tracks == 2


def test_heading_is_wrapped():
    live = LivePredictor(Forecaster('none'))
    f = frame(0, [1])
    f.heading[:] = 1e308
    live.add_frame(f)
    h = live.history.snapshot().heading[0, -1]
    assert -np.pi <= h < np.pi


def _pred(n=3, k=6, t=50, scales=True):
    rng = np.random.default_rng(0)
    prob = rng.random((n, k)).astype(np.float32)
    prob /= prob.sum(1, keepdims=True)
    return PredictionArrays(stamp_ns=T0, frame_id='map', time_step_ns=S, model='m',
                            track_id=np.arange(n, dtype=np.uint64), type=np.ones(n, np.uint8),
                            sub_type=np.ones(n, np.uint8), probability=prob,
                            positions=rng.random((n, k, t, 2)),
                            scales=rng.random((n, k, t, 2)) if scales else None)


def test_output_check_removes_agents_that_break_the_invariant():
    p = _pred(5)
    p.positions[0, 2, 7, 1] = np.nan
    p.probability[1] = np.nan
    p.probability[2, 0] += 0.5                       # sums to 1.5
    p.scales[3, 0, 0, 0] = np.inf
    checked, removed = check_prediction(p)
    assert removed == {'non_finite_positions': 1, 'bad_probabilities': 2, 'bad_scales': 1}
    assert checked.track_id.tolist() == [4]
    assert_valid(checked)
    ok, none = check_prediction(_pred(3, scales=False))
    assert none == {} and len(ok) == 3
