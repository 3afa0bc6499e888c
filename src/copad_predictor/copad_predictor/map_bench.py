"""Synthetic city maps as serialized LaneMap bytes, and what building them costs (ROS-free).

``python -m copad_predictor.map_bench`` builds maps of 1k, 10k, 20k (the default caps) and 50k
lane segments the way the node does (:class:`copad_predictor.map_ingest.MapIngest`, a separate
process) and prints, per map: message size, build time, the builder's peak RSS and what the
finished map holds in the node. The node-level figure (the longest gap between predictions while
a map at the default caps is ingested, and the node's own frame counters) is ``--node``; README
"Bounded resources" has both tables.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from copad_msgs_py.cdr import encode_lane_map


def city_lanes(n_lanes: int, points_per_lane: int = 10, lane_length_m: float = 30.0,
               origin=(419000.0, 4730000.0), seed: int = 0) -> list:
    """``n_lanes`` lane segments on a city grid (blocks of 4 lanes per street, each segment
    ``lane_length_m`` long with ``points_per_lane`` slightly bent points), ids like a real map's
    (``'lane_12345'``), each linked to the next one of its street."""
    from copad_dataset.scene import LaneSegmentData
    rng = np.random.default_rng(seed)
    streets = max(1, int(np.ceil(np.sqrt(n_lanes / 4.0))))
    out = []
    s = np.linspace(0.0, lane_length_m, points_per_lane)
    for i in range(n_lanes):
        street, k = divmod(i, 4)
        row, col = divmod(street, streets)
        along = 1.0 if k < 2 else -1.0
        x0 = origin[0] + col * (lane_length_m + 5.0)
        y0 = origin[1] + row * 40.0 + k * 3.5
        x = x0 + (s if along > 0 else lane_length_m - s)
        y = y0 + 0.3 * np.sin(s / max(lane_length_m, 1.0) * np.pi) + rng.normal(0, 0.01, len(s))
        out.append(LaneSegmentData(
            lane_id=f'lane_{i}', centerline=np.stack((x, y), 1),
            turn_direction=('NONE', 'LEFT', 'RIGHT')[i % 3], has_traffic_control=bool(i % 2),
            l_neighbor_id=f'lane_{i - 1}' if k % 2 else None, predecessors=[f'lane_{i - 4}'],
            successors=[f'lane_{i + 4}']))
    return out


def _rss_mb() -> float:
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return 0.0


def _proc_kb(pid: int, key: str) -> int:
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith(key + ':'):
                return int(line.split()[1])
    return 0


def node_ingest_run(isolation, client, map_bytes: bytes, n_lanes: int, *, agents: int = 16,
                    checkpoint: str = '', warm_s: float = 4.0, after_s: float = 3.0,
                    timeout_s: float = 300.0, params: dict | None = None) -> dict:
    """A copad-predictor-node (``checkpoint``: '' = shipped model) fed ``agents`` fused tracks at
    10 Hz; after ``warm_s`` the map is published (latched, as serialized bytes) and the feed goes
    on until ``after_s`` after the node reports the map. Returns the longest gap between two
    predictions (before / while / after the map), counts and the node's memory."""
    import threading

    from copad_msgs.msg import LaneMap
    from copad_msgs_py.diagnostics import PREDICTION_STATUS, values_of
    from copad_testing import predictor_topics, start_predictor, wait_predictor_ready
    from copad_testing.frames import straight_line_frames
    from copad_testing.ros import LATCHED_QOS
    t = predictor_topics(client)
    map_pub = client.publisher('/v2x/map', LaneMap, LATCHED_QOS)
    given = {'checkpoint': checkpoint} if checkpoint else {}       # '' = the shipped model
    node = start_predictor(isolation, {**given, 'diagnostics_period_s': 0.2, **(params or {})},
                           name=f'predictor_map{n_lanes}')
    wait_predictor_ready(client, t, timeout=60)
    frames = straight_line_frames(int(10 * (warm_s + after_s + timeout_s)) + 50,
                                  range(1, agents + 1), start=(419010.0, 4730001.0),
                                  velocity=(8.0, 0.0), spacing=3.5)
    stop = threading.Event()
    sent = []

    def feed():
        t0 = time.monotonic()
        for k, msg in enumerate(frames):
            delay = t0 + 0.1 * k - time.monotonic()
            if delay > 0 and stop.wait(delay):
                return
            t['pub'].publish(msg)
            sent.append(time.monotonic_ns())

    def diag(pred):
        for c in reversed(t['diag'].items):
            v = values_of(c.msg).get(PREDICTION_STATUS)
            if v is not None:
                return pred(v), v
        return False, None

    # This process feeds the node and receives its output: a full collection of its heap
    # (every received message is kept) stalled both for 0.3-0.6 s, which showed up as bursts of
    # frames (skips in the node) and gaps between predictions that the node did not make.
    import gc
    gc.collect()
    gc.freeze()
    gc_was_enabled = gc.isenabled()
    gc.disable()
    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    time.sleep(warm_s)
    rss_before_kb = _proc_kb(node.pid, 'VmRSS')
    hwm_before_kb = _proc_kb(node.pid, 'VmHWM')
    _, at_publication = diag(lambda v: True)
    published = time.monotonic_ns()
    map_pub.publish(map_bytes)
    swapped = None
    values = None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ok, values = diag(lambda v: int(v.get('map_lanes', 0)) == n_lanes or
                          int(v.get('bad_map', 0)) > 0)
        if ok:
            swapped = time.monotonic_ns()
            break
        time.sleep(0.05)
    time.sleep(after_s)
    stopped = time.monotonic_ns()
    stop.set()
    feeder.join(timeout=5)
    if gc_was_enabled:
        gc.enable()
    gc.unfreeze()
    _, values = diag(lambda v: True)
    # The node's own counters from the last status before the publication to the last one
    # after it: a frame it received and did not predict is counted as skipped (or dropped).
    counted = {k: (int(values.get(k, 0)) - int(at_publication.get(k, 0))
                   if values and at_publication else -1)
               for k in ('frames', 'predicted', 'skipped', 'dropped_messages')}
    hwm_kb = _proc_kb(node.pid, 'VmHWM')
    rss_kb = _proc_kb(node.pid, 'VmRSS')
    arrivals = [c.received_ns for c in t['preds'].items]
    # the node's own counters: did frames stop coming in (executor / DDS) or stop being
    # predicted (worker)? Longest time after the publication without an increase of each.
    counters = []
    for c in t['diag'].items:
        v = values_of(c.msg).get(PREDICTION_STATUS)
        if v is not None and c.received_ns >= published:
            counters.append((c.received_ns, int(v['frames']), int(v['predicted'])))

    def stall(col):
        longest, since, last = 0, None, None
        for ts, *vals in counters:
            if last is None or vals[col] > last:
                since, last = ts, vals[col]
            longest = max(longest, ts - since)
        return longest / 1e9
    isolation.processes.stop(node)

    def longest(lo, hi):
        xs = [a for a in arrivals if lo <= a <= hi]
        return max(np.diff(xs)) / 1e9 if len(xs) >= 2 else float('nan'), len(xs)

    end = arrivals[-1] if arrivals else published
    during, n_during = longest(published, swapped or end)
    before, _ = longest(published - int(warm_s * 1e9) + int(1e9), published)
    after, _ = longest(swapped or end, end)
    # a gap that straddles the publication counts as "while"
    edge = [b - a for a, b in zip(arrivals, arrivals[1:]) if a <= published <= b]
    # from the publication to after_s after the swap (the old path stalled after the swap,
    # building the lane vectors in the inference thread)
    window = [published] + [a for a in arrivals if a > published] + [stopped]
    whole = max(np.diff(window)) / 1e9 if len(window) >= 2 else float('nan')
    return dict(lanes=n_lanes, message_mib=len(map_bytes) / 2**20, agents=agents,
                swapped=swapped is not None and int(values.get('map_lanes', 0)) == n_lanes,
                ingest_s=((swapped or end) - published) / 1e9,
                gap_before_s=before, gap_while_s=max([during] + [e / 1e9 for e in edge]),
                gap_after_s=after, predictions_while=n_during, gap_publish_to_end_s=whole,
                input_stall_s=stall(0), worker_stall_s=stall(1),
                node_frames=counted['frames'], node_predicted=counted['predicted'],
                node_skipped=counted['skipped'], node_dropped=counted['dropped_messages'],
                node_before={k: int(at_publication.get(k, 0)) if at_publication else -1
                             for k in ('frames', 'predicted', 'skipped')},
                frames_sent=len(sent), predictions=len(arrivals),
                rss_before_mb=rss_before_kb / 1024, rss_after_mb=rss_kb / 1024,
                peak_before_mb=hwm_before_kb / 1024, peak_mb=hwm_kb / 1024,
                build_s=float(values.get('map_build_s', 'nan')) if values else float('nan'),
                builder_peak_mb=float(values.get('map_build_peak_mb', 'nan')) if values
                else float('nan'), bad_map=int(values.get('bad_map', 0)) if values else -1,
                last_problem=values.get('last_problem', '') if values else '')


