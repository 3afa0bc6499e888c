"""HD map export (parsed back with copad_dataset's reader) and traffic-light rows."""
import numpy as np
import pytest

from copad_dataset.reader import read_hdmap
from copad_dataset.writer import write_hdmap
from copad_sim.junctions import JUNCTIONS, build_network
from copad_sim.map_export import export_map, turn_direction


@pytest.fixture(scope='module', params=sorted(JUNCTIONS))
def exported(request, tmp_path_factory):
    spec = JUNCTIONS[request.param]
    d = tmp_path_factory.mktemp(f'net_{spec.name}')
    net = build_network(spec, d)
    return spec, export_map(net, spec), d


def test_turn_direction_mapping():
    assert [turn_direction(c) for c in 'lrtsLR'] == ['LEFT', 'RIGHT', 'UTURN', 'NONE', 'LEFT',
                                                       'RIGHT']


def test_map_round_trips_through_the_reader(exported):
    spec, mexp, d = exported
    path = d / f'hdmap{spec.map_number}.json'
    write_hdmap(path, mexp.hd_map)
    back = read_hdmap(path)
    assert set(back.lanes) == set(mexp.hd_map.lanes)
    for lid, lane in mexp.hd_map.lanes.items():
        b = back.lanes[lid]
        assert np.allclose(b.centerline, lane.centerline)
        assert (b.is_intersection, b.turn_direction, b.has_traffic_control, b.lane_type) == (
            lane.is_intersection, lane.turn_direction, lane.has_traffic_control, lane.lane_type)
        assert list(b.successors) == lane.successors and list(b.predecessors) == lane.predecessors


def test_map_topology(exported):
    spec, mexp, _ = exported
    lanes = mexp.hd_map.lanes
    assert all(lid.isdigit() and lid.startswith(str(spec.map_number)) for lid in lanes)
    kinds = {(ln.is_intersection, ln.turn_direction) for ln in lanes.values()}
    assert {(True, 'LEFT'), (True, 'RIGHT'), (True, 'NONE'), (False, 'NONE')} <= kinds
    assert {ln.lane_type for ln in lanes.values()} == {'CITY_DRIVING', 'BIKING'}
    for lid, ln in lanes.items():
        for s in ln.successors:
            assert lid in lanes[s].predecessors
            # Consecutive lanes join: this lane ends where its successor starts.
            assert np.linalg.norm(ln.centerline[-1] - lanes[s].centerline[0]) < 0.5
        if ln.l_neighbor_id is not None:
            assert lanes[ln.l_neighbor_id].r_neighbor_id == lid
        # Offset to the projected frame: the junction is around the spec's offset.
        assert np.linalg.norm(ln.centerline.mean(axis=0) - np.array(spec.offset)) < 250.0
    # Every approach's driving lanes are signal controlled and lead into the junction.
    controlled = [mexp.lane_id[s] for s in mexp.controlled]
    assert controlled and all(lanes[c].has_traffic_control and not lanes[c].is_intersection
                              for c in controlled)
    assert all(lanes[lanes[c].successors[0]].is_intersection for c in controlled)
    assert len(mexp.hd_map.crosswalks) == len(spec.arms)


def test_traffic_lights_of_a_scene(scenes):
    for s in scenes:
        tl = s.traffic_lights
        lanes = s.hd_map.lanes
        assert len(tl) > 0 and set(tl.lane_id) <= set(lanes)
        assert set(tl.color.ravel()) <= {'RED', 'YELLOW', 'GREEN', 'UNKNOWN'}
        stamps = np.unique(tl.timestamp)
        assert len(stamps) == 100
        n_lanes = len(np.unique(tl.lane_id))
        assert len(tl) == 100 * n_lanes
        for lid in np.unique(tl.lane_id):
            m = tl.lane_id == lid
            c, r = tl.color[m], tl.remain[m]
            # Position: the end of the lane's centreline.
            assert np.allclose(tl.position[m], lanes[lid].centerline[-1])
            assert np.allclose(tl.direction[m][0], np.arctan2(*(lanes[lid].centerline[-1]
                                                              - lanes[lid].centerline[-2])[::-1]),
                               atol=1e-5)
            for k in range(len(c) - 1):
                if c[k, 0] == c[k + 1, 0]:
                    # While the colour holds, the remaining time counts down by 0.1 s.
                    assert r[k + 1, 0] == pytest.approx(r[k, 0] - 0.1, abs=1e-6)
                else:
                    # At a switch, the announced next colour arrives for the announced time.
                    assert c[k + 1, 0] == c[k, 1]
                    assert r[k, 0] == pytest.approx(0.1, abs=1e-6)
                    assert r[k + 1, 0] == pytest.approx(r[k, 1], abs=1e-6)
        # Opposing colours exist (somebody has red while somebody has green) at some step.
        assert {'RED', 'GREEN'} <= set(tl.color[:, 0])
