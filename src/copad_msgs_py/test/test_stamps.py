from copad_msgs_py.stamps import StampGuard

S = 100_000_000
HOUR = 3600 * 10**9


def test_single_far_future_frame_is_dropped_but_a_confirmed_jump_loses_nothing():
    g = StampGuard(max_jump_s=5.0)
    assert all(g.admit(k * S, k) == [k] for k in range(10))
    assert g.admit(10**13, 'hostile') == []          # held
    assert g.admit(10 * S, 10) == [10]               # the stream goes on: the hostile frame is gone
    assert g.dropped == 1 and 'not confirmed' in g.last_reason
    assert g.admit(HOUR, 'a') == []                  # next scene: held ...
    assert g.admit(HOUR + S, 'b') == ['a', 'b']      # ... and released with its successor
    assert g.admit(HOUR + 2 * S, 'c') == ['c'] and g.dropped == 1
    assert g.admit(5 * S, 'loop') == ['loop'] and g.newest == 5 * S   # backwards: accepted
