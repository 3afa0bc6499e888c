"""Assertions about collected CoPAD output, with messages that say exactly what was wrong.

All take rclpy messages as collected by :class:`copad_testing.ros.TopicCollector`.
"""
from __future__ import annotations

from collections import defaultdict

import numpy as np

STEP_NS = 100_000_000


def stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def expected_agents(fused_frames, min_history: int = 2, window: int = 50) -> dict[int, set]:
    """{stamp: ids that have >= ``min_history`` observations in the last ``window`` steps of the
    fused stream up to and including that stamp, and are present at it}."""
    seen = defaultdict(list)                         # id -> stamps observed
    out = {}
    last = None
    for msg in sorted(fused_frames, key=stamp_ns):
        s = stamp_ns(msg)
        if last is not None and s < last:           # a loop: histories restart
            seen.clear()
        last = s
        ids = {int(t.id) for t in msg.tracks}
        for i in ids:
            seen[i].append(s)
        out[s] = {i for i in ids
                  if sum(1 for t in seen[i] if s - t < window * STEP_NS) >= min_history}
    return out


def assert_every_agent_predicted(predictions, fused_frames, *, modes: int = 6, points: int = 50,
                                 min_history: int = 2) -> int:
    """Every prediction message has exactly the fused agents with enough history at its stamp,
    each with ``modes`` modes of ``points`` points. Returns the number of messages checked."""
    expected = expected_agents(fused_frames, min_history)
    assert predictions, 'no predictions were collected'
    problems = []
    for p in predictions:
        s = stamp_ns(p)
        if s not in expected:
            problems.append(f'prediction stamped {s} matches no fused frame')
            continue
        got = [int(a.track_id) for a in p.agents]
        if len(got) != len(set(got)):
            problems.append(f'stamp {s}: duplicate agents {sorted(got)}')
        if set(got) != expected[s]:
            problems.append(f'stamp {s}: predicted {sorted(got)}, expected {sorted(expected[s])} '
                            f'(missing {sorted(expected[s] - set(got))}, extra '
                            f'{sorted(set(got) - expected[s])})')
        for a in p.agents:
            if len(a.modes) != modes:
                problems.append(f'stamp {s} agent {a.track_id}: {len(a.modes)} modes, expected {modes}')
            bad = [len(m.positions) for m in a.modes if len(m.positions) != points]
            if bad:
                problems.append(f'stamp {s} agent {a.track_id}: modes with {bad} points, '
                                f'expected {points}')
    assert not problems, f'{len(problems)} problem(s) in {len(predictions)} prediction messages:\n' + \
        '\n'.join(problems[:20])
    return len(predictions)


def assert_probabilities_sum_to_one(predictions, tol: float = 1e-4) -> None:
    bad = []
    for p in predictions:
        for a in p.agents:
            total = sum(float(m.probability) for m in a.modes)
            if abs(total - 1.0) > tol or any(m.probability < 0 for m in a.modes):
                bad.append(f'stamp {stamp_ns(p)} agent {a.track_id}: sum {total:.6f}')
    assert not bad, 'mode probabilities do not sum to 1:\n' + '\n'.join(bad[:20])


def assert_latency_within(outputs, inputs, max_ms: float, quantile: float = 0.99) -> float:
    """Receive time of each output minus receive time of the input with the same stamp; the
    ``quantile`` of it must be <= ``max_ms``. ``outputs``/``inputs`` are collectors' items
    (``TopicCollector.items``). Returns the measured quantile [ms]."""
    first_in = {}
    for c in inputs:
        first_in.setdefault(stamp_ns(c.msg), c.received_ns)
    lat = [(c.received_ns - first_in[stamp_ns(c.msg)]) / 1e6 for c in outputs
           if stamp_ns(c.msg) in first_in]
    assert lat, 'no output matched an input stamp: cannot measure latency'
    q = float(np.quantile(lat, quantile))
    assert q <= max_ms, (f'latency p{quantile * 100:g} = {q:.1f} ms > {max_ms} ms '
                         f'(median {np.median(lat):.1f} ms over {len(lat)} outputs)')
    return q


def prediction_metrics(predictions, fused_frames, bag_path, *, stamps: str = 'official') -> dict:
    """minADE / minFDE / MR of collected predictions against a bag's ground truth
    (``/v2x/ground_truth/tracks``), as :func:`copad_predictor.stream_eval.evaluate`.

    Scenes come from the bag's scene table (``Bag(bag_path).scenes()``, written by
    ``copad-bag convert``), so scenes that overlap in time or follow each other without a stamp
    jump stay apart; a bag without one falls back to stamp jumps. ``fused_frames`` in the order
    they were received (as collected)."""
    from copad_bag.reader import Bag
    from copad_msgs_py import convert
    from copad_predictor.stream_eval import evaluate
    with Bag(bag_path) as bag:
        scenes = bag.scenes()
        gt = [convert.track_array_to_arrays(m, strict=False)
              for _, _, m in bag.messages(['/v2x/ground_truth/tracks'])]
    return evaluate([convert.prediction_array_to_arrays(p) for p in predictions],
                    [convert.track_array_to_arrays(f, strict=False) for f in fused_frames], gt,
                    stamps=stamps, scenes=scenes)
