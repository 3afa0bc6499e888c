"""Shared fixtures: the hand-made V2X-Seq-TFD tree and small file helpers."""
import shutil
from types import SimpleNamespace
from pathlib import Path

import pytest

FIXTURE_ROOT = Path(__file__).parent / 'fixtures' / 'V2X-Seq-TFD'

VIEW_HEADER = ('city,timestamp,id,type,sub_type,tag,x,y,z,length,width,height,theta,v_x,v_y,'
               'intersect_id')
COOP_HEADER = VIEW_HEADER + ',vic_tag,from_side,car_side_id,road_side_id'
IX = 'yizhuang#4-1_po'


def row(t='1626247370.0', id_='1', type_='VEHICLE', sub='CAR', tag='OTHERS', x='419849.37',
        y='4730993.75', z='-0.5', l='4.6', w='1.9', h='1.5', theta='0.0', vx='8.0', vy='0.0',
        ix=IX):
    """One single-view CSV line with defaults; override any field by keyword."""
    return ','.join(['PEK', t, id_, type_, sub, tag, x, y, z, l, w, h, theta, vx, vy, ix])


@pytest.fixture
def fixture_root():
    return FIXTURE_ROOT


@pytest.fixture
def tree(tmp_path):
    """A writable copy of the fixture tree."""
    dst = tmp_path / 'V2X-Seq-TFD'
    shutil.copytree(FIXTURE_ROOT, dst)
    return dst


@pytest.fixture
def write_csv(tmp_path):
    """write_csv(lines, name='v.csv') -> path of a CSV made of the given lines."""
    def _write(lines, name='v.csv'):
        p = tmp_path / name
        p.write_text('\n'.join(lines) + '\n', encoding='utf-8')
        return p
    return _write


@pytest.fixture
def csvkit():
    """Helpers for writing CSV lines: .row(**fields), .VIEW_HEADER, .COOP_HEADER, .IX."""
    return SimpleNamespace(row=row, VIEW_HEADER=VIEW_HEADER, COOP_HEADER=COOP_HEADER, IX=IX)
