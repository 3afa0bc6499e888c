"""Every bad-input condition of the README table: its error (path, line, column) or its repair."""
import json

import numpy as np
import pytest

from copad_dataset.errors import DatasetError
from copad_dataset.reader import read_hdmap, read_traffic_lights, read_view


def _err(path, **kw):
    with pytest.raises(DatasetError) as e:
        read_view(path, **kw)
    assert e.value.path == str(path)
    assert 'np.' not in str(e.value)  # plain values in the message, not numpy reprs
    return e.value


def test_non_numeric_field(write_csv, csvkit):
    p = write_csv([csvkit.VIEW_HEADER, csvkit.row(), csvkit.row(t='1626247370.1', x='abc')])
    e = _err(p)
    assert (e.line, e.column) == (3, 'x') and "'abc'" in e.reason
    assert str(e).startswith(f"{p}:3: column 'x':")


@pytest.mark.parametrize('value', ['nan', 'inf', ''])
def test_nan_or_empty_numeric_field(write_csv, csvkit, value):
    p = write_csv([csvkit.VIEW_HEADER, csvkit.row(theta=value)])
    e = _err(p)
    assert (e.line, e.column) == (2, 'theta')


def test_missing_column(write_csv, csvkit):
    header = csvkit.VIEW_HEADER.replace(',theta', '')
    line = csvkit.row().split(',')
    del line[12]
    e = _err(write_csv([header, ','.join(line)]))
    assert (e.line, e.column) == (1, 'theta') and 'missing column' in e.reason


def test_extra_column(write_csv, csvkit):
    e = _err(write_csv([csvkit.VIEW_HEADER + ',score', csvkit.row() + ',0.9']))
    assert (e.line, e.column) == (1, 'score') and 'unexpected column' in e.reason


def test_reordered_columns_read_the_same(write_csv, csvkit):
    names = csvkit.VIEW_HEADER.split(',')
    cells = csvkit.row(x='419849.5').split(',')
    perm = list(reversed(range(len(names))))
    p = write_csv([','.join(names[i] for i in perm), ','.join(cells[i] for i in perm)])
    v, _ = read_view(p)
    assert v.position[0, 0] == 419849.5 and v.track_id[0] == '1'


def test_wrong_field_count(write_csv, csvkit):
    e = _err(write_csv([csvkit.VIEW_HEADER, csvkit.row(), csvkit.row() + ',extra']))
    assert e.line == 3 and 'expected 16 fields' in e.reason


def test_header_only_is_an_empty_scene(write_csv, csvkit):
    e = _err(write_csv([csvkit.VIEW_HEADER]))
    assert e.line == 1 and 'empty scene' in e.reason


def test_missing_file(tmp_path):
    e = _err(tmp_path / 'nope.csv')
    assert 'not found' in e.reason


def test_unknown_type_lists_known(write_csv, csvkit):
    e = _err(write_csv([csvkit.VIEW_HEADER, csvkit.row(), csvkit.row(id_='2', type_='SPACESHIP')]))
    assert (e.line, e.column) == (3, 'type') and 'PEDESTRIAN' in e.reason


def test_unknown_sub_type(write_csv, csvkit):
    e = _err(write_csv([csvkit.VIEW_HEADER, csvkit.row(sub='SEDAN')]))
    assert (e.line, e.column) == (2, 'sub_type') and 'TRICYCLIST' in e.reason


def test_type_compared_upper_case(write_csv, csvkit):
    v, _ = read_view(write_csv([csvkit.VIEW_HEADER, csvkit.row(type_='vehicle', sub='car')]))
    assert v.obj_type[0] == 'VEHICLE' and v.sub_type[0] == 'CAR'


def test_timestamp_far_off_grid(write_csv, csvkit):
    e = _err(write_csv([csvkit.VIEW_HEADER, csvkit.row(), csvkit.row(t='1626247370.12')]))
    assert (e.line, e.column) == (3, 'timestamp') and '20.0 ms' in e.reason


def test_timestamp_slightly_off_grid_is_snapped(write_csv, csvkit):
    p = write_csv([csvkit.VIEW_HEADER, csvkit.row(t='1626247370.003'),
                   csvkit.row(t='1626247370.1'), csvkit.row(t='1626247370.196', x='419850.17')])
    v, rep = read_view(p)
    assert rep['off_grid_snapped'] == 2
    assert v.timestamp.tolist() == [1626247370.0, 1626247370.1, 1626247370.2]


def test_identical_duplicates_dropped(write_csv, csvkit):
    p = write_csv([csvkit.VIEW_HEADER, csvkit.row(), csvkit.row(id_='2'), csvkit.row(),
                   csvkit.row(x='419849.370')])  # same value, other text: still identical
    v, rep = read_view(p)
    assert rep['duplicate_row'] == 2 and len(v) == 2


