"""Smoke tests of the benchmark scripts (tools/bench.py, tools/bench_nodes.py): tiny sizes, the
JSON schema and the latency accounting; no timing assertions."""
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from copad_testing import load_module

ROOT = Path(__file__).resolve().parents[1]


def _load(name):
    return load_module(ROOT / 'tools' / f'{name}.py', sibling_imports=True)


def test_all_frames_percentiles_count_misses_as_inf():
    bn = _load('bench_nodes')
    # 10 frames, 6 predicted: the misses are the 4 largest values.
    r = bn.all_frames_pcts([10, 20, 30, 40, 50, 60], 10)
    assert r['frames'] == 10 and r['predicted'] == 6 and r['misses'] == 4
    assert r['p50_ms'] == 50 and r['p90_ms'] == 'inf' and r['p99_ms'] == 'inf'
    # Skipping cannot make it look better: dropping the slow frames turns them into misses.
    fast_only = bn.all_frames_pcts([10, 20], 10)
    assert fast_only['p50_ms'] == 'inf'
    full = bn.all_frames_pcts([5.0] * 100, 100)
    assert full['misses'] == 0 and full['p99_ms'] == 5.0
    assert bn._ms('inf') == math.inf and bn._f('inf') == 'miss'
    json.dumps(r, allow_nan=False)                      # valid JSON: a miss is the string "inf"


def _replay(frames, lat, skipped):
    bn = _load('bench_nodes')
    return {'latency': bn._pcts(lat), 'latency_all_frames': bn.all_frames_pcts(lat, frames),
            'fused_latency': bn._pcts([1.0]), 'cpu_share': {'fusion': 0.1, 'predictor': 1.2,
                                                            'player': 0.01},
            'skipped': skipped, 'predictions': len(lat), 'vehicle_frames': frames,
            'agents_per_prediction_mean': 64.0, 'agents_per_prediction_max': 64,
            'rate_limited': 0, 'rss_mb': {'predictor': {'before': 700.0, 'after': 701.0},
                                          'fusion': {'before': 100.0, 'after': 100.0}}}


def test_node_rows_show_both_views_and_the_markers_ab():
    bn = _load('bench_nodes')
    res = {'model': 'copad:x.pt', 'load_average_before': (1.0, 1.0, 1.0),
           'load_average_after': (2.0, 1.0, 1.0), 'cpu_count': 2, 'replay_bag_seconds': 20.0,
           'latency_1x': {'64': {**_replay(200, [40.0] * 150, 50), 'cache': {
               'rebuilds': 3, 'resets': 0, 'rebases': 2,
               'last_rebuild_reason': '100 new steps at once'}}},
           'rates': {'3': _replay(200, [60.0] * 80, 120)}, 'max_rate_no_skips': None,
           'markers': {'repeats': 3, 'arms': {
               'markers': {'p50_ms_median': 41.0, 'p99_ms_median': 80.0,
                           'p50_ms_runs': [40.0, 41.0, 42.0]},
               'no_markers': {'p50_ms_median': 40.0, 'p99_ms_median': 79.0,
                              'p50_ms_runs': [39.0, 40.0, 41.0]}},
               'ratio_p50_markers_to_none': 41 / 40, 'ratio_p99_markers_to_none': 80 / 79}}
    table = {r[0]: r for r in bn.rows(res)}
    a = table['64 agents 1x: latency p50 / p99 over all frames (miss = +inf)']
    assert a[1] == '40.0 / miss ms' and '50 misses of 200' in a[2] and 'FAIL' in a[2]
    assert table['64 agents 1x: latency p50 / p99 over predicted frames'][1] == '40.0 / 40.0 ms'
    assert any('interleaved A/B, 3 repeats' in r[2] for r in table.values())
    assert 'target 0 skipped: FAIL' in table['64 agents 1x: skipped / predictions / frames'][2]
    cache = table['64 agents 1x: streaming cache rebuilds / resets / frame rebases']
    assert cache[1] == '3 / 0 / 2' and '100 new steps at once' in cache[2]
    assert '3x' in ''.join(table) and bn.markdown('t', bn.rows(res)).startswith('## t')


@pytest.mark.slow
def test_bench_py_smoke_writes_the_json_schema(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / 'tools' / 'bench.py'), '--smoke', '--only',
                        'fusion', 'model', '--out', str(tmp_path)], capture_output=True,
                       text=True, timeout=280)
    assert p.returncode == 0, p.stderr[-3000:]
    doc = json.loads((tmp_path / 'bench.json').read_text())
    meta = doc['meta']
    assert len(meta['load_average_start']) == 3 and len(meta['load_average_end']) == 3
    for name in ('fusion', 'model'):
        sec = doc['sections'][name]
        assert sec['ok'] and sec['table'] and 'load_average_1min_end' in sec
    on = doc['sections']['fusion']['data']['online']
    for r in on.values():
        assert r['interleaved'] and r['frames'] == 20
        assert {'ratio_frame_to_lsa_p50', 'ratio_frame_to_lsa_with_cost_p50',
                'lsa_with_cost_ms_p50', 'cost_matrix_ms_p50'} <= set(r)
    model = doc['sections']['model']['data']
    fw = model['forward']
    assert fw['interleaved'] and fw['repeats'] == 2 and fw['configs'] == ['default',
                                                                          'shipped_config']
    assert 'shipped_config' in fw['results'][0]['ratio_p50_to_default']
    live = model['live']['results'][0]
    assert 'full' in live['arms'] and live['preprocess']['n'] == 3
    assert 'live' in model['preprocess'] and 'offline' in model['preprocess']
    md = (tmp_path / 'bench.md').read_text()
    assert 'load average' in md and 'interleaved' in md


def test_latency_timeline_plot_from_per_frame_records(tmp_path):
    bn = _load('bench_nodes')
    hour = 3600 * 10**9
    stamps = [k * 10**8 for k in range(30)] + [hour + k * 10**8 for k in range(30)]
    r = _replay(60, [40.0] * 60, 0)
    r['per_frame'] = [{'stamp_ns': s, 'latency_ms': 40.0 + (s == hour) * 100.0,
                       'predictor_ms': None if i == 0 else 35.0} for i, s in enumerate(stamps)]
    res = {'latency_1x': {'64': r}, 'rates': {'1': r, '3': {**r, 'per_frame': []}}}
    out = bn.plot_latency_timeline(res, tmp_path / 'timeline.png')
    assert out == tmp_path / 'timeline.png' and out.stat().st_size > 5000
    r.pop('per_frame')
    assert bn.plot_latency_timeline(res, tmp_path / 'none.png') is None
    assert not (tmp_path / 'none.png').exists()


@pytest.mark.integration
def test_bench_transport_measures_both_profiles(tmp_path):
    """One round, tiny: both profiles deliver every message and the table says so."""
    bt = _load('bench_transport')
    res = bt.run(agents=(4, 16), frames=3, rounds=1, work=tmp_path)
    assert res['dds_profile']['default'] == 'middleware default'
    assert res['dds_profile']['large'].startswith('fastdds_large_messages.xml')
    for n in ('4', '16'):
        for p in ('default', 'large'):
            r = res['results'][n][p]
            assert r['received'] == r['sent'] == 3, r
            assert 0.0 < r['p50_ms'] <= r['p99_ms'] < 1000.0
    assert res['results']['16']['large']['bytes'] > res['results']['4']['large']['bytes']
    table = bt.rows(res)
    assert len(table) == 4 and 'default / profile p50' in table[1][2]
