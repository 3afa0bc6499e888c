"""Splits by junction, not by scene (issue 22, item 2).

    python -m copad_sim.splits SRC [SRC ...] -o OUT [--unseen-cities hamburg,berlin]
                               [--unseen-junction-frac 0.2] [--unseen-junctions K1,K2]
                               [--holdout-handdrawn] [--seed 0] [--copy]

Every scene of every SRC root (V2X-Seq-TFD layout, both ``train`` and ``val`` folders) goes to
one of four splits by its ``intersect_id`` (:func:`copad_sim.city.describe`):

- ``unseen_city``: its city is one of ``--unseen-cities`` (default hamburg, berlin);
- ``unseen_junction``: its junction is held out: one of ``--unseen-junctions``, or drawn with
  probability ``--unseen-junction-frac`` per junction (a hash of seed and junction key, so the
  draw of a junction does not depend on which other junctions exist); hand-drawn junctions are
  held out only with ``--holdout-handdrawn``;
- otherwise in distribution: ``train`` when the scene is in its root's train folder, ``val``
  when in its val folder (copad-sim's train and val come from different runs, so in-distribution
  val shares no simulated minute with train).

OUT gets one V2X-Seq-TFD root per split (``OUT/train``, ``OUT/val``, ``OUT/unseen_junction``,
``OUT/unseen_city``) whose scenes are symlinks (``--copy``: copies) in split ``train`` for
``OUT/train`` and ``val`` for the others; ``OUT/train`` also holds the in-distribution val
scenes in its split ``val``, so ``copad-train --data OUT/train --val-split val`` and
``copad-eval --data OUT/unseen_city --split val`` take them as they are; and ``OUT/splits.csv``,
one row per scene (source root, source split, scene id, split, city, network, junction, junction
type). Scene ids must be unique over the sources (give each copad-sim run its own
``--first-scene-id``).

Exit codes: 0 done; 1 a data error (a scene without an intersect_id, clashing scene ids); 2 a
usage error or a missing source.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from .city import describe

SPLITS = ('train', 'val', 'unseen_junction', 'unseen_city')
#: The default held-out draw (``--unseen-cities``, ``--unseen-junction-frac``, ``--seed``): the
#: one place of it, for the scripts whose data must agree with it (tools/make_junction_eval.sh,
#: tools/make_training_mix.sh, through tools/splits_defaults.py).
DEFAULT_UNSEEN_CITIES = ('hamburg', 'berlin')
DEFAULT_UNSEEN_JUNCTION_FRAC = 0.2
DEFAULT_SEED = 0
COOP = 'cooperative-vehicle-infrastructure'
VIEW_PARTS = (f'{COOP}/vehicle-trajectories', f'{COOP}/infrastructure-trajectories',
              f'{COOP}/cooperative-trajectories', 'single-vehicle/trajectories',
              'single-infrastructure/trajectories', 'copad-ground-truth')


class SplitError(Exception):
    """A scene that cannot be assigned (data error)."""


@dataclass(frozen=True)
class SceneRef:
    root: Path
    src_split: str
    scene_id: str
    intersect_id: str


def read_intersect_id(csv_path: Path) -> str:
    """The ``intersect_id`` of a scene CSV's first data row (SplitError if it has none)."""
    with open(csv_path, newline='', encoding='utf-8') as f:
        r = csv.reader(f)
        header = next(r, None)
        row = next(r, None)
    if not header or 'intersect_id' not in header:
        raise SplitError(f'{csv_path}: line 1: no intersect_id column')
    if row is None:
        raise SplitError(f'{csv_path}: line 2: no data row (cannot tell the junction)')
    return row[header.index('intersect_id')]


def list_refs(root: Path) -> list[SceneRef]:
    refs = []
    for split in ('train', 'val'):
        d = root / COOP / 'vehicle-trajectories' / split / 'data'
        if not d.is_dir():
            continue
        for p in sorted(d.glob('*.csv')):
            refs.append(SceneRef(root, split, p.stem, read_intersect_id(p)))
    return refs


def held_out(key: str, frac: float, seed: int) -> bool:
    """Deterministic per-junction draw: True with probability ``frac``."""
    h = hashlib.sha256(f'{seed}|{key}'.encode()).digest()
    return int.from_bytes(h[:8], 'big') / 2 ** 64 < frac


def assign(ref: SceneRef, unseen_cities: set[str], unseen_junctions: set[str], frac: float,
           seed: int, holdout_handdrawn: bool = False) -> str:
    d = describe(ref.intersect_id)
    if d['city'] in unseen_cities:
        return 'unseen_city'
    if d['junction'] in unseen_junctions:
        return 'unseen_junction'
    if (d['city'] != 'handdrawn' or holdout_handdrawn) and held_out(d['junction'], frac, seed):
        return 'unseen_junction'
    return 'train' if ref.src_split == 'train' else 'val'


def _place(src: Path, dst: Path, copy: bool) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if copy:
        shutil.copyfile(src, dst)
    else:
        os.symlink(src.resolve(), dst)


