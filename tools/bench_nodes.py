#!/usr/bin/env python3
"""End-to-end benchmark of the running nodes: copad-fusion-node + copad-predictor-node.

    tools/bench_nodes.py [--out build/bench] [--quick] [--agents 16 64 128] [--rates 1 3]
                         [--duration 20] [--markers-repeats 3] [--soak-min 10]

What it does (everything in an isolated ROS domain, every child ended by its process id):

1. Data (built once, cached under ``<out>/data``): ``copad-sim --dense`` val scenes, converted
   with ``copad-bag convert``; from that bag, one benchmark bag per agent count N. Their vehicle
   and roadside frames are made from the scene's ground-truth frame, so that the *fused* frame
   (what the predictor sees) carries about N agents:
   - the ground-truth agents are ranked per scene by how many frames they appear in (then id);
     a frame keeps its N best-ranked agents, so the selection is stable over time;
   - with fewer than N agents in a frame, copies of the present agents (in rank order) are
     added, copy k displaced by k x (6 m, 6 m) (beyond the 4 m association gate of the
     original, inside the 50 m map margin) with its own ids;
   - vehicle frame = those agents + N(0, 0.1 m) position noise, ids ``1 + rank + k*10000``;
     roadside frame = the same agents + N(0, 0.25 m) / N(0, 0.3 m/s) noise, other ids; both at
     the ground-truth stamp and bag time (no V2X delay), covariance unknown (zeros);
   - ``/v2x/map`` and ``/v2x/traffic_lights`` are copied from the converted bag; ``/clock`` and
     the ground truth are left out (the nodes run on wall time).
2. Both nodes are started once (``checkpoint``: '' = the shipped one if present, else the
   predictor runs constant velocity and says so); an in-process probe (rclpy, raw
   subscriptions, only header stamps are parsed) takes the middleware receive time
   (``MessageInfo.received_timestamp``) of every ``/v2x/vehicle/tracks``, ``/v2x/fused/tracks``
   and ``/v2x/predictions`` message and reads ``/diagnostics``.
3. Per bag, ``copad-bag play`` at 1x of the first ``--duration`` s of the bag: latency =
   prediction receive time - vehicle frame receive time for the same header stamp. Two views:
   - **over all frames**: every vehicle frame the probe received counts; a frame with no
     prediction (skipped by the predictor, lost, or not out 1 s after the replay) is a *miss*
     and counts as +inf, so skipping cannot make the percentiles look better; reported as the
     miss count and p50/p99 (nearest rank; "miss" where the rank falls on a miss);
   - over predicted frames only (p50/p99 of the frames that got a prediction).
   Also the fused stage alone (vehicle frame -> fused frame), the predictor stage (fused frame
   -> prediction, same stamp), CPU share of each node process
   (psutil ``cpu_times`` user+system delta / wall time of the replay), the predictor's
   ``skipped`` counter and the fusion node's ``rate_limited`` drops (its 50 Hz flood guard),
   and the predictor's RSS before / after, in MB.
4. Replay rates (``--rates``, default 1 and 3) on the 64-agent bag: skipped frames, misses,
   latency; the highest rate at which no frame was lost.
5. Markers (``--markers-repeats`` R, 0 = none): the 64-agent bag at 1x with
   ``publish_markers`` true / false, interleaved A/B over R repeats in alternating order (ABBA..);
   medians of each arm and the ratio of the medians. Without repeats no markers figure is given.
6. Soak (``--soak-min``): ``copad-bag play --loop`` of the 64-agent bag; RSS of both nodes every
   10 s in MB: first / last / max and the least-squares slope in MB/min (short soaks are only
   indicative; the "no growth" check is a 10-minute soak).

Targets printed next to the numbers (issue 10), judged on the all-frames view: at 1x p99 <= 50 ms
at 64 agents and <= 100 ms at 128, zero skipped frames at 1x; at 3x at 64 agents p99 <= 100 ms;
RSS slope < 1 MB/min per node. The machine's load average is recorded before and after.
See docs/benchmarking.md for how noisy this is on a shared 2-core machine.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import struct
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: Bumped when the way the benchmark bags are made changes (invalidates the cache).
DATA_VERSION = 1
AGENTS = (16, 64, 128)
RATES = (1.0, 3.0)
RATE_BAG_AGENTS = 64
#: Issue 10's targets, judged on the all-frames p99 (misses count as +inf).
TARGET_P99_MS = {(64, 1.0): 50.0, (128, 1.0): 100.0, (64, 3.0): 100.0}
TARGET_SLOPE_MB_MIN = 1.0
DURATION_S = 20.0                   # bag seconds per replay by default
MARKERS_REPEATS = 3
LINGER_S = 1.0                      # wait this long after a replay for the last predictions
COPY_OFFSET_M = (6.0, 6.0)
SOAK_SAMPLE_S = 10.0


def log(text: str) -> None:
    print(f'[bench_nodes] {text}', flush=True)


# ============================================================================ data
def _run_tool(group, name: str, argv: list[str], timeout: float) -> None:
    """A command-line tool as a child of ``group``; waits, ends it by id on timeout."""
    proc = group.start(name, argv)
    try:
        rc = proc.popen.wait(timeout=timeout)
    except Exception:  # noqa: BLE001 - TimeoutExpired or interrupted
        group.stop(proc)
        raise RuntimeError(f'{name} did not finish in {timeout:.0f} s; log: {proc.log_path}')
    if rc != 0:
        raise RuntimeError(f'{name} failed (exit {rc}): {proc.output()[-1500:]}')


def _rank_ids(frames) -> dict:
    """id -> rank (0 = most frames, ties by id) over ``frames`` (TrackArrays of one scene)."""
    counts: dict[int, int] = {}
    for a in frames:
        for i in a.id.tolist():
            counts[i] = counts.get(i, 0) + 1
    order = sorted(counts, key=lambda i: (-counts[i], i))
    return {i: r for r, i in enumerate(order)}


def _views(gt, ranks: dict, n: int, rng):
    """One ground-truth frame -> (vehicle TrackArrays, roadside TrackArrays) of ``n`` agents."""
    from copad_msgs_py import codes
    from copad_msgs_py.arrays import TrackArrays
    if len(gt) == 0:
        e = TrackArrays.empty(0, gt.stamp_ns, gt.frame_id)
        return e, TrackArrays.empty(0, gt.stamp_ns, gt.frame_id)
    r = np.array([ranks[i] for i in gt.id.tolist()])
    order = np.argsort(r, kind='stable')
    copies = -(-n // len(order))                        # ceil
    idx = np.tile(order, copies)[:n]
    k = np.repeat(np.arange(copies), len(order))[:n]
    rank = r[idx]
    out = []
    for source, base, pos_std, vel_std in ((codes.SOURCE_VEHICLE, 1, 0.1, 0.1),
                                           (codes.SOURCE_ROADSIDE, 5_000_001, 0.25, 0.3)):
        a = TrackArrays.empty(n, gt.stamp_ns, gt.frame_id)
        a.id[:] = (base + rank + 10_000 * k).astype(np.uint64)
        a.source[:] = source
        a.type[:], a.sub_type[:] = gt.type[idx], gt.sub_type[idx]
        a.position[:] = gt.position[idx]
        a.position[:, 0] += k * COPY_OFFSET_M[0] + rng.normal(0, pos_std, n)
        a.position[:, 1] += k * COPY_OFFSET_M[1] + rng.normal(0, pos_std, n)
        a.heading[:] = gt.heading[idx]
        a.velocity[:] = gt.velocity[idx]
        a.velocity[:, :2] += rng.normal(0, vel_std, (n, 2))
        a.size[:] = gt.size[idx]
        out.append(a)
    return out[0], out[1]


def build_agent_bag(src_bag: Path, out: Path, n: int, seed: int = 0) -> dict:
    """The benchmark bag of ``n`` agents per frame from a converted bag (see module doc)."""
    from copad_bag import topics as T
    from copad_bag.bagio import atomic_bag_writer
    from copad_bag.reader import Bag
    from copad_msgs_py import convert
    from copad_msgs_py.typestore import typestore
    store = typestore()
    f = convert.rosbags_factory(store)
    rng = np.random.default_rng(seed + n)
    items = []                                          # (bag_ns, priority, topic, bytes)
    with Bag(src_bag) as bag:
        scenes = bag.scenes()
        custom = bag.custom_data
        gt_by_scene: dict[int, list] = {}
        for raw in bag.raw([T.MAP, T.TRAFFIC_LIGHTS, T.GROUND_TRUTH_TRACKS]):
            if raw.topic == T.GROUND_TRUTH_TRACKS:
                a = convert.track_array_to_arrays(bag.decode(raw), strict=False)
                s = next((j for j, sc in enumerate(scenes)
                          if sc['bag_start_ns'] <= raw.bag_ns <= sc['bag_end_ns']), -1)
                gt_by_scene.setdefault(s, []).append((raw.bag_ns, a))
            else:
                items.append((raw.bag_ns, 0 if raw.topic == T.MAP else 1, raw.topic, raw.data))
    sizes = []
    for frames in gt_by_scene.values():
        ranks = _rank_ids([a for _, a in frames])
        for bag_ns, gt in frames:
            veh, road = _views(gt, ranks, n, rng)
            sizes.append(len(veh))
            for prio, topic, a in ((2, T.VEHICLE_TRACKS, veh), (3, T.ROADSIDE_TRACKS, road)):
                msg = convert.arrays_to_track_array(a, f, strict=False)
                items.append((bag_ns, prio, topic, store.serialize_cdr(msg, T.TRACK_ARRAY)))
    items.sort(key=lambda it: (it[0], it[1]))
    with atomic_bag_writer(out, force=True) as w:
        conns = {t: w.add_connection(t, T.TOPIC_TYPES[t], typestore=store,
                                     offered_qos_profiles=[T.TOPIC_QOS[t]])
                 for t in (T.MAP, T.TRAFFIC_LIGHTS, T.VEHICLE_TRACKS, T.ROADSIDE_TRACKS)}
        for bag_ns, _, topic, data in items:
            w.write(conns[topic], bag_ns, data)
        for key in ('copad_bag.scenes', 'copad_bag.source'):
            if key in custom:
                w.set_custom_data(key, custom[key])
        w.set_custom_data('copad_bench.agents_per_frame', str(n))
    return {'frames': len(sizes), 'agents_min': int(min(sizes)), 'agents_max': int(max(sizes)),
            'seconds': (items[-1][0] - items[0][0]) / 1e9 if items else 0.0}


def prepare_data(data_dir: Path, agents=AGENTS, scenes: int = 4, seed: int = 0,
                 group=None) -> dict[int, Path]:
    """{N: bag} built once: dense synthesized val scenes -> converted bag -> agent bags."""
    from copad_testing.isolation import ProcessGroup
    data_dir = Path(data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    tag = f'v{DATA_VERSION}_seed{seed}_scenes{scenes}'
    dataset = data_dir / f'dataset_{tag}'
    converted = data_dir / f'converted_{tag}'
    own = group is None
    group = group or ProcessGroup(data_dir / 'logs')
    try:
        if not (dataset / 'maps').is_dir() or not (dataset / '.complete').exists():
            log(f'generating {scenes} dense scenes -> {dataset}')
            import shutil
            shutil.rmtree(dataset, ignore_errors=True)
            _run_tool(group, 'copad-sim', ['copad-sim', '-o', str(dataset), '--scenes-train', '0',
                                           '--scenes-val', str(scenes), '--seed', str(seed),
                                           '--dense', '--quiet'], timeout=900)
            (dataset / '.complete').write_text('ok\n')
        if not (converted / 'metadata.yaml').is_file():
            log(f'converting -> {converted}')
            _run_tool(group, 'copad-bag-convert',
                      ['copad-bag', 'convert', str(dataset), '-o', str(converted), '--split',
                       'val', '--no-progress', '--force'], timeout=900)
    finally:
        if own:
            group.stop_all()
    bags = {}
    for n in agents:
        out = data_dir / f'agents{n}_{tag}'
        meta = out.with_name(out.name + '.json')
        if not (out / 'metadata.yaml').is_file() or not meta.is_file():
            log(f'building the {n}-agent bag -> {out}')
            meta.write_text(json.dumps(build_agent_bag(converted, out, n, seed), indent=1))
        bags[n] = out
    return bags


# ============================================================================ probe
def _cdr_stamp_and_count(data: bytes, prediction: bool):
    """Header stamp (ns) and the element count of the message's array (tracks / agents) from the
    CDR bytes of a TrackArray / PredictionArray, without deserializing it."""
    b = memoryview(data)[4:]                            # after the encapsulation header
    sec, nsec = struct.unpack_from('<iI', b, 0)
    pos = 8
    (ln,) = struct.unpack_from('<I', b, pos)            # header.frame_id
    pos += 4 + ln
    if prediction:
        pos += (-pos) % 4 + 8                           # time_step (Duration)
        (ln,) = struct.unpack_from('<I', b, pos)        # model
        model = bytes(b[pos + 4:pos + 4 + ln - 1]).decode(errors='replace')
        pos += 4 + ln
    else:
        model = ''
    pos += (-pos) % 4
    (count,) = struct.unpack_from('<I', b, pos)
    return sec * 1_000_000_000 + nsec, count, model


class Probe:
    """Receive times of vehicle / fused / prediction frames by stamp, and the latest
    diagnostics of both nodes, on an isolated domain (rclpy in a background thread)."""

    def __init__(self, domain_id: int):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from copad_msgs.msg import PredictionArray, TrackArray, TrafficLightArray
        from copad_testing.ros import RosTestNode
        self.ros = RosTestNode(domain_id, name='copad_bench_probe')
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.lock = threading.Lock()
        self.clock_fallbacks = 0
        self.reset()
        self.diag: dict[str, tuple[int, dict]] = {}     # status name -> (receive ns, values)
        n = self.ros.node
        n.create_subscription(TrackArray, '/v2x/vehicle/tracks',
                              lambda m, i: self._on_tracks(m, i, 'vehicle'), qos, raw=True)
        n.create_subscription(TrackArray, '/v2x/fused/tracks',
                              lambda m, i: self._on_tracks(m, i, 'fused'), qos, raw=True)
        n.create_subscription(PredictionArray, '/v2x/predictions', self._on_prediction, qos,
                              raw=True)
        # Not used, but with them every topic of the player has 2 subscribers, so that
        # ``copad-bag play --wait-for-subscribers 2`` starts only once the probe hears it too.
        for topic, msg_type in (('/v2x/infrastructure/tracks', TrackArray),
                                ('/v2x/traffic_lights', TrafficLightArray)):
            n.create_subscription(msg_type, topic, lambda m, i: None, qos, raw=True)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def reset(self) -> None:
        with self.lock:
            self.vehicle: dict[int, int] = {}           # stamp -> receive ns (latest)
            self.fused: dict[int, int] = {}
            self.vehicle_count = 0
            self.fused_latency: list[float] = []
            self.predictor_latency: list[float] = []    # fused frame -> prediction, ms
            self.pred_agents: list[int] = []
            # per predicted frame: (stamp ns, vehicle -> prediction ms, fused -> prediction ms
            # or None), in arrival order: which frames make the tail (JSON ``per_frame``)
            self.per_frame: list[tuple] = []
            self.matched_agents: list[int] = []         # of predictions matched to a frame
            self.predictions = 0
            self.unmatched = 0
            self.models: set[str] = set()

    @property
    def latency(self) -> list[float]:
        """Vehicle frame -> prediction [ms] of every matched prediction (hold ``lock``)."""
        return [lat for _, lat, _ in self.per_frame]

    def _recv_ns(self, info) -> int:
        t = int(info.get('received_timestamp', 0) or 0) if isinstance(info, dict) else 0
        if t <= 0:
            self.clock_fallbacks += 1
            t = time.time_ns()
        return t

    def _on_tracks(self, data, info, which: str) -> None:
        t = self._recv_ns(info)
        stamp, _, _ = _cdr_stamp_and_count(data, False)
        with self.lock:
            if which == 'vehicle':
                self.vehicle[stamp] = t
                self.vehicle_count += 1
            else:
                self.fused[stamp] = t
                v = self.vehicle.get(stamp)
                if v is not None:
                    self.fused_latency.append((t - v) / 1e6)

    def _on_prediction(self, data, info) -> None:
        t = self._recv_ns(info)
        stamp, count, model = _cdr_stamp_and_count(data, True)
        with self.lock:
            self.predictions += 1
            self.models.add(model)
            self.pred_agents.append(count)
            v, f = self.vehicle.get(stamp), self.fused.get(stamp)
            if f is not None:
                self.predictor_latency.append((t - f) / 1e6)
            if v is None:
                self.unmatched += 1
            else:
                self.matched_agents.append(count)
                self.per_frame.append((stamp, (t - v) / 1e6,
                                       None if f is None else (t - f) / 1e6))

    def _on_diag(self, msg) -> None:
        from copad_msgs_py.diagnostics import values_of
        now = time.monotonic_ns()
        with self.lock:
            for name, values in values_of(msg).items():
                self.diag[name] = (now, values)

    def diag_values(self, name: str, newer_than_ns: int = 0, timeout: float = 5.0) -> dict:
        """Latest values of a diagnostics status received after ``newer_than_ns``."""
        deadline = time.monotonic() + timeout
        while True:
            with self.lock:
                got = self.diag.get(name)
            if got is not None and got[0] > newer_than_ns:
                return got[1]
            if time.monotonic() > deadline:
                raise RuntimeError(f'no /diagnostics status {name!r} within {timeout:.0f} s')
            time.sleep(0.05)

    def close(self) -> None:
        self.ros.close()


PRED_STATUS = 'copad_predictor: prediction'
FUSION_STATUS = 'copad_fusion: fusion'


def _int(values: dict, key: str) -> int:
    try:
        return int(float(values.get(key, 0)))
    except (TypeError, ValueError):
        return 0


def _float(values: dict, key: str) -> float:
    try:
        return float(values.get(key, math.nan))
    except (TypeError, ValueError):
        return math.nan


#: The predictor's own timing of its last 100 predicted frames (/diagnostics, ms).
INNODE_KEYS = ('queue_p50_ms', 'work_p50_ms', 'work_p99_ms', 'model_p50_ms', 'model_p99_ms')


def _pcts(xs) -> dict:
    if not xs:
        return {'p50_ms': math.nan, 'p99_ms': math.nan, 'max_ms': math.nan, 'count': 0}
    a = np.asarray(xs, dtype=float)
    return {'p50_ms': float(np.percentile(a, 50)), 'p99_ms': float(np.percentile(a, 99)),
            'max_ms': float(a.max()), 'count': int(a.size)}


def nearest_rank(sorted_values: list[float], q: float) -> float:
    """The q-th percentile by nearest rank (a value of the list; inf stays inf)."""
    if not sorted_values:
        return math.nan
    k = max(1, math.ceil(q / 100.0 * len(sorted_values)))
    return sorted_values[k - 1]


def all_frames_pcts(latencies_ms, frames: int) -> dict:
    """Latency percentiles over all ``frames`` input frames: the ``len(latencies_ms)`` predicted
    ones with their latency, every other frame a miss (+inf). Nearest rank, so a percentile is
    either a measured latency or a miss; in the JSON a miss is the string "inf"."""
    lat = sorted(float(x) for x in latencies_ms)
    misses = max(0, int(frames) - len(lat))
    vals = lat + [math.inf] * misses
    out = {'frames': int(frames), 'predicted': len(lat), 'misses': misses,
           'miss_rate': misses / frames if frames else math.nan}
    for q in (50, 90, 99):
        v = nearest_rank(vals, q)
        out[f'p{q}_ms'] = 'inf' if v == math.inf else v
    return out


def _ms(v) -> float:
    """A percentile of :func:`all_frames_pcts` as a float (miss = inf)."""
    return math.inf if v == 'inf' else float(v)


# ============================================================================ bench
class NodeBench:
    """Both nodes + the probe on one leased domain; :meth:`replay` plays one bag through them."""

    def __init__(self, work: Path, checkpoint: str = '', extra_predictor_params: dict | None = None,
                 predictor_env: dict | None = None):
        import psutil

        from copad_testing.isolation import DomainLease, ProcessGroup, isolated_env
        self.work = Path(work)
        self.lease = DomainLease()
        self.env = isolated_env(self.lease.domain_id, self.work / 'ros_log')
        self.group = ProcessGroup(self.work / 'logs', env=self.env)
        self.probe = None
        try:
            params = {'checkpoint': checkpoint} if checkpoint else {}   # '' = node default
            params.update(extra_predictor_params or {})
            pargs = ['--ros-args']
            for k, v in params.items():
                pargs += ['-p', f'{k}:={v}']
            self.fusion = self.group.start('fusion', ['copad-fusion-node', '--ros-args'])
            self.predictor = self.group.start('predictor', ['copad-predictor-node', *pargs],
                                              env={**self.env, **(predictor_env or {})})
            self.ps = {'fusion': psutil.Process(self.fusion.pid),
                       'predictor': psutil.Process(self.predictor.pid)}
            self.probe = Probe(self.lease.domain_id)
            t0 = time.monotonic()
            for name in (FUSION_STATUS, PRED_STATUS):
                try:
                    self.probe.diag_values(name, timeout=90)
                except RuntimeError:
                    raise RuntimeError(self._dead_or(f'{name} never reported on /diagnostics'))
            self.model = self.probe.diag_values(PRED_STATUS).get('model', '?')
            log(f'nodes up in {time.monotonic() - t0:.1f} s on ROS domain {self.lease.domain_id}'
                f' (predictor model: {self.model})')
        except BaseException:
            self.close()
            raise

    def _dead_or(self, text: str) -> str:
        for p in (self.fusion, self.predictor):
            if not p.alive():
                return f'{p.name} exited ({p.popen.returncode}): {p.output()[-1500:]}'
        return text

    def _cpu(self) -> dict:
        out = {}
        for name, p in self.ps.items():
            t = p.cpu_times()
            out[name] = t.user + t.system
        return out

    def rss_mb(self) -> dict:
        return {name: p.memory_info().rss / 2**20 for name, p in self.ps.items()}

    def _counters(self, since_ns: int) -> dict:
        pv = self.probe.diag_values(PRED_STATUS, since_ns)
        fv = self.probe.diag_values(FUSION_STATUS, since_ns)
        return {'skipped': _int(pv, 'skipped'), 'predicted': _int(pv, 'predicted'),
                'frames': _int(pv, 'frames'), 'rate_limited': _int(fv, 'rate_limited'),
                'fused_frames': _int(fv, 'fused_frames'), 'model_failures':
                _int(pv, 'model_failures'), 'dropped_messages': _int(fv, 'dropped_messages')
                + _int(pv, 'dropped_messages'), 'cache_rebuilds': _int(pv, 'cache_rebuilds'),
                'cache_resets': _int(pv, 'cache_resets'), 'frame_rebases': _int(pv, 'frame_rebases'),
                **{k: _float(pv, k) for k in INNODE_KEYS}}

    def _player(self, name: str, bag: Path, rate: float, *, loop=False, duration=None):
        argv = ['copad-bag', 'play', str(bag), '--rate', f'{rate:g}',
                '--wait-for-subscribers', '2', '--delay', '0.5', '--linger', '1']
        if duration:
            argv += ['--duration', f'{duration:g}']
        if loop:
            argv.append('--loop')
        return self.group.start(name, argv)

    def _alive_check(self) -> None:
        for p in (self.fusion, self.predictor):
            if not p.alive():
                raise RuntimeError(self._dead_or(''))

    def drain(self, timeout: float = 30.0) -> bool:
        """Wait until the predictor has no frame in flight (its diagnostics: predicted + skipped
        + failures >= frames), so that a late prediction of the previous replay (same stamps:
        the bags share their scenes) does not land in the next one. False on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            c = self._counters(time.monotonic_ns())
            if c['predicted'] + c['skipped'] + c['model_failures'] >= c['frames']:
                return True
        return False

    def replay(self, bag: Path, rate: float, duration: float | None, label: str) -> dict:
        """Play ``bag`` once at ``rate``; latency, CPU share, skipped frames of that replay."""
        import psutil
        self._alive_check()
        drained = self.drain()
        before = self._counters(0)
        rss0 = self.rss_mb()
        self.probe.reset()
        bag_s = duration or json.loads(Path(str(bag) + '.json').read_text())['seconds']
        player = self._player(f'play_{label}', bag, rate, duration=duration)
        pp = psutil.Process(player.pid)
        try:
            deadline = time.monotonic() + 60
            while self.probe.vehicle_count == 0:        # the window starts at the first frame
                if not player.alive() or time.monotonic() > deadline:
                    raise RuntimeError(f'no vehicle frame from the player ({label}): '
                                       f'{player.output()[-1500:]}')
                time.sleep(0.02)
            cpu0, w0 = self._cpu(), time.monotonic()
            pcpu0 = pcpu1 = sum(pp.cpu_times()[:2])
            deadline = time.monotonic() + bag_s / rate + 60
            while player.popen.poll() is None:          # polled: its CPU time until it ends
                try:
                    pcpu1 = sum(pp.cpu_times()[:2])
                except psutil.Error:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError(f'player did not finish ({label})')
                time.sleep(0.1)
            if player.popen.returncode != 0:
                raise RuntimeError(f'player failed ({player.popen.returncode}): '
                                   f'{player.output()[-1500:]}')
            cpu1, w1 = self._cpu(), time.monotonic()
            time.sleep(LINGER_S)                        # the last predictions
        finally:
            self.group.stop(player)
        pcpu = pcpu1 - pcpu0
        wall = w1 - w0
        after = self._counters(time.monotonic_ns())     # a report sent after the replay
        self._alive_check()
        d = {k: after[k] - before[k] for k in after if k not in INNODE_KEYS}
        with self.probe.lock:
            lat, fl = self.probe.latency, list(self.probe.fused_latency)
            pl = list(self.probe.predictor_latency)
            per_frame = list(self.probe.per_frame)
            agents = [a for a in self.probe.matched_agents if a > 0]
            res = {'rate': rate, 'bag_seconds': bag_s, 'vehicle_frames': self.probe.vehicle_count,
                   'predictions': self.probe.predictions, 'unmatched_predictions':
                   self.probe.unmatched, 'models': sorted(self.probe.models)}
        res['drained_before'] = drained
        res['latency'] = _pcts(lat)
        res['latency_all_frames'] = all_frames_pcts(lat, res['vehicle_frames'])
        res['fused_latency'] = _pcts(fl)
        res['predictor_latency'] = _pcts(pl)
        res['per_frame'] = [{'stamp_ns': st, 'latency_ms': a, 'predictor_ms': b}
                            for st, a, b in per_frame]
        rss1 = self.rss_mb()
        res['rss_mb'] = {k: {'before': rss0[k], 'after': rss1[k]} for k in rss0}
        res['agents_per_prediction_mean'] = float(np.mean(agents)) if agents else 0.0
        res['agents_per_prediction_max'] = int(max(agents)) if agents else 0
        res['wall_s'] = wall
        res['cpu_share'] = {k: (cpu1[k] - cpu0[k]) / wall for k in cpu0}
        res['cpu_share']['player'] = pcpu / wall
        res.update({k: d[k] for k in ('skipped', 'rate_limited', 'model_failures',
                                      'dropped_messages')})
        res['predictor_frames'] = d['frames']
        # the last 100 predicted frames of this replay (the node's rolling window)
        res['in_node'] = {k: after[k] for k in INNODE_KEYS}
        # the streaming cache: a rebuild is one full encoder pass (a p99 frame, typically at a
        # scene change of the bag), a reset forgets the stream (stamps went backwards), a rebase
        # moves the float32 stream frame to the agents and keeps the cache
        res['cache'] = {'rebuilds': d['cache_rebuilds'], 'resets': d['cache_resets'],
                        'rebases': d['frame_rebases'],
                        'last_rebuild_reason': str(self.probe.diag_values(PRED_STATUS).get(
                            'last_rebuild_reason', ''))}
        return res

    def soak(self, bag: Path, minutes: float, label: str = 'soak') -> dict:
        """Looped replay for ``minutes``; RSS of both nodes every 10 s."""
        self._alive_check()
        self.drain()
        before = self._counters(0)
        self.probe.reset()
        player = self._player(f'play_{label}', bag, 1.0, loop=True)
        samples = []
        try:
            deadline = time.monotonic() + 60
            while self.probe.vehicle_count == 0:
                if not player.alive() or time.monotonic() > deadline:
                    raise RuntimeError(f'no vehicle frame from the looped player: '
                                       f'{player.output()[-1500:]}')
                time.sleep(0.05)
            t0 = time.monotonic()
            end = t0 + minutes * 60.0
            nxt = t0
            while True:
                now = time.monotonic()
                if now >= nxt:
                    samples.append({'t_s': now - t0, **self.rss_mb()})
                    nxt += SOAK_SAMPLE_S
                if now >= end:
                    break
                if not player.alive():
                    raise RuntimeError(f'the looped player exited: {player.output()[-1500:]}')
                self._alive_check()
                time.sleep(min(0.5, max(0.0, min(nxt, end) - now)))
            if samples[-1]['t_s'] < minutes * 60.0 - 1.0:
                samples.append({'t_s': time.monotonic() - t0, **self.rss_mb()})
        finally:
            self.group.stop(player)
        after = self._counters(time.monotonic_ns())
        out = {'minutes': minutes, 'samples': samples, 'sample_period_s': SOAK_SAMPLE_S}
        t_min = np.array([s['t_s'] for s in samples]) / 60.0
        for name in ('fusion', 'predictor'):
            rss = np.array([s[name] for s in samples])
            slope = float(np.polyfit(t_min, rss, 1)[0]) if len(rss) >= 2 else math.nan
            # Also the second half alone: allocator caches warming up over new tensor shapes
            # rise in steps early; a leak keeps rising. The verdict stays on the whole run.
            late = t_min >= t_min[-1] / 2 if len(t_min) else t_min
            slope2 = float(np.polyfit(t_min[late], rss[late], 1)[0]) if late.sum() >= 2 \
                else math.nan
            out[name] = {'rss_first_mb': float(rss[0]), 'rss_last_mb': float(rss[-1]),
                         'rss_max_mb': float(rss.max()), 'slope_mb_per_min': slope,
                         'slope_second_half_mb_per_min': slope2,
                         'growth_ok': bool(slope < TARGET_SLOPE_MB_MIN)}
        with self.probe.lock:
            lat = self.probe.latency
            out['latency'] = _pcts(lat)
            out['latency_all_frames'] = all_frames_pcts(lat, self.probe.vehicle_count)
            out['vehicle_frames'] = self.probe.vehicle_count
            out['predictions'] = self.probe.predictions
        out['skipped'] = after['skipped'] - before['skipped']
        out['rate_limited'] = after['rate_limited'] - before['rate_limited']
        return out

    def set_predictor_param(self, name: str, value: bool) -> None:
        """Set a (writable) boolean parameter of the running predictor node."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        node = self.probe.ros.node
        client = node.create_client(SetParameters, '/copad_predictor/set_parameters')
        try:
            if not client.wait_for_service(timeout_sec=10.0):
                raise RuntimeError('no /copad_predictor/set_parameters service')
            req = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
                type=ParameterType.PARAMETER_BOOL, bool_value=bool(value)))])
            fut = client.call_async(req)
            deadline = time.monotonic() + 10.0
            while not fut.done():
                if time.monotonic() > deadline:
                    raise RuntimeError(f'setting {name} timed out')
                time.sleep(0.02)
            result = fut.result().results[0]
            if not result.successful:
                raise RuntimeError(f'setting {name} refused: {result.reason}')
        finally:
            node.destroy_client(client)

    def close(self) -> None:
        try:
            if self.probe is not None:
                self.probe.close()
        finally:
            try:
                codes = self.group.stop_all()
                self.exit_codes = codes
            finally:
                self.lease.close()


def run(out: Path | str = ROOT / 'build' / 'bench', *, quick: bool = False,
        soak_minutes: float | None = None, data_dir: Path | str | None = None,
        agents=AGENTS, rates=RATES, scenes: int = 4, checkpoint: str = '',
        seed: int = 0, predictor_params: dict | None = None,
        markers_baseline: bool = True, duration: float | None = None,
        markers_repeats: int | None = None, predictor_env: dict | None = None) -> dict:
    """The whole node benchmark; returns the result dict (see module doc).

    Defaults: ``duration`` 20 s of bag per replay (quick 10), ``markers_repeats`` 3 (quick 0),
    ``soak_minutes`` 1 (quick 0.5). ``markers_baseline=False`` is ``markers_repeats=0``."""
    out = Path(out)
    data_dir = Path(data_dir) if data_dir else out / 'data'
    if soak_minutes is None:
        soak_minutes = 0.5 if quick else 1.0
    if duration is None:
        duration = 10.0 if quick else DURATION_S
    if markers_repeats is None:
        markers_repeats = 0 if quick else MARKERS_REPEATS
    if not markers_baseline:
        markers_repeats = 0
    agents = sorted(set(agents))
    need = sorted(set(agents) | ({RATE_BAG_AGENTS} if (rates or markers_repeats or soak_minutes)
                                 else set()))
    t_start = time.monotonic()
    bags = prepare_data(data_dir, need, scenes, seed)
    res = {'quick': quick, 'bags': {str(n): {'path': str(p), **json.loads(
        Path(str(p) + '.json').read_text())} for n, p in bags.items()},
        'replay_bag_seconds': duration, 'linger_s': LINGER_S, 'targets': {
            'p99_ms_all_frames': {f'{n}_agents_{r:g}x': v for (n, r), v in TARGET_P99_MS.items()},
            'skipped_at_1x': 0, 'rss_slope_mb_per_min': TARGET_SLOPE_MB_MIN},
        'load_average_before': os.getloadavg(), 'cpu_count': os.cpu_count(),
        'markers_repeats': markers_repeats}
    bench = NodeBench(out / 'nodes_run', checkpoint, predictor_params, predictor_env)
    res['predictor_params'] = dict(predictor_params or {})
    res['predictor_env'] = dict(predictor_env or {})
    try:
        res['model'] = bench.model
        res['latency_1x'] = {}
        for n in agents:
            log(f'{n} agents at 1x ...')
            r = bench.replay(bags[n], 1.0, duration, f'{n}_1x')
            res['latency_1x'][str(n)] = r
            a = r['latency_all_frames']
            log(f'  all frames p50 {_f(_ms(a["p50_ms"]))} / p99 {_f(_ms(a["p99_ms"]))} ms '
                f'({a["misses"]} misses of {a["frames"]}); predicted frames p50 '
                f'{r["latency"]["p50_ms"]:.1f} / p99 {r["latency"]["p99_ms"]:.1f} ms, '
                f'{r["agents_per_prediction_mean"]:.0f} agents/prediction, skipped {r["skipped"]}')
        if markers_repeats > 0:
            res['markers'] = markers_ab(bench, bags[RATE_BAG_AGENTS], duration, markers_repeats)
        res['rates'] = {}
        for rate in rates:
            if rate == 1.0 and str(RATE_BAG_AGENTS) in res['latency_1x']:
                r = res['latency_1x'][str(RATE_BAG_AGENTS)]
            else:
                log(f'{RATE_BAG_AGENTS} agents at {rate:g}x ...')
                r = bench.replay(bags[RATE_BAG_AGENTS], rate, duration, f'{RATE_BAG_AGENTS}_'
                                 f'{rate:g}x')
            res['rates'][f'{rate:g}'] = r
            log(f'  {rate:g}x: skipped {r["skipped"]}, misses '
                f'{r["latency_all_frames"]["misses"]}, rate_limited {r["rate_limited"]}, '
                f'p99 (predicted frames) {r["latency"]["p99_ms"]:.1f} ms')
        ok = [float(k) for k, r in res['rates'].items()
              if r['skipped'] == 0 and r['rate_limited'] == 0
              and r['latency_all_frames']['misses'] == 0]
        res['max_rate_no_skips'] = max(ok) if ok else None     # None: frames lost at every rate
        if soak_minutes > 0:
            log(f'soak: {soak_minutes:g} min looped replay of the {RATE_BAG_AGENTS}-agent bag ...')
            res['soak'] = bench.soak(bags[RATE_BAG_AGENTS], soak_minutes)
    finally:
        bench.close()
    res['exit_codes'] = getattr(bench, 'exit_codes', {})
    res['probe_clock_fallbacks'] = bench.probe.clock_fallbacks if bench.probe else 0
    res['load_average_after'] = os.getloadavg()
    res['seconds'] = time.monotonic() - t_start
    return res


def markers_ab(bench: 'NodeBench', bag: Path, duration: float, repeats: int) -> dict:
    """publish_markers true (A) / false (B) on the same bag at 1x, interleaved: repeat k runs
    A then B for even k, B then A for odd k. Medians per arm, ratio of the medians."""
    runs = {'markers': [], 'no_markers': []}
    try:
        for k in range(repeats):
            order = ('markers', 'no_markers') if k % 2 == 0 else ('no_markers', 'markers')
            for arm in order:
                log(f'markers A/B {k + 1}/{repeats}: publish_markers:={arm == "markers"} ...')
                bench.set_predictor_param('publish_markers', arm == 'markers')
                runs[arm].append(bench.replay(bag, 1.0, duration, f'ab{k}_{arm}'))
    finally:
        bench.set_predictor_param('publish_markers', True)
    out = {'repeats': repeats, 'interleaved': True, 'order': 'ABBA...', 'arms': {}}
    for arm, rs in runs.items():
        p50 = [r['latency']['p50_ms'] for r in rs]
        p99 = [r['latency']['p99_ms'] for r in rs]
        a50 = [_ms(r['latency_all_frames']['p50_ms']) for r in rs]
        out['arms'][arm] = {
            'p50_ms_median': float(np.median(p50)), 'p99_ms_median': float(np.median(p99)),
            'all_frames_p50_ms_median': float(np.median(a50)),
            'misses': [r['latency_all_frames']['misses'] for r in rs],
            'p50_ms_runs': p50, 'p99_ms_runs': p99,
            'predictor_cpu_share_median': float(np.median([r['cpu_share']['predictor']
                                                           for r in rs]))}
    m, b = out['arms']['markers'], out['arms']['no_markers']
    out['ratio_p50_markers_to_none'] = m['p50_ms_median'] / b['p50_ms_median']
    out['ratio_p99_markers_to_none'] = m['p99_ms_median'] / b['p99_ms_median']
    return out


# ============================================================================ report
def plot_latency_timeline(res: dict, path: Path) -> Path | None:
    """Each predicted frame's latency over the replay (one panel per 1x agent count, and the
    64-agent replays at other rates): vehicle frame -> prediction, and the predictor stage
    (fused frame -> prediction); a vertical line where the stamps jump (the bag's next scene:
    the stamp guards hold that frame for one frame period). Shows whether a p99 is a drift, a
    burst or single frames. None when no replay has per-frame records."""
    runs = [(f'{n} agents, 1x', r) for n, r in res.get('latency_1x', {}).items()]
    runs += [(f'{RATE_BAG_AGENTS} agents, {k}x', r) for k, r in res.get('rates', {}).items()
             if k != '1']
    runs = [(t, r) for t, r in runs if r.get('per_frame')]
    if not runs:
        return None
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(runs), 1, figsize=(9, 2.2 * len(runs) + 0.6), squeeze=False)
    for ax, (title, r) in zip(axes[:, 0], runs):
        pf = r['per_frame']
        stamps = np.array([x['stamp_ns'] for x in pf], dtype=np.int64)
        # replay time: frame index at 10 Hz (the stamps jump between scenes)
        t = np.arange(len(pf)) / 10.0
        lat = np.array([x['latency_ms'] for x in pf], float)
        pred = np.array([np.nan if x['predictor_ms'] is None else x['predictor_ms'] for x in pf])
        ax.plot(t, lat, lw=0.8, label='vehicle frame -> prediction')
        ax.plot(t, pred, lw=0.8, label='predictor stage')
        for i in np.nonzero(np.abs(np.diff(stamps)) > 10**9)[0]:
            ax.axvline(t[i + 1], color='0.6', ls=':', lw=0.8)
        a = r['latency_all_frames']
        ax.set_title(f'{title}: all-frames p50 / p99 {_f(_ms(a["p50_ms"]))} / '
                     f'{_f(_ms(a["p99_ms"]))} ms, {a["misses"]} misses of {a["frames"]}',
                     fontsize=9)
        ax.set_ylabel('ms')
        ax.set_ylim(bottom=0)
    axes[-1, 0].set_xlabel('predicted frame / 10 Hz [s] (dotted: next scene of the bag)')
    axes[0, 0].legend(fontsize=8, loc='upper right')
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _f(v, fmt='.1f') -> str:
    if v == 'inf' or v == math.inf:
        return 'miss'
    try:
        return 'n/a' if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)
    except (TypeError, ValueError):
        return str(v)


def _target(n: int, rate: float, a: dict) -> str:
    t = TARGET_P99_MS.get((n, rate))
    if t is None:
        return ''
    return f'target p99 <= {t:g} ms: ' + ('PASS' if _ms(a['p99_ms']) <= t else 'FAIL')


def rows(res: dict) -> list[tuple[str, str, str]]:
    """(metric, value, target / note) rows of a result of :func:`run`."""
    out = [('predictor model', str(res.get('model')),
            '' if str(res.get('model', '')).startswith('copad') else
            'no shipped checkpoint: constant velocity'),
           ('load average before / after', f'{_f(res["load_average_before"][0], ".2f")} / '
            f'{_f(res.get("load_average_after", [math.nan])[0], ".2f")}',
            f'{res.get("cpu_count")} CPUs; replays of {_f(res.get("replay_bag_seconds"), "g")} s '
            'of bag')]
    extra = {**res.get('predictor_params', {}), **res.get('predictor_env', {})}
    if extra:
        out.append(('predictor parameters / environment',
                    ', '.join(f'{k}={v}' for k, v in extra.items()), ''))
    for n, r in res.get('latency_1x', {}).items():
        lat, a = r['latency'], r['latency_all_frames']
        out.append((f'{n} agents 1x: latency p50 / p99 over all frames (miss = +inf)',
                    f'{_f(a["p50_ms"])} / {_f(a["p99_ms"])} ms',
                    '; '.join(x for x in (f'{a["misses"]} misses of {a["frames"]} frames',
                                          _target(int(n), 1.0, a)) if x)))
        out.append((f'{n} agents 1x: latency p50 / p99 over predicted frames',
                    f'{_f(lat["p50_ms"])} / {_f(lat["p99_ms"])} ms',
                    f'{lat["count"]} predicted frames'))
        out.append((f'{n} agents 1x: fused stage p50 / p99',
                    f'{_f(r["fused_latency"]["p50_ms"])} / {_f(r["fused_latency"]["p99_ms"])} ms',
                    'vehicle frame -> /v2x/fused/tracks'))
        if 'predictor_latency' in r:
            pl = r['predictor_latency']
            out.append((f'{n} agents 1x: predictor stage p50 / p99',
                        f'{_f(pl["p50_ms"])} / {_f(pl["p99_ms"])} ms',
                        '/v2x/fused/tracks -> /v2x/predictions (predicted frames)'))
        if 'in_node' in r:
            t = r['in_node']
            out.append((f'{n} agents 1x: in the predictor p50: queue / work / model',
                        f'{_f(t["queue_p50_ms"])} / {_f(t["work_p50_ms"])} / '
                        f'{_f(t["model_p50_ms"])} ms',
                        f'its /diagnostics, last 100 frames; p99 work / model '
                        f'{_f(t["work_p99_ms"])} / {_f(t["model_p99_ms"])} ms'))
        if 'cache' in r:
            c = r['cache']
            out.append((f'{n} agents 1x: streaming cache rebuilds / resets / frame rebases',
                        f'{c["rebuilds"]} / {c["resets"]} / {c.get("rebases", 0)}',
                        f'last rebuild: {c["last_rebuild_reason"] or "-"}'))
        cpu = r['cpu_share']
        out.append((f'{n} agents 1x: CPU share fusion / predictor',
                    f'{_f(100 * cpu["fusion"], ".0f")} % / {_f(100 * cpu["predictor"], ".0f")} %',
                    f'of one core; player {_f(100 * cpu.get("player", math.nan), ".0f")} %'))
        out.append((f'{n} agents 1x: skipped / predictions / frames',
                    f'{r["skipped"]} / {r["predictions"]} / {r["vehicle_frames"]}',
                    f'target 0 skipped: {"PASS" if r["skipped"] == 0 else "FAIL"}; '
                    f'{_f(r["agents_per_prediction_mean"], ".0f")} agents per prediction '
                    f'(max {r["agents_per_prediction_max"]})'))
        if 'rss_mb' in r:
            pr = r['rss_mb']['predictor']
            out.append((f'{n} agents 1x: predictor RSS before / after',
                        f'{_f(pr["before"])} / {_f(pr["after"])} MB', ''))
    mk = res.get('markers')
    if mk:
        m, b = mk['arms']['markers'], mk['arms']['no_markers']
        out.append((f'{RATE_BAG_AGENTS} agents 1x: p50 / p99 with markers / without '
                    '(medians, predicted frames)',
                    f'{_f(m["p50_ms_median"])} / {_f(m["p99_ms_median"])} ms vs '
                    f'{_f(b["p50_ms_median"])} / {_f(b["p99_ms_median"])} ms',
                    f'interleaved A/B, {mk["repeats"]} repeats each; ratio of medians p50 '
                    f'{_f(mk["ratio_p50_markers_to_none"], ".2f")}x, p99 '
                    f'{_f(mk["ratio_p99_markers_to_none"], ".2f")}x; per-run p50 '
                    + ', '.join(_f(x) for x in m['p50_ms_runs']) + ' vs '
                    + ', '.join(_f(x) for x in b['p50_ms_runs'])))
    for rate, r in res.get('rates', {}).items():
        a = r['latency_all_frames']
        out.append((f'{RATE_BAG_AGENTS} agents {rate}x: skipped / misses / rate-limited',
                    f'{r["skipped"]} / {a["misses"]} / {r["rate_limited"]}',
                    f'all frames p50 / p99 {_f(a["p50_ms"])} / {_f(a["p99_ms"])} ms, '
                    f'predicted frames p99 {_f(r["latency"]["p99_ms"])} ms, {r["predictions"]} '
                    f'predictions of {r["vehicle_frames"]} frames'
                    + (f'; p99 target (predicted frames, skips allowed) <= '
                       f'{TARGET_P99_MS[(RATE_BAG_AGENTS, float(rate))]:g} ms: '
                       + ('PASS' if r['latency']['p99_ms']
                          <= TARGET_P99_MS[(RATE_BAG_AGENTS, float(rate))] else 'FAIL')
                       if float(rate) != 1.0 and (RATE_BAG_AGENTS, float(rate)) in TARGET_P99_MS
                       else '')))
    if 'max_rate_no_skips' in res:
        best = res['max_rate_no_skips']
        out.append(('highest replay rate with no lost frame',
                    f'{best:g}x' if best is not None else
                    f'none of {", ".join(res.get("rates", {}))}x',
                    f'{RATE_BAG_AGENTS} agents; skipped, misses and rate_limited all 0'))
    soak = res.get('soak')
    if soak:
        for name in ('fusion', 'predictor'):
            s = soak[name]
            out.append((f'soak {soak["minutes"]:g} min: {name} RSS first / last / max',
                        f'{_f(s["rss_first_mb"])} / {_f(s["rss_last_mb"])} / '
                        f'{_f(s["rss_max_mb"])} MB',
                        f'sampled every {soak["sample_period_s"]:g} s'))
            out.append((f'soak {soak["minutes"]:g} min: {name} RSS slope (whole run; second half)',
                        f'{_f(s["slope_mb_per_min"], ".2f")} MB/min; '
                        f'{_f(s.get("slope_second_half_mb_per_min", math.nan), ".2f")} MB/min',
                        f'target no growth (< {TARGET_SLOPE_MB_MIN:g} MB/min): '
                        + ('PASS' if s['growth_ok'] else 'FAIL')
                        + (' (short soak: indicative)' if soak['minutes'] < 5 else '')))
        a = soak.get('latency_all_frames')
        out.append((f'soak {soak["minutes"]:g} min: latency p50 / p99 (predicted frames), '
                    'skipped', f'{_f(soak["latency"]["p50_ms"])} / '
                    f'{_f(soak["latency"]["p99_ms"])} ms, {soak["skipped"]}',
                    f'{soak["predictions"]} predictions'
                    + (f'; all frames p50 / p99 {_f(a["p50_ms"])} / {_f(a["p99_ms"])} ms, '
                       f'{a["misses"]} misses of {a["frames"]}' if a else '')))
    return out


def markdown(title: str, table: list[tuple[str, str, str]]) -> str:
    lines = [f'## {title}', '', '| metric | value | target / baseline / note |', '|---|---|---|']
    lines += [f'| {a} | {b} | {c} |' for a, b, c in table]
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog='tools/bench_nodes.py', description=__doc__.split('\n\n')[0],
        epilog='Writes OUT/bench_nodes.json, OUT/bench_nodes.md and OUT/latency_timeline.png '
               '(tools/bench.py runs this as its "nodes" section).', formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--out', type=Path, default=ROOT / 'build' / 'bench',
                    help='output folder (default build/bench)')
    ap.add_argument('--data-dir', type=Path, default=None,
                    help='cache of the generated scenes and bags (default OUT/data)')
    ap.add_argument('--quick', action='store_true',
                    help='10 s replays, no markers A/B, a 30 s soak (smoke run)')
    ap.add_argument('--soak-min', '--soak-minutes', dest='soak_minutes', type=float,
                    default=None, help='looped replay of the 64-agent bag for the memory check, '
                                       'minutes (default 1, --quick 0.5, 0 = none; 10 for the '
                                       'no-growth check)')
    ap.add_argument('--duration', type=float, default=None,
                    help=f'bag seconds per replay (default {DURATION_S:g}, --quick 10)')
    ap.add_argument('--agents', type=int, nargs='+', default=list(AGENTS),
                    help='agents per frame of the latency bags (default 16 64 128)')
    ap.add_argument('--rates', type=float, nargs='*', default=list(RATES),
                    help='replay rates on the 64-agent bag (default 1 3)')
    ap.add_argument('--markers-repeats', type=int, default=None,
                    help=f'interleaved markers on/off A/B repeats (default {MARKERS_REPEATS}, '
                         '--quick 0 = none)')
    ap.add_argument('--scenes', type=int, default=4, help='dense val scenes to synthesize')
    ap.add_argument('--checkpoint', default='',
                    help="predictor checkpoint ('' = the shipped one, 'none' = constant velocity)")
    ap.add_argument('--no-markers-baseline', action='store_true',
                    help='same as --markers-repeats 0')
    ap.add_argument('--predictor-env', action='append', default=[], metavar='NAME=VALUE',
                    help='environment variable of the predictor process (repeatable), e.g. '
                         'OMP_WAIT_POLICY=PASSIVE')
    ap.add_argument('-p', '--predictor-param', action='append', default=[], metavar='NAME:=VALUE',
                    help='extra copad-predictor-node parameter (repeatable), e.g. '
                         'publish_markers:=false')
    a = ap.parse_args(argv)
    params = {}
    for item in a.predictor_param:
        if ':=' not in item:
            ap.error(f'--predictor-param {item!r}: expected NAME:=VALUE')
        k, v = item.split(':=', 1)
        params[k] = v
    env = {}
    for item in a.predictor_env:
        if '=' not in item:
            ap.error(f'--predictor-env {item!r}: expected NAME=VALUE')
        k, v = item.split('=', 1)
        env[k] = v
    res = run(a.out, quick=a.quick, soak_minutes=a.soak_minutes, data_dir=a.data_dir,
              agents=a.agents, rates=a.rates, scenes=a.scenes, checkpoint=a.checkpoint,
              predictor_params=params, markers_baseline=not a.no_markers_baseline,
              duration=a.duration, markers_repeats=a.markers_repeats, predictor_env=env)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / 'bench_nodes.json').write_text(json.dumps(res, indent=1, default=str))
    md = markdown('End-to-end nodes', rows(res))
    (a.out / 'bench_nodes.md').write_text(md)
    print(md)
    fig = plot_latency_timeline(res, a.out / 'latency_timeline.png')
    if fig:
        print(f'per-frame latencies: {fig}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
