"""Shared tiny simulations (session-scoped, so the whole suite simulates only a few minutes)."""
from __future__ import annotations

import pytest

from copad_sim.generate import GenerateConfig, iter_scenes

#: A tiny configuration: short warm-up, 2 windows per run, so each run is ~50 s of simulation.
TINY = GenerateConfig(seed=7, warmup_s=40.0, windows_per_run=2)


@pytest.fixture(scope='session')
def tiny_cfg() -> GenerateConfig:
    return TINY


@pytest.fixture(scope='session')
def scenes(tiny_cfg):
    """Four in-memory scenes (3 train + 1 val) over the three junctions."""
    return [s for _, s in iter_scenes(tiny_cfg, {'train': 3, 'val': 1})]


@pytest.fixture(scope='session')
def dense_scenes():
    """Two dense scenes at the 4-way junction (many buses and trucks to occlude)."""
    cfg = GenerateConfig(seed=3, warmup_s=60.0, windows_per_run=2, junctions=('4way',),
                         dense=True)
    return [s for _, s in iter_scenes(cfg, {'train': 2})]
