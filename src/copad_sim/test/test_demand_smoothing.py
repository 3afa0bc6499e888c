"""Demand (seeded, prefix-stable, class mix) and the repairs of SUMO artefacts."""
import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pytest

from copad_sim.demand import (AGENT_TYPES, N_VARIANTS, NORMAL_DEMAND, REALISTIC_DEMAND,
                              destination_weights, driver_variants, make_departures, movement,
                              routes_xml)
from copad_sim.junctions import JUNCTIONS
from copad_sim.smoothing import repair_jumps, smooth_heading, smooth_path, smooth_person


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


def test_realistic_demand_is_prefix_stable_and_heterogeneous():
    spec = JUNCTIONS['signal4']
    a = make_departures(spec, 600.0, seed=5, config=REALISTIC_DEMAND)
    assert a == make_departures(spec, 600.0, seed=5, config=REALISTIC_DEMAND)
    assert make_departures(spec, 200.0, seed=5, config=REALISTIC_DEMAND) == [
        d for d in a if d.depart <= 200.0]
    motor = [d for d in a if d.kind in ('car', 'van', 'truck', 'bus')]
    # Every departure has a driver variant; slow variants (0) are rare but present.
    assert all(0 <= d.variant < N_VARIANTS for d in a)
    slow = sum(d.variant == 0 for d in motor) / len(motor)
    assert 0.0 < slow < 3 * REALISTIC_DEMAND.slow_p
    # Kerb stops only for cars, vans and buses, at about the configured share.
    stopping = [d for d in a if d.stop is not None]
    assert stopping and {d.kind for d in stopping} <= {'car', 'van', 'bus'}
    share = len(stopping) / sum(d.kind in ('car', 'van', 'bus') for d in a)
    assert 0.3 * REALISTIC_DEMAND.kerb_stop_p < share < 2 * REALISTIC_DEMAND.kerb_stop_p
    for d in stopping:
        on_exit, pos, dur = d.stop
        assert 0 < pos < spec.arm_length and dur > 0
    # The legacy demand has neither.
    legacy = make_departures(JUNCTIONS['4way'], 600.0, seed=5)
    assert all(d.variant == -1 and d.stop is None for d in legacy)


def test_platoons_modulate_the_arrivals():
    """With the rate swinging +-60 % over 50-130 s, departures per 30 s vary more than a plain
    Poisson stream's (whose counts have variance = mean)."""
    spec = JUNCTIONS['signal4']

    def dispersion(cfg):
        deps = make_departures(spec, 7200.0, seed=3, config=cfg)
        out = []
        for arm in range(len(spec.arms)):
            t = np.array([d.depart for d in deps
                          if d.kind in ('car', 'van', 'truck', 'bus') and d.from_arm == arm])
            c = np.bincount((t // 30).astype(int))
            out.append(c.var() / c.mean())
        return float(np.mean(out))

    plain = dispersion(replace(REALISTIC_DEMAND, platoon_amplitude=0.0))
    assert 0.8 < plain < 1.2
    assert dispersion(REALISTIC_DEMAND) > plain + 0.2


def test_realistic_route_file_has_driver_variants_and_stops():
    spec = JUNCTIONS['stoptee']
    deps = make_departures(spec, 900.0, seed=2, config=REALISTIC_DEMAND)
    root = ET.fromstring(routes_xml(spec, deps, driver_variants(2)))
    vtypes = {v.get('id'): v for v in root.iter('vType')}
    assert len(vtypes) == len(AGENT_TYPES) * (1 + N_VARIANTS)
    cars = [vtypes[f'car_{j}'] for j in range(N_VARIANTS)]
    for attr in ('sigma', 'tau', 'accel', 'decel', 'minGap', 'impatience', 'lcSpeedGain'):
        assert len({c.get(attr) for c in cars}) > 1, attr
    assert {c.get('carFollowModel', 'Krauss') for c in cars} == {'IDM', 'Krauss'}
    assert float(cars[0].get('speedFactor').split('(')[1].split(',')[0]) < 0.7   # the slow one
    used = {e.get('type') for e in root if e.tag in ('trip', 'person')}
    assert used <= set(vtypes)
    stops = [(e, e.find('stop')) for e in root.iter('trip') if e.find('stop') is not None]
    assert stops
    for trip, stop in stops:
        edge, lane = stop.get('lane').rsplit('_', 1)
        assert edge in (trip.get('from'), trip.get('to'))
        assert int(lane) == spec.first_driving_lane
    assert driver_variants(2) == driver_variants(2) != driver_variants(3)


def test_line_padded_smoothing_keeps_lines_and_smooths_track_ends():
    # Straight constant-speed motion is unchanged, ends included.
    xy = np.column_stack([np.arange(30) * 0.13, np.full(30, 2.0)])
    assert np.allclose(smooth_path(xy, 5, pad_ends=True), xy)
    # A sideways 5 cm flick at the last step: the shrinking window keeps it, the padded one
    # spreads it.
    flick = xy.copy()
    flick[-1, 1] += 0.05
    assert abs(smooth_path(flick, 5)[-1, 1] - 2.0) == pytest.approx(0.05)
    assert abs(smooth_path(flick, 5, pad_ends=True)[-1, 1] - 2.0) < 0.03
    _, _, speed = smooth_person(flick, np.zeros(30), 0.1, pad_ends=True)
    assert np.abs(np.diff(speed)).max() < 0.15
