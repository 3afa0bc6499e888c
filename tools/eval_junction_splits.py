#!/usr/bin/env python3
"""TARGET minFDE / MR of a checkpoint on the splits by junction (issue 22, item 2), overall and
per manoeuvre, with 95 % intervals.

    python tools/eval_junction_splits.py --splits .data/junction_eval/splits \\
        [--checkpoint CKPT] [--names val,unseen_junction,unseen_city] [--out build/junction_eval]

For each split root ``SPLITS/<name>`` (``python -m copad_sim.splits`` output, scenes in split
``val``): ``copad-eval --truth ground-truth`` (the official figures: TARGET_AGENT minFDE, MR,
constant velocity) and ``tools/miss_analysis.py`` (the same model and scoring, one row per
target). Per manoeuvre:

- path: the change of the target's heading (ground truth ``theta``) from the last history step
  (49) to the last future step (99): straight (< 30 deg), left / right (30-150 deg, CCW = left),
  U-turn (> 150 deg);
- speed: ``miss_analysis``'s categories (stationary, starts, stops, turns, slows, speeds up,
  straight; the first that applies).

Intervals: minFDE a bootstrap over the targets (2,000 resamples, seed 0), MR Wilson's. Writes
``OUT/junction_splits.md`` and ``.json``.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from copad_predictor.metrics import bootstrap_mean_interval, wilson_interval

ROOT = Path(__file__).resolve().parent.parent
CKPT = ROOT / 'src/copad_predictor/copad_predictor/checkpoints/copad_sim.safetensors'
MISS_M = 2.0


def wilson(k: int, n: int) -> tuple[float, float]:
    """MR interval: :func:`copad_predictor.metrics.wilson_interval` at z = 1.96."""
    return wilson_interval(k, n, z=1.96)


def boot_ci(x, n_boot: int = 2000) -> tuple[float, float]:
    """minFDE interval: :func:`copad_predictor.metrics.bootstrap_mean_interval` (seed 0); NaNs
    below 2 targets."""
    if len(x) < 2:
        return float('nan'), float('nan')
    return bootstrap_mean_interval(x, resamples=n_boot, seed=0)


def path_manoeuvre(gt_csv: Path) -> str:
    """straight / left / right / U-turn of the TARGET_AGENT's ground truth (see the docstring)."""
    with open(gt_csv, newline='', encoding='utf-8') as f:
        rows = list(csv.DictReader(f))
    ts = sorted({round(float(r['timestamp']), 1) for r in rows})
    tgt = {round(float(r['timestamp']), 1): float(r['theta']) for r in rows
           if r['tag'] == 'TARGET_AGENT'}
    if len(ts) < 100 or ts[49] not in tgt or ts[99] not in tgt:
        return 'unknown'
    d = (tgt[ts[99]] - tgt[ts[49]] + math.pi) % (2 * math.pi) - math.pi
    a = abs(math.degrees(d))
    if a < 30:
        return 'straight'
    if a > 150:
        return 'U-turn'
    return 'left' if d > 0 else 'right'


def summarise(fde: list[float], cv: list[float] | None = None) -> dict:
    n = len(fde)
    k = int(sum(x > MISS_M for x in fde))
    out = {'targets': n, 'minFDE': float(np.mean(fde)) if n else float('nan'),
           'minFDE_ci95': boot_ci(fde), 'MR': k / n if n else float('nan'),
           'MR_ci95': wilson(k, n)}
    if cv is not None:
        out['cv_minFDE'] = float(np.mean(cv)) if n else float('nan')
    return out


