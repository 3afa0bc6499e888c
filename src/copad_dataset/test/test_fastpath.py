"""The fast path (pandas' C engine) against the slow path (csv module): the same scenes, the same
repairs and the same errors (path, line, column, reason) on every fixture and on bad variants."""
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from copad_dataset import reader
from copad_dataset.errors import DatasetError
from copad_dataset.layout import list_scenes
from copad_dataset.reader import load_view, read_scene, read_traffic_lights
from copad_dataset.scene import TrafficLights, ViewTracks

from .conftest import FIXTURE_ROOT

TRAJECTORY_CSVS = sorted(p for p in FIXTURE_ROOT.rglob('*.csv') if '/data/' in p.as_posix())
LIGHT_CSVS = sorted((FIXTURE_ROOT / 'cooperative-vehicle-infrastructure' / 'traffic-light')
                    .rglob('*.csv'))


def _same_array(a, b, name):
    assert a.shape == b.shape, name
    if a.dtype.kind == 'f':
        assert b.dtype.kind == 'f' and a.tobytes() == b.tobytes(), name   # bit for bit, -0.0 too
    else:
        assert a.dtype.kind == b.dtype.kind == 'U', name
        assert a.tolist() == b.tolist(), name


def _same_view(a: ViewTracks, b: ViewTracks):
    for f in fields(ViewTracks):
        _same_array(a.column(f.name), b.column(f.name), f.name)


def _same_lights(a: TrafficLights, b: TrafficLights):
    for name in TrafficLights.__dataclass_fields__:
        _same_array(getattr(a, name), getattr(b, name), name)


def _outcome(fn):
    try:
        return 'ok', fn()
    except DatasetError as e:
        return 'error', (e.path, e.line, e.column, e.reason)


def _both_view(path, **kw):
    before = dict(reader.PATH_COUNTS)
    fast = _outcome(lambda: load_view(path, fast=True, **kw))
    took = {k: reader.PATH_COUNTS[k] - before.get(k, 0) for k in ('fast', 'declined', 'reparsed')}
    slow = _outcome(lambda: load_view(path, fast=False, **kw))
    assert fast[0] == slow[0], (fast, slow)
    if fast[0] == 'error':
        assert fast[1] == slow[1]
    else:
        a, b = fast[1], slow[1]
        _same_view(a.tracks, b.tracks)
        assert a.report.entries == b.report.entries
        assert (a.city, a.intersect_id, a.cooperative) == (b.city, b.intersect_id, b.cooperative)
    return fast[0], took


@pytest.mark.parametrize('path', TRAJECTORY_CSVS, ids=lambda p: p.relative_to(FIXTURE_ROOT).as_posix())
def test_every_fixture_view_same_on_both_paths(path):
    outcome, took = _both_view(path)
    assert outcome == 'ok' and took['fast'] == 1   # the fixtures are read by the fast path


@pytest.mark.parametrize('path', LIGHT_CSVS, ids=lambda p: p.name)
def test_every_fixture_light_file_same_on_both_paths(path):
    rf, rs = reader.RepairReport(), reader.RepairReport()
    _same_lights(read_traffic_lights(path, rf, fast=True), read_traffic_lights(path, rs, fast=False))
    assert rf.entries == rs.entries


@pytest.mark.parametrize('scene_id', list_scenes(FIXTURE_ROOT, 'val'))
def test_every_fixture_scene_same_on_both_paths(scene_id):
    rf, rs = reader.RepairReport(), reader.RepairReport()
    a = read_scene(FIXTURE_ROOT, 'val', scene_id, report=rf, fast=True)
    b = read_scene(FIXTURE_ROOT, 'val', scene_id, report=rs, fast=False)
    for name in ('vehicle', 'infrastructure', 'cooperative', 'ground_truth'):
        va, vb = getattr(a, name), getattr(b, name)
        assert (va is None) == (vb is None)
        if va is not None:
            _same_view(va, vb)
    assert (a.traffic_lights is None) == (b.traffic_lights is None)
    if a.traffic_lights is not None:
        _same_lights(a.traffic_lights, b.traffic_lights)
    assert rf.entries == rs.entries and rf.total > 0        # the fixtures hold repairs
    assert a.origin.tobytes() == b.origin.tobytes()
    assert (a.city, a.intersect_id) == (b.city, b.intersect_id)


# --- bad and unusual variants of a fixture file: each edits the text of a roadside view.
BASE = (FIXTURE_ROOT / 'cooperative-vehicle-infrastructure' / 'infrastructure-trajectories' / 'val'
        / 'data' / '10001.csv')
COOP = (FIXTURE_ROOT / 'cooperative-vehicle-infrastructure' / 'cooperative-trajectories' / 'val'
        / 'data' / '10001.csv')


def _cell(lines, line_no, column, value):
    header = lines[0].split(',')
    cells = lines[line_no - 1].split(',')
    cells[header.index(column)] = value
    lines[line_no - 1] = ','.join(cells)
    return lines


