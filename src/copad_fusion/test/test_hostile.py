"""Issue 12 regressions in the fusion core: finite but huge values, parameter ranges, bounded
state under id churn."""
import math

import numpy as np
import pytest

from copad_fusion.config import RANGES, ConfigError, FusionConfig, check_range
from copad_fusion.online import OnlineFusion
from copad_fusion.tracks import TrackBatch
from copad_fusion.validation import sanitize

X0, Y0 = 419000.0, 4730000.0


def _batch(n=4, **kw):
    pos = np.stack([X0 + 10.0 * np.arange(n), np.full(n, Y0)], 1)
    return TrackBatch.build(np.arange(1, n + 1), pos, velocity=(5.0, 0.0), **kw)


def _all_finite_psd(frame):
    t = frame.tracks
    for name in ('position', 'heading', 'velocity', 'size', 'covariance'):
        assert np.isfinite(getattr(t, name)).all(), name
    c = t.covariance
    assert np.allclose(c, np.swapaxes(c, 1, 2))
    if len(c):
        assert (np.linalg.eigvalsh(c)[:, 0] >= -1e-9).all()


@pytest.mark.parametrize('value', [1e39, 1e308, -1e308])
def test_huge_positions_are_dropped_with_a_reason(value):
    b = _batch()
    b.position[1, 0] = value
    b.position[2, 1] = value
    b.position[3, 2] = value                        # z only: repaired
    out, rep = sanitize(b, source='vehicle')
    assert rep.dropped['position_out_of_range'] == 2
    assert rep.repaired['nonfinite_z'] == 1
    assert len(out) == 2 and np.abs(out.position).max() < 1e7


def test_huge_velocity_repaired_on_trusted_and_dropped_on_untrusted_input():
    b = _batch()
    b.velocity[0] = (1e308, 0.0)
    b.velocity[1] = (0.0, -1e39)
    out, rep = sanitize(b, source='vehicle')
    assert rep.repaired['velocity_out_of_range'] == 2 and len(out) == 4
    assert np.abs(out.velocity).max() <= 5.0
    assert out.covariance[0, 2, 2] > 100.0               # velocity unknown, huge variance
    out, rep = sanitize(b, source='roadside')
    assert rep.dropped['overspeed'] == 2 and len(out) == 2


def test_huge_and_non_psd_covariances_become_unknown():
    b = _batch()
    b.covariance[0] = 1e308                              # finite, absurd
    b.covariance[1] = np.eye(4) * 1e7                    # beyond caps.max_variance
    c = np.eye(4)                                        # passes |c_ij| <= sqrt(c_ii c_jj),
    c[0, 1] = c[1, 0] = c[0, 2] = c[2, 0] = c[1, 2] = c[2, 1] = -0.9   # but not PSD
    b.covariance[2] = c
    b.covariance[3] = np.eye(4) * 0.1                    # fine
    with np.errstate(all='raise', under='ignore'):                       # no overflow warnings either
        out, rep = sanitize(b, source='vehicle')
    assert rep.repaired['bad_covariance'] == 3
    assert not out.covariance[:3].any() and np.allclose(out.covariance[3], np.eye(4) * 0.1)


@pytest.mark.parametrize('field,value', [('position', 1e39), ('position', 1e308),
                                         ('velocity', 1e39), ('velocity', 1e308),
                                         ('covariance', 1e308), ('heading', 1e308)])
def test_online_output_stays_finite_and_psd_with_huge_inputs(field, value):
    f = OnlineFusion(FusionConfig())
    for k in range(5):
        v, r = _batch(), _batch()
        r.position[:, 0] += 0.3
        for b in (v, r):
            arr = getattr(b, field)
            arr.reshape(len(b), -1)[1:3] = value
        with np.errstate(all='raise', under='ignore'):
            f.update_roadside(0.1 * k, r)
            frame = f.update_vehicle(0.1 * k, v)
        _all_finite_psd(frame)
    assert len(frame) >= 2                               # the clean tracks are still fused


def test_every_numeric_parameter_has_a_range_and_bad_values_are_refused():
    flat = FusionConfig().to_ros_params()
    numeric = [k for k, v in flat.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    assert set(numeric) <= set(RANGES), set(numeric) - set(RANGES)
    for name in numeric:
        lo, hi, lo_open, _ = RANGES[name]
        bad = [math.nan, math.inf, -math.inf, hi * 10 + 1] if isinstance(flat[name], float) \
            else [hi * 10 + 1, lo - 1]
        if isinstance(flat[name], float):
            bad.append(lo if lo_open else lo - 1.0)
        for value in bad:
            with pytest.raises(ConfigError) as e:
                FusionConfig.from_ros_params({name: value})
            msg = str(e.value)
            assert name in msg and '\n' not in msg and 'must be' in msg
    FusionConfig.from_ros_params({'gate.max_distance': 1000.0})   # the bound itself is allowed


def test_gate_nan_message_names_the_range():
    with pytest.raises(ConfigError, match=r'gate\.max_distance = nan refused: must be a finite '
                                          r'number in \(0, 1000\] m'):
        FusionConfig.from_ros_params({'gate.max_distance': float('nan')})
    with pytest.raises(ConfigError, match='non-empty'):
        FusionConfig.from_ros_params({'offline.roadside_id_prefix': ''})
    with pytest.raises(ConfigError):
        check_range('x', float('nan'))                    # an unranged float must still be finite


def test_coasting_state_is_bounded_under_id_churn_with_a_frozen_stamp():
    """Hostile frames with one repeated stamp and fresh ids every frame: max_coast never
    expires, so the state grew by every id ever seen (fusion RSS growth under a hostile mix)."""
    cfg = FusionConfig.from_dict({'caps': {'max_coasting_tracks': 300}})
    f = OnlineFusion(cfg)
    rng = np.random.default_rng(0)
    sizes = []
    for k in range(60):
        ids = rng.integers(0, 2**63, 100, dtype=np.uint64)
        pos = np.stack([X0 + rng.uniform(0, 500, 100), Y0 + rng.uniform(0, 500, 100)], 1)
        f.update_vehicle(5.0, TrackBatch.build(ids, pos))
        sizes.append(f.num_tracks)
    assert max(sizes) <= 300 + 100
    assert sizes[-1] == 400                               # full, and stays there