def run(cmd: list[str]) -> None:
    print('+ ' + ' '.join(cmd), file=sys.stderr)
    subprocess.run(cmd, check=True, cwd=ROOT)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--splits', required=True, type=Path)
    ap.add_argument('--checkpoint', default=str(CKPT))
    ap.add_argument('--names', default='val,unseen_junction,unseen_city')
    ap.add_argument('--out', type=Path, default=ROOT / 'build/junction_eval')
    ap.add_argument('--cache-dir', default=str(ROOT / 'build/cache'))
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--reuse', action='store_true', help='reuse the JSON of an earlier run')
    ap.add_argument('--miss-analysis-only', action='store_true',
                    help='skip copad-eval (half the time): the figures from miss_analysis\'s rows '
                         '(the same targets, model and scoring)')
    args = ap.parse_args(argv)
    names = [n for n in args.names.split(',') if n]
    missing = [n for n in names if not (args.splits / n).is_dir()]
    if missing:
        print(f'eval_junction_splits: {args.splits / missing[0]}: no such split root',
              file=sys.stderr)
        return 2
    py = str(ROOT / '.venv/bin/python')
    result = {}
    for name in names:
        root = args.splits / name
        out = args.out / name
        out.mkdir(parents=True, exist_ok=True)
        ev = out / 'copad_eval.json'
        if not args.miss_analysis_only and not (args.reuse and ev.is_file()):
            run([str(ROOT / '.venv/bin/copad-eval'), '--data', str(root), '--checkpoint',
                 args.checkpoint, '--split', 'val', '--truth', 'ground-truth', '--threads',
                 str(args.threads), '--cache-dir', args.cache_dir, '--json', str(ev),
                 '--markdown', str(out / 'copad_eval.md')])
        if not (args.reuse and (out / 'miss_analysis.json').is_file()):
            run([py, str(ROOT / 'tools/miss_analysis.py'), '--data', str(root), '--checkpoint',
                 args.checkpoint, '--split', 'val', '--truth', 'ground-truth', '--threads',
                 str(args.threads), '--cache-dir', args.cache_dir, '--out', str(out)])
        rows = json.loads((out / 'miss_analysis.json').read_text())
        if ev.is_file() and not args.miss_analysis_only:
            e = json.loads(ev.read_text())
        else:
            fde, cvf = [r['fde'] for r in rows], [r['cv_fde'] for r in rows]
            s_all = summarise(fde, cvf)
            e = {'num_scenes': len({r['scene'] for r in rows}),
                 'model': {'target': {'minFDE': s_all['minFDE'], 'MR': s_all['MR'],
                                      'count': len(rows)},
                           'details': {'target': {'minFDE_ci95': s_all['minFDE_ci95'],
                                                  'MR_ci95': s_all['MR_ci95']}}},
                 'constant_velocity': {'target': {
                     'minFDE': s_all['cv_minFDE'],
                     'MR': float(np.mean([x > MISS_M for x in cvf])) if cvf else float('nan')}}}
        gt = root / 'copad-ground-truth' / 'val' / 'data'
        by_path, by_speed = defaultdict(list), defaultdict(list)
        for r in rows:
            r['path'] = path_manoeuvre(gt / f'{r["scene"]}.csv')
            by_path[r['path']].append(r)
            by_speed[r['manoeuvre']].append(r)
        t = e['model']['target']
        result[name] = {
            'scenes': e.get('num_scenes'), 'copad_eval': {
                'minFDE': t['minFDE'], 'MR': t['MR'], 'count': t.get('count'),
                'cv_minFDE': e['constant_velocity']['target']['minFDE'],
                'cv_MR': e['constant_velocity']['target']['MR'],
                'minFDE_ci95': e['model']['details']['target'].get('minFDE_ci95'),
                'MR_ci95': e['model']['details']['target'].get('MR_ci95')},
            'all': summarise([r['fde'] for r in rows], [r['cv_fde'] for r in rows]),
            'path': {k: summarise([r['fde'] for r in v], [r['cv_fde'] for r in v])
                     for k, v in sorted(by_path.items())},
            'speed': {k: summarise([r['fde'] for r in v], [r['cv_fde'] for r in v])
                      for k, v in sorted(by_speed.items())}}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'junction_splits.json').write_text(json.dumps(result, indent=1) + '\n')
    f2 = lambda x: 'n/a' if x is None or x != x else f'{x:.2f}'  # noqa: E731
    ci = lambda c: f'[{f2(c[0])}, {f2(c[1])}]' if c else ''  # noqa: E731
    lines = [f'Checkpoint `{args.checkpoint}`, truth ground-truth, TARGET_AGENT, K = 6, miss at '
             '2 m. 95 % intervals: minFDE bootstrap over targets, MR Wilson.', '',
             '| split | scenes | targets | minFDE [m] | MR | CV minFDE [m] | CV MR | ratio |',
             '|---|---|---|---|---|---|---|---|']
    for name, r in result.items():
        c = r['copad_eval']
        lines.append(f'| {name} | {r["scenes"]} | {c["count"]} | {f2(c["minFDE"])} '
                     f'{ci(c["minFDE_ci95"])} | {f2(c["MR"])} {ci(c["MR_ci95"])} | '
                     f'{f2(c["cv_minFDE"])} | {f2(c["cv_MR"])} | '
                     f'{f2(c["minFDE"] / c["cv_minFDE"])}x |')
    for group, title in (('path', 'path of the true future'),
                         ('speed', 'speed manoeuvre (miss_analysis category)')):
        lines += ['', f'Per {title}:', '',
                  '| split | manoeuvre | targets | minFDE [m] | MR | CV minFDE [m] |',
                  '|---|---|---|---|---|---|']
        for name, r in result.items():
            for k, s in r[group].items():
                lines.append(f'| {name} | {k} | {s["targets"]} | {f2(s["minFDE"])} '
                             f'{ci(s["minFDE_ci95"])} | {f2(s["MR"])} {ci(s["MR_ci95"])} | '
                             f'{f2(s["cv_minFDE"])} |')
    text = '\n'.join(lines) + '\n'
    (args.out / 'junction_splits.md').write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
