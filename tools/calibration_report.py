#!/usr/bin/env python3
"""Endpoint calibration of recorded evaluations at the trained and a fitted temperature (issue 22,
item 7), and the reliability diagram of the model card.

    tools/calibration_report.py --temperature T [--png OUT.png] LABEL=RECORDS.npz ...

RECORDS.npz: ``copad-eval --records`` (the probabilities at the temperature they were scored
with, which the file names; any other temperature follows exactly: softmax(z / T') =
apply_temperature(softmax(z / T), T' / T)). Per file and agent set: the endpoint ECE ("this
mode's endpoint is within 2 m", 10 equal-width bins over all modes of all agents), the NLL of
the winning mode and Brier-minFDE, at T = 1 and at ``--temperature``. The PNG: the reliability
curves of every file at both temperatures (all agents). The scores are
``tools/calibration_transfer.py``'s (which fits T on another file and adds the ECE floor and the
best-mode ECE); this is its table at a temperature given instead of fitted.
Exit 0 done, 2 usage / missing input.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibration_transfer import first_missing, record_files, scored  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('records', nargs='+', help='LABEL=RECORDS.npz')
    ap.add_argument('--temperature', type=float, required=True)
    ap.add_argument('--png')
    args = ap.parse_args(argv)
    files = record_files(args.records)
    missing = first_missing([f for _, f in files])
    if missing:
        print(f'calibration_report: {missing}: no such file', file=sys.stderr)
        return 2
    curves = {}
    print('| evaluation | agents | n | T | ECE within 2 m | NLL of the winning mode | '
          'Brier-minFDE |')
    print('|---|---|---|---|---|---|---|')
    for label, g, t, s in scored(files, args.temperature):
        print(f'| {label} | {g} | {s["agents"]} | {t:.3f} | {s["ece_2m"]:.3f} | '
              f'{s["nll_winner"]:.3f} | {s["brier_minFDE"]:.2f} |')
        if g == 'all':
            curves[f'{label}, T = {t:.2f}'] = s['rel_2m']
    if args.png:
        from copad_predictor.plotting import plot_reliability
        plot_reliability(curves, args.png, event='within',
                         title='mode endpoint within 2 m, all agents (synthesizer noise-free '
                               'truth)')
        print(f'wrote {args.png}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
