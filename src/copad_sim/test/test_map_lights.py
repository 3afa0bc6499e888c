"""HD map export (parsed back with copad_dataset's reader) and traffic-light rows."""
import json

import numpy as np
import pytest

from copad_dataset.layout import map_json
from copad_dataset.reader import read_hdmap
from copad_dataset.scene import Scene
from copad_dataset.writer import write_hdmap
from copad_sim.junctions import JUNCTIONS, build_network
from copad_sim.map_export import export_map, hdmap_json_text, turn_direction, write_scene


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
    assert {(True, 'RIGHT'), (True, 'NONE'), (False, 'NONE')} <= kinds
    # A roundabout's connections are all right turns or straight on at its ring nodes.
    assert ((True, 'LEFT') in kinds) == (spec.kind != 'roundabout')
    assert {ln.lane_type for ln in lanes.values()} == (
        {'CITY_DRIVING', 'BIKING'} if spec.bike_lane else {'CITY_DRIVING'})
    for lid, ln in lanes.items():
        for s in ln.successors:
            assert lid in lanes[s].predecessors
            # Consecutive lanes join: this lane ends where its successor starts.
            assert np.linalg.norm(ln.centerline[-1] - lanes[s].centerline[0]) < 0.5
        if ln.l_neighbor_id is not None:
            assert lanes[ln.l_neighbor_id].r_neighbor_id == lid
        # Offset to the projected frame: the junction is around the spec's offset.
        assert np.linalg.norm(ln.centerline.mean(axis=0) - np.array(spec.offset)) < 250.0
    assert len(mexp.hd_map.crosswalks) == len(spec.arms)
    controlled = [mexp.lane_id[s] for s in mexp.controlled]
    if spec.kind != 'signalised':
        assert not controlled and not mexp.hd_map.stoplines
        return
    # Every approach's driving lanes are signal controlled and lead into the junction.
    assert controlled and all(lanes[c].has_traffic_control and not lanes[c].is_intersection
                              for c in controlled)
    assert all(lanes[lanes[c].successors[0]].is_intersection for c in controlled)


def _fixed_slice_xy(pt: str) -> tuple[float, float]:
    """How the dataset's own map tool (AIR-THU DAIR-V2X-Seq tools/data_converter/maps_merge.py)
    reads a point string: x and y at fixed character positions."""
    return float(pt[1:14]), float(pt[-15:-1])


def test_map_points_parse_with_the_datasets_fixed_slices(exported, tmp_path):
    spec, mexp, _ = exported
    obj = json.loads(hdmap_json_text(mexp.hd_map))
    n = 0
    for lid, lane in obj['LANE'].items():
        want = mexp.hd_map.lanes[lid].centerline
        got = np.array([_fixed_slice_xy(pt) for pt in lane['centerline']])
        assert got.shape == want.shape
        assert np.abs(got - want).max() < 1e-6
        n += len(got)
    for group, key in (('STOPLINE', 'centerline'), ('CROSSWALK', 'polygon')):
        for item in obj[group].values():
            for pt in item[key]:
                x, y = _fixed_slice_xy(pt)
                assert pt == f'({x:.6f}, {y:.6f})'
                n += 1
    assert n > 100
    # The file the generator writes is this text, and the project's reader gets the same lanes.
    root = tmp_path / 'root'
    scene = Scene(scene_id='1', split='train', intersect_id=spec.intersect_id,
                  hd_map=mexp.hd_map)
    write_scene(root, scene)
    path = map_json(root, spec.intersect_id)
    assert path.read_text(encoding='utf-8') == hdmap_json_text(mexp.hd_map)
    back = read_hdmap(path)
    for lid, lane in mexp.hd_map.lanes.items():
        assert np.array_equal(back.lanes[lid].centerline, lane.centerline)


def test_traffic_lights_of_a_scene(scenes):
    signalised = 0
    for s in scenes:
        tl = s.traffic_lights
        lanes = s.hd_map.lanes
        if JUNCTIONS[s.intersect_id[4:].split('#')[0]].kind != 'signalised':
            assert len(tl) == 0   # stop signs, priority rules and roundabouts have no lights
            continue
        signalised += 1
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
    assert signalised > 0
