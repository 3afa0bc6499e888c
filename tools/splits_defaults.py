#!/usr/bin/env python3
"""Print ``python -m copad_sim.splits``' defaults as shell assignments, read from its own parser,
for scripts that make data its default split must agree with (tools/make_junction_eval.sh):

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
from unittest import mock

DEFAULTS = (('SPLIT_FRAC', 'unseen_junction_frac'), ('SPLIT_SEED', 'seed'),
            ('SPLIT_UNSEEN_CITIES', 'unseen_cities'))


class _Parser(Exception):
    pass


def split_parser() -> argparse.ArgumentParser:
    """copad_sim.splits.main's argument parser (the one place of its defaults): main is stopped
    where it parses its arguments."""
    from copad_sim import splits

    def stop(parser, *args, **kwargs):
        raise _Parser(parser)
    with mock.patch.object(argparse.ArgumentParser, 'parse_args', stop):
        try:
            splits.main([])
        except _Parser as got:
            return got.args[0]
    raise RuntimeError('copad_sim.splits.main did not parse its arguments')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split('\n\n', 1)[1])
    ap.parse_args(argv)
    from copad_sim.city import CITIES
    p = split_parser()
    values = {var: p.get_default(dest) for var, dest in DEFAULTS}
    cities = [c.strip() for c in values['SPLIT_UNSEEN_CITIES'].split(',') if c.strip()]
    values['SPLIT_UNSEEN_NETWORKS'] = ','.join(n for c in cities for n in CITIES[c])
    for var, v in values.items():
        print(f'{var}={shlex.quote(str(v))}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
