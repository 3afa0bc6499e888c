import math

import numpy as np

from copad_dataset.reader import unflip_headings
from copad_dataset.scene import ViewTracks


def _track(heading, speed=5.0, direction=0.3, track_id='7'):
    n = len(heading)
    t = 100.0 + np.arange(n) / 10
    d = speed * (t - t[0])
    pos = np.stack([d * math.cos(direction), d * math.sin(direction), np.zeros(n)], axis=1)
    return ViewTracks(timestamp=t, track_id=np.full(n, track_id), obj_type=np.full(n, 'VEHICLE'),
                      sub_type=np.full(n, 'CAR'), tag=np.full(n, 'OTHERS'), position=pos,
                      size=np.ones((n, 3)), heading=np.asarray(heading, float),
                      velocity=np.zeros((n, 2)))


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


def test_slow_object_untouched():
    h = np.full(10, 0.3)
    h[5] += math.pi
    out, n = unflip_headings(_track(h, speed=0.5))
    assert n == 0 and out.heading[5] == h[5]


def test_tracks_handled_separately():
    a = _track(np.full(5, 0.3), track_id='a')
    h = np.full(5, 0.3)
    h[2] -= math.pi
    b = _track(h, track_id='b')
    out, n = unflip_headings(ViewTracks.concatenate([a, b]).sorted())
    assert n == 1
    np.testing.assert_allclose(out.heading, 0.3)
