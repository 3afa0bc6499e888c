"""Shared fixtures: tiny synthetic scenes (no synthesizer needed) and tiny configs."""
import numpy as np
import pytest
import torch

from copad_predictor.config import tiny_config
from copad_predictor.data.batch import collate
from copad_predictor.data.preprocess import scene_to_sample
from copad_predictor.synthetic import make_scene

torch.set_num_threads(1)


@pytest.fixture
def scene_factory():
    return make_scene


@pytest.fixture
def tiny():
    return tiny_config


@pytest.fixture
def batch_factory():
    """batch_factory(cfg, scenes=((6, 0), (3, 1))) -> Batch of synthetic scenes."""
    def make(cfg, scenes=((6, 0), (3, 1)), **scene_kw):
        samples = [scene_to_sample(make_scene(n, seed=s, scene_id=f's{s}', **scene_kw), cfg)
                   for n, s in scenes]
        return collate(samples)
    return make


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    np.random.seed(0)
