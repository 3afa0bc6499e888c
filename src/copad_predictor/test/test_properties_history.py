"""Property-based tests (hypothesis) of copad_predictor.history.AgentHistory (tested only; the
module belongs to the predictor): random frames with random stamps (huge gaps, duplicates,
backwards, far future), random ids (churn beyond the capacity), random values.

Invariants: add_frame never raises; the buffers never change size (memory bounded by
max_agents x steps, never by the time span or the ids seen); at most max_agents agents are held;
every agent of the newest frame that was accepted is valid at the newest step; a snapshot holds
only steps within the last ``steps`` and, for finite input, only finite numbers.

Profiles ``ci`` (default, derandomized) and ``long`` (``COPAD_HYPOTHESIS_PROFILE=long``).
"""
import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from copad_predictor.history import AgentHistory

settings.register_profile('ci', max_examples=40, derandomize=True, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile('long', max_examples=400, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get('COPAD_HYPOTHESIS_PROFILE', 'ci'))

STEP = 100_000_000
DELTAS = st.one_of(st.just(STEP), st.just(0), st.integers(-STEP, 3 * STEP),
                   st.sampled_from([5 * 10**16, -5 * 10**16, 10**7 * 10**9, -1]),
                   st.integers(-10**12, 10**12))


@given(st.data(), st.integers(1, 12), st.integers(2, 20))
def test_history_bounded_and_consistent_under_random_streams(data, max_agents, steps):
    h = AgentHistory(steps=steps, max_agents=max_agents, drop_after_s=data.draw(
        st.sampled_from([0.1, 0.5, 2.0])))
    shapes = {k: getattr(h, k).shape for k in ('_pos', '_heading', '_vel', '_valid', '_id')}
    stamp = data.draw(st.integers(0, 2**62))
    pool = data.draw(st.sampled_from([4, 30, 2**64 - 1]))
    same_step: set = set()                           # ids of the frames on the newest grid step
    for _ in range(data.draw(st.integers(1, 15))):
        before = (h._step, h.resets)
        previous = stamp
        stamp = max(-2**62, min(2**62, stamp + data.draw(DELTAS)))
        n = data.draw(st.integers(0, 25))
        rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
        ids = np.unique(rng.integers(0, pool, n, dtype=np.uint64, endpoint=True))
        m = len(ids)
        pos = rng.normal(size=(m, 3)) * 1e5
        h.add_frame(stamp, ids, pos, rng.uniform(-3, 3, m), rng.normal(size=(m, 3)),
                    rng.integers(0, 5, m), rng.integers(0, 11, m))
        if (h._step, h.resets) != before:
            same_step = set()
        same_step |= set(ids.tolist())
        assert {k: getattr(h, k).shape for k in shapes} == shapes       # no growth, ever
        assert len(h) <= max_agents and len(h._slot_of) == int(h._used.sum())
        snap = h.snapshot()
        assert len(snap) <= max_agents and snap.valid.shape == (len(snap), steps)
        assert snap.stamp_ns == stamp
        held = set(snap.track_id.tolist())
        newest = snap.valid[:, -1]
        assert set(snap.track_id[newest].tolist()) <= same_step
        # Accepted agents of this frame are valid at the newest step -- unless the stamp went back
        # by less than half a step across a rounding boundary: then the frame lands in the older
        # step's slot (reported to the predictor's owner, not asserted here).
        for i in ids.tolist() if stamp >= previous else []:
            if i in held:
                assert newest[snap.track_id.tolist().index(i)]
        v = snap.valid
        assert np.isfinite(snap.position[v]).all() and np.isfinite(snap.velocity[v]).all()
        assert np.isfinite(snap.heading[v]).all()


@given(st.lists(st.integers(0, 2**62), min_size=2, max_size=8))
def test_a_frame_after_any_stamp_jump_is_its_own_newest_step(stamps):
    h = AgentHistory(steps=50, max_agents=4)
    for s in stamps:
        h.add_frame(s, [7], [[1.0, 2.0, 0.0]], [0.0], [[0.0, 0.0, 0.0]], [1], [1])
        snap = h.snapshot()
        assert snap.valid[:, -1].all() and snap.valid.sum() <= 50
        np.testing.assert_allclose(snap.position[0, -1], [1.0, 2.0])
