#!/usr/bin/env python3
"""``make bench``: the benchmarks of every part, one table per section.

    tools/bench.py --out build/bench [--quick] [--only SECTION ...] [--soak-minutes 10]

Sections (each guarded: a failing section is reported as an error entry, the others still run;
the exit status is non-zero if any failed):

- ``sim``: synthesizer scenes/s (copad_sim.bench), default and dense demand;
- ``bag``: copad-bag convert scenes/s, player timing error p50/p99 at 1x and 5x;
- ``fusion``: online frame time p50/p99 at 16/64/128/256 tracks per source vs
  linear_sum_assignment alone on the same frame (baseline) and their ratio; offline scenes/s;
- ``model``: forward latency p50/p99 and peak memory at 8/32/64/128 agents (~200 lane vectors)
  with the default config and, if the shipped checkpoint exists, its config (ratio to the
  default); preprocessing ms/scene; training scenes/s;
- ``nodes``: end-to-end node latency, CPU share, skipped frames, highest replay rate and a
  memory soak (tools/bench_nodes.py).

Repeated figures are medians; every baseline and ratio is measured in the same run (the machine
is small and noisy). Writes OUT/bench.json and OUT/bench.md and prints the tables.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_nodes  # noqa: E402  (tools/bench_nodes.py)

SECTIONS = ('sim', 'bag', 'fusion', 'model', 'nodes')
TITLES = {'sim': '1. Synthesizer (copad_sim)', 'bag': '2. Bags (copad_bag)',
          'fusion': '3. Fusion core (copad_fusion)', 'model': '4. Model (copad_predictor)',
          'nodes': '5. End-to-end nodes (copad-fusion-node + copad-predictor-node)'}


def _f(v, fmt='.2f') -> str:
    try:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return 'n/a'
        return format(v, fmt)
    except (TypeError, ValueError):
        return str(v)


def _median(xs):
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


# ============================================================================ sections
def section_sim(a) -> tuple[dict, list]:
    from copad_sim.bench import run
    repeats = 1 if a.quick else 3
    n = 3 if a.quick else 12
    data, rows = {}, []
    for dense in (False, True):
        runs = [run(n_scenes=n, dense=dense, workers=1, seed=k) for k in range(repeats)]
        med = _median([r['scenes_per_s'] for r in runs])
        key = 'dense' if dense else 'default'
        data[key] = {'scenes_per_s_median': med, 'runs': runs}
        rows.append((f'scenes/s, {key} demand', _f(med),
                     f'median of {repeats} x {n} scenes, '
                     f'{_f(_median([r["mean_agents"] for r in runs]), ".0f")} agents/scene, '
                     '1 worker'))
    data['dense_to_default_time_ratio'] = (data['default']['scenes_per_s_median']
                                           / data['dense']['scenes_per_s_median'])
    rows.append(('time per scene dense / default', _f(data['dense_to_default_time_ratio']),
                 'same run'))
    return data, rows


def section_bag(a) -> tuple[dict, list]:
    from copad_bag.bench import run
    d = run(quick=a.quick)
    rows = [('convert scenes/s', _f(d['convert_scenes_per_s']),
             f'{d["convert_scenes"]} scenes of {d["convert_dataset"]}, '
             f'{d["convert_bytes_per_scene"] / 1024:.0f} KiB/scene')]
    for r in ('1', '5'):
        k = f'play_{r}x'
        rows.append((f'player timing error p50 / p99 at {r}x',
                     f'{_f(d[f"{k}_timing_error_ms_p50"])} / {_f(d[f"{k}_timing_error_ms_p99"])} '
                     'ms', f'max {_f(d[f"{k}_timing_error_ms_max"])} ms, '
                           f'{d[f"{k}_messages"]} messages'))
    return d, rows


def section_fusion(a) -> tuple[dict, list]:
    from copad_fusion import bench as fb
    data, rows = {}, []
    errors = []
    if hasattr(fb, 'bench_online'):
        try:
            on = fb.bench_online(frames=40 if a.quick else 300, warmup=5 if a.quick else 20)
            data['online'] = on
            for n, r in on.items():
                rows.append((f'online frame p50 / p99, {n} tracks/source',
                             f'{_f(r["frame_ms_p50"], ".3f")} / {_f(r["frame_ms_p99"], ".3f")} ms',
                             f'lsa alone {_f(r["lsa_ms_p50"], ".3f")} / '
                             f'{_f(r["lsa_ms_p99"], ".3f")} ms; ratio p50 '
                             f'{_f(r["ratio_frame_to_lsa_p50"], ".1f")}x'))
        except Exception as e:  # noqa: BLE001 - the other half may still work
            errors.append(f'bench_online: {type(e).__name__}: {e}')
    else:
        errors.append('copad_fusion.bench has no bench_online')
    if hasattr(fb, 'bench_offline'):
        try:
            off = fb.bench_offline(n_scenes=5 if a.quick else 40, repeats=1 if a.quick else 3)
            data['offline'] = off
            for name, r in off.items():
                rows.append((f'offline fuse_scene scenes/s ({name})', _f(r['scenes_per_s'], '.1f'),
                             f'{_f(r["ms_per_scene"])} ms/scene, {r["scenes"]} scenes, '
                             f'{_f(r["mean_tracks_per_scene"], ".0f")} tracks/scene'))
        except Exception as e:  # noqa: BLE001
            errors.append(f'bench_offline: {type(e).__name__}: {e}')
    else:
        errors.append('copad_fusion.bench has no bench_offline')
    if errors:
        data['errors'] = errors
        if not rows:
            raise RuntimeError('; '.join(errors))
        rows += [('error', e, '') for e in errors]
        data['partial'] = True
    return data, rows


def section_model(a) -> tuple[dict, list]:
    from copad_predictor import bench as pb
    from copad_predictor.config import CoPADConfig
    from copad_predictor.inference import SHIPPED_CHECKPOINT
    repeats = 5 if a.quick else 20
    configs = {'default': CoPADConfig()}
    data, rows = {'checkpoint': str(SHIPPED_CHECKPOINT)}, []
    if SHIPPED_CHECKPOINT.exists():
        from copad_predictor.checkpoint import load_checkpoint
        _, configs['checkpoint'] = load_checkpoint(SHIPPED_CHECKPOINT)
    else:
        rows.append(('shipped checkpoint', 'absent', f'{SHIPPED_CHECKPOINT.name}: default '
                                                     'config only'))
    data['forward'] = {}
    for name, cfg in configs.items():
        fw = pb.bench_forward(cfg, agents=(8, 32, 64, 128), lanes=200, threads=2,
                              repeats=repeats, warmup=2 if a.quick else 3)
        data['forward'][name] = fw
        for r in fw['results']:
            rows.append((f'forward p50 / p99, {r["agents"]} agents ({name} config)',
                         f'{_f(r["p50_ms"], ".1f")} / {_f(r["p99_ms"], ".1f")} ms',
                         f'CPU p50 {_f(r.get("cpu_p50_ms"), ".1f")} ms, '
                         f'peak RSS +{_f(r["peak_rss_delta_mb"], ".0f")} MB, '
                         f'{r["lane_vectors"]} lane vectors, {fw["threads"]} threads, '
                         f'{fw["parameters"]} parameters'))
    if 'checkpoint' in data['forward']:
        base = {r['agents']: r for r in data['forward']['default']['results']}
        ratios = {}
        for r in data['forward']['checkpoint']['results']:
            ratios[r['agents']] = r['p50_ms'] / base[r['agents']]['p50_ms']
            rows.append((f'forward p50 checkpoint / default, {r["agents"]} agents',
                         f'{_f(ratios[r["agents"]])}x', 'same run'))
        data['forward_ratio_checkpoint_to_default_p50'] = ratios
    cfg = configs.get('checkpoint', configs['default'])
    pre = pb.bench_preprocess(cfg, scenes=3 if a.quick else 5)
    data['preprocess'] = pre
    for mode in ('none', 'kf', 'ia'):
        rows.append((f'preprocess ms/scene (fusion={mode})', _f(pre[mode]['mean_ms'], '.1f'),
                     f'{pre["agents"]} agents, in-memory scene -> sample'))
    rows.append(('read_scene ms/scene', _f(pre['read_scene']['mean_ms'], '.1f'), 'from disk'))
    tr = pb.bench_train_throughput(cfg, steps=3 if a.quick else 5, threads=2)
    data['train'] = tr
    rows.append(('training scenes/s', _f(tr['scenes_per_s']),
                 f'batch {tr["batch_size"]}, {tr["agents_per_scene"]} agents/scene, '
                 f'{tr["threads"]} threads'))
    return data, rows


def section_nodes(a) -> tuple[dict, list]:
    res = bench_nodes.run(a.out, quick=a.quick, soak_minutes=a.soak_minutes,
                          data_dir=a.data_dir)
    return res, bench_nodes.rows(res)


RUNNERS = {'sim': section_sim, 'bag': section_bag, 'fusion': section_fusion,
           'model': section_model, 'nodes': section_nodes}


# ============================================================================ main
def markdown(results: dict, meta: dict) -> str:
    out = [f'# CoPAD benchmarks{" (quick)" if meta["quick"] else ""}', '',
           f'{meta["date"]}, {meta["cpu_count"]} CPUs ({meta["machine"]}), Python '
           f'{meta["python"]}, load average at start {", ".join(f"{x:.2f}" for x in meta["load_average"])}.',
           '']
    for name, r in results.items():
        title = TITLES[name]
        if r['ok']:
            out.append(bench_nodes.markdown(f'{title} ({r["seconds"]:.0f} s, load average '
                                            f'{r["load_average_1min_start"]:.2f} at start)',
                                            r['rows']))
        else:
            out.append(bench_nodes.markdown(f'{title}: FAILED', [('error', r['error'].replace(
                '|', '/').replace('\n', ' '), '')]))
    return '\n'.join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='tools/bench.py', description=__doc__.split('\n\n')[0],
                                 epilog=__doc__.split('\n\n', 2)[2].split('Repeated')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--out', type=Path, default=ROOT / 'build' / 'bench',
                    help='output folder (default build/bench)')
    ap.add_argument('--quick', action='store_true',
                    help='small counts and a 1-minute soak (smoke run)')
    ap.add_argument('--only', nargs='+', choices=SECTIONS, metavar='SECTION',
                    help=f'run only these sections ({", ".join(SECTIONS)})')
    ap.add_argument('--soak-minutes', type=float, default=None,
                    help='memory soak of the nodes section (default 10; --quick: 1; 0 = none)')
    ap.add_argument('--data-dir', type=Path, default=None,
                    help='cache of the nodes section\'s scenes and bags (default OUT/data)')
    a = ap.parse_args(argv)
    if a.soak_minutes is None:
        a.soak_minutes = 1.0 if a.quick else 10.0
    a.out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault('ROS_LOG_DIR', str(ROOT / 'build' / 'ros_log'))
    meta = {'date': time.strftime('%Y-%m-%d %H:%M:%S'), 'quick': a.quick,
            'cpu_count': os.cpu_count(), 'machine': platform.processor() or platform.machine(),
            'python': platform.python_version(), 'load_average': os.getloadavg(),
            'sections': list(a.only or SECTIONS), 'soak_minutes': a.soak_minutes}
    results: dict[str, dict] = {}
    failed = []
    for name in a.only or SECTIONS:
        print(f'== {TITLES[name]} ...', flush=True)
        t0 = time.monotonic()
        load0 = os.getloadavg()[0]
        try:
            data, rows = RUNNERS[name](a)
            results[name] = {'ok': True, 'seconds': time.monotonic() - t0, 'rows': rows,
                             'load_average_1min_start': load0, 'data': data}
            print(bench_nodes.markdown(TITLES[name], rows), flush=True)
        except BaseException as e:  # noqa: BLE001 - report, go on with the next section
            if isinstance(e, KeyboardInterrupt):
                raise
            tb = traceback.format_exc()
            results[name] = {'ok': False, 'seconds': time.monotonic() - t0,
                             'load_average_1min_start': load0, 'error': f'{type(e).__name__}: {e}', 'traceback': tb}
            failed.append(name)
            print(f'== {TITLES[name]}: FAILED\n{tb}', file=sys.stderr, flush=True)
        # Written after every section: a later crash keeps what was measured.
        doc = {'meta': meta, 'sections': {k: {kk: vv for kk, vv in v.items() if kk != 'rows'}
                                          | ({'table': [list(r) for r in v['rows']]}
                                             if 'rows' in v else {})
                                          for k, v in results.items()}}
        (a.out / 'bench.json').write_text(json.dumps(doc, indent=1, default=str))
        (a.out / 'bench.md').write_text(markdown(results, meta))
    md = markdown(results, meta)
    print('\n' + md)
    print(f'wrote {a.out / "bench.json"} and {a.out / "bench.md"}')
    if failed:
        print(f'bench: FAILED section(s): {", ".join(failed)}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
