"""copad-sim's city profile (real networks) and the splits by junction: a few seconds."""
from __future__ import annotations

import csv
import gzip
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from copad_sim import city, splits
from copad_sim.cli import main as sim_main
from copad_sim.generate import GenerateConfig, generate

C = 'cooperative-vehicle-infrastructure'

#: sumolib, nodes with >= 3 neighbouring nodes (issue 22): signalised + priority (+ right before
#: left). Roundabout nodes are priority nodes.
EXPECTED = {'acosta': (16, 43, 0), 'pasubio': (13, 16, 0), 'hamburg': (43, 54, 0),
            'doerpfeld': (8, 83, 32)}


@pytest.mark.parametrize('network', sorted(EXPECTED))
def test_junction_listing_counts(network):
    js = city.list_junctions(network)
    by_type = Counter(j.sumo_type for j in js)
    sig = sum(v for k, v in by_type.items() if k.startswith('traffic_light'))
    assert (sig, by_type['priority'], by_type['right_before_left']) == EXPECTED[network]
    kinds = Counter(j.kind for j in js)
    assert kinds['signalised'] == EXPECTED[network][0]
    assert kinds['priority'] + kinds['roundabout'] == EXPECTED[network][1]
    assert all(j.arms >= 3 for j in js)
    assert len({j.map_number for j in js}) == len(js)


def test_acosta_has_roundabouts_and_describe_round_trip():
    js = city.list_junctions('acosta')
    assert sum(j.kind == 'roundabout' for j in js) == 8
    for j in js[:5]:
        spec = city.city_spec(j.key)
        d = city.describe(spec.intersect_id)
        assert d == {'city': 'bologna', 'network': 'acosta', 'junction': j.key, 'kind': j.kind}
        # Real UTM coordinates (zone 32 for Bologna): 6-digit x, 7-digit y.
        assert 600_000 < spec.centre_xy[0] < 800_000 and 4_900_000 < spec.centre_xy[1] < 5_000_000
    assert city.describe('sim-signal4#104-1_po')['city'] == 'handdrawn'
    assert city.describe('yizhuang#4-1_po')['kind'] == 'other'


def test_resolve_names():
    assert len(city.resolve(('bologna',))) == 59 + 29
    assert city.resolve(('acosta/27',)) == ('acosta/27',)
    with pytest.raises(ValueError, match='nope'):
        city.resolve(('acosta/nope',))
    cfg = GenerateConfig(profile='city', junctions=('pasubio', 'realistic'))
    assert len(cfg.junctions) == 29 + 7 and 'signal4' in cfg.junctions


@pytest.fixture(scope='module')
def city_root(tmp_path_factory):
    out = tmp_path_factory.mktemp('city')
    cfg = GenerateConfig(seed=5, profile='city', junctions=('acosta/27',), windows_per_run=3,
                         city_warmup_s=90.0)
    summary = generate(out, cfg, 2, 1, progress=False)
    assert summary['scenes'] == {'train': 2, 'val': 1}
    return out


def _rows(path: Path) -> list[dict]:
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def test_city_scenes_layout_and_junction(city_root):
    spec = city.city_spec('acosta/27')
    assert not list(city_root.glob('.copad-sim-*'))     # staging folder gone
    assert (city_root / 'maps' / f'hdmap{spec.map_number}.json').is_file()
    for split, ids in (('train', ('10000', '10001')), ('val', ('10002',))):
        for sid in ids:
            for part in ('vehicle-trajectories', 'infrastructure-trajectories',
                         'cooperative-trajectories'):
                assert (city_root / C / part / split / 'data' / f'{sid}.csv').is_file()
            gt = _rows(city_root / 'copad-ground-truth' / split / 'data' / f'{sid}.csv')
            veh = _rows(city_root / C / 'vehicle-trajectories' / split / 'data' / f'{sid}.csv')
            assert {r['intersect_id'] for r in gt + veh} == {spec.intersect_id}
            assert {r['city'] for r in gt} == {'BLQ'}
            tags = {r['tag'] for r in veh}
            assert 'AV' in tags and 'TARGET_AGENT' in tags
            xy = np.array([[float(r['x']), float(r['y'])] for r in gt])
            d = np.linalg.norm(xy - np.asarray(spec.centre_xy), axis=1)
            # Only the vehicles around the junction are recorded (150 m + a car length).
            assert d.max() < city.RECORD_RADIUS_M + 10.0
            av = np.array([[float(r['x']), float(r['y'])] for r in gt if r['tag'] == 'AV'])
            assert np.linalg.norm(av - np.asarray(spec.centre_xy), axis=1).min() < 20.0
            # Lights of the real signal programme, on the map's lanes.
            tl = _rows(city_root / C / 'traffic-light' / split / f'{sid}.csv')
            assert tl and {r['lane_id'][:4] for r in tl} == {str(spec.map_number)}
            assert {r['color_1'] for r in tl} <= {'GREEN', 'YELLOW', 'RED'}


