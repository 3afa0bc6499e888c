#!/usr/bin/env python3
"""The targets of issue 24, measured: SIGKILL of `copad-bag record` at random moments of a replay,
and byte-mutated bags / scene folders read by the readers of outside files.

    tools/fuzz_readers.py [--n 500] [--seed 24] [--kills 20] [--only bags|scenes|kill ...]
                          [--timeout 30] [--json FILE] [--work DIR]

- kill: the sample bag is replayed in a loop on an isolated ROS domain; a reference recorder
  records it all; K recorders are started one after the other and SIGKILLed after a random
  2.5-8 s; each one's temporary folder is repaired (`copad-bag repair`), and the fraction of the
  messages the reference received more than 1 s before the kill (and 1 s after the victim
  subscribed) that the repaired bag holds is reported (target: >= 0.99 for every kill).
- bags: N mutated copies of the sample bag (half of them of an uncompressed copy, so payload
  bytes are hit too) read completely by copad_bag.reader.Bag (every message decoded), and an
  unreadable one repaired and the result read (target: 0 tracebacks, 0 hangs, errors name the
  file, peak RSS within the caps).
- scenes: N copies of the fixture scene folder with one file damaged (bytes, text damage such
  as a 100 MB line or another encoding, hostile map JSON), read by copad_dataset.reader.read_scene.

Cases run in one worker process (`python -m copad_bag.fuzzing worker`) so the import cost is paid
once; a case without an answer after --timeout seconds is a hang (the worker is killed and a
fresh one started). ``worker_peak_rss_mb`` is the worker process's own peak RSS (its
``getrusage(RUSAGE_SELF).ru_maxrss``, which it reports with every answer: the highest of those,
over the fresh workers too; a worker killed after a hang is counted up to its last answer), not
that of this process's other children (the recorders and players of the kill trials, which
``RUSAGE_CHILDREN`` counted too); the RSS target is on the worker's peak over its own start (after imports,
``worker_rss_base_mb``). Prints a JSON summary; exit 0 when every target is met, 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import select
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / 'bags' / 'sample' / 'sample.mcap'
SCENES = ROOT / 'src' / 'copad_dataset' / 'test' / 'fixtures' / 'V2X-Seq-TFD'
#: Peak RSS the worker may reach over its own start (after imports): a decompressed chunk
#: (64 MiB cap) + its message copies + the summary cap (64 MiB) for bags; a scene file's
#: bytes, twice (the fast path's copy and numpy's view), for the up to ~100 MB damaged files.
RSS_CAP_MB = 768


class Worker:
    def __init__(self, timeout):
        self.timeout = timeout
        self.peak = 0.0              # highest ru_maxrss any worker reported [MB]
        self.growth = 0.0            # highest (reported peak - that worker's start RSS) [MB]
        self.start()

    def start(self):
        env = dict(os.environ, ROS_LOG_DIR=os.environ.get('ROS_LOG_DIR', str(ROOT / 'build' /
                                                                           'ros_log')))
        self.p = subprocess.Popen([sys.executable, '-m', 'copad_bag.fuzzing', 'worker'],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                  env=env, bufsize=1)
        self.base = json.loads(self.p.stdout.readline())['rss_mb']
        self.peak = max(self.peak, self.base)

    def run(self, case) -> dict | None:
        self.p.stdin.write(json.dumps(case) + '\n')
        self.p.stdin.flush()
        ready, _, _ = select.select([self.p.stdout], [], [], self.timeout)
        line = self.p.stdout.readline() if ready else ''
        if not line:                       # hang (or the worker died): a fresh one
            self.p.kill()
            self.p.wait()
            self.start()
            return None
        r = json.loads(line)
        self.peak = max(self.peak, r['rss_mb'])
        self.growth = max(self.growth, r['rss_mb'] - self.base)
        return r

    def close(self):
        self.p.stdin.close()
        self.p.wait(timeout=30)


def _tally(kind_results, timeout):
    out = dict(cases=len(kind_results), ok=0, data_errors=0, tracebacks=0, hangs=0,
               errors_not_naming_file=0, max_seconds=0.0, examples={})
    for desc, r in kind_results:
        if r is None:
            out['hangs'] += 1
            out['examples'].setdefault('hang', desc)
            continue
        out['max_seconds'] = max(out['max_seconds'], r['s'])
        if r['kind'] == 'ok':
            out['ok'] += 1
        elif r['kind'] == 'error':
            out['data_errors'] += 1
            if not r.get('names_file') or r.get('repair_names_file') is False:
                out['errors_not_naming_file'] += 1
                out['examples'].setdefault('not_naming_file', f'{desc}: {r["msg"]}')
        else:
            out['tracebacks'] += 1
            out['examples'].setdefault('traceback', f'{desc}: {r["msg"][-800:]}')
    return out


def fuzz_bags(n, rng, work, worker):
    from copad_bag.fuzzing import mutate_bytes
    from copad_bag.repair import repair
    unc = repair(SAMPLE, work / 'uncompressed').out
    results, repaired = [], 0
    for i in range(n):
        src = SAMPLE if i % 2 == 0 else unc
        bag = work / f'bag{i}'
        shutil.copytree(src, bag)
        f = next(bag.glob('*.mcap'))
        data, desc = mutate_bytes(f.read_bytes(), rng)
        f.write_bytes(data)
        r = worker.run(dict(id=i, what='bag', path=str(bag), names=[str(bag), str(f)],
                            work=str(work)))
        if r and str(r.get('repair', '')).startswith('recovered'):
            repaired += 1
        results.append((f'{src.name}: {desc}', r))
        shutil.rmtree(bag, ignore_errors=True)
    out = _tally(results, worker.timeout)
    out['repaired_after_error'] = repaired
    out['worst_errors'] = sorted({r['msg'][:160] for _d, r in results
                                  if r and r['kind'] == 'error'})[:5]
    return out


def fuzz_scenes(n, rng, work, worker):
    from copad_bag.fuzzing import map_damage, mutate_bytes, text_damage
    results = []
    for i in range(n):
        root = work / f'scene{i}' / 'V2X-Seq-TFD'
        shutil.copytree(SCENES, root)
        files = sorted(p for p in root.rglob('*') if p.is_file()
                       and (p.stem == '10001' or p.suffix == '.json'))
        f = rng.choice(files)
        how = rng.random()
        if f.suffix == '.json' and how < 0.4:
            data, desc = map_damage(rng)
        elif how < 0.7:
            data, desc = text_damage(f.read_bytes(), rng)
        else:
            data, desc = mutate_bytes(f.read_bytes(), rng)
        f.write_bytes(data)
        r = worker.run(dict(id=i, what='scene', path=str(root), scene='10001', names=[str(f)]))
        results.append((f'{f.relative_to(root)}: {desc}', r))
        shutil.rmtree(root.parent, ignore_errors=True)
    return _tally(results, worker.timeout)


def kill_replay(k, rng, work):
    from copad_testing.isolation import DomainLease, ProcessGroup, isolated_env

    from copad_bag import topics as T
    from copad_bag.fuzzing import kill_trials
    # From 2.5 s: the counted window runs from 1 s after the victim subscribed to 1 s before the
    # kill, so a kill before ~2 s leaves nothing to count (a trial without evidence fails the run).
    delays = [rng.uniform(2.5, 8.0) for _ in range(k)]
    with DomainLease() as lease:
        env = isolated_env(lease.domain_id, work / 'ros_log')
        with ProcessGroup(work / 'proc_logs', env=env) as group:
            res = kill_trials(group, SAMPLE, (T.VEHICLE_TRACKS, T.ROADSIDE_TRACKS), delays,
                              work / 'kill', log=lambda t: print(t, file=sys.stderr))
            group.stop_all()
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split('\n\n', 2)[2])
    p.add_argument('--n', type=int, default=500, help='mutated bags and scene folders (each)')
    p.add_argument('--kills', type=int, default=20, help='recorders SIGKILLed (default 20)')
    p.add_argument('--seed', type=int, default=24)
    p.add_argument('--only', nargs='+', choices=('bags', 'scenes', 'kill'),
                   default=['kill', 'bags', 'scenes'])
    p.add_argument('--timeout', type=float, default=30.0, help='a case slower is a hang')
    p.add_argument('--json', metavar='FILE', help='also write the summary here')
    p.add_argument('--work', metavar='DIR', help='scratch folder (default: a temporary one)')
    a = p.parse_args(argv)
    rng = random.Random(a.seed)
    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix='fuzz_readers-'))
    work.mkdir(parents=True, exist_ok=True)
    summary = dict(seed=a.seed, n=a.n, load_avg_start=os.getloadavg()[0])
    t0 = time.monotonic()
    ok = True
    try:
        if 'kill' in a.only:
            summary['kill'] = kill_replay(a.kills, rng, work)
            ok &= bool(summary['kill']['all_at_least_99'])
        worker = None
        if 'bags' in a.only or 'scenes' in a.only:
            worker = Worker(a.timeout)
        for what, fn in (('bags', fuzz_bags), ('scenes', fuzz_scenes)):
            if what in a.only:
                res = fn(a.n, rng, work, worker)
                res['worker_rss_base_mb'] = round(worker.base, 1)
                summary[what] = res
                ok &= res['tracebacks'] == 0 and res['hangs'] == 0 and \
                    res['errors_not_naming_file'] == 0
        if worker is not None:
            worker.close()
            summary['worker_peak_rss_mb'] = round(worker.peak, 1)
            summary['rss_cap_mb'] = RSS_CAP_MB
            ok &= worker.growth <= RSS_CAP_MB
    finally:
        if not a.work:
            shutil.rmtree(work, ignore_errors=True)
    summary.update(wall_s=round(time.monotonic() - t0, 1), load_avg_end=os.getloadavg()[0],
                   targets_met=bool(ok))
    text = json.dumps(summary, indent=2)
    print(text)
    if a.json:
        Path(a.json).write_text(text + '\n')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.path.insert(0, str(ROOT / 'bags'))
    sys.exit(main())
