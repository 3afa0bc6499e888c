"""Read time per scene: the fast path, the slow path, an older reader and plain pandas, interleaved.

    python -m copad_dataset.bench ROOT [--split val] [--repeats 3] [--before DIR] [--json OUT]
    python -m copad_dataset.bench ROOT --flips [--split val] [--before DIR]   # un-flip vs truth

Per scene and repeat every method reads the same scene once, in an order that rotates from scene
to scene (ABCD, BCDA, ...), so load changes on a shared machine hit all methods alike. Methods:

- ``fast``: ``read_scene(..., fast=True)`` as ``copad-fuse`` reads a scene (vehicle and
  infrastructure views + map; ``--full``: every file of the scene);
- ``default``: ``fast=None``, what callers get (the slow path for files under
  ``reader.FAST_MIN_BYTES``);
- ``slow``: the same with the csv-module parser (``fast=False``);
- ``before``: the same call on another copy of the package, importable as
  ``copad_dataset_before`` from ``--before DIR`` (e.g. the reader of an older commit:
  ``git archive <commit> src/copad_dataset/copad_dataset | tar -x -C DIR --strip-components=2
  && mv DIR/copad_dataset DIR/copad_dataset_before``);
- ``pandas``: ``pandas.read_csv`` with default options of the same trajectory CSVs, which is how
  the dataset's own tools (PP-VIC) read them: a floor for any reader that checks and repairs.

Reports the median and mean ms per scene of each method, the ratios to ``fast`` (medians of the
per-scene ratios), the load average at start and end, and the number of repeats.
"""
from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import sys
import time

import numpy as np


def _methods(root, split, full: bool, before_dir: str | None):
    import pandas as pd

    from . import layout
    from .reader import read_scene
    kw = {} if full else dict(views=('vehicle', 'infrastructure'), with_lights=False,
                              with_ground_truth=False)
    views = ('vehicle', 'infrastructure', 'cooperative') if full else ('vehicle', 'infrastructure')
    methods = {
        'fast': lambda sid: read_scene(root, split, sid, fast=True, **kw),
        'default': lambda sid: read_scene(root, split, sid, **kw),
        'slow': lambda sid: read_scene(root, split, sid, fast=False, **kw),
    }
    if before_dir:
        sys.path.insert(0, before_dir)
        old = importlib.import_module('copad_dataset_before.reader')
        methods['before'] = lambda sid: old.read_scene(root, split, sid, **kw)

    def _pandas(sid):
        for v in views:
            p = layout.view_csv(root, v, split, sid)
            if p.is_file():
                pd.read_csv(p)
        if full:
            for p in (layout.traffic_light_csv(root, split, sid),
                      layout.ground_truth_csv(root, split, sid)):
                if p.is_file():
                    pd.read_csv(p)
    methods['pandas'] = _pandas
    return methods


def bench_read(root, split: str = 'val', *, repeats: int = 3, full: bool = False,
               before_dir: str | None = None, max_scenes: int | None = None) -> dict:
    from .layout import list_scenes
    logging.getLogger('copad_dataset').setLevel(logging.ERROR)
    logging.getLogger('copad_dataset_before').setLevel(logging.ERROR)
    scenes = list_scenes(root, split)[:max_scenes]
    methods = _methods(root, split, full, before_dir)
    names = list(methods)
    load_start = os.getloadavg()
    for name in names:                          # warm-up: imports, map cache, page cache
        methods[name](scenes[0])
    times = {name: [] for name in names}
    k = 0
    for _ in range(repeats):
        for sid in scenes:
            order = names[k % len(names):] + names[:k % len(names)]
            k += 1
            for name in order:
                t0 = time.perf_counter()
                methods[name](sid)
                times[name].append(time.perf_counter() - t0)
    load_end = os.getloadavg()
    arr = {n: np.array(v) * 1e3 for n, v in times.items()}
    out = dict(root=str(root), split=split, scenes=len(scenes), repeats=repeats,
               what='every file of the scene' if full else 'vehicle + infrastructure views + map',
               load_avg_start=[round(x, 2) for x in load_start],
               load_avg_end=[round(x, 2) for x in load_end], cpus=os.cpu_count(),
               ms_per_scene_median={n: round(float(np.median(a)), 2) for n, a in arr.items()},
               ms_per_scene_mean={n: round(float(a.mean()), 2) for n, a in arr.items()},
               ratio_to_fast_median={n: round(float(np.median(a / arr['fast'])), 2)
                                     for n, a in arr.items()})
    return out


