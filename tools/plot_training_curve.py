#!/usr/bin/env python3
"""Training curve of a copad-train run: train loss terms and val minFDE / MR per epoch.

    python tools/plot_training_curve.py RUN/metrics.csv OUT.png

Rows of ``metrics.csv`` with ``complete=False`` (an epoch stopped by the time budget and resumed
later) are left out; the resumed row of the same epoch is drawn. An optional ``val_set`` column
names the validation scenes of each row: each set is its own line (a run continued on other
data, validated on other scenes, does not join its curve to the first one's), and a row with
val columns only (no train loss) is a reference point, e.g. the starting checkpoint scored on
the new set.
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('metrics', type=Path, help='metrics.csv of a copad-train run')
    ap.add_argument('out', type=Path, help='PNG to write')
    args = ap.parse_args(argv)
    if not args.metrics.is_file():
        print(f'{args.metrics}: no such file', file=sys.stderr)
        return 2
    rows = list(csv.DictReader(open(args.metrics, encoding='utf-8')))
    if not rows:
        print(f'{args.metrics}: no rows', file=sys.stderr)
        return 2
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    done = [r for r in rows if r['complete'] == 'True']
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    trained = [r for r in done if r.get('train_loss')]
    ep = [int(r['epoch']) for r in trained]
    for key, label in (('train_loss', 'train loss (total)'), ('train_reg', 'L_reg (Laplace NLL)'),
                       ('train_cls', 'L_cls'), ('train_anchor', 'L_anchor')):
        a.plot(ep, [float(r[key]) for r in trained], marker='o', label=label)
    a.set_xlabel('epoch')
    a.set_ylabel('loss')
    a.set_title('training loss (per epoch)')
    a.grid(alpha=0.3)
    a.legend(fontsize=8)
    sets: dict[str, list] = {}
    for r in done:
        if r.get('val_minFDE'):
            sets.setdefault(r.get('val_set') or '', []).append(r)
    if sets:
        b2 = b.twinx()
        styles = ('-', ':', '-.')
        for i, (name, val) in enumerate(sets.items()):
            ve = [int(r['epoch']) for r in val]
            tag = f' ({name})' if len(sets) > 1 and name else ''
            ls = styles[i % len(styles)]
            b.plot(ve, [float(r['val_minFDE']) for r in val], marker='o', ls=ls, color='tab:blue',
                   label='TARGET_AGENT minFDE [m]' + tag)
            b.plot(ve, [float(r['val_all_minFDE']) for r in val], marker='s', ls=ls,
                   color='tab:orange', label='all agents minFDE [m]' + tag)
            b2.plot(ve, [float(r['val_MR']) for r in val], color='tab:red', ls=ls, marker='^',
                    label='TARGET_AGENT MR' + tag)
        b2.set_ylabel('miss rate (2 m)')
        b2.legend(fontsize=7, loc='center right')
    b.set_xlabel('epoch')
    b.set_title('validation (vehicle-side future, K = 6)')
    b.grid(alpha=0.3)
    b.legend(fontsize=7, loc='upper right')
    from matplotlib.ticker import MaxNLocator
    for ax in (a, b):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
