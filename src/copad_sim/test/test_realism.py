"""Behaviours of the realistic profile, checked on simulated runs: stops at the all-way stop,
kerb stops that stand and drive off, drifting free-flow speeds."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from copad_sim.generate import GenerateConfig, _network
from copad_sim.junctions import get_junction
from copad_sim.demand import write_routes
from copad_sim.simulate import REALISTIC_SUMO_OPTIONS, STEP_S, run_simulation


def _run(name, seconds, tmp_path, profile='realistic'):
    cfg = GenerateConfig(seed=7, profile=profile)
    spec = get_junction(name)
    net, _ = _network(name)
    routes = write_routes(spec, tmp_path / f'{name}.rou.xml', seconds, 11, cfg.demand)
    realistic = profile != 'legacy'
    rec = run_simulation(net, routes, int(round(seconds / STEP_S)), 12, pad_ends=realistic,
                         speed_wander=realistic,
                         extra=REALISTIC_SUMO_OPTIONS if realistic else ())
    return rec, routes


def _tracks(rec, classes):
    """(agent id, vclass, (n, 2) xy, (n,) speed) per agent of the given SUMO classes."""
    for a in range(len(rec.agent_id)):
        if rec.vclass[a] not in classes:
            continue
        m = np.nonzero(rec.row_agent == a)[0]
        m = m[np.argsort(rec.row_step[m])]
        yield rec.agent_id[a], rec.vclass[a], rec.row_xy[m], rec.row_speed[m]


MOTOR = ('passenger', 'delivery', 'truck', 'bus')


def test_every_vehicle_stops_before_crossing_the_all_way_stop(tmp_path):
    rec, _ = _run('allstop', 150.0, tmp_path)
    crossing = 0
    for aid, _, xy, speed in _tracks(rec, MOTOR + ('bicycle',)):
        d = np.linalg.norm(xy, axis=1)        # the junction centre is the local origin
        inside = np.nonzero(d < 3.0)[0]
        if not len(inside):
            continue
        far = np.nonzero(d[:inside[0]] > 20.0)[0]
        if not len(far):
            continue                          # already at the stop line when it was recorded
        crossing += 1
        assert speed[far[-1]:inside[0]].min() < 0.5, aid
    assert crossing >= 10


def test_kerb_stops_stand_for_their_duration_and_drive_off(tmp_path):
    rec, routes = _run('signal4', 200.0, tmp_path)
    planned = {e.get('id'): float(e.find('stop').get('duration'))
               for e in ET.parse(routes).getroot().iter('trip') if e.find('stop') is not None}
    assert planned
    done = 0
    for aid, _, xy, speed in _tracks(rec, MOTOR):
        if aid not in planned:
            continue
        still = speed < 0.1
        runs = np.zeros(len(still), int)
        for k in range(len(still)):
            runs[k] = (runs[k - 1] + 1 if k else 1) if still[k] else 0
        end = int(np.argmax(runs))
        if runs[end] * STEP_S >= 0.9 * planned[aid] and speed[end:].max() > 5.0:
            done += 1
    assert done >= 3


def test_free_flow_speed_drifts_in_the_realistic_profile_only(tmp_path):
    def spread(profile):
        rec, _ = _run('signal4' if profile == 'realistic' else '4way', 120.0, tmp_path, profile)
        out = []
        for _, vclass, xy, speed in _tracks(rec, ('passenger',)):
            # 10 s windows of free flow: moving fast the whole time.
            for k in range(0, len(speed) - 100, 100):
                w = speed[k:k + 100]
                if w.min() > 8.0:
                    out.append(w.std())
        return np.median(out) if out else 0.0

    assert spread('legacy') < 0.1
    assert spread('realistic') > 0.15
