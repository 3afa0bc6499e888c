"""``copad-fuse`` end to end: scenes/s at 1..N workers and where one scene's time goes.

    python -m copad_fusion.fuse_bench ROOT [--split val] [--workers 1 2] [--repeats 3]
                                      [--before DIR] [--profile] [--json OUT]

1. **End to end** (:func:`copad_fusion.cli.run`, read + fuse + write + copies, process pool
   included): the worker counts run in turn (ABAB..., the order rotating per repeat), each into a
   fresh folder. Reported per worker count: median wall scenes/s, scenes/s per worker, and CPU
   seconds per scene (this process and its workers: ``os.times``), with the load average at start
   and end. On a shared machine the wall figures move with the load; CPU per scene much less.
2. **Stages of one scene** (in this process, every scene twice: wall and CPU time
   (``process_time``), interleaved per scene with the older
   pipeline when ``--before DIR`` holds ``copad_dataset_before/``): read (the views
   ``copad-fuse`` fuses + map), fuse (:func:`offline.fuse_scene`), write (the cooperative view),
   copy (the other files). ``before``: the same scene the old way (``read_scene`` of every file
   with the old reader, ``fuse_scene``, ``write_scene`` of every file with the old writer).
3. ``--profile``: cProfile of the stage loop, the top functions by cumulative time.
"""
from __future__ import annotations

import argparse
import importlib
import io
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def bench_end_to_end(root, split: str, workers=(1, 2), repeats: int = 3) -> dict:
    from .cli import run
    logging.getLogger('copad_dataset').setLevel(logging.ERROR)
    res = {w: [] for w in workers}
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix='fuse-bench-') as tmp:
        for rep in range(repeats):
            order = list(workers)[rep % len(workers):] + list(workers)[:rep % len(workers)]
            for w in order:
                out = Path(tmp) / f'w{w}-r{rep}'
                c0 = _cpu()
                r = run(root, out, split=split, workers=w, progress=False)
                cpu = _cpu() - c0
                res[w].append(dict(scenes_per_s=r['scenes_per_s'], cpu_s=cpu,
                                   scenes=r['scenes'], workers=r['workers']))
                shutil.rmtree(out, ignore_errors=True)
    load_end = os.getloadavg()
    out = dict(root=str(root), split=split, repeats=repeats, cpus=os.cpu_count(),
               load_avg_start=[round(x, 2) for x in load_start],
               load_avg_end=[round(x, 2) for x in load_end], by_workers={})
    for w, runs in res.items():
        sps = np.array([r['scenes_per_s'] for r in runs])
        cpu = np.array([r['cpu_s'] / r['scenes'] for r in runs])
        used = runs[0]['workers']
        out['by_workers'][str(w)] = dict(
            workers_used=used, scenes=runs[0]['scenes'],
            scenes_per_s_median=round(float(np.median(sps)), 2),
            scenes_per_s_all=[round(float(x), 2) for x in sps],
            scenes_per_s_per_worker=round(float(np.median(sps)) / used, 2),
            cpu_ms_per_scene_median=round(float(np.median(cpu)) * 1e3, 2),
            scenes_per_cpu_s=round(1.0 / float(np.median(cpu)), 2))
    return out


def _stage_fns(root, split, out):
    from copad_dataset import layout
    from copad_dataset.reader import read_scene
    from copad_dataset.writer import atomic_copy, write_view

    from .offline import fuse_scene

    clock = time.perf_counter

    def stages(sid, t, cpu=None):
        nonlocal clock
        clock = time.process_time if cpu else time.perf_counter
        t0 = clock()
        scene = read_scene(root, split, sid, views=('vehicle', 'infrastructure'),
                           with_lights=False, with_ground_truth=False)
        t1 = clock()
        fused = fuse_scene(scene)
        t2 = clock()
        write_view(layout.view_csv(out, 'cooperative', split, sid), fused, cooperative=True,
                   city=scene.city, intersect_id=scene.intersect_id)
        t3 = clock()
        for name in ('vehicle', 'infrastructure'):
            atomic_copy(layout.view_csv(root, name, split, sid),
                        layout.view_csv(out, name, split, sid))
        for src, dst in ((layout.traffic_light_csv(root, split, sid),
                          layout.traffic_light_csv(out, split, sid)),
                         (layout.ground_truth_csv(root, split, sid),
                          layout.ground_truth_csv(out, split, sid))):
            if src.is_file():
                atomic_copy(src, dst)
        t4 = clock()
        for k, v in (('read', t1 - t0), ('fuse', t2 - t1), ('write', t3 - t2),
                     ('copy', t4 - t3), ('total', t4 - t0)):
            t[k].append(v)
    return stages


