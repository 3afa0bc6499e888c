"""write -> read gives back exactly the same numbers (bit for bit) and strings."""
import os
from dataclasses import fields

import numpy as np
import pytest

from copad_dataset.layout import (ground_truth_csv, map_json, traffic_light_csv, view_csv)
from copad_dataset.reader import read_hdmap, read_scene, read_traffic_lights, read_view
from copad_dataset.scene import HDMap, LaneSegmentData, Scene, TrafficLights, ViewTracks
from copad_dataset.writer import write_hdmap, write_scene, write_traffic_lights, write_view


def _view(rng, n_agents=4, steps=12, coop=False):
    t0 = 1626247370.0
    t = np.repeat((t0 * 10 + np.arange(steps)) / 10, n_agents)
    ids = np.tile(np.array([str(i) for i in range(10, 10 + n_agents)]), steps)
    r = len(t)
    # Awkward floats on purpose: full 17-digit values, negative zero, a tiny value.
    pos = rng.normal([4.2e5, 4.73e6, -0.5], [50.0, 50.0, 1.0], (r, 3))
    pos[0, 2] = -0.0
    pos[-1, 2] = 1e-300
    v = ViewTracks(timestamp=t, track_id=ids, obj_type=np.full(r, 'VEHICLE'),
                   sub_type=np.full(r, 'BUS'), tag=np.full(r, 'OTHERS'), position=pos,
                   size=rng.uniform(0.5, 12.0, (r, 3)), heading=rng.uniform(-0.2, 0.2, r),
                   velocity=rng.normal(0, 3, (r, 2)))
    v.tag[ids == '10'] = 'AV'
    if coop:
        v.vic_tag = np.full(r, 'OTHERS')
        v.from_side = np.where(np.arange(r) % 3 == 0, 'inf', 'fused')
        v.car_side_id = np.where(np.arange(r) % 2 == 0, ids, '')
        v.road_side_id = np.full(r, '301')
    return v


def _assert_view_equal(a, b):
    assert len(a) == len(b)
    for f in fields(ViewTracks):
        x, y = a.column(f.name), b.column(f.name)
        if x.dtype.kind == 'f':
            # Exact, including the sign of zero.
            assert x.tobytes() == y.tobytes(), f.name
        else:
            assert x.tolist() == y.tolist(), f.name


@pytest.mark.parametrize('coop', [False, True])
def test_view_roundtrip_exact(tmp_path, coop):
    v = _view(np.random.default_rng(3), coop=coop)
    p = tmp_path / 'v.csv'
    write_view(p, v, city='PEK', intersect_id='yizhuang#4-1_po', cooperative=coop)
    back, rep = read_view(p)
    assert rep.total == 0
    _assert_view_equal(back, v)
    assert [q.name for q in tmp_path.iterdir()] == ['v.csv']  # no temp file left behind


def test_header_and_format_are_the_real_ones(tmp_path):
    v = _view(np.random.default_rng(0), n_agents=1, steps=1)
    v.velocity[:] = np.nan  # written as empty fields, like the dataset's fused files
    p = tmp_path / 'v.csv'
    write_view(p, v, city='PEK', intersect_id='yizhuang#4-1_po', cooperative=True)
    lines = p.read_text().splitlines()
    assert lines[0] == ('city,timestamp,id,type,sub_type,tag,x,y,z,length,width,height,theta,'
                        'v_x,v_y,intersect_id,vic_tag,from_side,car_side_id,road_side_id')
    cells = lines[1].split(',')
    assert cells[:6] == ['PEK', '1626247370.0', '10', 'VEHICLE', 'BUS', 'AV']
    assert cells[13:16] == ['', '', 'yizhuang#4-1_po'] and cells[16:] == ['', '', '', '']


