"""Benchmarks of the fusion core for ``make bench`` (functions returning plain dicts).

- :func:`bench_online`: frame time of :class:`OnlineFusion` (``update_roadside`` +
  ``update_vehicle``, validation included) at N vehicle + N roadside tracks, and, as the
  reference measured on the same frame (interleaved frame by frame, the order alternating),
  the bare assignment a fusion without hysteresis would solve: the full gated cost matrix of
  the frame (all vehicle tracks x all roadside tracks propagated to the vehicle stamp,
  ``association.cost_matrix``) and ``scipy.optimize.linear_sum_assignment`` on it. The reference
  is reported twice: the solver alone (``lsa_*``) and cost-matrix build + solver
  (``lsa_with_cost_*``); so are the ratios. Medians and 99th percentiles; ratio = median /
  median.
- :func:`bench_offline`: :func:`offline.fuse_scene` scenes per second on synthetic scenes
  (:mod:`synthetic`, ~50 agents) and, when a dataset root is given, on its scenes (already read,
  so the reader's time is not counted). Median over repeats.

``python -m copad_fusion.bench [--quick]`` prints the JSON.
"""
from __future__ import annotations

import argparse
import gc
import json
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from .association import cost_matrix
from .config import FusionConfig
from .offline import fuse_scene
from .online import OnlineFusion
from .synthetic import make_scene
from .tracks import TrackBatch


def synthetic_frames(n: int, frames: int, seed: int = 0, *, density: float = 0.006,
                     latency: float = 0.05, dropout: float = 0.03):
    """Frames of N agents moving at constant velocity in a square holding ``density`` agents per
    m^2 (0.006: 128 agents in ~146 m x 146 m); each source misses an agent with probability
    ``dropout`` per frame; the roadside frame is ``latency`` s older than the vehicle frame.
    Returns [(vehicle stamp, vehicle batch, roadside stamp, roadside batch)]."""
    rng = np.random.default_rng(seed)
    side = np.sqrt(n / density)
    p0 = rng.uniform(0.0, side, (n, 2)) + np.array([419000.0, 4730000.0])
    v = rng.normal(0.0, 4.0, (n, 2))
    heading = np.arctan2(v[:, 1], v[:, 0])
    vid = rng.permutation(10 * n + 100)[:n].astype(np.uint64) + 1
    rid = rng.permutation(10 * n + 100)[:n].astype(np.uint64) + 100000
    out = []
    for k in range(frames):
        t = 1.0e9 + 0.1 * k
        pv = p0 + v * (t - 1.0e9)
        pr = p0 + v * (t - latency - 1.0e9)
        sv = rng.random(n) >= dropout
        sr = rng.random(n) >= dropout
        vb = TrackBatch.build(vid[sv], pv[sv] + rng.normal(0, 0.15, (sv.sum(), 2)),
                              velocity=v[sv] + rng.normal(0, 0.3, (sv.sum(), 2)), heading=heading[sv])
        flip = np.where(rng.random(sr.sum()) < 0.2, np.pi, 0.0)
        rb = TrackBatch.build(rid[sr], pr[sr] + 0.3 + rng.normal(0, 0.3, (sr.sum(), 2)),
                              velocity=v[sr] + rng.normal(0, 0.8, (sr.sum(), 2)),
                              heading=heading[sr] + flip)
        out.append((t, vb, t - latency, rb))
    return out


def _pct(a, q):
    return float(np.percentile(np.asarray(a) * 1e3, q))


