"""Benchmarks of the predictor (CPU): model work per frame of the node's path, forward latency,
thread settings, preprocessing, training throughput.

    python -m copad_predictor.bench [live|forward|threads|preprocess|train ...] [--checkpoint P]
        [--config YAML] [--set k=v ...] [--threads 2] [--agents 64] [--json OUT]

- :func:`time_model_work` / :func:`bench_streaming`: what the node does per frame (history
  snapshot -> ``Forecaster.predict``: ``build_inputs_from_histories`` + model + outputs) on a
  synthetic 10 Hz stream of N agents and ~200 lane vectors; several forecasters (e.g.
  ``streaming=True/False`` where the Forecaster has that option) interleaved frame by frame;
- :func:`bench_forward` / :func:`bench_forward_interleaved`: ``model(batch)`` alone, one
  scene; several configs interleaved (ABAB, rotating order) for their ratio;
- :func:`bench_threads`: the live path at 1 / 2 torch threads, with / without
  ``OMP_WAIT_POLICY=PASSIVE``, with / without a CPU hog, interleaved (child processes);
- :func:`bench_preprocess`: the node's preprocessing (snapshot -> model inputs) and, for
  training, the offline ``scene_to_sample`` and ``read_scene``.

CPU time is reported only where it measures work: at 1 thread or with
``OMP_WAIT_POLICY=PASSIVE`` (else idle OpenMP threads spin and the CPU time is ~2x the wall time
at 2 threads). Scenes are synthetic, so numbers compare machines, configs and modes; they are
not a statement about real traffic. See docs/benchmarking.md.
"""
from __future__ import annotations

import argparse
import contextlib
import gc
import json
import math
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from .config import CoPADConfig
from .data.batch import collate
from .data.preprocess import scene_to_sample
from .synthetic import make_scene


def synthetic_batch(cfg: CoPADConfig, agents: int, lanes: int = 200, seed: int = 0,
                    scenes: int = 1):
    """A batch of ``scenes`` synthetic scenes with ``agents`` agents and <= ``lanes`` vectors."""
    pcfg = cfg.replace(max_lane_vectors=lanes, map_radius=max(cfg.map_radius, 80.0))
    samples = [scene_to_sample(make_scene(agents, seed=seed + i, scene_id=f'b{i}'), pcfg)
               for i in range(scenes)]
    return collate(samples)


def _percentile(xs, q) -> float:
    return float(np.percentile(np.asarray(xs) * 1e3, q))


def _rss_mb() -> float:
    import psutil
    return psutil.Process().memory_info().rss / 2 ** 20


def _measure(cfg_dict: dict, agents: int, lanes: int, threads: int, repeats: int,
             warmup: int) -> dict:
    torch.set_num_threads(threads)
    from .model import CoPAD
    cfg = CoPADConfig.from_dict(cfg_dict)
    model = CoPAD(cfg).eval()
    batch = synthetic_batch(cfg, agents, lanes)
    base = _rss_mb()
    times, cpu = [], []
    with torch.inference_mode():
        for i in range(warmup + repeats):
            t, c = time.perf_counter(), time.process_time()
            model(batch)
            if i >= warmup:
                times.append(time.perf_counter() - t)
                cpu.append(time.process_time() - c)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0       # KiB -> MiB
    ok, note = cpu_time_means_work()
    return {'agents': agents, 'lane_vectors': int(batch.lane_mask.sum()),
            'p50_ms': _percentile(times, 50), 'p99_ms': _percentile(times, 99),
            'mean_ms': float(np.mean(times) * 1e3),
            'cpu_p50_ms': _percentile(cpu, 50) if ok else None, 'cpu_time_note': note,
            'peak_rss_delta_mb': max(0.0, peak - base),
            'repeats': repeats}


def bench_forward(cfg: CoPADConfig | None = None, agents=(8, 32, 64, 128), lanes: int = 200,
                  threads: int = 2, repeats: int = 20, warmup: int = 3,
                  subprocess_memory: bool = True) -> dict:
    """Forward latency p50/p99 (``model(batch)``, inference mode, one scene) per agent count,
    the CPU time of a forward where it means work (1 thread or ``OMP_WAIT_POLICY=PASSIVE``;
    else None), and the peak RSS growth during the forward passes (measured in a fresh process
    per size when ``subprocess_memory``, else in this process, where earlier peaks may hide
    later ones). For a ratio between configs use :func:`bench_forward_interleaved`."""
    cfg = cfg or CoPADConfig()
    from .model import CoPAD, count_parameters
    params = count_parameters(CoPAD(cfg))
    results = []
    if subprocess_memory:
        import multiprocessing as mp
        ctx = mp.get_context('spawn')
        for n in agents:
            with ctx.Pool(1) as pool:
                results.append(pool.apply(_measure, (cfg.to_dict(), n, lanes, threads, repeats,
                                                     warmup)))
    else:
        old = torch.get_num_threads()
        try:
            results = [_measure(cfg.to_dict(), n, lanes, threads, repeats, warmup)
                       for n in agents]
        finally:
            torch.set_num_threads(old)
    return {'threads': threads, 'parameters': params, 'results': results,
            'device': 'cpu', 'cpu': platform.processor() or platform.machine(),
            'load_average': os.getloadavg(), 'cpu_count': os.cpu_count()}