def write_split_roots(refs: list[SceneRef], splits: list[str], out: Path, copy: bool) -> None:
    """The split roots under ``out`` (built in a temporary folder, renamed at the end)."""
    from copad_dataset.layout import is_copad_sim, map_json, write_sim_marker

    tmp = out.parent / f'.{out.name}.tmp-{os.getpid()}'
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        placed = []
        for ref, split in zip(refs, splits):
            placed.append((ref, split, 'train' if split == 'train' else 'val'))
            if split == 'val':
                # The trainer takes one root: OUT/train holds the in-distribution val too.
                placed.append((ref, 'train', 'val'))
        sim_only: dict[str, bool] = {}        # split root -> every source is copad-sim's
        for ref, split, dst_split in placed:
            root = tmp / split
            sim_only[split] = sim_only.get(split, True) and is_copad_sim(ref.root)
            for part in VIEW_PARTS:
                src = ref.root / part / ref.src_split / 'data' / f'{ref.scene_id}.csv'
                if src.is_file():
                    _place(src, root / part / dst_split / 'data' / f'{ref.scene_id}.csv', copy)
            tl = ref.root / COOP / 'traffic-light' / ref.src_split / f'{ref.scene_id}.csv'
            if tl.is_file():
                _place(tl, root / COOP / 'traffic-light' / dst_split / f'{ref.scene_id}.csv',
                       copy)
            m = map_json(ref.root, ref.intersect_id)
            mdst = map_json(root, ref.intersect_id)
            if m.is_file() and not (mdst.is_file() or mdst.is_symlink()):
                _place(m, mdst, copy)
        for split, sim in sim_only.items():
            if sim:       # its truth stays "synthesizer truth" for copad-eval (layout.sim_marker)
                write_sim_marker(tmp / split)
        with open(tmp / 'splits.csv', 'w', newline='', encoding='utf-8') as f:
            w = csv.writer(f)
            w.writerow(['source', 'source_split', 'scene', 'split', 'city', 'network',
                        'junction', 'junction_type'])
            for ref, split in zip(refs, splits):
                d = describe(ref.intersect_id)
                w.writerow([str(ref.root), ref.src_split, ref.scene_id, split, d['city'],
                            d['network'], d['junction'], d['kind']])
        out.mkdir(parents=True, exist_ok=True)
        for name in [*SPLITS, 'splits.csv']:
            if (out / name).exists() or (out / name).is_symlink():
                if (out / name).is_dir():
                    shutil.rmtree(out / name)
                else:
                    (out / name).unlink()
            if (tmp / name).exists():
                os.replace(tmp / name, out / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m copad_sim.splits',
                                 description='Split copad-sim scenes by junction and city into '
                                             'train / val (in distribution) / unseen_junction / '
                                             'unseen_city roots.')
    ap.add_argument('sources', nargs='+', type=Path, help='V2X-Seq-TFD roots (copad-sim output)')
    ap.add_argument('-o', '--out', required=True, type=Path, help='output folder')
    ap.add_argument('--unseen-cities', default=','.join(DEFAULT_UNSEEN_CITIES),
                    help='comma-separated cities never trained on (default %(default)s)')
    ap.add_argument('--unseen-junction-frac', type=float, default=DEFAULT_UNSEEN_JUNCTION_FRAC,
                    help='share of the other city junctions held out (default %(default)s)')
    ap.add_argument('--unseen-junctions', default='',
                    help='comma-separated junction keys always held out (e.g. acosta/27, or a '
                         'hand-drawn name)')
    ap.add_argument('--holdout-handdrawn', action='store_true',
                    help='hand-drawn junctions take part in the held-out draw too')
    ap.add_argument('--seed', type=int, default=DEFAULT_SEED,
                    help='seed of the held-out draw (default %(default)s)')
    ap.add_argument('--copy', action='store_true', help='copy the files instead of symlinks')
    ap.add_argument('-v', '--verbose', action='store_true', help='one line per junction')
    args = ap.parse_args(argv)
    if not 0.0 <= args.unseen_junction_frac <= 1.0:
        ap.error('--unseen-junction-frac must be in [0, 1]')
    missing = [s for s in args.sources if not s.is_dir()]
    if missing:
        print(f'copad-sim split: {missing[0]}: no such folder', file=sys.stderr)
        return 2
    try:
        refs = [r for s in args.sources for r in list_refs(s)]
        seen: dict[str, SceneRef] = {}
        for r in refs:
            if r.scene_id in seen:
                o = seen[r.scene_id]
                raise SplitError(f'{r.root}: scene {r.scene_id} ({r.src_split}) clashes with '
                                 f'{o.root} ({o.src_split}); generate with distinct '
                                 '--first-scene-id')
            seen[r.scene_id] = r
    except SplitError as exc:
        print(f'copad-sim split: {exc}', file=sys.stderr)
        return 1
    if not refs:
        print(f'copad-sim split: no scenes under {", ".join(map(str, args.sources))}',
              file=sys.stderr)
        return 1
    cities = {c.strip() for c in args.unseen_cities.split(',') if c.strip()}
    junctions = {j.strip() for j in args.unseen_junctions.split(',') if j.strip()}
    splits = [assign(r, cities, junctions, args.unseen_junction_frac, args.seed,
                     args.holdout_handdrawn) for r in refs]
    write_split_roots(refs, splits, args.out, args.copy)
    counts = {s: splits.count(s) for s in SPLITS}
    njunc = {s: len({describe(r.intersect_id)['junction'] for r, x in zip(refs, splits) if x == s})
             for s in SPLITS}
    if args.verbose:
        per: dict[tuple[str, str], int] = {}
        for r, x in zip(refs, splits):
            k = (x, describe(r.intersect_id)['junction'])
            per[k] = per.get(k, 0) + 1
        for (x, j), n in sorted(per.items()):
            print(f'  {x}\t{j}\t{n}')
    print('copad-sim split: ' + ', '.join(f'{s} {counts[s]} scenes ({njunc[s]} junctions)'
                                          for s in SPLITS) + f' -> {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
