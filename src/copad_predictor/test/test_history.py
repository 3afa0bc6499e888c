"""AgentHistory: the predictor node's bounded 5 s buffer."""
import numpy as np

from copad_predictor.history import AgentHistory

S = 100_000_000  # 0.1 s in ns
T0 = 1_700_000_000 * 10**9


def frame(h, k, ids, x=None):
    ids = np.asarray(ids, dtype=np.uint64)
    n = len(ids)
    x = np.full(n, float(k)) if x is None else np.asarray(x, float)
    pos = np.stack([x, ids.astype(float), np.zeros(n)], 1)
    return h.add_frame(T0 + k * S, ids, pos, np.zeros(n), np.zeros((n, 2)), np.ones(n), np.ones(n))


def test_steps_are_ordered_oldest_first_and_capped_at_50():
    h = AgentHistory()
    for k in range(70):
        frame(h, k, [1, 2])
    snap = h.snapshot()
    assert snap.position.shape == (2, 50, 2) and snap.valid.all()
    np.testing.assert_array_equal(snap.position[0, :, 0], np.arange(20, 70))
    assert snap.stamp_ns == T0 + 69 * S


def test_gaps_become_missing_steps_and_jitter_snaps_to_grid():
    h = AgentHistory()
    frame(h, 0, [1])
    frame(h, 1, [1])
    frame(h, 4, [1])                      # steps 2 and 3 never came
    h.add_frame(T0 + 5 * S + 12_000_000, np.array([1], np.uint64), [[5.0, 0, 0]], [0], [[0, 0]],
                [1], [1])                 # 12 ms late: still step 5
    snap = h.snapshot()
    assert snap.valid[0, -6:].tolist() == [True, True, False, False, True, True]
    assert snap.position[0, -1, 0] == 5.0


def test_agent_that_leaves_loses_its_old_steps_and_is_dropped_later():
    h = AgentHistory(drop_after_s=1.0)
    for k in range(10):
        frame(h, k, [1, 2])
    for k in range(10, 25):
        frame(h, k, [1])                  # agent 2 left at step 9
        if k == 15:
            assert 2 in h.snapshot().track_id.tolist()
    snap = h.snapshot()
    assert snap.track_id.tolist() == [1] and len(h) == 1


def test_backwards_stamp_resets_history():
    h = AgentHistory()
    for k in range(30):
        frame(h, k, [1, 2, 3])
    assert frame(h, 3, [9]) is False      # a loop of the bag
    snap = h.snapshot()
    assert snap.track_id.tolist() == [9] and snap.valid.sum() == 1 and h.resets == 1


def test_memory_is_bounded_and_refusals_counted():
    h = AgentHistory(max_agents=4, drop_after_s=0.5)
    frame(h, 0, [1, 2, 3, 4, 5, 6])
    assert len(h) == 4 and h.refused_agents == 2
    for k in range(1, 10):                # the first four go stale, new ones get their slots
        frame(h, k, [7, 8])
    assert set(h.snapshot().track_id.tolist()) == {7, 8}
    assert h._pos.shape == (4, 50, 2)


def test_min_history_filter():
    h = AgentHistory()
    frame(h, 0, [1])
    frame(h, 1, [1, 2])
    snap = h.snapshot().with_min_history(2)
    assert snap.track_id.tolist() == [1]


def _add(h, stamp_ns, ids):
    ids = np.asarray(ids, dtype=np.uint64)
    n = len(ids)
    pos = np.stack([np.full(n, 1.0), ids.astype(float), np.zeros(n)], 1)
    return h.add_frame(stamp_ns, ids, pos, np.zeros(n), np.zeros((n, 2)), np.ones(n), np.ones(n))


def test_huge_forward_jump_costs_steps_not_time_span():
    """Issue 12: two frames 5e7 s before the stream, then the stream: the jump forward back to the
    stream is 5e8 steps; the old code allocated an index array of that length (4 GB)."""
    import tracemalloc
    h = AgentHistory(max_agents=8)
    for k in range(5):
        frame(h, k, [1, 2])
    tracemalloc.start()
    _add(h, T0 - 5 * 10**16, [1, 2])         # 5e7 s earlier: reset
    _add(h, T0 - 5 * 10**16 + S, [1, 2])
    for k in range(5, 8):                     # the stream again: +5e8 steps at once
        frame(h, k, [1, 2])
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 1_000_000, f'{peak} bytes for a 5e7 s jump'
    snap = h.snapshot()
    assert snap.stamp_ns == T0 + 7 * S and snap.valid.sum(axis=1).tolist() == [3, 3]
    np.testing.assert_array_equal(snap.valid[0, -4:], [False, True, True, True])


def test_stamps_near_zero_or_negative_then_the_stream_recovers():
    """sec=1, 0 and negative stamps, then the valid stream: the old code raised MemoryError on
    every later frame (an index array of 1.6e10 steps)."""
    h = AgentHistory(max_agents=8)
    for k in range(5):
        frame(h, k, [1])
    for bad in (10**9, 0, -5 * 10**9):
        _add(h, bad, [1])
    assert frame(h, 10, [1])                  # forward: no reset, no MemoryError
    frame(h, 11, [1])
    snap = h.snapshot()
    assert snap.stamp_ns == T0 + 11 * S and snap.valid[0, -2:].all() and snap.valid.sum() == 2


def test_a_track_that_jumps_starts_a_new_history_under_its_id():
    """Id 2 reappears 60 m away one step later (another object under a reused id): only its
    past is cleared; id 1, moving at 30 m/s with 1 m of noise, keeps its 10 steps."""
    h = AgentHistory()
    for k in range(10):
        frame(h, k, [1, 2, 3], x=[3.0 * k + (k % 2), 0.0, 5.0])
    assert frame(h, 10, [1, 2, 3], x=[30.0, 60.0, 5.0])
    snap = h.snapshot()
    valid = dict(zip(snap.track_id.tolist(), snap.valid.sum(axis=1).tolist()))
    assert valid == {1: 11, 2: 1, 3: 11}
    assert h.restarted_tracks == 1 and h.resets == 0


def test_a_track_back_after_a_gap_is_judged_on_the_elapsed_time():
    h = AgentHistory(drop_after_s=5.0)
    for k in range(5):
        frame(h, k, [1, 9], x=[0.0, 0.0])
    frame(h, 35, [1, 9], x=[150.0, 0.0])        # 150 m in 3.1 s: 48 m/s, possible
    assert h.restarted_tracks == 0 and h.snapshot().valid.sum(axis=1).tolist() == [6, 6]


def test_a_scene_jump_resets_everything_and_says_so():
    """Most known tracks moved 1 km in one step, stamps running on: another scene (a replay of
    concatenated scenes reusing ids): the old scene's agents go too."""
    h = AgentHistory()
    for k in range(20):
        frame(h, k, [1, 2, 3, 4], x=[k, k, k, k])
    assert not frame(h, 20, [1, 2, 3, 7], x=[1000.0, 1000.0, 20.0, 1000.0])
    assert h.resets == 1 and h.last_reset_reason.startswith('scene jump: 2 of 3 known tracks')
    snap = h.snapshot()
    assert sorted(snap.track_id.tolist()) == [1, 2, 3, 7] and snap.valid.sum() == 4