def bench_forward_interleaved(configs: dict, agents=(8, 32, 64, 128), lanes: int = 200,
                              threads: int = 2, repeats: int = 20, warmup: int = 3,
                              seed: int = 0) -> dict:
    """``model(batch)`` of several configs ({name: CoPADConfig}, random weights, this process)
    interleaved: per agent count, ``warmup + repeats`` rounds, each running every config once
    on the same synthetic scene, in an order rotated from round to round (ABAB). Per config:
    wall p50/p99 and CPU p50 where it means work; ratios: p50 of each config / p50 of the
    first, and the median of the per-round ratios."""
    from .model import CoPAD, count_parameters
    names = list(configs)
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    load0 = os.getloadavg()
    try:
        torch.manual_seed(0)
        models = {n: CoPAD(c).eval() for n, c in configs.items()}
        out = {'threads': threads, 'configs': names, 'repeats': repeats, 'warmup': warmup,
               'parameters': {n: count_parameters(m) for n, m in models.items()},
               'interleaved': True, 'results': []}
        ok, note = cpu_time_means_work()
        out['cpu_time_note'] = note
        for n_agents in agents:
            batches = {n: synthetic_batch(configs[n], n_agents, lanes, seed) for n in names}
            wall = {n: [] for n in names}
            cpu = {n: [] for n in names}
            gc.collect()
            with torch.inference_mode():
                for i in range(warmup + repeats):
                    order = names[i % len(names):] + names[:i % len(names)]
                    for n in order:
                        t, c = time.perf_counter(), time.process_time()
                        models[n](batches[n])
                        if i >= warmup:
                            wall[n].append(time.perf_counter() - t)
                            cpu[n].append(time.process_time() - c)
            r = {'agents': n_agents,
                 'lane_vectors': {n: int(b.lane_mask.sum()) for n, b in batches.items()},
                 'arms': {}}
            for n in names:
                s = _stats_ms(wall[n])
                s['cpu_p50_ms'] = _stats_ms(cpu[n])['p50_ms'] if ok else None
                r['arms'][n] = s
            b0 = names[0]
            r['ratio_p50_to_' + b0] = {n: r['arms'][n]['p50_ms'] / r['arms'][b0]['p50_ms']
                                       for n in names[1:]}
            r['ratio_median_of_rounds_to_' + b0] = {
                n: float(np.median(np.asarray(wall[n]) / np.asarray(wall[b0])))
                for n in names[1:]}
            out['results'].append(r)
    finally:
        torch.set_num_threads(old)
    out['load_average_start'] = load0
    out['load_average_end'] = os.getloadavg()
    return out


# ============================================================================ the node's path
# What the live node does per frame (copad_predictor.live.LivePredictor): store the fused frame
# in the 5 s history, take a snapshot, and ``Forecaster.predict(snapshot, lanes, lights)``, which
# builds the model inputs with ``data.features.build_inputs_from_histories`` and runs the model.
# The functions below replay a synthetic fused stream of N agents through that path.

def live_stream(agents: int, frames: int, seed: int = 0, lanes_per_side: int = 1):
    """A synthetic fused stream for the live path: ``frames`` consecutive 10 Hz TrackArrays of
    ``agents`` vehicles driving circles (radius 8-60 m, 2-12 m/s) around the centre of the
    synthetic grid map, which stays inside the map for any length, and that map
    (``lanes_per_side=1``: 20 lanes of 40 m, 200 vectors of 4 m) with 4 traffic lights.
    Returns (frames, hd_map, lights)."""
    from copad_msgs_py.arrays import TrackArrays

    from .synthetic import WORLD_OFFSET, grid_map
    rng = np.random.default_rng(seed)
    hd_map = grid_map(lanes_per_side=lanes_per_side)
    radius = rng.uniform(8.0, 60.0, agents)
    phase = rng.uniform(0.0, 2 * np.pi, agents)
    omega = rng.uniform(2.0, 12.0, agents) / radius * rng.choice([-1.0, 1.0], agents)
    ids = (rng.permutation(10 * agents + 10)[:agents] + 1).astype(np.uint64)
    t0 = 1_600_000_000_000_000_000
    out = []
    for k in range(frames):
        a = TrackArrays.empty(agents, t0 + k * 100_000_000)
        ang = phase + omega * 0.1 * k
        a.id[:] = ids
        a.type[:] = 1                                         # VEHICLE
        a.sub_type[:] = 1                                     # CAR
        a.position[:, 0] = WORLD_OFFSET[0] + radius * np.cos(ang)
        a.position[:, 1] = WORLD_OFFSET[1] + radius * np.sin(ang)
        a.velocity[:, 0] = -radius * omega * np.sin(ang)
        a.velocity[:, 1] = radius * omega * np.cos(ang)
        a.heading[:] = np.arctan2(a.velocity[:, 1], a.velocity[:, 0])
        a.size[:] = (4.5, 1.8, 1.5)
        out.append(a)
    ctrl = [k for k, v in hd_map.lanes.items() if v.has_traffic_control][:4]
    lights = dict(zip(ctrl, ['GREEN', 'RED', 'YELLOW', 'RED']))
    return out, hd_map, lights