def test_conflicting_duplicates(write_csv, csvkit):
    p = write_csv([csvkit.VIEW_HEADER, csvkit.row(), csvkit.row(id_='2'), csvkit.row(y='4730999.0')])
    v, rep = read_view(p)
    assert rep['duplicate_conflict'] == 1 and len(v) == 2
    assert v.position[v.track_id == '1'][0, 1] == 4730993.75  # the first one is kept
    e = _err(p, strict=True)
    assert (e.line, e.column) == (4, 'y') and 'line 2' in e.reason


def test_unsorted_rows_are_sorted(write_csv, csvkit):
    p = write_csv([csvkit.VIEW_HEADER, csvkit.row(t='1626247370.1'), csvkit.row(id_='2'),
                   csvkit.row()])
    v, rep = read_view(p)
    assert rep['unsorted'] == 1
    assert v.timestamp.tolist() == [1626247370.0, 1626247370.0, 1626247370.1]
    assert v.track_id.tolist() == ['1', '2', '1']


def test_empty_velocity_from_finite_differences(write_csv, csvkit):
    p = write_csv([csvkit.VIEW_HEADER,
                   csvkit.row(t='1626247370.0', x='100.0', vx='', vy=''),
                   csvkit.row(t='1626247370.1', x='101.0', vx='', vy=''),
                   csvkit.row(t='1626247370.3', x='103.0', vx='5.0', vy='0.5'),  # after a gap
                   csvkit.row(id_='2', vx='', vy='')])                            # single row
    v, rep = read_view(p)
    assert rep['velocity_from_positions'] == 3
    one = v.velocity[v.track_id == '1']
    np.testing.assert_allclose(one[:2, 0], [10.0, 10.0], rtol=1e-6)
    assert tuple(one[2]) == (5.0, 0.5)  # given velocities are kept
    assert tuple(v.velocity[v.track_id == '2'][0]) == (0.0, 0.0)


def test_different_intersection_in_one_file(write_csv, csvkit):
    e = _err(write_csv([csvkit.VIEW_HEADER, csvkit.row(), csvkit.row(id_='2', ix='yizhuang#5')]))
    assert (e.line, e.column) == (3, 'intersect_id')


def test_cooperative_required_columns(write_csv, csvkit):
    e = _err(write_csv([csvkit.VIEW_HEADER, csvkit.row()]), cooperative=True)
    assert (e.line, e.column) == (1, 'vic_tag')


def test_light_bad_number(write_csv):
    p = write_csv(['city,timestamp,x,y,direction,lane_id,color_1,remain_1,color_2,remain_2,'
                   'color_3,remain_3,intersect_id',
                   'PEK,1626247370.0,1.0,2.0,1.0,l1,RED,x,RED,3.0,RED,4.0,yizhuang#4-1_po'])
    with pytest.raises(DatasetError) as e:
        read_traffic_lights(p)
    assert (e.value.line, e.value.column) == (2, 'remain_1')


def _lane(**over):
    lane = {'has_traffic_control': False, 'lane_type': 'CITY_DRIVING', 'turn_direction': 'NONE',
            'is_intersection': False, 'l_neighbor_id': None, 'r_neighbor_id': None,
            'predecessors': [], 'successors': [], 'centerline': ['(1.0, 2.0)', '(3.0, 4.0)']}
    lane.update(over)
    return lane


def test_map_errors(tmp_path):
    p = tmp_path / 'hdmap4.json'
    with pytest.raises(DatasetError) as e:
        read_hdmap(p)
    assert e.value.path == str(p) and 'not found' in e.value.reason

    p.write_text('{"LANE": {\n"1": [}\n')
    with pytest.raises(DatasetError) as e:
        read_hdmap(p)
    assert e.value.line == 2 and 'invalid JSON' in e.value.reason

    p.write_text(json.dumps({'LANE': {'7': _lane(centerline=['(1.0, 2.0)', '(3.0; 4.0)'])}}))
    with pytest.raises(DatasetError) as e:
        read_hdmap(p)
    assert e.value.column == 'LANE/7/centerline[1]'

    p.write_text(json.dumps({'STOPLINE': {}}))
    with pytest.raises(DatasetError) as e:
        read_hdmap(p)
    assert e.value.column == 'LANE'


def test_map_lenient_forms(tmp_path):
    p = tmp_path / 'hdmap4.json'
    p.write_text(json.dumps({'LANE': {'7': _lane(l_neighbor_id='None', r_neighbor_id=12,
                                                  is_intersection='True', predecessors=None,
                                                  centerline=['(1.5,2)', [3, 4.25]])}}))
    lane = read_hdmap(p).lanes['7']
    assert lane.l_neighbor_id is None and lane.r_neighbor_id == '12'
    assert lane.is_intersection is True and lane.predecessors == []
    assert lane.centerline.tolist() == [[1.5, 2.0], [3.0, 4.25]]
