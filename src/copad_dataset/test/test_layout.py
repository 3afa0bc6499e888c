from pathlib import Path

import pytest

from copad_dataset.errors import DatasetError
from copad_dataset.layout import (ground_truth_csv, list_scenes, map_json, map_number,
                                  traffic_light_csv, view_csv)


def test_view_paths_follow_the_real_layout():
    r = Path('/d/V2X-Seq-TFD')
    coop = r / 'cooperative-vehicle-infrastructure'
    assert view_csv(r, 'vehicle', 'val', '7') == coop / 'vehicle-trajectories/val/data/7.csv'
    assert view_csv(r, 'infrastructure', 'train', '7') == \
        coop / 'infrastructure-trajectories/train/data/7.csv'
    assert view_csv(r, 'cooperative', 'val', '7') == coop / 'cooperative-trajectories/val/data/7.csv'
    assert view_csv(r, 'single-vehicle', 'val', '7') == r / 'single-vehicle/trajectories/val/data/7.csv'
    assert view_csv(r, 'single-infrastructure', 'val', '7') == \
        r / 'single-infrastructure/trajectories/val/data/7.csv'
    assert traffic_light_csv(r, 'val', '7') == coop / 'traffic-light/val/7.csv'
    assert ground_truth_csv(r, 'val', '7') == r / 'copad-ground-truth/val/data/7.csv'


def test_unknown_view_is_rejected_with_the_known_ones():
    with pytest.raises(ValueError, match='single-vehicle'):
        view_csv('/d', 'drone', 'val', '7')


@pytest.mark.parametrize('ix, n', [('yizhuang#4-1_po', 4), ('yizhuang#13-2', 13), ('x#0', 0)])
def test_map_number_from_intersect_id(ix, n):
    assert map_number(ix) == n
    assert map_json('/d', ix) == Path(f'/d/maps/hdmap{n}.json')


@pytest.mark.parametrize('ix', ['yizhuang', '', 'yizhuang#x-1'])
def test_unparsable_intersect_id(ix):
    with pytest.raises(ValueError, match='map number'):
        map_json('/d', ix)


def test_list_scenes(fixture_root, tmp_path):
    assert list_scenes(fixture_root, 'val') == ['10001', '10002']
    with pytest.raises(DatasetError) as e:
        list_scenes(tmp_path, 'val')
    assert 'vehicle-trajectories' in e.value.path and "'val'" in e.value.reason