def streaming_supported() -> bool:
    """Whether ``Forecaster(..., streaming=...)`` exists in this checkout."""
    import inspect

    from .inference import Forecaster
    return 'streaming' in inspect.signature(Forecaster.__init__).parameters


def random_checkpoint(cfg: CoPADConfig, workdir: str | None = None) -> str:
    """A checkpoint of ``cfg`` with random weights (seed 0) under ``workdir``: for timing a
    config that has no trained checkpoint through the node's own loading path."""
    from .checkpoint import save_checkpoint
    from .model import CoPAD
    torch.manual_seed(0)
    path = Path(workdir or tempfile.mkdtemp(prefix='copad_bench_')) / 'random_init.pt'
    save_checkpoint(path, CoPAD(cfg).eval(), cfg)
    return str(path)


def make_forecaster(model: 'str | CoPADConfig' = '', threads: int = 2,
                    streaming: bool | None = None, workdir: str | None = None):
    """A :class:`~copad_predictor.inference.Forecaster` as the node builds it: ``model`` is a
    checkpoint path ('' = the shipped one) or a :class:`CoPADConfig` (randomly initialised
    weights written to a checkpoint under ``workdir``, for configs with no trained checkpoint).
    ``streaming`` is passed only when not None (and the constructor accepts it)."""
    from .inference import Forecaster
    if isinstance(model, CoPADConfig):
        model = random_checkpoint(model, workdir)
    kw = {}
    if streaming is not None:
        if not streaming_supported():
            raise ValueError('this Forecaster has no streaming option')
        kw['streaming'] = streaming
    f = Forecaster(model, num_threads=threads, **kw)
    if f.is_fallback:
        raise RuntimeError(f'no model: {f.problem}')
    return f


def cpu_time_means_work() -> tuple[bool, str]:
    """Whether process CPU time is a measure of work in this process: with one torch thread, or
    with ``OMP_WAIT_POLICY=PASSIVE`` (else idle OpenMP threads spin, ~2x wall at 2 threads)."""
    threads = torch.get_num_threads()
    passive = os.environ.get('OMP_WAIT_POLICY', '').upper() == 'PASSIVE'
    if threads == 1:
        return True, '1 thread'
    if passive:
        return True, f'{threads} threads, OMP_WAIT_POLICY=PASSIVE'
    return False, (f'{threads} threads without OMP_WAIT_POLICY=PASSIVE: CPU time includes '
                   'OpenMP spin-waiting, not reported')


def _stats_ms(xs) -> dict:
    a = np.asarray(xs, float) * 1e3
    if a.size == 0:
        return {'p50_ms': math.nan, 'p90_ms': math.nan, 'p99_ms': math.nan, 'mean_ms': math.nan,
                'n': 0}
    return {'p50_ms': float(np.percentile(a, 50)), 'p90_ms': float(np.percentile(a, 90)),
            'p99_ms': float(np.percentile(a, 99)), 'mean_ms': float(a.mean()), 'n': int(a.size)}


class _LiveArm:
    """One forecaster fed frame by frame through its own LivePredictor (own history/cache)."""

    def __init__(self, forecaster, frames, hd_map, lights):
        from .live import LivePredictor
        self.live = LivePredictor(forecaster, max_agents=max(256, len(frames[0])))
        self.frames, self.hd_map, self.lights = frames, hd_map, lights
        self.k = 0

    def feed(self, n: int) -> None:
        """Store ``n`` frames without predicting (fills the 5 s history)."""
        for _ in range(n):
            self.live.add_frame(self.frames[self.k])
            self.k += 1

    def step(self):
        """Store the next frame and predict it: (wall s, CPU s, snapshot, fallback reason)."""
        self.live.add_frame(self.frames[self.k])
        self.k += 1
        snap = self.live.snapshot()
        t, c = time.perf_counter(), time.process_time()
        _, reason = self.live.predict(self.hd_map, self.lights, snapshot=snap)
        return time.perf_counter() - t, time.process_time() - c, snap, reason


def time_preprocess(cfg: CoPADConfig, snap, hd_map, lights, cpu: bool = False):
    """Seconds of the node's preprocessing of one snapshot: the call ``Forecaster`` makes
    (history snapshot -> model inputs, ``build_inputs_from_histories``, lanes from the HDMap).
    With ``cpu``: (wall s, process CPU s)."""
    from .data.features import build_inputs_from_histories
    ids = [str(i) for i in snap.track_id.tolist()]
    origin = snap.position[:, -1][snap.valid[:, -1]].mean(axis=0)
    t, c = time.perf_counter(), time.process_time()
    build_inputs_from_histories(ids, snap.type.astype(np.int64), snap.position, snap.valid,
                                snap.heading, hd_map, lights, origin, cfg)
    wall = time.perf_counter() - t
    return (wall, time.process_time() - c) if cpu else wall