VARIANTS = {
    'unchanged': lambda L: L,
    'non_numeric_x': lambda L: _cell(L, 5, 'x', 'abc'),
    'nan_theta': lambda L: _cell(L, 4, 'theta', 'nan'),
    'inf_y': lambda L: _cell(L, 6, 'y', 'inf'),
    'huge_z': lambda L: _cell(L, 6, 'z', '1e400'),
    'empty_length': lambda L: _cell(L, 3, 'length', ''),
    'empty_velocity': lambda L: _cell(L, 3, 'v_x', ''),
    'nan_text_velocity': lambda L: _cell(L, 3, 'v_y', 'NaN'),
    'inf_velocity': lambda L: _cell(L, 3, 'v_y', '-inf'),
    'empty_id': lambda L: _cell(L, 7, 'id', ''),
    'leading_zero_ids': lambda L: [L[0]] + [_cell([L[0], x], 2, 'id', '00' + x.split(',')[2])[1]
                                            for x in L[1:]],
    'unknown_type': lambda L: _cell(L, 4, 'type', 'SPACESHIP'),
    'lower_case_type': lambda L: _cell(L, 4, 'type', 'vehicle'),
    'unknown_sub_type': lambda L: _cell(L, 4, 'sub_type', 'ZEPPELIN'),
    'other_intersection': lambda L: _cell(L, 8, 'intersect_id', 'yizhuang#9-1_po'),
    'other_city': lambda L: _cell(L, 9, 'city', 'SHA'),
    'far_off_grid': lambda L: _cell(L, 5, 'timestamp', '1626247370.53'),
    'slightly_off_grid': lambda L: _cell(L, 5, 'timestamp',
                                         str(float(L[4].split(',')[1]) + 0.002)),
    'extra_field': lambda L: L[:4] + [L[4] + ',9'] + L[5:],
    'short_line': lambda L: L[:4] + [L[4].rsplit(',', 1)[0]] + L[5:],
    'blank_line': lambda L: L[:4] + [''] + L[4:],
    'commas_only_line': lambda L: L[:4] + [',' * 15] + L[4:],
    'spaces': lambda L: [L[0]] + [x.replace(',', ', ') for x in L[1:]],
    'quoted': lambda L: [L[0]] + [x.replace(',PEK,', ',"PEK",').replace('PEK,', '"PEK",', 1)
                                  for x in L[1:]],
    'crlf': lambda L: [x + '\r' for x in L],
    'bom': lambda L: ['\ufeff' + L[0]] + L[1:],
    'reordered_columns': lambda L: [','.join(reversed(x.split(','))) for x in L],
    'missing_column': lambda L: [','.join(x.split(',')[:-1]) for x in L],
    'extra_column': lambda L: [L[0] + ',score'] + [x + ',0.5' for x in L[1:]],
    'doubled_column': lambda L: [L[0] + ',x'] + [x + ',1.0' for x in L[1:]],
    'header_only': lambda L: L[:1],
    'identical_duplicate': lambda L: L[:6] + [L[5]] + L[6:],
    'conflicting_duplicate': lambda L: L[:6] + [_cell([L[0], L[5]], 2, 'x', '1.5')[1]] + L[6:],
    'long_floats': lambda L: _cell(L, 3, 'x', '419853.470000000000000000001'),
    'exponent_floats': lambda L: _cell(L, 3, 'height', '15e-1'),
    'plus_sign': lambda L: _cell(L, 3, 'z', '+0.6'),
    'negative_zero': lambda L: _cell(L, 3, 'theta', '-0.0'),
    'hex_float': lambda L: _cell(L, 3, 'z', '0x10'),
    'underscore_float': lambda L: _cell(L, 3, 'z', '1_0'),
    'integer_column': lambda L: [L[0]] + [_cell([L[0], x], 2, 'length', str(3 + i % 4))[1]
                                          for i, x in enumerate(L[1:])],
    'integer_column_negative_zero': lambda L: [L[0]] + [
        _cell([L[0], x], 2, 'z', '-0' if i == 3 else str(i % 3))[1] for i, x in enumerate(L[1:])],
    'integer_column_huge': lambda L: _cell(L, 3, 'z', '123456789012345678901234567890'),
    'bool_like_column': lambda L: [L[0]] + [_cell([L[0], x], 2, 'z', 'True')[1] for x in L[1:]],
    'space_around_number': lambda L: _cell(L, 3, 'x', ' 419853.47 '),
    'whitespace_only_velocity': lambda L: _cell(L, 3, 'v_x', ' '),
    'whitespace_only_theta': lambda L: _cell(L, 3, 'theta', '  '),
    'tab_in_id': lambda L: _cell(L, 3, 'id', '\t201'),
    'space_in_tag': lambda L: _cell(L, 3, 'tag', 'AV '),
    'blank_lines_at_end': lambda L: L + ['', ''],
    'nul_byte': lambda L: _cell(L, 3, 'tag', 'A\x00V'),
    'cr_only_line_ends': 'cr-only',
    'unicode_ids': lambda L: [L[0]] + [_cell([L[0], x], 2, 'id', 'Fahrzeug-' + x.split(',')[2] + '-ü')[1]
                                       for x in L[1:]],
    'not_utf8': None,    # bytes, see below
    'no_trailing_newline': 'no-newline',
}


