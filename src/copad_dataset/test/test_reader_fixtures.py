"""Reading the hand-made tree in the exact real format."""
import math

import numpy as np
import pytest

from copad_dataset.errors import DatasetError, RepairReport
from copad_dataset.layout import map_json, traffic_light_csv, view_csv
from copad_dataset.reader import read_hdmap, read_scene, read_traffic_lights, read_view

T0 = 1626247370.0


def test_vehicle_view_values(fixture_root):
    v, rep = read_view(view_csv(fixture_root, 'vehicle', 'val', '10001'))
    assert rep.total == 0
    assert len(v) == 290  # 3 agents x 100 steps, pedestrian unseen for 10 steps
    # Sorted by (timestamp, id).
    key = list(zip(v.timestamp.tolist(), v.track_id.tolist()))
    assert key == sorted(key)
    first = np.flatnonzero((v.track_id == '2'))[0]
    assert v.timestamp[first] == T0
    assert v.obj_type[first] == 'VEHICLE' and v.sub_type[first] == 'VAN'
    assert v.tag[first] == 'TARGET_AGENT'
    np.testing.assert_array_equal(v.position[first], [419880.12, 4730960.5, -0.52])
    np.testing.assert_array_equal(v.size[first], [5.1, 2.0, 2.1])
    assert v.heading[first] == 1.5708 and tuple(v.velocity[first]) == (0.0, 6.0)
    assert v.position.dtype == np.float64
    # Single views have empty cooperative columns.
    assert (v.from_side == '').all() and (v.road_side_id == '').all()


def test_blinking_object_is_kept_as_a_gap(fixture_root):
    v, _ = read_view(view_csv(fixture_root, 'vehicle', 'val', '10001'))
    steps = np.rint((v.timestamp[v.track_id == '3'] - T0) * 10).astype(int)
    assert len(steps) == 90
    assert set(range(100)) - set(steps.tolist()) == set(range(30, 40))


def test_infrastructure_quirks_are_repaired_and_counted(fixture_root):
    v, rep = read_view(view_csv(fixture_root, 'infrastructure', 'val', '10001'))
    assert rep['unsorted'] == 1 and rep['heading_flip'] == 3 and rep.total == 4
    key = list(zip(v.timestamp.tolist(), v.track_id.tolist()))
    assert key == sorted(key)
    h = v.heading[v.track_id == '202']
    assert np.allclose(h, math.pi / 2, atol=1e-3)  # the flipped steps 60..62 turned back


def test_cooperative_view_empty_velocities_are_filled(fixture_root):
    v, rep = read_view(view_csv(fixture_root, 'cooperative', 'val', '10001'))
    assert rep['velocity_from_positions'] == len(v) == 290
    assert np.isfinite(v.velocity).all()
    av = v.track_id == '1'
    np.testing.assert_allclose(v.velocity[av], [[8.0, 0.0]] * av.sum(), atol=1e-3)
    assert set(v.from_side.tolist()) == {'veh'}
    assert v.road_side_id[av][0] == '-1' and v.car_side_id[av][0] == '1'
    assert v.vic_tag[av][0] == 'AV'


def test_traffic_lights(fixture_root):
    tl = read_traffic_lights(traffic_light_csv(fixture_root, 'val', '10001'))
    assert len(tl) == 200
    assert np.all(np.diff(tl.timestamp) >= 0)
    assert tl.position.shape == (200, 2) and tl.color.shape == (200, 3)
    assert tl.lane_id[0] == 'lane_101' and tuple(tl.color[0]) == ('GREEN', 'RED', 'RED')
    assert tuple(tl.remain[0]) == (6.0, 10.0, 10.0) and tl.direction[1] == 2.0


def test_hdmap(fixture_root):
    m = read_hdmap(map_json(fixture_root, 'yizhuang#4-1_po'))
    assert m.map_id == 'hdmap4' and sorted(m.lanes) == ['101', '102', '103', '104']
    lane = m.lanes['101']
    np.testing.assert_array_equal(lane.centerline, [[419820.0, 4730993.5], [419840.0, 4730993.5],
                                                    [419860.25, 4730993.75]])
    assert lane.centerline.dtype == np.float64
    assert lane.l_neighbor_id == '102' and lane.r_neighbor_id is None
    assert lane.successors == ['103'] and lane.predecessors == []
    assert lane.has_traffic_control is True and lane.is_intersection is False
    assert m.lanes['102'].l_neighbor_id is None  # the string "None"
    assert m.lanes['104'].turn_direction == 'LEFT' and m.lanes['104'].is_intersection
    assert '1' in m.stoplines and '7' in m.crosswalks


def test_read_scene_full(fixture_root):
    rep = RepairReport()
    s = read_scene(fixture_root, 'val', '10001', report=rep)
    assert s.city == 'PEK' and s.intersect_id == 'yizhuang#4-1_po'
    assert len(s.vehicle) == 290 and len(s.infrastructure) == 190 and len(s.cooperative) == 290
    assert len(s.ground_truth) == 300 and len(s.traffic_lights) == 200
    assert len(s.hd_map.lanes) == 4
    assert len(s.timestamps()) == 100
    # AV (x0 = 419849.37, 8 m/s along x) at history step 49 (t = 4.9 s).
    np.testing.assert_allclose(s.origin, [419849.37 + 8 * 4.9, 4730993.75], atol=1e-6)
    assert rep['heading_flip'] == 3 and rep['velocity_from_positions'] == 290
    gt = s.ground_truth
    ped = gt.track_id == '3'
    assert (gt.car_side_id[ped] == '').sum() == 10  # unseen by the vehicle for 10 steps
    assert (gt.road_side_id[ped] == '').all()


def test_read_scene_optional_parts_absent(fixture_root):
    s = read_scene(fixture_root, 'val', '10002')
    assert s.cooperative is None and s.traffic_lights is None and s.ground_truth is None
    assert s.infrastructure is not None and s.hd_map is not None
    s = read_scene(fixture_root, 'val', '10002', views=('vehicle',), with_map=False)
    assert s.infrastructure is None and s.hd_map is None


def test_read_scene_missing_vehicle_view(fixture_root):
    with pytest.raises(DatasetError) as e:
        read_scene(fixture_root, 'val', '99999')
    assert e.value.path.endswith('vehicle-trajectories/val/data/99999.csv')


def test_read_scene_missing_map_names_expected_path(tree):
    (tree / 'maps' / 'hdmap4.json').unlink()
    with pytest.raises(DatasetError) as e:
        read_scene(tree, 'val', '10001')
    assert e.value.path == str(tree / 'maps' / 'hdmap4.json')
    assert 'not found' in e.value.reason
    assert read_scene(tree, 'val', '10001', with_map=False).hd_map is None


def test_read_scene_origin_falls_back_to_mean(tree):
    # Keep only the first 20 steps: no history step 49 -> the mean vehicle position.
    p = view_csv(tree, 'vehicle', 'val', '10002')
    lines = p.read_text().splitlines()
    p.write_text('\n'.join(lines[:41]) + '\n')
    s = read_scene(tree, 'val', '10002', views=('vehicle',), with_map=False)
    np.testing.assert_allclose(s.origin, s.vehicle.position[:, :2].mean(axis=0))
