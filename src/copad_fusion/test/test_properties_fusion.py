"""Property-based tests (hypothesis) of the fusion cores: input validation and the online core
under random frames with random stamps (huge gaps, duplicates, backwards), non-finite and huge
values and duplicate ids. Invariants: nothing raises, every output number is finite, covariances
are symmetric PSD, and the state never exceeds its caps.

Profiles: ``ci`` (default: derandomized, so CI is stable; ~seconds) and ``long``
(``COPAD_HYPOTHESIS_PROFILE=long``, 10x the examples; ``make fuzz`` uses it).
"""
import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from copad_fusion.config import FusionConfig
from copad_fusion.online import OnlineFusion
from copad_fusion.tracks import TrackBatch
from copad_fusion.validation import sanitize

settings.register_profile('ci', max_examples=40, derandomize=True, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile('long', max_examples=400, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get('COPAD_HYPOTHESIS_PROFILE', 'ci'))

X0, Y0 = 419000.0, 4730000.0
HOSTILE = [np.nan, np.inf, -np.inf, 1e39, -1e39, 1e308, -1e308, 1e-300, 0.0, -0.0]
CFG = FusionConfig.from_dict({'caps': {'max_tracks_per_frame': 24, 'max_fused_tracks': 30,
                                       'max_coasting_tracks': 20}})


@st.composite
def frames(draw, max_tracks=40):
    """One TrackBatch: ids from a small pool (duplicates, re-use) or anywhere in uint64; mostly
    plausible values, some replaced by hostile ones."""
    n = draw(st.integers(0, max_tracks))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    pool = draw(st.sampled_from([8, 64, 2**64 - 1]))
    ids = rng.integers(0, pool, n, dtype=np.uint64, endpoint=True)
    pos = np.stack([X0 + rng.uniform(-50, 50, n), Y0 + rng.uniform(-50, 50, n),
                    rng.uniform(-1, 1, n)], 1)
    vel = rng.normal(0, 8, (n, 2))
    cov = np.zeros((n, 4, 4))
    kind = rng.integers(0, 3, n)
    a = rng.normal(size=(n, 4, 4)) * 0.3
    cov[kind == 1] = (a @ np.swapaxes(a, 1, 2))[kind == 1]            # PSD
    cov[kind == 2] = a[kind == 2]                                       # anything
    b = TrackBatch(ids=ids, obj_type=rng.integers(0, 7, n).astype(np.uint8),
                   sub_type=rng.integers(0, 14, n).astype(np.uint8), position=pos,
                   heading=rng.uniform(-7, 7, n), velocity=vel,
                   size=rng.uniform(-1, 6, (n, 3)), covariance=cov,
                   tag=rng.integers(0, 6, n).astype(np.uint8),
                   agent_index=rng.integers(0, 256, n).astype(np.uint8))
    if n and draw(st.booleans()):                                      # hostile values
        hostile = np.asarray(HOSTILE)
        for name in ('position', 'heading', 'velocity', 'size', 'covariance'):
            arr = getattr(b, name).reshape(-1)
            hit = rng.random(arr.size) < draw(st.sampled_from([0.02, 0.2, 1.0]))
            arr[hit] = hostile[rng.integers(0, len(hostile), int(hit.sum()))]
    return b


def stamps(n):
    """n stamps: steps forward, duplicates, backwards, huge gaps both ways, big absolute values."""
    step = st.one_of(st.just(0.1), st.just(0.0), st.floats(-0.3, 0.5), st.just(-1e3),
                     st.just(1e6), st.just(-1e9), st.floats(-1e7, 1e7))
    return st.lists(step, min_size=n, max_size=n)


def _assert_finite_psd(batch: TrackBatch, what: str):
    for name in ('position', 'heading', 'velocity', 'size', 'covariance'):
        v = getattr(batch, name)
        assert np.isfinite(v).all(), f'{what}: {name} not finite'
    c = batch.covariance
    if len(c):
        assert np.allclose(c, np.swapaxes(c, 1, 2)), f'{what}: covariance not symmetric'
        ev = np.linalg.eigvalsh(c)
        assert (ev[:, 0] >= -1e-9 * (1 + np.abs(ev[:, -1]))).all(), f'{what}: covariance not PSD'


@given(frames(), st.sampled_from(['vehicle', 'roadside']))
def test_sanitize_outputs_are_finite_bounded_and_counted(batch, source):
    with np.errstate(all='raise', under='ignore'):
        out, rep = sanitize(batch, source=source, config=CFG)
    _assert_finite_psd(out, 'sanitize')
    assert rep.n_in == len(batch) and rep.n_out == len(out) <= CFG.caps.max_tracks_per_frame
    assert rep.n_in - rep.n_out == rep.n_dropped
    assert len(np.unique(out.ids)) == len(out)
    assert (np.abs(out.position) <= CFG.caps.max_abs_position).all()
    assert (np.abs(out.velocity) <= CFG.caps.max_abs_velocity).all()
    assert (out.obj_type < 5).all() and (out.sub_type < 11).all() and (out.tag < 4).all()
    assert ((out.heading >= -np.pi) & (out.heading < np.pi)).all()


@given(st.data())
def test_online_core_invariants_under_random_streams(data):
    n = data.draw(st.integers(1, 12))
    dts = data.draw(stamps(n))
    fusion = OnlineFusion(CFG)
    t = 1.6e9
    cap = CFG.caps
    for k in range(n):
        t += dts[k]
        road, veh = data.draw(frames()), data.draw(frames())
        with np.errstate(all='raise', under='ignore'):
            if data.draw(st.booleans()):
                fusion.update_roadside(t - data.draw(st.sampled_from([0.0, 0.05, 0.4, 3.0])), road)
            f = fusion.update_vehicle(t, veh)
            tick = fusion.tick(t + data.draw(st.sampled_from([0.0, 0.6, 10.0])))
        for frame in (f, tick):
            if frame is None:
                continue
            _assert_finite_psd(frame.tracks, 'fused frame')
            k_out = len(frame)
            assert k_out <= cap.max_fused_tracks
            assert len(np.unique(frame.tracks.ids)) == k_out               # fused ids unique
            for arr in (frame.source, frame.vehicle_id, frame.has_vehicle, frame.roadside_id,
                        frame.has_roadside):
                assert len(arr) == k_out
            assert set(frame.vehicle_id[frame.has_vehicle].tolist()) <= set(veh.ids.tolist())
        # bounded state: output tracks + coasting ones, whatever the stamps and ids did
        assert fusion.num_tracks <= cap.max_fused_tracks + cap.max_coasting_tracks
        for name in ('_vid', '_hv', '_rid', '_hr', '_seen', '_pos', '_vel', '_typ'):
            assert len(getattr(fusion, name)) == fusion.num_tracks
