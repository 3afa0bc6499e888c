#!/usr/bin/env python3
"""Transport of the predictions: publish -> subscriber callback of a PredictionArray between two
processes on one host, with the predictor's Fast DDS profile (``copad_predictor/dds_profile.py``)
and with the middleware default, interleaved.

    tools/bench_transport.py [--agents 16 64 128] [--frames 40] [--rounds 2] [--out DIR]

Per round and profile: a subscriber process (raw subscription, the node's PREDICTIONS_QOS) and a
publisher process (the profile is applied to the publisher only, as the node applies it to
itself) on an isolated ROS domain; the publisher sends ``frames`` messages of every agent count
at 10 Hz, each stamped with CLOCK_MONOTONIC at publish time; the subscriber takes the stamp
from the raw bytes at its callback. Latency = callback time - publish time (the stamp is taken
just before the message is serialized from numpy, as the node serializes it). Rounds alternate
the order of the two profiles. Writes OUT/bench_transport.json and OUT/bench_transport.md.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PROFILES = ('default', 'large')

SUBSCRIBER = r'''
import json, struct, sys, time
import rclpy
from copad_msgs.msg import PredictionArray
from copad_predictor.node import PREDICTIONS_QOS
rclpy.init()
node = rclpy.create_node('transport_sub')
got, done = [], []
def on_message(data):
    now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
    if len(data) < 256:                                     # the publisher's 0-agent 'end'
        done.append(True)
        return
    sec, nsec = struct.unpack_from('<iI', data, 4)          # CDR header, then header.stamp
    got.append([now - (sec * 10**9 + nsec), len(data)])
node.create_subscription(PredictionArray, 'bench/predictions', on_message, PREDICTIONS_QOS,
                         raw=True)
print('ready', flush=True)
deadline = time.monotonic() + float(sys.argv[1])
while time.monotonic() < deadline and not done:
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps(got), flush=True)
'''

PUBLISHER = r'''
import sys, time
import numpy as np
import rclpy
from copad_msgs.msg import PredictionArray
from copad_msgs_py.arrays import PredictionArrays
from copad_msgs_py.cdr import encode_prediction_array
from copad_predictor.dds_profile import apply_profile
from copad_predictor.node import PREDICTIONS_QOS
profile = sys.argv[1]
if profile == 'large':
    why = apply_profile()
else:
    why = 'middleware default'
agents, frames = [int(a) for a in sys.argv[2].split(',')], int(sys.argv[3])
rclpy.init()
node = rclpy.create_node('transport_pub')
pub = node.create_publisher(PredictionArray, 'bench/predictions', PREDICTIONS_QOS)
deadline = time.monotonic() + 30
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(0.5)
def arrays(n):
    rng = np.random.default_rng(n)
    return PredictionArrays(
        stamp_ns=0, frame_id='map', time_step_ns=100_000_000, model='bench',
        track_id=np.arange(n, dtype=np.uint64), type=np.ones(n, np.uint8),
        sub_type=np.ones(n, np.uint8), probability=np.full((n, 6), 1 / 6, np.float32),
        positions=rng.normal(size=(n, 6, 50, 2)) * 10 + 4e5, scales=np.ones((n, 6, 50, 2)))
def message(p, stamp_ns):
    p.stamp_ns = stamp_ns
    return encode_prediction_array(p)
for n in agents:
    p = arrays(n)
    for _ in range(frames):
        # timed from the stamp: serialization (as the node does it, ~0.3 ms) + transport
        pub.publish(message(p, time.clock_gettime_ns(time.CLOCK_MONOTONIC)))
        time.sleep(0.1)
time.sleep(0.5)
for _ in range(5):                                          # 'end' (reliable; repeated anyway)
    pub.publish(message(arrays(0), 0))
    time.sleep(0.1)
print(why, flush=True)
'''


def one_round(profile: str, agents: list[int], frames: int, work: Path) -> dict:
    """One subscriber + one publisher process; per agent count the latencies [ms]."""
    from copad_predictor.dds_profile import USER_SETTINGS
    from copad_testing.isolation import DomainLease, ProcessGroup, isolated_env, wait_until
    with DomainLease() as lease:
        env = isolated_env(lease.domain_id, work / 'ros_log')
        for name in USER_SETTINGS:          # a user's own Fast DDS setting would mask both arms
            env.pop(name, None)
        seconds = 10 + len(agents) * frames * 0.15
        with ProcessGroup(work / 'logs', env=env) as group:
            sub = group.python('sub', ['-c', SUBSCRIBER, str(seconds)])
            if not wait_until(lambda: 'ready' in sub.output(), 60):
                raise RuntimeError(f'subscriber did not start: {sub.output()[-2000:]}')
            pub = group.python('pub', ['-c', PUBLISHER, profile, ','.join(map(str, agents)),
                                       str(frames)])
            if pub.popen.wait(seconds + 60) != 0:
                raise RuntimeError(f'publisher failed: {pub.output()[-2000:]}')
            why = pub.output().strip().splitlines()[-1]
            sub.popen.wait(30)
            lines = [ln for ln in sub.output().splitlines() if ln.startswith('[')]
            if not lines:
                raise RuntimeError(f'subscriber printed no result: {sub.output()[-2000:]}')
            got = json.loads(lines[-1])
    sizes = sorted({s for _, s in got})
    out = {'profile': profile, 'dds_profile': why, 'by_agents': {}}
    # messages of one agent count share one size; counts are sent in order
    for n, size in zip(agents, sizes if len(sizes) == len(agents) else [None] * len(agents)):
        lat = [d / 1e6 for d, s in got if s == size]
        out['by_agents'][str(n)] = {'bytes': size, 'received': len(lat), 'sent': frames,
                                    'latency_ms': lat}
    return out


def summarize(rounds: list[dict], agents: list[int]) -> dict:
    res = {}
    for n in agents:
        row = {}
        for p in PROFILES:
            lat = np.concatenate([r['by_agents'][str(n)]['latency_ms'] for r in rounds
                                  if r['profile'] == p] or [np.zeros(0)])
            got = [r['by_agents'][str(n)] for r in rounds if r['profile'] == p]
            row[p] = {'p50_ms': float(np.median(lat)) if len(lat) else float('nan'),
                      'p90_ms': float(np.percentile(lat, 90)) if len(lat) else float('nan'),
                      'p99_ms': float(np.percentile(lat, 99)) if len(lat) else float('nan'),
                      'received': int(sum(g['received'] for g in got)),
                      'sent': int(sum(g['sent'] for g in got)),
                      'bytes': next((g['bytes'] for g in got if g['bytes']), None)}
        row['ratio_p50_default_to_large'] = row['default']['p50_ms'] / row['large']['p50_ms']
        res[str(n)] = row
    return res


def run(agents=(16, 64, 128), frames: int = 40, rounds: int = 2, work: Path | None = None
        ) -> dict:
    work = Path(work or tempfile.mkdtemp(prefix='copad_transport_'))
    agents = sorted(agents)     # one_round tells the counts apart by message size, ascending
    load0 = os.getloadavg()
    done = []
    for r in range(rounds):
        for p in (PROFILES if r % 2 == 0 else PROFILES[::-1]):
            done.append(one_round(p, agents, frames, work / f'round{r}_{p}'))
    return {'agents': agents, 'frames_per_round': frames, 'rounds': rounds,
            'load_average_start': load0, 'load_average_end': os.getloadavg(),
            'dds_profile': {d['profile']: d['dds_profile'] for d in done},
            'results': summarize(done, agents), 'raw': done}


def rows(res: dict) -> list[tuple[str, str, str]]:
    out = []
    for n, r in res['results'].items():
        d, g = r['default'], r['large']
        out.append((f'{n} agents ({(d["bytes"] or 0) / 1024:.0f} KiB): publish -> callback '
                    'p50 / p90 / p99, middleware default',
                    f'{d["p50_ms"]:.2f} / {d["p90_ms"]:.2f} / {d["p99_ms"]:.2f} ms',
                    f'{d["received"]} of {d["sent"]} received'))
        out.append((f'{n} agents: the same with the predictor\'s profile',
                    f'{g["p50_ms"]:.2f} / {g["p90_ms"]:.2f} / {g["p99_ms"]:.2f} ms',
                    f'{g["received"]} of {g["sent"]} received; default / profile p50 = '
                    f'{r["ratio_p50_default_to_large"]:.2f}x'))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='tools/bench_transport.py',
                                 description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split('\n\n', 2)[2])
    ap.add_argument('--agents', type=int, nargs='+', default=[16, 64, 128])
    ap.add_argument('--frames', type=int, default=40, help='messages per agent count and round')
    ap.add_argument('--rounds', type=int, default=2, help='rounds (each runs both profiles)')
    ap.add_argument('--out', type=Path, default=ROOT / 'build' / 'bench')
    a = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_nodes
    res = run(a.agents, a.frames, a.rounds, a.out / 'transport_run')
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / 'bench_transport.json').write_text(json.dumps(res, indent=1))
    la = ', '.join(f'{x:.2f}' for x in res['load_average_start'])
    lb = ', '.join(f'{x:.2f}' for x in res['load_average_end'])
    md = bench_nodes.markdown(f'Transport of the predictions (load average {la} -> {lb}; '
                              f'{a.rounds} rounds x {a.frames} messages per agent count, '
                              'profiles interleaved)', rows(res))
    (a.out / 'bench_transport.md').write_text(md + '\n')
    print(md)
    return 0


if __name__ == '__main__':
    sys.exit(main())
