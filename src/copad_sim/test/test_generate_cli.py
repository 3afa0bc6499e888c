"""Determinism (same seed -> byte-identical files, whatever the worker count), the CLI, the
written layout read back with copad_dataset, and the benchmark entry point."""
import filecmp
from pathlib import Path

import numpy as np
import pytest

from copad_dataset.layout import list_scenes
from copad_dataset.reader import read_scene
from copad_sim import bench
from copad_sim.cli import main
from copad_sim.generate import plan_round

ARGS = ['--scenes-train', '2', '--scenes-val', '1', '--seed', '11', '--warmup', '40',
        '--windows-per-run', '2', '--quiet']


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob('*') if p.is_file())


@pytest.fixture(scope='module')
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp('sim_a')
    assert main(['-o', str(out)] + ARGS) == 0
    return out


def test_cli_help_and_summary(capsys, written):
    with pytest.raises(SystemExit) as e:
        main(['--help'])
    assert e.value.code == 0
    assert '--scenes-train' in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(['-o', 'x', '--junctions', 'cloverleaf'])


def test_layout_and_read_back(written):
    files = _files(written)
    assert sum(f.startswith('maps/hdmap') for f in files) >= 2
    assert list_scenes(written, 'train') == ['10000', '10001']
    assert list_scenes(written, 'val') == ['10002']
    for split, sid in (('train', '10000'), ('val', '10002')):
        for sub in ('cooperative-vehicle-infrastructure/vehicle-trajectories',
                    'cooperative-vehicle-infrastructure/infrastructure-trajectories',
                    'cooperative-vehicle-infrastructure/cooperative-trajectories',
                    'copad-ground-truth'):
            assert f'{sub}/{split}/data/{sid}.csv' in files
        assert f'cooperative-vehicle-infrastructure/traffic-light/{split}/{sid}.csv' in files
        s = read_scene(written, split, sid)
        assert len(np.unique(s.vehicle.timestamp)) <= 100
        assert s.ground_truth is not None and s.traffic_lights is not None
        assert s.hd_map is not None and len(s.hd_map.lanes) > 20
        assert (s.vehicle.tag == 'TARGET_AGENT').any()


def test_same_seed_gives_identical_files_with_any_worker_count(written, tmp_path):
    out = tmp_path / 'sim_b'
    assert main(['-o', str(out), '--workers', '2'] + ARGS) == 0
    a, b = _files(written), _files(out)
    assert a == b
    match, mismatch, errors = filecmp.cmpfiles(written, out, a, shallow=False)
    assert not mismatch and not errors
    # A different seed gives different data.
    out_c = tmp_path / 'sim_c'
    args = list(ARGS)
    args[args.index('--seed') + 1] = '12'
    assert main(['-o', str(out_c)] + args) == 0
    f = 'cooperative-vehicle-infrastructure/vehicle-trajectories/train/data/10000.csv'
    assert (written / f).read_bytes() != (out_c / f).read_bytes()


def test_plan_round_spreads_over_junctions():
    assert plan_round(4, 12, 3) == [2, 1, 1]
    assert plan_round(30, 12, 3) == [10, 10, 10]
    assert plan_round(40, 12, 3) == [10, 10, 10, 10]
    assert plan_round(1, 12, 3) == [1]


def test_bench_reports_scenes_per_second(monkeypatch):
    # A tiny benchmark: 1 scene (the default config's warm-up is 60 s of simulation).
    r = bench.run(1)
    assert r['scenes'] == 1 and r['scenes_per_s'] > 0 and r['seconds'] > 0


def test_profiles_pick_their_junctions_and_demand():
    from copad_sim.demand import NORMAL_DEMAND, REALISTIC_DEMAND
    from copad_sim.generate import GenerateConfig
    from copad_sim.junctions import JUNCTIONS, PROFILES

    legacy = GenerateConfig(profile='legacy')
    assert legacy.junctions == ('4way', 'tee', 'skewed') and legacy.demand == NORMAL_DEMAND
    new = GenerateConfig()
    assert new.junctions == PROFILES['realistic'] and new.demand == REALISTIC_DEMAND
    kinds = {JUNCTIONS[n].kind for n in new.junctions}
    assert kinds == {'signalised', 'allway_stop', 'priority_stop', 'priority', 'roundabout'}
    assert max(len(JUNCTIONS[n].arms) for n in new.junctions) == 5
    assert any(a.curve_deg for n in new.junctions for a in JUNCTIONS[n].arms)
    with pytest.raises(ValueError):
        GenerateConfig(profile='nope')


def test_legacy_profile_writes_the_legacy_junctions(tmp_path):
    out = tmp_path / 'legacy'
    assert main(['-o', str(out), '--profile', 'legacy', '--scenes-train', '1', '--scenes-val',
                 '0', '--seed', '11', '--warmup', '40', '--windows-per-run', '2',
                 '--quiet']) == 0
    s = read_scene(out, 'train', '10000')
    assert s.intersect_id == 'sim-4way#101-1_po'
    assert (out / 'maps' / 'hdmap101.json').is_file()


def test_a_second_seed_adds_scenes_past_the_ids_and_never_overwrites(written, tmp_path, capsys):
    import shutil
    out = tmp_path / 'two_seeds'
    shutil.copytree(written, out)
    before = {p: p.read_bytes() for p in out.rglob('*.csv')}
    ids_before = set(list_scenes(out, 'train'))
    # an id range that overlaps the first seed's scenes is refused, with the file named
    assert main(['-o', str(out), '--first-scene-id', '10001'] + ARGS[:-1] + ['--seed', '12',
                                                                            '--quiet']) == 2
    err = capsys.readouterr().err
    assert 'exists already' in err and '10001.csv' in err
    args = ['--scenes-train', '2', '--scenes-val', '0', '--seed', '12', '--warmup', '40',
            '--windows-per-run', '2', '--quiet']
    assert main(['-o', str(out), '--first-scene-id', '20000'] + args) == 0
    ids_after = set(list_scenes(out, 'train'))
    assert ids_after - ids_before == {'20000', '20001'}
    assert list_scenes(out, 'val') == list_scenes(written, 'val')
    assert all(p.read_bytes() == b for p, b in before.items())     # the first seed untouched
