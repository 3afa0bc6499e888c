"""Benchmarks (CPU by default): forward latency / peak memory, preprocessing, training throughput.

    python -m copad_predictor.bench [--config YAML] [--set k=v ...] [--threads 2] [--json OUT]

Every function returns a plain dict. Scenes are synthetic (``copad_predictor.synthetic``) with the
requested number of agents and lane vectors, so numbers are comparable between machines and
configs, not a statement about real traffic.
"""
from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import tempfile
import time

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
    return {'agents': agents, 'lane_vectors': int(batch.lane_mask.sum()),
            'p50_ms': _percentile(times, 50), 'p99_ms': _percentile(times, 99),
            'mean_ms': float(np.mean(times) * 1e3), 'cpu_p50_ms': _percentile(cpu, 50),
            'peak_rss_delta_mb': max(0.0, peak - base),
            'repeats': repeats}


def bench_forward(cfg: CoPADConfig | None = None, agents=(8, 32, 64, 128), lanes: int = 200,
                  threads: int = 2, repeats: int = 20, warmup: int = 3,
                  subprocess_memory: bool = True) -> dict:
    """Forward latency p50/p99 (inference mode, one scene) per agent count, the CPU time of a
    forward (all threads; with one thread a load-independent cost measure), and the peak RSS
    growth during the forward passes (measured in a fresh process per size when
    ``subprocess_memory``, else in this process, where earlier peaks may hide later ones)."""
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
    import os
    return {'threads': threads, 'parameters': params, 'results': results,
            'device': 'cpu', 'cpu': platform.processor() or platform.machine(),
            'load_average': os.getloadavg(), 'cpu_count': os.cpu_count()}


def bench_preprocess(cfg: CoPADConfig | None = None, scenes: int = 5, agents: int = 30) -> dict:
    """Scene -> sample time per fusion mode (in-memory scenes), and reading a scene from disk."""
    cfg = cfg or CoPADConfig()
    out = {}
    data = [make_scene(agents, seed=i, scene_id=f'p{i}') for i in range(scenes)]
    for fusion in ('none', 'kf', 'ia'):
        c = cfg.replace(fusion=fusion)
        scene_to_sample(data[0], c)                      # warm the lane cache
        ts = []
        for s in data:
            t = time.perf_counter()
            scene_to_sample(s, c)
            ts.append(time.perf_counter() - t)
        out[fusion] = {'mean_ms': float(np.mean(ts) * 1e3), 'p50_ms': _percentile(ts, 50)}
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
    out['read_scene'] = {'mean_ms': float(np.mean(ts) * 1e3), 'p50_ms': _percentile(ts, 50)}
    out['agents'] = agents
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='copad-bench', description=__doc__.split('\n\n')[0])
    ap.add_argument('--config')
    ap.add_argument('--set', nargs='*', default=[])
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--agents', type=int, nargs='*', default=[8, 32, 64, 128])
    ap.add_argument('--lanes', type=int, default=200)
    ap.add_argument('--repeats', type=int, default=20)
    ap.add_argument('--skip', nargs='*', default=[], choices=['forward', 'preprocess', 'train'])
    ap.add_argument('--json')
    args = ap.parse_args(argv)
    cfg = CoPADConfig.load_yaml(args.config) if args.config else CoPADConfig()
    if args.set:
        cfg = cfg.with_overrides(args.set)
    res = {'config': cfg.to_dict()}
    if 'forward' not in args.skip:
        res['forward'] = bench_forward(cfg, tuple(args.agents), args.lanes, args.threads,
                                       args.repeats)
    if 'preprocess' not in args.skip:
        res['preprocess'] = bench_preprocess(cfg)
    if 'train' not in args.skip:
        res['train'] = bench_train_throughput(cfg, threads=args.threads)
    text = json.dumps(res, indent=2)
    if args.json:
        with open(args.json, 'w') as f:
            f.write(text)
    print(json.dumps({k: v for k, v in res.items() if k != 'config'}, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
