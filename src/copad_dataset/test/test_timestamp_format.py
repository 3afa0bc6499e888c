"""Timestamps are written as the dataset writes them (one decimal on the 0.1 s grid)."""
import re

import numpy as np

from copad_dataset.layout import view_csv
from copad_dataset.reader import read_scene, read_view
from copad_dataset.scene import Scene, ViewTracks
from copad_dataset.writer import format_timestamp, view_csv_text, write_scene

from .conftest import FIXTURE_ROOT


def _stamp_texts(path):
    lines = path.read_text(encoding='utf-8').splitlines()
    k = lines[0].split(',').index('timestamp')
    return [line.split(',')[k] for line in lines[1:]]


def test_format_timestamp():
    assert format_timestamp(1626000015.1999998) == '1626000015.2'
    assert format_timestamp(1626000015.2) == '1626000015.2'
    assert format_timestamp(1626247370.0) == '1626247370.0'
    assert format_timestamp(1626247370.0 + 0.1 * 7) == '1626247370.7'
    assert format_timestamp(-1.5) == '-1.5'
    assert format_timestamp(1626247370.53) == '1626247370.53'      # off the grid: exact text
    assert float(format_timestamp(1626247370.0000021)) == 1626247370.0000021


def test_scene_grid_is_exactly_k_over_10():
    sc = read_scene(FIXTURE_ROOT, 'val', '10001')
    ts = sc.timestamps()
    k = np.rint(ts * 10)
    assert (ts == k / 10).all() and (np.diff(k) == 1).all()


def test_drifting_grid_stamps_written_like_the_dataset(tmp_path):
    # t0 + 0.1 * i drifts off k/10 in the last bits (1626000015.1999998): written as the grid.
    t = 1626000000.0 + 0.1 * np.arange(200)
    assert any('99999' in repr(x) or '00000' in repr(x) for x in t.tolist())
    r = len(t)
    v = ViewTracks(timestamp=t, track_id=np.full(r, '1'), obj_type=np.full(r, 'VEHICLE'),
                   sub_type=np.full(r, 'CAR'), tag=np.full(r, 'AV'), position=np.zeros((r, 3)),
                   size=np.ones((r, 3)), heading=np.zeros(r), velocity=np.zeros((r, 2)))
    text = view_csv_text(v, city='PEK', intersect_id='yizhuang#4-1_po')
    stamps = [line.split(',')[1] for line in text.splitlines()[1:]]
    assert all(re.fullmatch(r'\d{10}\.\d', s) for s in stamps)
    assert stamps[152] == '1626000015.2'
    p = tmp_path / 'v.csv'
    p.write_text(text, encoding='utf-8')
    back, rep = read_view(p)
    assert (back.timestamp == (16260000000 + np.arange(200)) / 10).all() and rep.total == 0


def test_rewritten_fixture_scene_has_the_fixture_timestamp_text(tmp_path):
    sc = read_scene(FIXTURE_ROOT, 'val', '10001')
    write_scene(tmp_path, sc)
    for name in ('vehicle', 'infrastructure', 'cooperative'):
        src = view_csv(FIXTURE_ROOT, name, 'val', '10001')
        out = view_csv(tmp_path, name, 'val', '10001')
        assert sorted(set(_stamp_texts(out))) == sorted(set(_stamp_texts(src)))
        assert all(re.fullmatch(r'\d{10}\.\d', s) for s in _stamp_texts(out))
