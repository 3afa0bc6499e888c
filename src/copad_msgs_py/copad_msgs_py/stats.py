"""Small running statistics the nodes report in /diagnostics (ROS-free)."""
from __future__ import annotations

import collections
import time

import numpy as np


class RateMeter:
    """Events per second over a sliding window of wall-clock time."""

    def __init__(self, window_s: float = 5.0):
        self.window_s = window_s
        self._t: collections.deque = collections.deque()

    def tick(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        self._t.append(now)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._t and now - self._t[0] > self.window_s:
            self._t.popleft()

    def rate(self, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        self._trim(now)
        if len(self._t) < 2:
            return 0.0
        return (len(self._t) - 1) / max(self._t[-1] - self._t[0], 1e-9)

    def age(self, now: float | None = None) -> float:
        """Seconds since the last event (inf if none)."""
        now = time.monotonic() if now is None else now
        return now - self._t[-1] if self._t else float('inf')


class LatencyStats:
    """The last ``n`` latencies [s]: p50 / p99 / max."""

    def __init__(self, n: int = 500):
        self._v: collections.deque = collections.deque(maxlen=n)

    def add(self, seconds: float) -> None:
        self._v.append(float(seconds))

    def last_ms(self) -> float:
        """The latest value [ms] (nan if none)."""
        return 1e3 * self._v[-1] if self._v else float('nan')

    def summary_ms(self) -> dict[str, float]:
        if not self._v:
            return {'p50_ms': float('nan'), 'p99_ms': float('nan'), 'max_ms': float('nan')}
        a = np.asarray(self._v) * 1e3
        return {'p50_ms': float(np.percentile(a, 50)), 'p99_ms': float(np.percentile(a, 99)),
                'max_ms': float(a.max())}