def time_model_work(forecasters, agents: int = 64, frames: int = 30, warmup: int = 5,
                    seed: int = 0, lanes_per_side: int = 1, preprocess: bool = True) -> dict:
    """Model work per frame of the live path, for one Forecaster or several interleaved.

    ``forecasters``: a Forecaster or {name: Forecaster}. Each gets its own LivePredictor, fed
    the same synthetic stream (:func:`live_stream`, ``agents`` agents, ~200 lane vectors): 50
    frames fill the history, ``warmup`` predicted frames are not counted, then ``frames``
    frames are timed; per frame every forecaster stores the frame and predicts it, in an order
    that rotates from frame to frame (ABAB, same inputs). Timed: ``LivePredictor.predict`` of
    the snapshot, as the node calls it (``Forecaster.predict``: preprocessing + model + outputs,
    then the mode ordering), wall clock; process CPU time where it means work
    (:func:`cpu_time_means_work`). With ``preprocess``, the preprocessing alone
    (:func:`time_preprocess`) is timed as one more arm. Ratios: p50 of each arm / p50 of the
    first."""
    if not isinstance(forecasters, dict):
        forecasters = {'model': forecasters}
    names = list(forecasters)
    stream, hd_map, lights = live_stream(agents, 50 + warmup + frames, seed, lanes_per_side)
    arms = {n: _LiveArm(f, stream, hd_map, lights) for n, f in forecasters.items()}
    for arm in arms.values():
        arm.feed(49)
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    pre, pre_cpu, reasons = [], [], set()
    cfg0 = forecasters[names[0]].cfg
    gc.collect()
    for i in range(warmup + frames):
        order = names[i % len(names):] + names[:i % len(names)]
        snap = None
        for n in order:
            w, c, snap, reason = arms[n].step()
            if reason:
                reasons.add(f'{n}: {reason}')
            if i >= warmup:
                wall[n].append(w)
                cpu[n].append(c)
        if preprocess:
            p, pc = time_preprocess(cfg0, snap, hd_map, lights, cpu=True)
            if i >= warmup:
                pre.append(p)
                pre_cpu.append(pc)
    if reasons:
        raise RuntimeError('the model fell back to constant velocity: ' + '; '.join(sorted(reasons)))
    ok, note = cpu_time_means_work()
    lanes = lane_vector_count(cfg0, snap, hd_map, lights)
    res = {'agents': agents, 'lane_vectors': lanes, 'frames': frames, 'warmup': warmup,
           'threads': torch.get_num_threads(),
           'omp_wait_policy': os.environ.get('OMP_WAIT_POLICY', ''),
           'interleaved': len(names) > 1 or preprocess, 'cpu_time_note': note, 'arms': {}}
    for n in names:
        r = _stats_ms(wall[n])
        r['cpu_p50_ms'] = _stats_ms(cpu[n])['p50_ms'] if ok else None
        r['model'] = forecasters[n].name
        res['arms'][n] = r
    if preprocess:
        res['preprocess'] = _stats_ms(pre)
        res['preprocess']['cpu_p50_ms'] = _stats_ms(pre_cpu)['p50_ms'] if ok else None
        res['preprocess']['what'] = ('build_inputs_from_histories(snapshot, HDMap, lights): the '
                                     "Forecaster's own preprocessing call")
    base = res['arms'][names[0]]['p50_ms']
    res['ratio_p50_to_' + names[0]] = {n: res['arms'][n]['p50_ms'] / base for n in names[1:]}
    return res


def lane_vector_count(cfg: CoPADConfig, snap, hd_map, lights) -> int:
    """Lane vectors the model sees for this snapshot."""
    from .data.features import build_inputs_from_histories
    ids = [str(i) for i in snap.track_id.tolist()]
    origin = snap.position[:, -1][snap.valid[:, -1]].mean(axis=0)
    b = build_inputs_from_histories(ids, snap.type.astype(np.int64), snap.position, snap.valid,
                                    snap.heading, hd_map, lights, origin, cfg)
    return int(b.lane_mask.sum())


def bench_streaming(model: 'str | CoPADConfig' = '', agents=(64,), threads: int = 2,
                    frames: int = 30, warmup: int = 5) -> dict:
    """Model work per frame of the live path at each agent count; when the Forecaster has a
    ``streaming`` option, streaming and full recompute of the same weights interleaved and the
    ratio full / streaming (else the one mode there is, and ``streaming_supported: False``)."""
    old = torch.get_num_threads()
    out = {'streaming_supported': streaming_supported(), 'threads': threads, 'results': []}
    with tempfile.TemporaryDirectory() as d:
        try:
            if out['streaming_supported']:
                fc = {'full': make_forecaster(model, threads, False, d),
                      'streaming': make_forecaster(model, threads, True, d)}
            else:
                fc = {'full': make_forecaster(model, threads, None, d)}
            out['model'] = fc['full'].name
            for n in agents:
                r = time_model_work(fc, n, frames, warmup)
                if 'streaming' in fc:
                    r['ratio_full_to_streaming_p50'] = (r['arms']['full']['p50_ms']
                                                        / r['arms']['streaming']['p50_ms'])
                out['results'].append(r)
        finally:
            torch.set_num_threads(old)
    out['load_average_end'] = os.getloadavg()
    return out


