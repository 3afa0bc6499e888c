"""Benchmarks of copad-bag for ``make bench``: every function returns a flat dict of figures.

- :func:`bench_convert`: scenes/s of ``convert_dataset`` (no progress bar, into a temp folder).
- :func:`bench_player`: the player's timing error (publish time - deadline) p50/p99 at a rate,
  measured by ``copad-bag play`` itself in a child process on an isolated ROS domain, with no
  subscriber (it measures the scheduler, not the middleware).
- :func:`run`: both, at 1x and 5x.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SAMPLE_BAG = REPO / 'bags' / 'sample' / 'sample.mcap'


def fixture_dataset() -> Path:
    """The real-format fixture of copad_dataset (2 short scenes)."""
    import copad_dataset
    return Path(copad_dataset.__file__).resolve().parents[1] / 'test/fixtures/V2X-Seq-TFD'


def bench_convert(dataset_dir=None, split: str = 'val', repeat: int = 10) -> dict:
    """Convert every scene of ``dataset_dir`` (default: the fixture) ``repeat`` times in one bag."""
    import logging

    from copad_dataset.layout import list_scenes

    from .convert import convert_dataset
    logging.getLogger('copad_dataset').setLevel(logging.ERROR)
    root = Path(dataset_dir) if dataset_dir else fixture_dataset()
    scenes = list_scenes(root, split) * repeat
    with tempfile.TemporaryDirectory(prefix='copad-bag-bench-') as tmp:
        t0 = time.perf_counter()
        res = convert_dataset(root, Path(tmp) / 'bench', split=split, scene_ids=scenes,
                              progress=False)
        dt = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in (Path(tmp) / 'bench').iterdir())
    return {'convert_dataset': f'{root.name}/{split}', 'convert_scenes': len(scenes),
            'convert_messages': res.messages, 'convert_seconds': round(dt, 3),
            'convert_scenes_per_s': round(len(scenes) / dt, 2),
            'convert_bytes_per_scene': int(size / len(scenes))}


def _isolated_env() -> tuple[dict, object]:
    env = dict(os.environ)
    lease = None
    try:
        from copad_testing.isolation import DomainLease, isolated_env
        lease = DomainLease()
        log_dir = Path(tempfile.gettempdir()) / 'copad-bag-bench-log'
        env = isolated_env(lease.domain_id, log_dir)
    except ImportError:
        env.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.setdefault('ROS_LOG_DIR', str(Path(tempfile.gettempdir()) / 'copad-bag-bench-log'))
    return env, lease


def bench_player(rate: float = 1.0, bag_seconds: float = 5.0, bag=None) -> dict:
    """Play ``bag_seconds`` of bag time of ``bag`` (default: the committed sample, else the
    fixture converted) at ``rate``; returns the player's own timing statistics."""
    with tempfile.TemporaryDirectory(prefix='copad-bag-bench-') as tmp:
        if bag is None:
            bag = SAMPLE_BAG
            if not (bag / 'metadata.yaml').is_file():
                from .convert import convert_dataset
                bag = Path(tmp) / 'fixture'
                convert_dataset(fixture_dataset(), bag, progress=False)
        summary = Path(tmp) / 'summary.json'
        env, lease = _isolated_env()
        try:
            proc = subprocess.run(
                [sys.executable, '-m', 'copad_bag.cli', 'play', str(bag), '--rate', str(rate),
                 '--duration', str(bag_seconds), '--summary-json', str(summary), '--linger', '0'],
                env=env, capture_output=True, text=True, timeout=bag_seconds / rate + 60)
        finally:
            if lease is not None:
                lease.close()
        if proc.returncode != 0 or not summary.is_file():
            raise RuntimeError(f'copad-bag play failed ({proc.returncode}): {proc.stderr[-2000:]}')
        s = json.loads(summary.read_text())
    key = f'play_{rate:g}x'
    return {f'{key}_messages': s['published'],
            f'{key}_timing_error_ms_p50': s['timing_error_ms_p50'],
            f'{key}_timing_error_ms_p99': s['timing_error_ms_p99'],
            f'{key}_timing_error_ms_max': s['timing_error_ms_max'],
            f'{key}_wall_s': s['wall_s']}


def run(quick: bool = False, dataset_dir=None) -> dict:
    """All copad-bag figures (``quick``: fewer scenes, shorter replays)."""
    out = bench_convert(dataset_dir, repeat=3 if quick else 10)
    out.update(bench_player(1.0, bag_seconds=2.0 if quick else 5.0))
    out.update(bench_player(5.0, bag_seconds=5.0 if quick else 10.0))
    return out


if __name__ == '__main__':
    import argparse
    p = argparse.ArgumentParser(prog='python -m copad_bag.bench',
                                description='copad-bag benchmarks (JSON on stdout)')
    p.add_argument('--quick', action='store_true', help='fewer scenes, shorter replays')
    p.add_argument('--dataset', help='V2X-Seq-TFD folder to convert (default: the fixture)')
    a = p.parse_args()
    print(json.dumps(run(a.quick, a.dataset), indent=1))
