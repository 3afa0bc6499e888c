"""Issue-22 baseline tools: tools/calibration_transfer.py (the temperature fitted on one file, scored
on another; the "within 2 m" ECE never below its floor at any temperature),
tools/calibration_report.py (its scores at a given temperature) and tools/variant_root.py
(vehicle-only and Lanelet2 round-trip twins of a copad-sim split)."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'tools'))
import calibration_transfer as ct  # noqa: E402

C = 'cooperative-vehicle-infrastructure'


def _records(path, seed, m=400, k=6):
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(m, k)) * 2.0
    p = np.exp(z) / np.exp(z).sum(1, keepdims=True)
    # errors: the likelier modes nearer the truth, several modes often within 2 m
    fde = rng.gamma(2.0, 1.5, size=(m, k)) * (1.5 - p)
    best = fde.argmin(1)
    np.savez(path, temperature=np.float64(1.0),
             **{f'{g}_{n}': v for g in ('target', 'all') for n, v in
                (('probs', p), ('mode_fde', fde), ('best', best), ('ade', fde.min(1) / 2),
                 ('fde', fde.min(1)), ('scene', np.arange(m)))})


def test_floor_bounds_the_endpoint_ece_at_every_temperature(tmp_path):
    from copad_predictor.calibration import apply_temperature
    _records(tmp_path / 'a.npz', 0)
    d = np.load(tmp_path / 'a.npz')
    hit = (d['all_mode_fde'] <= 2.0).mean()
    for t in (0.2, 0.63, 1.0, 3.0, 20.0):
        s = ct.scores(apply_temperature(d['all_probs'], t), d, 'all')
        assert abs(s['floor_2m'] - abs(hit - 1 / 6)) < 1e-9      # probabilities sum to 1
        assert s['ece_2m'] >= s['floor_2m'] - 1e-9


def test_fit_on_one_file_scored_on_another(tmp_path):
    _records(tmp_path / 'fit.npz', 1)
    _records(tmp_path / 'other.npz', 2)
    out = tmp_path / 'r.json'
    r = subprocess.run([sys.executable, str(ROOT / 'tools/calibration_transfer.py'), '--fit',
                        str(tmp_path / 'fit.npz'), '--json', str(out), '--png',
                        str(tmp_path / 'r.png'), f'other={tmp_path / "other.npz"}'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    j = json.loads(out.read_text())
    t = j['fit']['temperature']
    assert j['fit']['value_after'] <= j['fit']['value_before'] + 1e-12
    assert set(j['scored']['other']['all']) == {'1.0000', f'{t:.4f}'}
    assert (tmp_path / 'r.png').stat().st_size > 0
    bad = subprocess.run([sys.executable, str(ROOT / 'tools/calibration_transfer.py'), '--fit',
                          str(tmp_path / 'none.npz')], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and 'no such file' in bad.stderr


def test_calibration_report_is_the_transfer_scores_at_a_given_temperature(tmp_path):
    """calibration_report.py --temperature T prints calibration_transfer.py's ECE within 2 m,
    winner NLL and Brier-minFDE at T = 1 and T (the same scores); a missing file: exit 2."""
    _records(tmp_path / 'fit.npz', 1)
    _records(tmp_path / 'other.npz', 2)
    out = tmp_path / 'r.json'
    r = subprocess.run([sys.executable, str(ROOT / 'tools/calibration_transfer.py'), '--fit',
                        str(tmp_path / 'fit.npz'), '--json', str(out),
                        f'other={tmp_path / "other.npz"}'], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    j = json.loads(out.read_text())
    t = j['fit']['temperature']
    rep = subprocess.run([sys.executable, str(ROOT / 'tools/calibration_report.py'),
                          '--temperature', repr(t), '--png', str(tmp_path / 'rep.png'),
                          f'other={tmp_path / "other.npz"}'], capture_output=True, text=True,
                         timeout=120)
    assert rep.returncode == 0, rep.stderr
    rows = [ln.split(' | ') for ln in rep.stdout.splitlines()[2:]]
    assert len(rows) == 4 and (tmp_path / 'rep.png').stat().st_size > 0
    for (label, grp, n, tt, ece, nll, brier), (key, want_t) in zip(
            rows, [('1.0000', 1.0), (f'{t:.4f}', t)] * 2):
        s = j['scored']['other'][grp][key]
        assert (label, n, tt) == ('| other', str(s['agents']), f'{want_t:.3f}')
        assert (ece, nll, brier) == (f'{s["ece_2m"]:.3f}', f'{s["nll_winner"]:.3f}',
                                     f'{s["brier_minFDE"]:.2f} |')
    bad = subprocess.run([sys.executable, str(ROOT / 'tools/calibration_report.py'),
                          '--temperature', '1', f'x={tmp_path / "none.npz"}'],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and 'no such file' in bad.stderr

def test_variant_roots(tmp_path):
    from copad_sim.cli import main as sim
    src = tmp_path / 'sim'
    assert sim(['-o', str(src), '--scenes-train', '0', '--scenes-val', '2', '--seed', '3',
                '--warmup', '40', '--windows-per-run', '2', '--quiet']) == 0
    tool = str(ROOT / 'tools/variant_root.py')
    v = tmp_path / 'vonly'
    r = subprocess.run([sys.executable, tool, str(src), str(v), '--vehicle-only'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (v / C).iterdir()) == ['traffic-light', 'vehicle-trajectories']
    assert len(list((v / C / 'vehicle-trajectories/val/data').glob('*.csv'))) == 2
    assert (v / 'copad-ground-truth/val/data').is_dir() and (v / 'maps').is_dir()
    lane = tmp_path / 'l2'
    r = subprocess.run([sys.executable, tool, str(src), str(lane), '--lanelet2'],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    maps = sorted((src / 'maps').glob('hdmap*.json'))
    assert maps and all((lane / 'maps' / m.name).is_file() for m in maps)
    assert all((lane / 'maps_osm' / f'{m.stem}.osm').is_file() for m in maps)
    a = json.loads(maps[0].read_text())['LANE']
    b = json.loads((lane / 'maps' / maps[0].name).read_text())['LANE']
    assert set(a) == set(b)                                     # lane ids survive the round trip
    assert (lane / C / 'infrastructure-trajectories/val/data').is_dir()
    again = subprocess.run([sys.executable, tool, str(src), str(lane), '--lanelet2'],
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and 'exists' in again.stderr


def test_variant_root_strip_attributes(tmp_path):
    """--strip-attributes (item 2c, the attributes a real map may lack left out): alone on the
    exporter's maps and after the Lanelet2 round trip; every lane NONE / not in an intersection /
    no traffic control, all else (geometry, topology, stop lines, crosswalks, light rows) kept."""
    from copad_dataset.reader import read_hdmap
    from copad_sim.cli import main as sim
    src = tmp_path / 'sim'
    assert sim(['-o', str(src), '--scenes-train', '0', '--scenes-val', '2', '--seed', '3',
                '--warmup', '40', '--windows-per-run', '2', '--quiet']) == 0
    tool = str(ROOT / 'tools/variant_root.py')
    maps = sorted((src / 'maps').glob('hdmap*.json'))
    assert maps
    before = [read_hdmap(m) for m in maps]
    src_bytes = [m.read_bytes() for m in maps]
    assert any(ln.is_intersection or ln.has_traffic_control or ln.turn_direction != 'NONE'
               for h in before for ln in h.lanes.values())            # something to strip
    for extra in ([], ['--lanelet2']):
        dst = tmp_path / ('strip' + '_'.join(extra))
        r = subprocess.run([sys.executable, tool, str(src), str(dst), '--strip-attributes',
                            *extra], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        assert not (dst / 'maps').is_symlink()
        assert (dst / C / 'infrastructure-trajectories/val/data').is_dir()
        assert sorted(p.name for p in (dst / C / 'traffic-light/val').iterdir()) == sorted(
            p.name for p in (src / C / 'traffic-light/val').iterdir())
        for m, a in zip(maps, before):
            b = read_hdmap(dst / 'maps' / m.name)
            assert set(b.lanes) == set(a.lanes)                      # lights still bind by id
            assert all(not ln.is_intersection and not ln.has_traffic_control
                       and ln.turn_direction == 'NONE' for ln in b.lanes.values())
            if not extra:                                            # all else as the exporter's
                for k, la in a.lanes.items():
                    lb = b.lanes[k]
                    np.testing.assert_array_equal(lb.centerline, la.centerline)
                    assert (lb.lane_type, lb.l_neighbor_id, lb.r_neighbor_id, lb.predecessors,
                            lb.successors) == (la.lane_type, la.l_neighbor_id, la.r_neighbor_id,
                                               la.predecessors, la.successors)
                assert b.stoplines == a.stoplines and b.crosswalks == a.crosswalks
    assert [m.read_bytes() for m in maps] == src_bytes               # the source untouched
    keep = tmp_path / 'keep'
    r = subprocess.run([sys.executable, tool, str(src), str(keep), '--strip-attributes',
                        '--keep-control'], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for m, a in zip(maps, before):
        b = read_hdmap(keep / 'maps' / m.name)
        assert all(b.lanes[k].has_traffic_control == la.has_traffic_control
                   and not b.lanes[k].is_intersection and b.lanes[k].turn_direction == 'NONE'
                   for k, la in a.lanes.items())
    for bad in (['--vehicle-only', '--strip-attributes'], [], ['--lanelet2', '--keep-control']):
        r = subprocess.run([sys.executable, tool, str(src), str(tmp_path / 'x'), *bad],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and not (tmp_path / 'x').exists(), r.stderr
    # a map that cannot be read: exit 1, one line naming it
    broken = tmp_path / 'broken'
    (broken / C / 'vehicle-trajectories/val/data').mkdir(parents=True)
    (broken / C / 'vehicle-trajectories/val/data/1.csv').write_text('')
    (broken / 'maps').mkdir()
    (broken / 'maps/hdmap1.json').write_text('{"LANE": ')
    r = subprocess.run([sys.executable, tool, str(broken), str(tmp_path / 'y'),
                        '--strip-attributes'], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and 'hdmap1.json' in r.stderr and len(r.stderr.splitlines()) == 1


def test_eval_by_junction_reuse_groups_paired_targets_by_kind(tmp_path):
    """tools/eval_by_junction.py --reuse: no runs, the per-target rows of two copad-eval JSONs
    paired by scene and grouped by junction type (copad_sim.city.describe); two roots with the
    same scene ids pool as different scenes."""
    from copad_predictor.metrics import paired_gain
    kinds = {'1': 'sim-4way#1', '2': 'sim-allstop#2', '3': 'sim-4way#3',
             '4': 'city-hamburg-priority-312938329#4031-1_po', '5': 'sim-roundabout#5'}
    specs, want = [], {}
    for r, scale in (('a', 1.0), ('b', 2.0)):
        root = tmp_path / r
        d = root / C / 'vehicle-trajectories/val/data'
        d.mkdir(parents=True)
        for sid, iid in kinds.items():
            (d / f'{sid}.csv').write_text('city,timestamp,id,intersect_id\nX,0.0,7,' + iid + '\n')
        coop = [[sid, 0.0, scale * float(sid)] for sid in kinds]
        vonly = [[sid, 0.0, scale * (float(sid) + 1.0)] for sid in kinds if sid != '5']
        for name, rows in (('coop', coop), ('vonly', vonly)):
            (tmp_path / f'{r}_{name}.json').write_text(json.dumps({'model': {'per_target': rows}}))
        specs += ['--reuse', f'{root}={tmp_path}/{r}_coop.json:{tmp_path}/{r}_vonly.json']
        for sid in '1234':
            k = {'1': 'signalised', '2': 'allway_stop', '3': 'signalised', '4': 'priority'}[sid]
            want.setdefault(k, ([], []))
            want[k][0].append(scale * float(sid))
            want[k][1].append(scale * (float(sid) + 1.0))
    out = tmp_path / 'out'
    r = subprocess.run([sys.executable, str(ROOT / 'tools/eval_by_junction.py'), *specs,
                        '--out', str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = json.loads((out / 'by_kind.json').read_text())
    assert set(rows) == {'signalised', 'allway_stop', 'priority', 'all'}   # 5: no vehicle-only
    for k, (a, b) in want.items():
        assert rows[k]['targets'] == len(a)
        assert rows[k]['cooperative']['minFDE'] == pytest.approx(np.mean(a))
        assert rows[k]['vehicle_only']['MR'] == pytest.approx(np.mean(np.array(b) > 2.0))
        assert rows[k]['gain_paired']['gain'] == pytest.approx(paired_gain(a, b)[0])
    assert rows['all']['targets'] == 8
    assert '| signalised | 4 |' in (out / 'by_kind.md').read_text()
    bad = subprocess.run([sys.executable, str(ROOT / 'tools/eval_by_junction.py'), '--reuse',
                          f'{tmp_path}/none=x.json:y.json'], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and 'no such root' in bad.stderr