@contextlib.contextmanager
def _streaming_forecaster(model: 'str | CoPADConfig', threads: int):
    """A streaming forecaster of ``model`` at ``threads`` torch threads (restored on exit);
    RuntimeError if the model does not stream."""
    old = torch.get_num_threads()
    with tempfile.TemporaryDirectory() as d:
        try:
            fc = make_forecaster(model, threads, True, d)
            if fc.stream is None:
                raise RuntimeError(f'{fc.name} does not stream ({fc.problem})')
            yield fc
        finally:
            torch.set_num_threads(old)


def bench_rebuild(model: 'str | CoPADConfig' = '', agents=(64,), threads: int = 1,
                  rounds: int = 6, block: int = 10) -> dict:
    """What one cache rebuild costs a streaming frame: per round ``block`` streaming frames,
    then one frame whose update must rebuild the cache from the full 5 s history (what a move
    of the stream frame did until 2026-12-24, and what a new map still does). p50 ms of both."""
    out = {'threads': threads, 'results': []}
    with _streaming_forecaster(model, threads) as fc:
        out['model'] = fc.name
        for n in agents:
            arm = _LiveArm(fc, *live_stream(n, 49 + 10 + rounds * (block + 1)))
            arm.feed(49)
            for _ in range(10):
                arm.step()
            normal, rebuild = [], []
            before = fc.stream.stats.rebuilds
            for _ in range(rounds):
                normal += [arm.step()[0] for _ in range(block)]
                fc.stream._needs_rebuild = 'benchmark'
                rebuild.append(arm.step()[0])
            if fc.stream.stats.rebuilds - before != rounds:
                raise RuntimeError('the forced rebuilds did not all happen')
            out['results'].append({'agents': n, 'streaming_p50_ms': _stats_ms(normal)['p50_ms'],
                                   'rebuild_p50_ms': _stats_ms(rebuild)['p50_ms'],
                                   'frames': len(normal), 'rebuilds': len(rebuild)})
    out['load_average_end'] = os.getloadavg()
    return out


def bench_stages(model: 'str | CoPADConfig' = '', agents=(64,), threads: int = 1,
                 frames: int = 30, warmup: int = 5) -> dict:
    """Where a streaming frame's time goes: the live path (:func:`time_model_work`'s stream)
    with the streaming encoder's stages timed (wall clock, p50 per frame): ``update`` (new step:
    ``encode_steps``, causal headings, lanes, PTA step, cache writes) and ``predict`` (relative-
    pose ``pooling``, scene ``interaction``, ``decode`` = mode expansion + mode attention +
    anchor-oriented decoder), the rest of ``LivePredictor.predict`` being preprocessing and
    output conversion (the snapshot is taken before, as in :func:`time_model_work`). Stages are
    timed by wrapping the methods, so nested stages sum to their parent
    up to the wrapper's cost (~µs)."""
    out = {'threads': threads, 'results': []}
    with _streaming_forecaster(model, threads) as fc:
        st, m = fc.stream, fc.model
        times: dict[str, list] = {}

        def wrap(obj, attr, label):
            fn = getattr(obj, attr)

            def timed(*a, **k):
                t = time.perf_counter()
                r = fn(*a, **k)
                times.setdefault(label, []).append(time.perf_counter() - t)
                return r
            object.__setattr__(obj, attr, timed)      # instance attribute, modules too
        wrap(st, 'update', 'update')
        wrap(st.enc, 'encode_steps', 'update.encode_steps')
        wrap(st.enc, 'headings', 'update.headings')
        wrap(st, 'predict', 'predict')
        wrap(st.enc, 'pooled', 'predict.pooling')
        wrap(m.global_interaction, 'forward', 'predict.interaction')
        wrap(m, 'decode', 'predict.decode')
        if m.mode_attention is not None:
            wrap(m.mode_attention, 'forward', 'predict.decode.mode_attention')
        wrap(m.decoder, 'forward', 'predict.decode.decoder')
        for n in agents:
            arm = _LiveArm(fc, *live_stream(n, 49 + warmup + frames))
            arm.feed(49)
            total = []
            for i in range(warmup + frames):
                if i == warmup:
                    times.clear()
                wall, _, _, reason = arm.step()
                if reason:
                    raise RuntimeError(f'fallback: {reason}')
                if i >= warmup:
                    total.append(wall)
            res = {'agents': n, 'frames': len(total), 'live_predict': _stats_ms(total),
                   'stages_p50_ms': {k: float(np.median(v) * 1e3) * len(v) / len(total)
                                     for k, v in sorted(times.items())}}
            out['results'].append(res)
        out['model'] = fc.name
    out['load_average_end'] = os.getloadavg()
    return out


