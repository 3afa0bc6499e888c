#!/usr/bin/env python3
"""Print ``python -m copad_sim.splits``' default held-out draw (``copad_sim.splits.DEFAULT_*``,
which its parser uses) as shell assignments, for scripts that make data its default split must
agree with (tools/make_junction_eval.sh, tools/make_training_mix.sh):

    eval "$(tools/splits_defaults.py)"

    SPLIT_FRAC=0.2                        # --unseen-junction-frac: share of junctions held out
    SPLIT_SEED=0                          # --seed of that draw (copad_sim.splits.held_out)
    SPLIT_UNSEEN_CITIES=hamburg,berlin    # --unseen-cities
    SPLIT_UNSEEN_NETWORKS=hamburg,doerpfeld   # their networks (copad_sim.city.CITIES)

Exit 0 done, 2 usage.
"""
from __future__ import annotations

import argparse
import shlex
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split('\n\n', 1)[1])
    ap.parse_args(argv)
    from copad_sim import splits
    from copad_sim.city import CITIES
    cities = splits.DEFAULT_UNSEEN_CITIES
    values = {'SPLIT_FRAC': splits.DEFAULT_UNSEEN_JUNCTION_FRAC, 'SPLIT_SEED': splits.DEFAULT_SEED,
              'SPLIT_UNSEEN_CITIES': ','.join(cities),
              'SPLIT_UNSEEN_NETWORKS': ','.join(n for c in cities for n in CITIES[c])}
    for var, v in values.items():
        print(f'{var}={shlex.quote(str(v))}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