def test_traffic_lights_roundtrip_exact(tmp_path):
    rng = np.random.default_rng(1)
    n = 6
    tl = TrafficLights(timestamp=1626247370.0 + np.arange(n) / 10,
                       position=rng.normal(4.2e5, 10, (n, 2)), direction=np.arange(n) % 4 + 1.0,
                       lane_id=np.array([f'lane_{i}' for i in range(n)]),
                       color=np.array([['GREEN', 'RED', 'YELLOW']] * n),
                       remain=rng.uniform(0, 30, (n, 3)))
    p = tmp_path / 'tl.csv'
    write_traffic_lights(p, tl, city='PEK', intersect_id='yizhuang#4-1_po')
    back = read_traffic_lights(p)
    for name in ('timestamp', 'position', 'direction', 'remain'):
        assert getattr(back, name).tobytes() == getattr(tl, name).tobytes(), name
    assert back.lane_id.tolist() == tl.lane_id.tolist() and back.color.tolist() == tl.color.tolist()


def _map(rng):
    return HDMap('hdmap4', lanes={
        '5': LaneSegmentData('5', rng.normal(4.2e5, 100, (7, 2)), True, 'LEFT', True,
                             'CITY_DRIVING', '6', None, ['1', '2'], ['9']),
        '6': LaneSegmentData('6', rng.normal(4.2e5, 100, (2, 2)))},
        stoplines={'1': {'centerline': ['(1.0, 2.0)', '(3.0, 4.0)']}}, crosswalks={})


def test_hdmap_roundtrip_exact(tmp_path):
    m = _map(np.random.default_rng(2))
    p = tmp_path / 'hdmap4.json'
    write_hdmap(p, m)
    text = p.read_text()
    assert '"centerline": [\n' in text and '"(' in text  # points as "(x, y)" strings
    back = read_hdmap(p)
    assert back.map_id == 'hdmap4' and list(back.lanes) == ['5', '6']
    for k, lane in m.lanes.items():
        b = back.lanes[k]
        assert b.centerline.tobytes() == lane.centerline.tobytes()
        assert (b.is_intersection, b.turn_direction, b.has_traffic_control, b.lane_type,
                b.l_neighbor_id, b.r_neighbor_id, b.predecessors, b.successors) == \
            (lane.is_intersection, lane.turn_direction, lane.has_traffic_control, lane.lane_type,
             lane.l_neighbor_id, lane.r_neighbor_id, lane.predecessors, lane.successors)
    assert back.stoplines == m.stoplines and back.crosswalks == {}


def test_write_scene_then_read_scene(tmp_path):
    rng = np.random.default_rng(4)
    veh = _view(rng, steps=60)
    gt = _view(rng, steps=60, coop=True)
    scene = Scene('42', 'train', intersect_id='yizhuang#4-1_po', vehicle=veh,
                  cooperative=_view(rng, steps=60, coop=True), ground_truth=gt, hd_map=_map(rng))
    written = write_scene(tmp_path, scene)
    assert set(written) == {view_csv(tmp_path, 'vehicle', 'train', '42'),
                            view_csv(tmp_path, 'cooperative', 'train', '42'),
                            ground_truth_csv(tmp_path, 'train', '42'),
                            map_json(tmp_path, 'yizhuang#4-1_po')}
    assert not traffic_light_csv(tmp_path, 'train', '42').exists()
    back = read_scene(tmp_path, 'train', '42')
    _assert_view_equal(back.vehicle, veh)
    _assert_view_equal(back.ground_truth, gt)
    assert back.infrastructure is None and back.traffic_lights is None
    # Origin: the AV (id '10') at step 49.
    av49 = veh.position[(veh.tag == 'AV') & (veh.timestamp == back.timestamps()[49]), :2][0]
    assert back.origin.tolist() == av49.tolist()

    # The shared map file is left alone when identical, replaced when it differs.
    mp = map_json(tmp_path, 'yizhuang#4-1_po')
    os.utime(mp, ns=(1, 1))
    assert mp not in write_scene(tmp_path, scene)
    assert mp.stat().st_mtime_ns == 1
    scene.hd_map.lanes['6'].successors = ['5']
    assert mp in write_scene(tmp_path, scene)
    assert read_hdmap(mp).lanes['6'].successors == ['5']


def test_writer_rejects_inconsistent_lengths(tmp_path):
    v = _view(np.random.default_rng(5))
    v.heading = v.heading[:-1]
    with pytest.raises(ValueError, match='heading'):
        write_view(tmp_path / 'v.csv', v, city='PEK', intersect_id='x#1')
    assert not (tmp_path / 'v.csv').exists()