def stages_markdown(res: dict) -> str:
    """One column per agent count, one row per stage (p50 ms per frame)."""
    cols = res['results']
    names = sorted({k for r in cols for k in r['stages_p50_ms']})
    lines = ['| stage (p50 ms per frame) | ' + ' | '.join(f"{r['agents']} agents" for r in cols)
             + ' |', '|---|' + '---|' * len(cols),
             '| LivePredictor.predict (whole) | ' + ' | '.join(
                 f"{r['live_predict']['p50_ms']:.1f}" for r in cols) + ' |']
    for k in names:
        depth = k.count('.')
        label = ('&nbsp;' * 4 * depth) + k.split('.')[-1]
        lines.append(f'| {label} | ' + ' | '.join(
            f"{r['stages_p50_ms'].get(k, float('nan')):.1f}" for r in cols) + ' |')
    return '\n'.join(lines)


# ============================================================================ threads
def _thread_worker(conn, model, threads, agents, seed, streaming):
    """Child of :func:`bench_threads`: build the forecaster, fill the history, then run blocks
    of frames on request and send back their wall / CPU seconds."""
    try:
        torch.set_num_threads(threads)
        fc = make_forecaster(model, threads, streaming)
        n_frames = conn.recv()
        stream, hd_map, lights = live_stream(agents, 50 + n_frames, seed)
        arm = _LiveArm(fc, stream, hd_map, lights)
        arm.feed(49)
        conn.send(('ready', fc.name, torch.get_num_threads()))
        while True:
            cmd = conn.recv()
            if cmd is None:
                break
            times = []
            for _ in range(cmd):
                w, c, _, reason = arm.step()
                if reason:
                    raise RuntimeError(f'fell back to constant velocity: {reason}')
                times.append((w, c))
            conn.send(('ok', times))
    except BaseException as e:  # noqa: BLE001 - reported to the parent
        conn.send(('error', f'{type(e).__name__}: {e}'))
    finally:
        conn.close()


def _hog() -> None:
    while True:
        pass


def bench_threads(model: 'str | CoPADConfig' = '', agents: int = 64, block: int = 8,
                  rounds: int = 4, warmup: int = 3, threads=(1, 2),
                  policies=('', 'PASSIVE'), contention=(False, True),
                  streaming: bool | None = None, hog_cpu: int | None = None) -> dict:
    """The predictor's model work per frame (live path) at each torch thread count, with and
    without ``OMP_WAIT_POLICY=PASSIVE``, on the machine as it is and under contention (one
    busy-loop process pinned to one core, ``hog_cpu``: default the last CPU).

    One child process per (threads, policy) (the OpenMP policy is read at start-up), all fed
    the same stream. In each of ``rounds`` rounds every (contention, configuration) cell runs a
    block of ``block`` frames, cells in an order rotated from round to round; the hog is
    stopped (SIGSTOP) between contended blocks. Only one child works at a time. Per cell: wall
    p50/p90/p99 over all its frames; CPU p50 where it means work (1 thread or PASSIVE)."""
    import multiprocessing as mp
    import signal
    ctx = mp.get_context('spawn')
    configs = [(t, p) for t in threads for p in policies]
    cells = [(c, t, p) for c in contention for (t, p) in configs]
    frames_needed = warmup + rounds * block * len(contention) + 1
    load0 = os.getloadavg()
    workers, hog = {}, None
    old_env = os.environ.get('OMP_WAIT_POLICY')
    try:
        with tempfile.TemporaryDirectory() as d:
            if isinstance(model, CoPADConfig):          # one random-init checkpoint for all
                model = random_checkpoint(model, d)
            for t, p in configs:
                if p:
                    os.environ['OMP_WAIT_POLICY'] = p
                else:
                    os.environ.pop('OMP_WAIT_POLICY', None)
                a, b = ctx.Pipe()
                proc = ctx.Process(target=_thread_worker, args=(b, model, t, agents, 0, streaming),
                                   daemon=True)
                proc.start()
                workers[(t, p)] = (proc, a)
            if old_env is None:
                os.environ.pop('OMP_WAIT_POLICY', None)
            else:
                os.environ['OMP_WAIT_POLICY'] = old_env
            name = None
            for key, (proc, conn) in workers.items():     # one at a time: build + warm up
                conn.send(frames_needed)
                msg = conn.recv()
                if msg[0] != 'ready':
                    raise RuntimeError(f'worker {key}: {msg[1]}')
                name = msg[1]
                conn.send(warmup)
                msg = conn.recv()
                if msg[0] != 'ok':
                    raise RuntimeError(f'worker {key}: {msg[1]}')
            if any(contention):
                hog = ctx.Process(target=_hog, daemon=True)
                hog.start()
                cpu = (sorted(os.sched_getaffinity(0))[-1] if hog_cpu is None else hog_cpu)
                os.sched_setaffinity(hog.pid, {cpu})
                os.kill(hog.pid, signal.SIGSTOP)
            times = {c: [] for c in cells}
            for r in range(rounds):
                order = cells[r % len(cells):] + cells[:r % len(cells)]
                for cell in order:
                    busy, t, p = cell
                    if busy:
                        os.kill(hog.pid, signal.SIGCONT)
                        time.sleep(0.2)
                    try:
                        proc, conn = workers[(t, p)]
                        conn.send(block)
                        msg = conn.recv()
                    finally:
                        if busy:
                            os.kill(hog.pid, signal.SIGSTOP)
                    if msg[0] != 'ok':
                        raise RuntimeError(f'worker {(t, p)}: {msg[1]}')
                    times[cell] += msg[1]
    finally:
        if hog is not None:
            os.kill(hog.pid, signal.SIGCONT)
            hog.terminate()
            hog.join(5)
        for proc, conn in workers.values():
            try:
                conn.send(None)
            except (OSError, BrokenPipeError):
                pass
            proc.join(10)
            if proc.is_alive():
                proc.terminate()
    out = {'model': name, 'agents': agents, 'block': block, 'rounds': rounds,
           'warmup': warmup, 'hog_cpu': (sorted(os.sched_getaffinity(0))[-1]
                                         if hog_cpu is None else hog_cpu),
           'load_average_start': load0, 'load_average_end': os.getloadavg(),
           'streaming': streaming, 'cells': []}
    for (busy, t, p), ts in times.items():
        r = _stats_ms([w for w, _ in ts])
        cpu_ok = t == 1 or p == 'PASSIVE'
        r['cpu_p50_ms'] = _stats_ms([c for _, c in ts])['p50_ms'] if cpu_ok else None
        r.update({'contention': busy, 'threads': t, 'omp_wait_policy': p or 'default'})
        out['cells'].append(r)
    return out


