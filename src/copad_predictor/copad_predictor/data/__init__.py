"""Scene -> model tensors: preprocessing, cache, dataset, collate, inputs from live histories."""
from .batch import Batch, collate
from .features import build_inputs_from_histories
from .preprocess import scene_to_sample

__all__ = ['Batch', 'collate', 'build_inputs_from_histories', 'scene_to_sample']