def bench_online(sizes=(16, 64, 128, 256), frames: int = 300, warmup: int = 20, seed: int = 0,
                 config: FusionConfig | None = None) -> dict:
    """Online frame time vs the bare assignment (solver alone, and cost matrix + solver), per
    track count (see module docstring)."""
    cfg = config or FusionConfig()
    res = {}

    def reference(tv, vb, tr, rb):
        t0 = time.perf_counter()
        rp = rb.position[:, :2] + (tv - tr) * rb.velocity
        cost, _ = cost_matrix(vb.position, rp, vb.obj_type, rb.obj_type, heading_a=vb.heading,
                              heading_b=rb.heading, config=cfg)
        t1 = time.perf_counter()
        linear_sum_assignment(cost)
        return t1 - t0, time.perf_counter() - t1

    for n in sizes:
        data = synthetic_frames(n, frames + warmup, seed)
        fusion = OnlineFusion(cfg)
        t_frame, t_lsa, t_cost = [], [], []
        gc.collect()
        for i, (tv, vb, tr, rb) in enumerate(data):
            if i % 2:                                   # reference first on odd frames
                tc, tl = reference(tv, vb, tr, rb)
            t0 = time.perf_counter()
            fusion.update_roadside(tr, rb)
            fusion.update_vehicle(tv, vb)
            t1 = time.perf_counter()
            if not i % 2:
                tc, tl = reference(tv, vb, tr, rb)
            if i >= warmup:
                t_frame.append(t1 - t0)
                t_cost.append(tc)
                t_lsa.append(tl)
        both = np.asarray(t_cost) + np.asarray(t_lsa)
        res[str(n)] = {
            'tracks_per_source': n,
            'frame_ms_p50': _pct(t_frame, 50), 'frame_ms_p99': _pct(t_frame, 99),
            'lsa_ms_p50': _pct(t_lsa, 50), 'lsa_ms_p99': _pct(t_lsa, 99),
            'cost_matrix_ms_p50': _pct(t_cost, 50), 'cost_matrix_ms_p99': _pct(t_cost, 99),
            'lsa_with_cost_ms_p50': _pct(both, 50), 'lsa_with_cost_ms_p99': _pct(both, 99),
            'ratio_frame_to_lsa_p50': float(np.median(t_frame) / np.median(t_lsa)),
            'ratio_frame_to_lsa_with_cost_p50': float(np.median(t_frame) / np.median(both)),
            'frames': len(t_frame), 'warmup': warmup, 'interleaved': True,
        }
    return res


def bench_offline(n_scenes: int = 40, repeats: int = 3, seed: int = 0, dataset: str | None = None,
                  split: str = 'val', config: FusionConfig | None = None) -> dict:
    """Offline scene fusion throughput (scenes/s, median over ``repeats``)."""
    cfg = config or FusionConfig()
    out = {}
    sets = {'synthetic': [make_scene(seed + i) for i in range(n_scenes)]}
    if dataset is not None:
        from copad_dataset.layout import list_scenes
        from copad_dataset.reader import read_scene
        ids = list_scenes(dataset, split)[:n_scenes]
        sets['dataset'] = [read_scene(dataset, split, s) for s in ids]
    for name, scenes in sets.items():
        if not scenes:
            continue
        fuse_scene(scenes[0], cfg)                                   # warm-up
        times = []
        for _ in range(repeats):
            gc.collect()
            t0 = time.perf_counter()
            for s in scenes:
                fuse_scene(s, cfg)
            times.append(time.perf_counter() - t0)
        agents = np.mean([len(np.unique(s.vehicle.track_id)) + len(np.unique(s.infrastructure.track_id))
                          for s in scenes])
        out[name] = {'scenes': len(scenes), 'scenes_per_s': float(len(scenes) / np.median(times)),
                     'ms_per_scene': float(1e3 * np.median(times) / len(scenes)),
                     'mean_tracks_per_scene': float(agents)}
    return out


def run_all(quick: bool = False, dataset: str | None = None) -> dict:
    """Both benchmarks (``quick``: fewer frames and scenes, for tests)."""
    frames = 40 if quick else 300
    return {'online': bench_online(frames=frames, warmup=5 if quick else 20),
            'offline': bench_offline(n_scenes=5 if quick else 40, repeats=1 if quick else 3,
                                     dataset=dataset)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='python -m copad_fusion.bench',
                                description='Fusion benchmarks (JSON on stdout).')
    p.add_argument('--quick', action='store_true')
    p.add_argument('--dataset', default=None, help='also time fuse_scene on this dataset root')
    a = p.parse_args(argv)
    print(json.dumps(run_all(a.quick, a.dataset), indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
