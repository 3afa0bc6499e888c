#!/usr/bin/env python3
"""Fit the mode temperature on one split's records and score it on OTHER splits (issue 22, item 7):
no fitting on the scenes it is judged on, and no re-run of the model.

    tools/calibration_transfer.py --fit FIT.npz [--objective nll|ece_2m] [--agents all|target]
        [--png OUT.png [--title TITLE]] [--json OUT.json] LABEL=RECORDS.npz ...

FIT.npz / RECORDS.npz: ``copad-eval --records`` files (the probabilities at the temperature they
were scored with, which the file names; any other temperature follows exactly from them). The fit
is :func:`copad_predictor.calibration.fit_temperature` (what ``copad-eval --fit-temperature``
runs), on the FIT file's agent set. Per RECORDS file and agent set (targets, all agents), at
T = 1 and at the fitted T:

- ``ECE 2 m``: endpoint ECE of "this mode's endpoint is within 2 m" (10 bins over all modes of
  all agents, :func:`metrics.endpoint_reliability`);
- ``floor 2 m``: |mean hit rate - mean probability| over all (agent, mode) pairs, a lower bound of
  that ECE at ANY temperature (the count-weighted sum of |freq - p| per bin is at least |sum of
  (freq - p)|, and the probabilities of an agent's K modes sum to 1 whatever T, so the mean
  probability is 1/K): when several modes of an agent end within 2 m of the truth, no
  temperature can bring this ECE below the floor;
- ``ECE best``: ECE of "this mode is the best one (by endpoint)" (:func:`metrics.reliability`),
  an event with exactly one hit per agent, which probabilities summing to 1 can match;
- NLL of the winning mode; Brier-minFDE (minFDE + (1 - p_best)^2).

PNG: the "within 2 m" reliability curves (all agents) of every RECORDS file at T = 1 and at the
fitted T. Exit 0 done, 2 usage / missing input.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def scores(p, d, g) -> dict:
    from copad_predictor.calibration import winner_nll
    from copad_predictor.metrics import endpoint_reliability, reliability
    fde_k, best, fde = d[f'{g}_mode_fde'], d[f'{g}_best'].astype(int), d[f'{g}_fde']
    rel = endpoint_reliability(p, fde_k)
    ok = np.isfinite(p) & np.isfinite(fde_k)
    floor = abs(float((fde_k[ok] <= 2.0).mean()) - float(p[ok].mean()))
    return {'agents': int(len(p)), 'ece_2m': rel['ece'], 'floor_2m': floor,
            'ece_best': reliability(p, best)['ece'], 'nll_winner': winner_nll(p, best),
            'brier_minFDE': float(np.mean(fde + (1.0 - p[np.arange(len(p)), best]) ** 2)),
            'rel_2m': rel}


def record_files(specs) -> list[tuple[str, str]]:
    """LABEL=RECORDS.npz (or RECORDS.npz, labelled by its stem) -> [(label, path)]."""
    return [(s.split('=', 1) if '=' in s else (Path(s).stem, s)) for s in specs]


def first_missing(paths) -> str | None:
    """The first of ``paths`` that is no file, or None."""
    return next((str(f) for f in paths if not Path(f).is_file()), None)


def scored(files, t: float):
    """(label, agent set, T, :func:`scores`) of every (label, RECORDS.npz) of ``files`` and agent
    set (targets, all agents) at T = 1 and at ``t``, in that order."""
    from copad_predictor.calibration import apply_temperature
    for label, f in files:
        r = np.load(f)
        t0 = float(r['temperature'])
        for grp in ('target', 'all'):
            for tt in (1.0, t):
                yield label, grp, tt, scores(apply_temperature(r[f'{grp}_probs'], tt / t0), r, grp)


def main(argv=None) -> int:
    from copad_predictor.calibration import OBJECTIVES, apply_temperature, fit_temperature
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('records', nargs='*', help='LABEL=RECORDS.npz to score on')
    ap.add_argument('--fit', required=True, type=Path)
    ap.add_argument('--objective', default='nll', choices=OBJECTIVES)
    ap.add_argument('--agents', default='all', choices=('all', 'target'))
    ap.add_argument('--png')
    ap.add_argument('--title', help='title of the PNG')
    ap.add_argument('--json', type=Path)
    args = ap.parse_args(argv)
    files = record_files(args.records)
    missing = first_missing([args.fit] + [f for _, f in files])
    if missing:
        print(f'calibration_transfer: {missing}: no such file', file=sys.stderr)
        return 2
    d = np.load(args.fit)
    g = args.agents
    p1 = apply_temperature(d[f'{g}_probs'], 1.0 / float(d['temperature']))   # back to T = 1
    fit = fit_temperature(p1, best=d[f'{g}_best'].astype(int), mode_fde=d[f'{g}_mode_fde'],
                          objective=args.objective)
    t = fit['temperature']
    print(f'fitted on {args.fit} ({g}, {fit["agents"]} agents, objective {args.objective}): '
          f'T = {t:.3f} ({fit["value_before"]:.4f} -> {fit["value_after"]:.4f} there)')
    print()
    print('| scored on | agents | n | T | ECE within 2 m | floor (any T) | ECE best mode | '
          'NLL winner | Brier-minFDE |')
    print('|---|---|---|---|---|---|---|---|---|')
    out, curves = {'fit': {**fit, 'file': str(args.fit), 'agent_set': g}, 'scored': {}}, {}
    for label, grp, tt, s in scored(files, t):
        print(f'| {label} | {grp} | {s["agents"]} | {tt:.3f} | {s["ece_2m"]:.3f} | '
              f'{s["floor_2m"]:.3f} | {s["ece_best"]:.3f} | {s["nll_winner"]:.3f} | '
              f'{s["brier_minFDE"]:.2f} |')
        out['scored'].setdefault(label, {}).setdefault(grp, {})[f'{tt:.4f}'] = {
            k: v for k, v in s.items() if k != 'rel_2m'}
        if grp == 'all':
            curves[f'{label}, T = {tt:.2f}'] = s['rel_2m']
    if args.png:
        from copad_predictor.plotting import plot_reliability
        plot_reliability(curves, args.png, event='within',
                         title=args.title or f'mode endpoint within 2 m, all agents; T fitted '
                                             f'on {args.fit}')
        print(f'wrote {args.png}', file=sys.stderr)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