def threads_markdown(res: dict) -> str:
    """The table of :func:`bench_threads`."""
    lines = [f'| machine | torch threads | OMP_WAIT_POLICY | wall p50 / p90 / p99 [ms] | '
             f'CPU p50 [ms] | frames |', '|---|---|---|---|---|---|']
    for r in res['cells']:
        cpu = 'n/a (spin)' if r['cpu_p50_ms'] is None else f'{r["cpu_p50_ms"]:.1f}'
        lines.append(f'| {"1 busy-loop hog" if r["contention"] else "as is"} | {r["threads"]} | '
                     f'{r["omp_wait_policy"]} | {r["p50_ms"]:.1f} / {r["p90_ms"]:.1f} / '
                     f'{r["p99_ms"]:.1f} | {cpu} | {r["n"]} |')
    return '\n'.join(lines) + '\n'


def bench_preprocess(cfg: CoPADConfig | None = None, scenes: int = 5, agents: int = 30,
                     live_agents=(64,), live_frames: int = 20) -> dict:
    """Preprocessing time.

    ``live``: the node's path, per agent count in ``live_agents``: a history snapshot of the
    synthetic stream (:func:`live_stream`, ~200 lane vectors) -> model inputs with
    ``build_inputs_from_histories`` (the call ``Forecaster`` makes per frame), p50 over
    ``live_frames`` consecutive frames. ``offline``: the training/evaluation path,
    ``scene_to_sample`` of in-memory scenes per fusion mode, and ``read_scene`` from CSV."""
    from .history import AgentHistory
    cfg = cfg or CoPADConfig()
    out = {'live': {}, 'offline': {}}
    for n in live_agents:
        stream, hd_map, lights = live_stream(n, 50 + live_frames)
        hist = AgentHistory(max_agents=max(256, n))
        ts, cs = [], []
        for k, a in enumerate(stream):
            hist.add_frame(a.stamp_ns, a.id, a.position, a.heading, a.velocity, a.type,
                           a.sub_type)
            if k >= 50:
                w, c = time_preprocess(cfg, hist.snapshot().with_min_history(2), hd_map,
                                       lights, cpu=True)
                ts.append(w)
                cs.append(c)
        r = _stats_ms(ts)
        ok, note = cpu_time_means_work()
        r['cpu_p50_ms'] = _stats_ms(cs)['p50_ms'] if ok else None
        r['cpu_time_note'] = note
        r['lane_vectors'] = lane_vector_count(cfg, hist.snapshot().with_min_history(2), hd_map,
                                              lights)
        out['live'][str(n)] = r
    off = out['offline']
    data = [make_scene(agents, seed=i, scene_id=f'p{i}') for i in range(scenes)]
    for fusion in ('none', 'kf', 'ia'):
        c = cfg.replace(fusion=fusion)
        scene_to_sample(data[0], c)                      # warm the lane cache
        ts = []
        for s in data:
            t = time.perf_counter()
            scene_to_sample(s, c)
            ts.append(time.perf_counter() - t)
        off[fusion] = {'mean_ms': float(np.mean(ts) * 1e3), 'p50_ms': _percentile(ts, 50)}
    from copad_dataset.reader import read_scene
    from copad_dataset.writer import write_scene
    with tempfile.TemporaryDirectory() as d:
        for s in data:
            write_scene(d, s)
        import logging
        logging.disable(logging.WARNING)
        try:
            ts = []
            for s in data:
                t = time.perf_counter()
                read_scene(d, s.split, s.scene_id)
                ts.append(time.perf_counter() - t)
        finally:
            logging.disable(logging.NOTSET)
    off['read_scene'] = {'mean_ms': float(np.mean(ts) * 1e3), 'p50_ms': _percentile(ts, 50)}
    off['agents'] = agents
    # The old flat keys (offline path), kept for readers of earlier JSON.
    out.update({k: off[k] for k in ('none', 'kf', 'ia', 'read_scene', 'agents')})
    return out


