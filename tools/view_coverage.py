#!/usr/bin/env python3
"""How much of each scene's history the vehicle alone sees, per junction type (copad-sim split).

    python tools/view_coverage.py --data .data/sim2 [--split val]

For every scene: the agents of the 5 s history in the cooperative view, the share of them the
vehicle view holds, and the share of the TARGET_AGENT's cooperative history steps that the
vehicle view also has (its ``car_side_id`` track). A junction type where the vehicle already
sees most of the history leaves the roadside little to add (the cooperative gain of
``tools/eval_by_junction.py`` is small there). Prints a markdown table.
"""
from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np
import pandas as pd

C = 'cooperative-vehicle-infrastructure'
HISTORY_STEPS = 50


def scene_coverage(vehicle_csv: Path, coop_csv: Path) -> tuple[str, float, float, int]:
    """(junction type, share of the history's agents the vehicle sees, share of the target's
    history steps the vehicle sees, agents in the cooperative history)."""
    v, c = pd.read_csv(vehicle_csv), pd.read_csv(coop_csv)
    name = str(c['intersect_id'].iloc[0]).split('#')[0]
    junction = name[4:] if name.startswith('sim-') else name
    hist = np.sort(c['timestamp'].unique())[:HISTORY_STEPS]
    ch, vh = c[c['timestamp'].isin(hist)], v[v['timestamp'].isin(hist)]
    tgt = ch[ch['tag'] == 'TARGET_AGENT']
    tid = pd.to_numeric(tgt['car_side_id'], errors='coerce').dropna().astype(np.int64)
    seen = vh[vh['id'].astype(np.int64).isin(set(tid.tolist()))]
    n_c = ch['id'].nunique()
    return junction, vh['id'].nunique() / max(n_c, 1), len(seen) / max(len(tgt), 1), n_c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--data', type=Path, required=True, help='V2X-Seq-TFD root (copad-sim)')
    ap.add_argument('--split', default='val')
    args = ap.parse_args(argv)
    vdir = args.data / C / 'vehicle-trajectories' / args.split / 'data'
    if not vdir.is_dir():
        print(f'{vdir}: no such folder', file=sys.stderr)
        return 2
    rows = collections.defaultdict(list)
    for f in sorted(vdir.glob('*.csv')):
        coop = args.data / C / 'cooperative-trajectories' / args.split / 'data' / f.name
        if coop.is_file():
            j, agents, target, n = scene_coverage(f, coop)
            rows[j].append((agents, target, n))
    print('| junction | scenes | agents in the history (cooperative) | share the vehicle sees | '
          'target history steps the vehicle sees |')
    print('|---|---|---|---|---|')
    for j, r in sorted(rows.items()):
        a = np.array(r)
        print(f'| {j} | {len(a)} | {a[:, 2].mean():.1f} | {a[:, 0].mean():.2f} | '
              f'{a[:, 1].mean():.2f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
