"""unflip_headings: runs of pi flips anywhere in a track are undone; right headings are never
turned, however slow the object and however noisy its positions."""
import math

import numpy as np
import pytest

from copad_dataset.reader import unflip_headings
from copad_dataset.scene import ViewTracks


def _track(heading, speed=5.0, direction=0.3, track_id='7', noise=0.0, seed=0, t0=100.0):
    n = len(heading)
    t = (t0 * 10 + np.arange(n)) / 10
    d = speed * (t - t[0])
    pos = np.stack([d * math.cos(direction), d * math.sin(direction), np.zeros(n)], axis=1)
    if noise:
        pos[:, :2] += np.random.default_rng(seed).normal(0.0, noise, (n, 2))
    return ViewTracks(timestamp=t, track_id=np.full(n, track_id), obj_type=np.full(n, 'VEHICLE'),
                      sub_type=np.full(n, 'CAR'), tag=np.full(n, 'OTHERS'), position=pos,
                      size=np.ones((n, 3)), heading=np.asarray(heading, float),
                      velocity=np.zeros((n, 2)))


def _wrapped_close(a, b):
    return np.allclose(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))), 0.0, atol=1e-9)


def test_interior_flip_fixed():
    h = np.full(10, 0.3)
    h[4:6] = 0.3 - math.pi
    out, n = unflip_headings(_track(h))
    assert n == 2
    np.testing.assert_allclose(out.heading, 0.3)
    assert h[4] == 0.3 - math.pi  # the input is not modified


def test_flip_at_track_start_fixed():
    h = np.full(10, 0.3)
    h[:3] = 0.3 + math.pi
    out, n = unflip_headings(_track(h))
    assert n == 3
    np.testing.assert_allclose(out.heading, 0.3)


def test_reversing_vehicle_untouched():
    # Heading constantly opposite to motion: reversing, not a flip (no jump between steps).
    out, n = unflip_headings(_track(np.full(10, 0.3 + math.pi)))
    assert n == 0


@pytest.mark.parametrize('speed', [0.0, 0.2, 0.5, 0.9])
def test_slow_vehicle_with_right_headings_and_noisy_positions_untouched(speed):
    # The issue-12 false repairs: a slow vehicle whose position noise makes the "motion"
    # point backwards. No heading jump -> nothing to repair, whatever the motion says.
    for seed in range(20):
        rng = np.random.default_rng(seed)
        h = 0.3 + rng.normal(0.0, 0.05, 100)
        trk = _track(h, speed=speed, noise=0.4, seed=seed)
        out, n = unflip_headings(trk)
        assert n == 0 and out.heading.tobytes() == trk.heading.tobytes()


def test_slow_vehicle_single_flip_fixed_by_consistency():
    # Too slow for motion votes: the one row turned against all others is the flip.
    h = np.full(40, 0.3)
    h[17] += math.pi
    out, n = unflip_headings(_track(h, speed=0.3, noise=0.3))
    assert n == 1 and _wrapped_close(out.heading, 0.3)


def test_slow_vehicle_half_flipped_left_alone():
    # No motion evidence and no clear majority: no repair.
    h = np.full(40, 0.3)
    h[20:] += math.pi
    out, n = unflip_headings(_track(h, speed=0.2, noise=0.3))
    assert n == 0


@pytest.mark.parametrize('runs', [[(0, 30)], [(70, 100)], [(10, 40)], [(5, 8), (20, 45), (90, 100)],
                                  [(i, i + 1) for i in range(1, 100, 2)]])
def test_runs_of_flips_fixed(runs):
    h = np.full(100, 0.3)
    for a, b in runs:
        h[a:b] += math.pi
    flipped = sum(b - a for a, b in runs)
    out, n = unflip_headings(_track(h, speed=4.0, noise=0.3))
    assert n == flipped and _wrapped_close(out.heading, 0.3)


def test_mostly_flipped_moving_vehicle_follows_its_motion():
    # 70 of 100 rows flipped: the motion (reliable at 5 m/s) says which class is right.
    h = np.full(100, 0.3 + math.pi)
    h[30:60] = 0.3
    h[90:] = 0.3
    out, n = unflip_headings(_track(h, speed=5.0, noise=0.3))
    assert n == 60 and _wrapped_close(out.heading, 0.3)


def test_vehicle_stopping_with_flips_while_stopped():
    # Moves at 6 m/s for 3 s, stops for 5 s (flips while stopped), moves on.
    t = np.arange(110) / 10
    x = np.concatenate([6 * t[:30], np.full(50, 6 * 2.9), 6 * 2.9 + 6 * (t[80:] - t[79])])
    h = np.full(110, 0.0)
    h[40:55] = math.pi
    trk = _track(h)
    trk.position[:, 0] = x
    trk.position[:, 1] = 0.0
    out, n = unflip_headings(trk)
    assert n == 15 and _wrapped_close(out.heading, 0.0)


def test_u_turn_during_a_long_gap_is_not_a_flip():
    a = _track(np.full(20, 0.0), speed=5.0, direction=0.0)
    b = _track(np.full(20, math.pi), speed=5.0, direction=math.pi, t0=105.0)
    b.position[:, 0] += a.position[-1, 0] + 3.0
    out, n = unflip_headings(ViewTracks.concatenate([a, b]).sorted())
    assert n == 0


def test_tracks_handled_separately():
    a = _track(np.full(5, 0.3), track_id='a')
    h = np.full(5, 0.3)
    h[2] -= math.pi
    b = _track(h, track_id='b')
    out, n = unflip_headings(ViewTracks.concatenate([a, b]).sorted())
    assert n == 1
    np.testing.assert_allclose(out.heading, 0.3)


def test_random_flip_runs_all_fixed_and_nothing_else():
    # Many moving tracks with random flip runs (at most 1/3 of a track), noisy positions and
    # heading noise: every flip is undone, no right heading is turned.
    rng = np.random.default_rng(12)
    parts, truth, flips = [], [], 0
    for k in range(60):
        n = int(rng.integers(20, 100))
        base = rng.uniform(-math.pi, math.pi)
        true_h = base + rng.normal(0.0, 0.03, n)
        h = true_h.copy()
        for _ in range(int(rng.integers(0, 4))):
            a = int(rng.integers(0, n))
            b = min(n, a + int(rng.integers(1, max(2, n // 8))))
            h[a:b] += math.pi
        h = np.angle(np.exp(1j * h))
        flipped = ~_close_each(h, true_h)
        if flipped.sum() > n / 3:
            continue
        flips += int(flipped.sum())
        parts.append(_track(h, speed=float(rng.uniform(2.0, 12.0)), direction=base,
                            track_id=f'{k:03d}', noise=0.3, seed=k))
        truth.append(true_h)
    view = ViewTracks.concatenate(parts)
    out, n = unflip_headings(view)
    assert flips > 50 and n == flips
    assert _wrapped_close(out.heading, np.concatenate(truth))


def _close_each(a, b):
    return np.abs(np.angle(np.exp(1j * (a - b)))) < 1e-6
