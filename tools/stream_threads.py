#!/usr/bin/env python3
"""Streaming predictor per frame vs torch threads and OpenMP wait policy (one child process per
setting, since OMP_WAIT_POLICY is read when torch loads).

    python tools/stream_threads.py [--agents 16 64 128] [--frames 30] [--checkpoint CKPT]

The node's path (LivePredictor.add_frame -> predict) on the synthetic stream of
``test_streaming.py`` (constant-turn-rate agents, 2 % gaps) with a 20-lane grid map (~200 lane
vectors); 60 warm-up frames, then p50 / p90 over ``--frames`` frames. Prints a markdown table.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r'''
import json, sys, time
import numpy as np, torch
sys.path.insert(0, {test!r})
import test_streaming as ts
from copad_dataset.scene import HDMap, LaneSegmentData
from copad_predictor.inference import Forecaster
from copad_predictor.live import LivePredictor
threads, agents, frames, ckpt = {threads}, {agents}, {frames}, {ckpt!r}
torch.set_num_threads(threads)
lanes = {{}}
for i in range(10):
    x = np.linspace(-60, 60, 13); y = -30 + 6.5 * i
    lanes[f'h{{i}}'] = LaneSegmentData(lane_id=f'h{{i}}', centerline=np.stack((x, np.full_like(x, y)), 1),
                                     is_intersection=False, turn_direction='NONE', has_traffic_control=True)
    lanes[f'v{{i}}'] = LaneSegmentData(lane_id=f'v{{i}}', centerline=np.stack((np.full_like(x, y), x), 1),
                                     is_intersection=True, turn_direction='LEFT', has_traffic_control=False)
hd = HDMap(map_id='bench', lanes=lanes)
stream = ts.Stream(1, agents=agents, steps=60 + frames, gap_rate=0.02, birth_late=False, deaths=False)
live = LivePredictor(Forecaster(ckpt, streaming=True, num_threads=threads))
t = []
for k in range(60 + frames):
    live.add_frame(stream.frame(k))
    t0 = time.perf_counter()
    live.predict(hd, stream.lights[k])
    if k >= 60:
        t.append(time.perf_counter() - t0)
print(json.dumps({{'p50_ms': float(np.median(t) * 1e3), 'p90_ms': float(np.percentile(t, 90) * 1e3)}}))
'''


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--agents', type=int, nargs='+', default=[16, 64, 128])
    ap.add_argument('--frames', type=int, default=30)
    ap.add_argument('--checkpoint', default='', help="'' = the shipped checkpoint")
    args = ap.parse_args(argv)
    print(f'load average at start: {os.getloadavg()}', file=sys.stderr)
    rows = []
    for threads, policy in ((1, 'PASSIVE'), (1, 'ACTIVE'), (2, 'PASSIVE'), (2, 'ACTIVE')):
        cells = []
        for n in args.agents:
            code = CHILD.format(test=str(ROOT / 'src/copad_predictor/test'), threads=threads,
                                agents=n, frames=args.frames, ckpt=args.checkpoint)
            env = dict(os.environ, OMP_WAIT_POLICY=policy)
            out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                                 text=True, check=True).stdout.strip().splitlines()[-1]
            r = json.loads(out)
            cells.append(f"{r['p50_ms']:.1f} / {r['p90_ms']:.1f}")
        rows.append(f'| {threads}, {policy} | ' + ' | '.join(cells) + ' |')
    print('| torch threads, OpenMP wait policy | ' + ' | '.join(f'{n} agents p50 / p90 ms'
                                                            for n in args.agents) + ' |')
    print('|---|' + '---|' * len(args.agents))
    print('\n'.join(rows))
    print(f'load average at end: {os.getloadavg()}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