def bench_train_throughput(cfg: CoPADConfig | None = None, scenes: int = 16, batch_size: int = 4,
                           steps: int = 5, threads: int = 2, agents: int = 20) -> dict:
    """Training steps (forward + backward + AdamW) on preprocessed in-memory scenes: scenes/s."""
    from .loss import copad_loss
    from .model import CoPAD
    cfg = cfg or CoPADConfig()
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        samples = [scene_to_sample(make_scene(agents, seed=i, scene_id=f't{i}'), cfg)
                   for i in range(scenes)]
        batches = [collate(samples[i:i + batch_size]) for i in range(0, scenes, batch_size)]
        model = CoPAD(cfg).train()
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)

        def step(b):
            loss = copad_loss(model(b), b, cfg)['loss']
            opt.zero_grad()
            loss.backward()
            opt.step()

        step(batches[0])                                  # warm-up
        t = time.perf_counter()
        done = 0
        for i in range(steps):
            b = batches[i % len(batches)]
            step(b)
            done += b.num_scenes
        dt = time.perf_counter() - t
    finally:
        torch.set_num_threads(old)
    return {'scenes_per_s': done / dt, 'batch_size': batch_size, 'agents_per_scene': agents,
            'steps': steps, 'threads': threads}


def _model_arg(a):
    """--checkpoint P (a trained checkpoint, '' = shipped) or --config/--set (random weights)."""
    if a.config or a.set:
        cfg = CoPADConfig.load_yaml(a.config) if a.config else CoPADConfig()
        return cfg.with_overrides(a.set) if a.set else cfg
    return a.checkpoint


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m copad_predictor.bench',
                                 description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog='See docs/benchmarking.md.')
    ap.add_argument('what', nargs='*', default=['live', 'forward', 'preprocess', 'train'],
                    choices=['live', 'stages', 'rebuild', 'forward', 'threads', 'preprocess',
                             'train'],
                    help='benchmarks to run (default: live forward preprocess train)')
    ap.add_argument('--checkpoint', default='',
                    help="live/threads: checkpoint ('' = the shipped one)")
    ap.add_argument('--config', help='a config YAML (random weights) instead of a checkpoint')
    ap.add_argument('--set', nargs='*', default=[])
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--agents', type=int, nargs='*', default=None,
                    help='agent counts (default: live/threads 64; forward 8 32 64 128)')
    ap.add_argument('--lanes', type=int, default=200, help='forward: max lane vectors')
    ap.add_argument('--repeats', type=int, default=20, help='forward: timed passes; live: frames')
    ap.add_argument('--rounds', type=int, default=4, help='threads: rounds of blocks')
    ap.add_argument('--block', type=int, default=8, help='threads: frames per block')
    ap.add_argument('--no-contention', action='store_true', help='threads: no CPU hog cells')
    ap.add_argument('--policies', nargs='+', default=['default', 'PASSIVE'],
                    choices=['default', 'PASSIVE'],
                    help='threads: OMP_WAIT_POLICY values to compare (default: both)')
    ap.add_argument('--json')
    args = ap.parse_args(argv)
    model = _model_arg(args)
    cfg = model if isinstance(model, CoPADConfig) else None
    if cfg is None:
        from .checkpoint import load_checkpoint
        from .inference import SHIPPED_CHECKPOINT
        _, cfg = load_checkpoint(model or SHIPPED_CHECKPOINT)
    res = {'config': cfg.to_dict(), 'load_average_start': os.getloadavg(),
           'cpu_count': os.cpu_count(), 'omp_wait_policy': os.environ.get('OMP_WAIT_POLICY', '')}
    if 'live' in args.what:
        res['live'] = bench_streaming(model, tuple(args.agents or (64,)), args.threads,
                                      frames=args.repeats)
    if 'forward' in args.what:
        res['forward'] = bench_forward(cfg, tuple(args.agents or (8, 32, 64, 128)), args.lanes,
                                       args.threads, args.repeats)
    if 'stages' in args.what:
        res['stages'] = bench_stages(model, tuple(args.agents or (16, 64, 128)), args.threads,
                                     frames=args.repeats)
    if 'rebuild' in args.what:
        res['rebuild'] = bench_rebuild(model, tuple(args.agents or (64,)), args.threads)
    if 'threads' in args.what:
        res['threads'] = bench_threads(model, (args.agents or [64])[0], args.block, args.rounds,
                                       contention=(False,) if args.no_contention
                                       else (False, True),
                                       policies=tuple('' if p == 'default' else p
                                                      for p in args.policies))
    if 'preprocess' in args.what:
        res['preprocess'] = bench_preprocess(cfg, live_agents=tuple(args.agents or (64,)))
    if 'train' in args.what:
        res['train'] = bench_train_throughput(cfg, threads=args.threads)
    res['load_average_end'] = os.getloadavg()
    text = json.dumps(res, indent=2)
    if args.json:
        with open(args.json, 'w') as f:
            f.write(text)
    print(json.dumps({k: v for k, v in res.items() if k != 'config'}, indent=2))
    if 'threads' in res:
        print(threads_markdown(res['threads']))
    if 'stages' in res:
        print(stages_markdown(res['stages']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
