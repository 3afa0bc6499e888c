import math

from copad_msgs_py.stats import LatencyStats


def test_latency_stats_keep_the_last_n_and_say_nan_when_empty():
    s = LatencyStats(3)
    assert math.isnan(s.last_ms()) and math.isnan(s.summary_ms()['p50_ms'])
    for v in (0.010, 0.020, 0.030, 0.040):
        s.add(v)
    assert s.last_ms() == 40.0                            # the latest value, in ms
    assert s.summary_ms() == {'p50_ms': 30.0, 'p99_ms': 39.8, 'max_ms': 40.0}   # 20, 30, 40 kept
