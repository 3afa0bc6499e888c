"""Benchmark of the synthesizer: ``run(n_scenes)`` generates scenes into a temporary folder."""
from __future__ import annotations

import tempfile

from .generate import GenerateConfig, generate


def run(n_scenes: int = 12, dense: bool = False, workers: int = 1, seed: int = 0) -> dict:
    """Generate ``n_scenes`` train scenes (written with copad_dataset.writer, then deleted).

    Returns {'scenes', 'seconds', 'scenes_per_s', 'mean_agents', 'dense', 'workers'}; the time
    covers simulation, sensor models and writing.
    """
    cfg = GenerateConfig(seed=seed, dense=dense)
    with tempfile.TemporaryDirectory(prefix='copad_sim_bench_') as out:
        s = generate(out, cfg, int(n_scenes), 0, workers=workers, progress=False)
    return {'scenes': int(n_scenes), 'seconds': s['seconds'], 'scenes_per_s': s['scenes_per_s'],
            'mean_agents': s['mean_agents'], 'dense': dense, 'workers': workers}


if __name__ == '__main__':
    print(run())
