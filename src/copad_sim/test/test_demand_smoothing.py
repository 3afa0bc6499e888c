"""Demand (seeded, prefix-stable, class mix) and the repairs of SUMO artefacts."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from copad_sim.demand import (AGENT_TYPES, NORMAL_DEMAND, destination_weights, make_departures,
                              movement, routes_xml)
from copad_sim.junctions import JUNCTIONS
from copad_sim.smoothing import repair_jumps, smooth_heading, smooth_person


def test_demand_is_seeded_and_prefix_stable():
    spec = JUNCTIONS['4way']
    a = make_departures(spec, 300.0, seed=5)
    assert a == make_departures(spec, 300.0, seed=5)
    assert a != make_departures(spec, 300.0, seed=6)
    short = make_departures(spec, 120.0, seed=5)
    assert short == [d for d in a if d.depart <= 120.0]


def test_class_mix_and_route_file():
    spec = JUNCTIONS['skewed']
    deps = make_departures(spec, 3600.0, seed=1)
    kinds = [d.kind for d in deps]
    assert set(kinds) == set(AGENT_TYPES)
    frac_car = kinds.count('car') / sum(k in ('car', 'van', 'truck', 'bus') for k in kinds)
    assert 0.65 < frac_car < 0.85
    # Hourly volume of motor vehicles: sum of arm weights x 420 (Poisson, so +- a few %).
    n_motor = sum(k in ('car', 'van', 'truck', 'bus') for k in kinds)
    expected = NORMAL_DEMAND.vehicles_per_h * sum(a.weight for a in spec.arms)
    assert abs(n_motor - expected) < 0.1 * expected
    root = ET.fromstring(routes_xml(spec, deps[:50]))
    assert {v.get('vClass') for v in root.iter('vType')} == {
        'passenger', 'delivery', 'truck', 'bus', 'bicycle', 'pedestrian'}
    departs = [float(e.get('depart')) for e in root if e.tag in ('trip', 'person')]
    assert departs == sorted(departs)


def test_turning_movements():
    spec = JUNCTIONS['4way']   # arms E (0 deg), N, W, S
    assert movement(spec, 0, 2) == 'straight'      # from the east to the west
    assert movement(spec, 0, 3) == 'left'          # westbound, turning left goes south
    assert movement(spec, 0, 1) == 'right'
    p = destination_weights(spec, 0, 'vehicle')
    assert p[0] == 0 and p[2] > p[1] and p[2] > p[3]
    assert destination_weights(spec, 0, 'bicycle')[3] == 0     # no bicycle left turns
    assert destination_weights(spec, 0, 'pedestrian')[0] > 0   # may cross its own arm


def test_repair_jumps_spreads_an_offset():
    # Straight motion at 10 m/s along x with a 0.6 m backwards jump after step 40.
    n = 80
    x = np.arange(n) * 1.0
    x[41:] -= 0.6
    xy = np.column_stack([x, np.zeros(n)])
    fixed = repair_jumps(xy, np.zeros(n), np.full(n, 10.0), 0.1)
    step = np.diff(fixed[:, 0])
    # No step is off by more than offset / ramp (0.6 m over 20 steps = 0.03 m).
    assert np.abs(step - 1.0).max() < 0.035
    assert np.array_equal(fixed[41:], xy[41:])      # the part after the jump is untouched
    assert np.array_equal(fixed[:21], xy[:21])      # and so is everything before the ramp


def test_smoothing_of_heading_and_persons():
    th = np.concatenate([np.zeros(10), np.full(10, 0.1)])
    s = smooth_heading(th)
    assert np.abs(np.diff(s)).max() < 0.1 / 2   # the kink is spread over the window
    # A person waiting (SUMO flickers the heading) and then walking north.
    n = 60
    xy = np.zeros((n, 2))
    xy[30:, 1] = np.arange(n - 30) * 0.13
    flicker = np.where(np.arange(n) % 2 == 0, 0.0, np.pi / 2)
    p, heading, speed = smooth_person(xy, flicker, 0.1)
    assert np.abs(np.diff(heading)).max() <= 3.0 * 0.1 + 1e-9   # turn-rate limited
    assert heading[-1] == pytest.approx(np.pi / 2, abs=1e-6)
    assert speed[-5] == pytest.approx(1.3, abs=0.05)
    assert np.abs(np.diff(p, axis=0)).max() < 0.14