def test_split_by_junction(city_root, tmp_path):
    # A second root with the same junction under another name is not needed: the city scenes
    # go to unseen_city when Bologna is unseen, to train/val otherwise.
    out = tmp_path / 'splits'
    assert splits.main([str(city_root), '-o', str(out), '--unseen-cities', 'bologna']) == 0
    rows = _rows(out / 'splits.csv')
    assert {r['split'] for r in rows} == {'unseen_city'} and len(rows) == 3
    assert len(list((out / 'unseen_city' / C / 'vehicle-trajectories' / 'val' / 'data')
                    .glob('*.csv'))) == 3
    out2 = tmp_path / 'splits2'
    assert splits.main([str(city_root), '-o', str(out2), '--unseen-cities', 'hamburg',
                        '--unseen-junction-frac', '0']) == 0
    rows = _rows(out2 / 'splits.csv')
    assert Counter(r['split'] for r in rows) == {'train': 2, 'val': 1}
    assert all(r['junction'] == 'acosta/27' and r['junction_type'] == 'signalised' for r in rows)
    assert (out2 / 'train' / 'maps').is_dir()
    # copad-sim's marker goes with its scenes: copad-eval still calls their truth the simulator's
    from copad_dataset.layout import is_copad_sim
    assert is_copad_sim(city_root) and is_copad_sim(out2 / 'train') and is_copad_sim(out2 / 'val')
    # The trainer's root holds the in-distribution val scenes too.
    assert len(list((out2 / 'train' / C / 'vehicle-trajectories' / 'val' / 'data')
                    .glob('*.csv'))) == 1
    out3 = tmp_path / 'splits3'
    assert splits.main([str(city_root), '-o', str(out3), '--unseen-junctions', 'acosta/27']) == 0
    assert {r['split'] for r in _rows(out3 / 'splits.csv')} == {'unseen_junction'}
    # The same root twice: clashing scene ids are a data error.
    assert splits.main([str(city_root), str(city_root), '-o', str(tmp_path / 'x')]) == 1
    assert splits.main([str(tmp_path / 'missing'), '-o', str(tmp_path / 'y')]) == 2


def test_held_out_draw_is_per_junction():
    keys = [f'acosta/{i}' for i in range(400)]
    drawn = [splits.held_out(k, 0.2, 0) for k in keys]
    assert 0.1 < np.mean(drawn) < 0.3
    assert drawn == [splits.held_out(k, 0.2, 0) for k in keys]


@pytest.fixture
def copied_networks(tmp_path, monkeypatch):
    """A copy of the vendored networks, used instead of them (caches emptied)."""
    dst = tmp_path / 'networks'
    shutil.copytree(city.NETWORK_DIR, dst)
    monkeypatch.setattr(city, 'NETWORK_DIR', dst)
    monkeypatch.setattr(city, '_CHECKED', set())
    monkeypatch.setattr(city, '_NETS', {})
    monkeypatch.setattr(city, '_LISTS', {})
    return dst


@pytest.fixture
def broken_networks(copied_networks):
    """The copy with the acosta route file cut in the middle."""
    bad = copied_networks / 'acosta' / 'acosta.rou.xml.gz'
    data = gzip.decompress(bad.read_bytes())
    bad.write_bytes(gzip.compress(data[:len(data) // 2]))
    return copied_networks


def test_malformed_file_named_and_nothing_written(broken_networks, tmp_path, capsys):
    out = tmp_path / 'out'
    rc = sim_main(['-o', str(out), '--profile', 'city', '--junctions', 'acosta/27',
                   '--scenes-train', '1', '--scenes-val', '0', '--quiet'])
    err = capsys.readouterr().err
    assert rc == 1
    assert 'acosta.rou.xml.gz' in err and 'malformed XML' in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_missing_file_named(copied_networks):
    (copied_networks / 'acosta' / 'acosta_tls.add.xml').unlink()
    with pytest.raises(city.CityDataError, match='acosta_tls.add.xml: missing'):
        city.check_network('acosta')


def test_describe_gives_the_real_key_of_a_sanitised_node_id():
    # hamburg's 2084-A is written 2084_A into intersect_id; the key must be the one that
    # --junctions and copad_sim.splits --unseen-junctions take.
    j = city.get_city_junction('hamburg/2084-A')
    spec = city.city_spec(j.key)
    assert '2084_A' in spec.intersect_id
    d = city.describe(spec.intersect_id)
    assert d['junction'] == 'hamburg/2084-A'
    city.get_city_junction(d['junction'])        # a key that resolves
    assert city.describe('city-hamburg-priority-nosuchnode#1')['junction'] == 'hamburg/nosuchnode'