def main(argv=None) -> int:
    from copad_predictor.bounded_input import InputCaps
    from copad_predictor.map_ingest import MapIngest
    ap = argparse.ArgumentParser(prog='python -m copad_predictor.map_bench', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--lanes', type=int, nargs='+', default=[1000, 10000, 20000, 50000])
    ap.add_argument('--points-per-lane', type=int, default=10)
    ap.add_argument('--lane-length', type=float, default=30.0, help='[m] per segment')
    ap.add_argument('--vector-length', type=float, default=4.0)
    ap.add_argument('--node', action='store_true',
                    help='feed a copad-predictor-node (shipped model) at 10 Hz and publish each '
                         'map: the longest gap between predictions while it is ingested')
    ap.add_argument('--agents', type=int, default=16)
    ap.add_argument('--warm', type=float, default=6.0, help='[s] of frames before the map')
    ap.add_argument('--after', type=float, default=15.0, help='[s] of frames after the swap')
    ap.add_argument('--node-pythonpath', default='',
                    help='PYTHONPATH of the node only (e.g. an older copad_predictor checkout, '
                         'to measure the same maps against it)')
    ap.add_argument('--gil', action='store_true',
                    help='in one process: frame steps of the model while a map is built in a '
                         'thread (as before) and in the builder process')
    args = ap.parse_args(argv)
    if args.node:
        return _main_node(args)
    if args.gil:
        import os
        for n in args.lanes:
            print(f'load average {os.getloadavg()[0]:.1f}; {n} lanes', flush=True)
            for case, r in gil_run(n, args.points_per_lane, args.lane_length,
                                   args.agents).items():
                print(f'  {case:8s} frames {r["frames"]:4d}  step p50 {r["p50_ms"]:6.1f} ms  '
                      f'longest {r["max_ms"]:7.1f} ms  steps over 100 ms {r["over_100ms"]:3d}  '
                      f'map built after {r["build_s"]:.1f} s', flush=True)
        return 0
    print('| lanes | points | message | vectors | build (process) | builder peak RSS | '
          'held by the node |')
    print('|---|---|---|---|---|---|---|')
    for n in args.lanes:
        data = encode_lane_map(f'city{n}', city_lanes(n, args.points_per_lane, args.lane_length))
        # the bench measures cost, not the caps: a 50k map is built with caps that allow it
        caps = InputCaps(max_map_lanes=max(n, 1), max_map_points=max(n * args.points_per_lane, 2),
                         max_map_vectors=10 ** 9)
        ingest = MapIngest(caps, args.vector_length)
        t0 = time.perf_counter()
        ingest.submit('cdr', data)
        if not ingest.wait_idle(600):
            print(f'{n}: not built in 600 s', file=sys.stderr)
            return 1
        wall = time.perf_counter() - t0
        m = ingest.take()
        ingest.close()
        if m is None:
            print(f'{n}: refused', file=sys.stderr)
            return 1
        print(f'| {n:,} | {m.point_count:,} | {len(data) / 2**20:.1f} MiB | {len(m.start):,} | '
              f'{wall:.2f} s ({m.build_s:.2f} s in the builder) | {m.build_peak_mb:.0f} MB | '
              f'{m.nbytes / 2**20:.1f} MiB |', flush=True)
    return 0


def gil_run(n_lanes: int = 20000, points_per_lane: int = 10, lane_length_m: float = 30.0,
            agents: int = 16, seconds: float = 6.0) -> dict:
    """In one process: the shipped model predicts ``agents`` at 10 Hz in a thread (as the node's
    worker) while the same map is built (a) nowhere, (b) in a Python thread (decode, check and
    lane vectors in-process: the node before this change) and (c) by :class:`MapIngest` (a
    process). Returns per case the frames predicted and the p50 / longest frame step [s]."""
    import threading

    from copad_predictor.bounded_input import InputCaps, check_hdmap, decode_lane_map
    from copad_predictor.history import AgentHistory
    from copad_predictor.inference import Forecaster
    from copad_predictor.lane_vectors import lane_vectors_world
    from copad_predictor.map_ingest import MapIngest
    data = encode_lane_map('city', city_lanes(n_lanes, points_per_lane, lane_length_m))
    caps = InputCaps(max_map_lanes=max(n_lanes, 1), max_map_points=n_lanes * points_per_lane,
                     max_map_vectors=10 ** 9)
    forecaster = Forecaster('', num_threads=1, max_agents=64)
    hist = AgentHistory(max_agents=64, drop_after_s=5.0)
    ids = np.arange(1, agents + 1, dtype=np.uint64)
    t0 = 1_626_155_000 * 10**9

    def in_thread():
        from copad_dataset.scene import HDMap
        map_id, lanes = decode_lane_map(data, caps)
        hd = HDMap(map_id=map_id, lanes={lane.lane_id: lane for lane in lanes})
        check_hdmap(hd, caps, 'map message')
        lane_vectors_world(hd.lanes.values(), 4.0)

    out = {}
    k = 0
    for case in ('idle', 'thread', 'process'):
        done = threading.Event()
        if case == 'thread':
            worker = threading.Thread(target=lambda: (in_thread(), done.set()), daemon=True)
            worker.start()
        elif case == 'process':
            ingest = MapIngest(caps, 4.0, on_ready=lambda m: done.set(),
                               on_refused=lambda w, r: done.set())
            ingest.submit('cdr', data)
        steps = []
        start = time.monotonic()
        build_s = float('nan')
        while time.monotonic() - start < seconds or (case != 'idle' and not done.is_set()
                                                     and time.monotonic() - start < 120):
            tick = start + 0.1 * len(steps)
            delay = tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pos = np.stack([419010.0 + 0.8 * k + np.zeros(agents),
                            4730001.0 + 3.5 * np.arange(agents)], 1)
            vel = np.tile([8.0, 0.0], (agents, 1))
            hist.add_frame(t0 + k * 100_000_000, ids, np.c_[pos, np.zeros(agents)],
                           np.zeros(agents), np.c_[vel, np.zeros(agents)],
                           np.ones(agents, np.uint8), np.ones(agents, np.uint8))
            k += 1
            s0 = time.perf_counter()
            forecaster.predict(hist.snapshot(), None, {})
            steps.append(time.perf_counter() - s0)
            if case != 'idle' and done.is_set() and build_s != build_s:
                build_s = time.monotonic() - start
        if case == 'process':
            ingest.close()
        gaps = np.asarray(steps[5:])
        out[case] = dict(frames=len(steps), p50_ms=float(np.median(gaps) * 1e3),
                         max_ms=float(gaps.max() * 1e3), build_s=build_s,
                         over_100ms=int((gaps > 0.1).sum()))
    return out


def _main_node(args) -> int:
    import os
    import tempfile
    from pathlib import Path

    from copad_testing.isolation import DomainLease, ProcessGroup, isolated_env
    from copad_testing.plugin import RosIsolation
    from copad_testing.ros import RosTestNode

    from copad_predictor.bounded_input import InputCaps
    print(f'load average {os.getloadavg()[0]:.1f}', flush=True)
    print('| lanes | message | agents | ingest (publish -> swapped) | longest gap before / while '
          '/ after | node: frames / predicted / skipped before the map; from its publication on '
          '| predictor RSS before -> after (peak) | builder peak RSS |')
    print('|---|---|---|---|---|---|---|---|')
    rc = 0
    for n in args.lanes:
        data = encode_lane_map(f'city{n}', city_lanes(n, args.points_per_lane, args.lane_length))
        with tempfile.TemporaryDirectory(prefix='copad_map_bench_') as tmp, DomainLease() as lease:
            env = isolated_env(lease.domain_id, Path(tmp) / 'ros_log')
            if args.node_pythonpath:
                env['PYTHONPATH'] = os.pathsep.join(
                    [args.node_pythonpath] + [p for p in [env.get('PYTHONPATH')] if p])
            for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR'):
                os.environ[key] = env[key]
            group = ProcessGroup(Path(tmp) / 'proc', env=env)
            client = RosTestNode(lease.domain_id)
            try:
                iso = RosIsolation(lease.domain_id, env, Path(tmp) / 'ros_log', group)
                caps = InputCaps()
                over = {} if (n <= caps.max_map_lanes and n * args.points_per_lane <=
                              caps.max_map_points) else {
                    'caps.max_map_lanes': n, 'caps.max_map_points': n * args.points_per_lane,
                    'caps.max_map_vectors': 50_000_000}
                r = node_ingest_run(iso, client, data, n, agents=args.agents, params=over,
                                    warm_s=args.warm, after_s=args.after)
            finally:
                client.close()
                group.stop_all()
        state = '' if r['swapped'] else f' (not swapped: {r["last_problem"][:80]})'
        rc |= 0 if r['swapped'] else 1
        print(f'| {n:,} | {r["message_mib"]:.1f} MiB | {r["agents"]} | {r["ingest_s"]:.1f} s'
              f'{state} | {r["gap_before_s"] * 1e3:.0f} / {r["gap_while_s"] * 1e3:.0f} / '
              f'{r["gap_after_s"] * 1e3:.0f} ms ({r["gap_publish_to_end_s"] * 1e3:.0f} ms from '
              f'publication to {args.after:g} s after the swap; no frame in / none predicted '
              f'for {r["input_stall_s"]:.1f} / {r["worker_stall_s"]:.1f} s) | '
              f'{r["node_before"]["frames"]} / {r["node_before"]["predicted"]} / '
              f'{r["node_before"]["skipped"]}; {r["node_frames"]} / {r["node_predicted"]} / '
              f'{r["node_skipped"]} | '
              f'{r["rss_before_mb"]:.0f} -> '
              f'{r["rss_after_mb"]:.0f} MB ({r["peak_mb"]:.0f}) | {r["builder_peak_mb"]:.0f} MB |',
              flush=True)
    print(f'load average {os.getloadavg()[0]:.1f}', flush=True)
    return rc


if __name__ == '__main__':
    sys.exit(main())
