#!/usr/bin/env python3
"""Cooperative vs vehicle-only vs constant velocity per junction type (copad-sim val split).

    python tools/eval_by_junction.py --data .data/sim2 [--checkpoint CKPT] [--truth ground-truth]
                                     [--out build/model_card/by_junction]

The junction type of a scene is the name in its ``intersect_id`` (``sim-<junction>#...``, see
copad_sim). For each type, two roots of symlinks are made (all views / the vehicle view only,
the same scenes) and ``copad-eval`` runs on both; the table (markdown + JSON) gives TARGET_AGENT
minFDE / MR of CoPAD and constant velocity, the CoPAD/CV ratio and the cooperative gain, with
95 % intervals: MR's Wilson interval, and the gain's paired bootstrap over the scenes that both
runs scored (``copad_predictor.metrics.paired_gain``). A last row pools every junction type. A
split of 200-300 scenes has 20-60 per type, where one scene moves a row by several per cent: the
intervals say which rows can be told apart at all.

    python tools/eval_by_junction.py --reuse ROOT=COOP.json:VONLY.json [--reuse ...]
                                     [--group kind] [--out DIR]

``--reuse``: no runs; the per-target rows of existing ``copad-eval --json`` files (cooperative on
ROOT, vehicle-only on its twin, e.g. ``tools/variant_root.py --vehicle-only``), paired by scene and
grouped by the junction of each scene in ROOT; several ``--reuse`` are pooled (scenes as pairs
(ROOT, scene id), so two roots may use the same ids). ``--group kind`` (default with ``--reuse``): by junction type, the city
listing's (``copad_sim.city.describe``: signalised, priority, priority_stop, allway_stop,
roundabout, right_before_left, ...; a hand-drawn junction its spec's kind); ``junction``: by
junction. The table then has TARGET minFDE / MR (Wilson 95 %) of both runs and the paired gain.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from copad_predictor.metrics import paired_gain

ROOT = Path(__file__).resolve().parent.parent
C = 'cooperative-vehicle-infrastructure'
VIEWS = ('vehicle-trajectories', 'infrastructure-trajectories', 'cooperative-trajectories')


def intersect_id_of(csv: Path) -> str:
    """The ``intersect_id`` of a scene CSV (its first row's; '' without one)."""
    with open(csv, encoding='utf-8') as f:
        header = f.readline().strip().split(',')
        row = f.readline().strip().split(',')
    return row[header.index('intersect_id')] if 'intersect_id' in header and row else ''


def junction_of(csv: Path) -> str:
    name = intersect_id_of(csv).split('#')[0]
    return name[4:] if name.startswith('sim-') else (name or 'unknown')


def link_root(data: Path, dst: Path, split: str, ids: list[str], views) -> None:
    for part in views:
        d = dst / C / part / split / 'data'
        d.mkdir(parents=True, exist_ok=True)
        for i in ids:
            os.symlink(data / C / part / split / 'data' / f'{i}.csv', d / f'{i}.csv')
    tl = dst / C / 'traffic-light' / split
    tl.mkdir(parents=True, exist_ok=True)
    for i in ids:
        src = data / C / 'traffic-light' / split / f'{i}.csv'
        if src.exists():
            os.symlink(src, tl / f'{i}.csv')
    gt = data / 'copad-ground-truth' / split / 'data'
    if gt.is_dir():
        (dst / 'copad-ground-truth' / split / 'data').mkdir(parents=True, exist_ok=True)
        for i in ids:
            os.symlink(gt / f'{i}.csv', dst / 'copad-ground-truth' / split / 'data' / f'{i}.csv')
    os.symlink(data / 'maps', dst / 'maps')


def paired_errors(coop: list, vonly: list) -> tuple[list, list]:
    """minFDE of the scenes both runs scored, in pairs: per_target rows [scene, minADE, minFDE]
    of ``copad-eval``'s JSON (one TARGET_AGENT per scene)."""
    v = {row[0]: row[2] for row in vonly}
    keys = [row[0] for row in coop if row[0] in v]
    c = {row[0]: row[2] for row in coop}
    return [c[k] for k in keys], [v[k] for k in keys]


def group_of(csv: Path, group: str) -> str:
    """The scene's junction (``junction_of``) or, ``group='kind'``, its junction type."""
    if group == 'junction':
        return junction_of(csv)
    from copad_sim.city import describe
    return describe(intersect_id_of(csv))['kind']


def reuse_table(specs: list[str], split: str, group: str) -> tuple[str, dict]:
    """Markdown table + JSON rows of ``--reuse ROOT=COOP.json:VONLY.json`` (see the doc)."""
    from copad_predictor.metrics import MISS_THRESHOLD, wilson_interval
    pairs = defaultdict(list)                     # group -> [(scene, coop minFDE, vonly minFDE)]
    for spec in specs:
        root, _, files = spec.partition('=')
        coop_f, _, vonly_f = files.partition(':')
        if not (root and coop_f and vonly_f):
            raise SystemExit(f'eval_by_junction: --reuse {spec!r}: want ROOT=COOP.json:VONLY.json')
        veh = Path(root) / C / VIEWS[0] / split / 'data'
        coop = json.loads(Path(coop_f).read_text())['model']['per_target']
        vonly = {str(r[0]): float(r[2]) for r in
                 json.loads(Path(vonly_f).read_text())['model']['per_target']}
        for sid, _, fde in coop:
            sid = str(sid)
            if sid in vonly:
                pairs[group_of(veh / f'{sid}.csv', group)].append((f'{root}/{sid}', float(fde),
                                                                   vonly[sid]))
    rows = {}
    lines = [f'| {group} | paired targets | cooperative minFDE / MR [95 %] | vehicle-only minFDE / '
             'MR [95 %] | cooperative gain [95 % interval, paired] |', '|---|---|---|---|---|']

    def row(name, items):
        a = np.array([x[1] for x in items])
        b = np.array([x[2] for x in items])
        g, lo, hi = paired_gain(a, b)
        ka, kb = int((a > MISS_THRESHOLD).sum()), int((b > MISS_THRESHOLD).sum())
        wa, wb = wilson_interval(ka, len(a)), wilson_interval(kb, len(b))
        rows[name] = {'targets': len(a), 'cooperative': {'minFDE': float(a.mean()),
                                                        'MR': ka / len(a), 'MR_ci95': list(wa)},
                      'vehicle_only': {'minFDE': float(b.mean()), 'MR': kb / len(b),
                                       'MR_ci95': list(wb)},
                      'gain_paired': {'gain': g, 'ci95': [lo, hi]}}
        lines.append(f'| {name} | {len(a)} | {a.mean():.2f} / {ka / len(a):.3f} [{wa[0]:.2f}, '
                     f'{wa[1]:.2f}] | {b.mean():.2f} / {kb / len(b):.3f} [{wb[0]:.2f}, '
                     f'{wb[1]:.2f}] | {100 * g:+.1f} % [{100 * lo:+.1f}, {100 * hi:+.1f}] |')
    for name in sorted(pairs):
        row(name, pairs[name])
    row('all', [x for v in pairs.values() for x in v])
    return '\n'.join(lines), rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--data', type=Path, help='copad-sim root (V2X-Seq-TFD layout)')
    ap.add_argument('--reuse', action='append', metavar='ROOT=COOP.json:VONLY.json',
                    help='no runs: group the per-target rows of these copad-eval JSONs')
    ap.add_argument('--group', choices=('junction', 'kind'), default=None,
                    help='group by junction or by junction type (default: junction, kind with '
                         '--reuse)')
    ap.add_argument('--split', default='val')
    ap.add_argument('--checkpoint', default=str(ROOT / 'src/copad_predictor/copad_predictor/'
                                                       'checkpoints/copad_sim.safetensors'))
    ap.add_argument('--truth', default='ground-truth', choices=('ground-truth', 'vehicle-side'))
    ap.add_argument('--out', type=Path, default=ROOT / 'build/model_card/by_junction')
    ap.add_argument('--cache-dir', default=str(ROOT / 'build/cache'))
    args = ap.parse_args(argv)
    if args.reuse:
        if args.data:
            ap.error('--reuse takes the roots in its specs: leave --data out')
        for spec in args.reuse:
            root = Path(spec.partition('=')[0])
            files = [Path(f) for f in spec.partition('=')[2].split(':') if f]
            if not (root / C / VIEWS[0] / args.split / 'data').is_dir() or not all(
                    f.is_file() for f in files):
                print(f'eval_by_junction: --reuse {spec}: no such root or file', file=sys.stderr)
                return 2
        group = args.group or 'kind'
        table, rows = reuse_table(args.reuse, args.split, group)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f'by_{group}.md').write_text(
            'TARGET_AGENT, reused runs: ' + ', '.join(args.reuse) + f'\n\n{table}\n')
        (args.out / f'by_{group}.json').write_text(json.dumps(rows, indent=1))
        print(table)
        return 0
    if args.data is None:
        ap.error('--data (or --reuse) is required')
    if args.group == 'kind':
        ap.error('--group kind goes with --reuse')
    data = args.data.resolve()
    veh = data / C / 'vehicle-trajectories' / args.split / 'data'
    if not veh.is_dir():
        print(f'{veh}: no such folder (a copad-sim root with a {args.split} split?)',
              file=sys.stderr)
        return 2
    groups = defaultdict(list)
    for f in sorted(veh.glob('*.csv')):
        groups[junction_of(f)].append(f.stem)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = {}
    import shutil
    import tempfile
    for name, ids in sorted(groups.items()):
        res = {'scenes': len(ids)}
        for label, views in (('cooperative', VIEWS), ('vehicle_only', VIEWS[:1])):
            tmp = Path(tempfile.mkdtemp(prefix=f'junction-{name}-'))
            try:
                link_root(data, tmp, args.split, ids, views)
                out = args.out / f'{name}_{label}.json'
                cmd = [sys.executable, '-m', 'copad_predictor.evaluate', '--data', str(tmp),
                       '--checkpoint', args.checkpoint, '--split', args.split, '--truth',
                       args.truth, '--threads', '2', '--cache-dir', args.cache_dir, '--json',
                       str(out)]
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
                j = json.loads(out.read_text())
                res[label] = {m: j[m]['target'] for m in ('model', 'constant_velocity') if m in j}
                res[label]['per_target'] = j['model'].get('per_target', [])
                res[label]['MR_ci95'] = j['model']['details']['target'].get('MR_ci95')
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
        rows[name] = res
        print(name, json.dumps({k: ({m: x for m, x in v.items() if m != 'per_target'}
                                    if isinstance(v, dict) else v) for k, v in res.items()}),
              flush=True)
    lines = ['| junction | scenes | CoPAD coop minFDE / MR [95 % interval] | CV minFDE | CoPAD / CV | '
             'CoPAD vehicle-only minFDE / MR | cooperative gain [95 % interval, paired scenes] |',
             '|---|---|---|---|---|---|---|']
    pooled = {'cooperative': [], 'vehicle_only': []}
    for name, r in rows.items():
        c, v = r['cooperative'], r['vehicle_only']
        cm, cv, vm = c['model'], c['constant_velocity'], v['model']
        a, b = paired_errors(c['per_target'], v['per_target'])
        pooled['cooperative'] += a
        pooled['vehicle_only'] += b
        gain, lo, hi = paired_gain(a, b)
        r['gain_paired'] = {'gain': gain, 'ci95': [lo, hi], 'scenes': len(a)}
        mr_ci = c.get('MR_ci95') or [float('nan')] * 2
        lines.append(f"| {name} | {r['scenes']} | {cm['minFDE']:.2f} / {cm['MR']:.2f} "
                     f"[{mr_ci[0]:.2f}, {mr_ci[1]:.2f}] | "
                     f"{cv['minFDE']:.2f} | {cm['minFDE'] / cv['minFDE']:.2f}x | "
                     f"{vm['minFDE']:.2f} / {vm['MR']:.2f} | {100 * gain:+.1f} % "
                     f"[{100 * lo:+.1f}, {100 * hi:+.1f}] ({len(a)} scenes) |")
    gain, lo, hi = paired_gain(pooled['cooperative'], pooled['vehicle_only'])
    rows['_pooled'] = {'gain_paired': {'gain': gain, 'ci95': [lo, hi],
                                       'scenes': len(pooled['cooperative'])}}
    lines.append(f"| all types | {sum(r['scenes'] for k, r in rows.items() if k != '_pooled')} | "
                 f"| | | | {100 * gain:+.1f} % [{100 * lo:+.1f}, {100 * hi:+.1f}] "
                 f"({len(pooled['cooperative'])} scenes) |")
    for r in rows.values():                     # the per-scene lists stay in the per-run JSONs
        for label in ('cooperative', 'vehicle_only'):
            if label in r:
                r[label].pop('per_target', None)
    table = '\n'.join(lines)
    (args.out / 'by_junction.md').write_text(
        f'TARGET_AGENT, truth = {args.truth}, checkpoint {args.checkpoint}\n\n{table}\n')
    (args.out / 'by_junction.json').write_text(json.dumps(rows, indent=1))
    print(table)
    return 0


if __name__ == '__main__':
    sys.exit(main())