@pytest.mark.parametrize('strict', [False, True])
@pytest.mark.parametrize('name', sorted(VARIANTS))
def test_variant_same_on_both_paths(tmp_path, name, strict):
    lines = BASE.read_text(encoding='utf-8').splitlines()
    p = tmp_path / 'v.csv'
    edit = VARIANTS[name]
    if edit is None:
        p.write_bytes(BASE.read_bytes().replace(b'PEK', b'P\xffK', 1))
    elif edit == 'no-newline':
        p.write_text('\n'.join(lines), encoding='utf-8')
    elif edit == 'cr-only':
        p.write_text('\r'.join(lines) + '\r', encoding='utf-8', newline='')
    else:
        p.write_text('\n'.join(edit(list(lines))) + '\n', encoding='utf-8', newline='')
    _both_view(p, strict=strict)


def test_cooperative_view_with_empty_velocities_same(tmp_path):
    outcome, took = _both_view(COOP)
    assert outcome == 'ok' and took['fast'] == 1


def test_random_float_text_parses_bit_for_bit(tmp_path):
    # Floats written in many textual forms (17 significant digits, shortest repr, long decimal
    # expansions, exponents): the C parser and numpy's parser agree bit for bit.
    rng = np.random.default_rng(5)
    lines = BASE.read_text(encoding='utf-8').splitlines()
    header = lines[0].split(',')
    forms = [repr, lambda v: f'{v:.17g}', lambda v: f'{v:.25f}', lambda v: f'{v:.12e}',
             lambda v: f'{v:.3f}']
    out = [lines[0]]
    for i, line in enumerate(lines[1:]):
        cells = line.split(',')
        for col, scale in (('x', 4e5), ('y', 4.7e6), ('z', 1.0), ('length', 5.0),
                           ('theta', 3.0), ('v_x', 10.0)):
            v = scale * (1 + rng.standard_normal() * 1e-3) if scale > 1e3 else \
                scale * rng.standard_normal()
            cells[header.index(col)] = forms[i % len(forms)](v)
        out.append(','.join(cells))
    p = tmp_path / 'floats.csv'
    p.write_text('\n'.join(out) + '\n', encoding='utf-8')
    outcome, took = _both_view(p)
    assert outcome == 'ok' and took['fast'] == 1


def test_fast_path_declines_or_reparses_the_unusual_files(tmp_path):
    lines = BASE.read_text(encoding='utf-8').splitlines()
    p = tmp_path / 'v.csv'
    p.write_text('\n'.join(VARIANTS['spaces'](list(lines))) + '\n', encoding='utf-8')
    assert _both_view(p)[1]['declined'] == 1
    p.write_text('\n'.join(VARIANTS['non_numeric_x'](list(lines))) + '\n', encoding='utf-8')
    assert _both_view(p)[1]['declined'] == 1          # pandas refuses 'abc' in a float column
    p.write_text('\n'.join(VARIANTS['inf_y'](list(lines))) + '\n', encoding='utf-8')
    outcome, took = _both_view(p)
    assert outcome == 'error' and took['reparsed'] == 1   # parsed, then the check sends it back


def test_fast_path_logs_repairs_once(caplog):
    import logging
    with caplog.at_level(logging.WARNING, logger='copad_dataset'):
        vf = load_view(BASE, fast=True)
    logged = [r for r in caplog.records if 'repaired' in r.getMessage()]
    assert vf.report.total > 0 and len(logged) == len(vf.report.entries)


def test_light_variants_same_on_both_paths(tmp_path):
    src = LIGHT_CSVS[0].read_text(encoding='utf-8').splitlines()
    variants = [src, _cell(list(src), 3, 'remain_2', 'x'), _cell(list(src), 3, 'x', ''),
                [src[0], src[3], src[1], src[2]] + src[4:], src[:1]]
    for i, lines in enumerate(variants):
        p = tmp_path / f'l{i}.csv'
        p.write_text('\n'.join(lines) + '\n', encoding='utf-8')
        rf, rs = reader.RepairReport(), reader.RepairReport()
        a = _outcome(lambda: read_traffic_lights(p, rf, fast=True))
        b = _outcome(lambda: read_traffic_lights(p, rs, fast=False))
        assert a[0] == b[0]
        if a[0] == 'ok':
            _same_lights(a[1], b[1])
            assert rf.entries == rs.entries
        else:
            assert a[1] == b[1]