def bench_stages(root, split: str, repeats: int = 1, before_dir: str | None = None,
                 profile: bool = False) -> dict:
    from copad_dataset.layout import list_scenes

    from .offline import fuse_scene
    logging.getLogger('copad_dataset').setLevel(logging.ERROR)
    logging.getLogger('copad_dataset_before').setLevel(logging.ERROR)
    scenes = list_scenes(root, split)
    tmp = tempfile.mkdtemp(prefix='fuse-stages-')
    try:
        stages = _stage_fns(root, split, Path(tmp) / 'new')
        t = {k: [] for k in ('read', 'fuse', 'write', 'copy', 'total')}
        tc = {k: [] for k in t}                         # the same in CPU time (process_time)
        before = []
        old = None
        if before_dir:
            sys.path.insert(0, before_dir)
            old = (importlib.import_module('copad_dataset_before.reader'),
                   importlib.import_module('copad_dataset_before.writer'))

        def old_way(sid):
            t0 = time.perf_counter()
            sc = old[0].read_scene(root, split, sid)
            sc.cooperative = fuse_scene(sc)
            old[1].write_scene(Path(tmp) / 'old', sc)
            before.append(time.perf_counter() - t0)

        stages(scenes[0], {k: [] for k in t})          # warm-up (imports, map cache)
        if old:
            old_way(scenes[0])
            before.clear()
        prof = None
        if profile:
            import cProfile
            prof = cProfile.Profile()
        load_start = os.getloadavg()
        k = 0
        for _ in range(repeats):
            for sid in scenes:
                if old and k % 2:
                    old_way(sid)
                if prof:
                    prof.enable()
                stages(sid, t)
                stages(sid, tc, cpu=True)
                if prof:
                    prof.disable()
                if old and not k % 2:
                    old_way(sid)
                k += 1
        load_end = os.getloadavg()
        ms = {k: np.array(v) * 1e3 for k, v in t.items()}
        out = dict(scenes=len(scenes), repeats=repeats,
                   load_avg_start=[round(x, 2) for x in load_start],
                   load_avg_end=[round(x, 2) for x in load_end],
                   ms_per_scene_median={k: round(float(np.median(v)), 2) for k, v in ms.items()},
                   ms_per_scene_mean={k: round(float(v.mean()), 2) for k, v in ms.items()},
                   cpu_ms_per_scene_median={k: round(float(np.median(v)) * 1e3, 2)
                                            for k, v in tc.items()})
        if before:
            b = np.array(before) * 1e3
            out['before_ms_per_scene_median'] = round(float(np.median(b)), 2)
            out['before_over_new_median'] = round(float(np.median(b / ms['total'])), 2)
        if prof:
            import pstats
            buf = io.StringIO()
            pstats.Stats(prof, stream=buf).sort_stats('cumulative').print_stats(30)
            out['profile'] = buf.getvalue()
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='python -m copad_fusion.fuse_bench', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('root')
    p.add_argument('--split', default='val')
    p.add_argument('--workers', type=int, nargs='+', default=[1, 2])
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--before', default=None, metavar='DIR')
    p.add_argument('--profile', action='store_true')
    p.add_argument('--skip-end-to-end', action='store_true')
    p.add_argument('--json', default=None)
    a = p.parse_args(argv)
    res = {}
    if not a.skip_end_to_end:
        res['end_to_end'] = bench_end_to_end(a.root, a.split, a.workers, a.repeats)
    res['stages'] = bench_stages(a.root, a.split, 1, a.before, a.profile)
    prof = res['stages'].pop('profile', None)
    print(json.dumps(res, indent=2))
    if prof:
        print(prof)
    if a.json:
        with open(a.json, 'w', encoding='utf-8') as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