def flip_accuracy(root, split: str = 'val', before_dir: str | None = None) -> dict:
    """The heading un-flip of roadside views scored against the ground truth of synthesized
    scenes (``copad-ground-truth/``, which holds each agent's roadside id per row): a roadside
    row read without un-flip is a flip when its heading is more than pi/2 from the truth.
    Counts per reader: flips fixed, flips missed, right headings turned (false repairs)."""
    from . import layout
    from .reader import read_view, unflip_headings
    logging.getLogger('copad_dataset').setLevel(logging.ERROR)
    readers = {'now': unflip_headings}
    if before_dir:
        sys.path.insert(0, before_dir)
        old = importlib.import_module('copad_dataset_before.reader')
        old_vt = importlib.import_module('copad_dataset_before.scene').ViewTracks

        def _old(view):
            return old.unflip_headings(old_vt(**{f: getattr(view, f)
                                                 for f in view.__dataclass_fields__}))
        readers['before'] = _old

    def wrap(a):
        return (a + np.pi) % (2 * np.pi) - np.pi
    out = {name: dict(fixed=0, missed=0, false_repairs=0) for name in readers}
    flips = rows = 0
    for sid in layout.list_scenes(root, split):
        gt_path = layout.ground_truth_csv(root, split, sid)
        inf_path = layout.view_csv(root, 'infrastructure', split, sid)
        if not (gt_path.is_file() and inf_path.is_file()):
            continue
        inf, _ = read_view(inf_path, fix_headings=False)
        gt, _ = read_view(gt_path, fix_headings=False)
        truth = {(r, int(round(t * 10))): h for r, t, h in
                 zip(gt.road_side_id.tolist(), gt.timestamp.tolist(), gt.heading.tolist()) if r}
        keys = [(r, int(round(t * 10))) for r, t in zip(inf.track_id.tolist(),
                                                          inf.timestamp.tolist())]
        idx = np.array([i for i, k in enumerate(keys) if k in truth], dtype=np.int64)
        if not len(idx):
            continue
        h_true = np.array([truth[keys[i]] for i in idx])
        raw = inf.heading[idx]
        flipped = np.abs(wrap(raw - h_true)) > np.pi / 2
        flips += int(flipped.sum())
        rows += len(idx)
        for name, fn in readers.items():
            h = fn(inf)[0].heading[idx]
            changed = np.abs(wrap(h - raw)) > 1e-9
            right = np.abs(wrap(h - h_true)) <= np.pi / 2
            out[name]['fixed'] += int((flipped & right).sum())
            out[name]['missed'] += int((flipped & ~right).sum())
            out[name]['false_repairs'] += int((~flipped & changed).sum())
    return dict(root=str(root), split=split, roadside_rows_with_truth=rows, flips=flips,
                **out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='python -m copad_dataset.bench', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('root')
    p.add_argument('--split', default='val')
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--full', action='store_true', help='read every file of each scene')
    p.add_argument('--before', default=None, metavar='DIR',
                   help='folder holding copad_dataset_before/ (an older copy of the package)')
    p.add_argument('--max-scenes', type=int, default=None)
    p.add_argument('--json', default=None, help='also write the result here')
    p.add_argument('--flips', action='store_true',
                   help='instead: score the heading un-flip against copad-ground-truth/')
    a = p.parse_args(argv)
    if a.flips:
        res = flip_accuracy(a.root, a.split, a.before)
    else:
        res = bench_read(a.root, a.split, repeats=a.repeats, full=a.full, before_dir=a.before,
                         max_scenes=a.max_scenes)
    print(json.dumps(res, indent=2))
    if a.json:
        with open(a.json, 'w', encoding='utf-8') as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
