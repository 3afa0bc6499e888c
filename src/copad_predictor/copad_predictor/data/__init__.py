"""Scene -> model tensors: preprocessing, cache, dataset, collate, inputs from live histories."""
from .batch import Batch, collate

__all__ = ['Batch', 'collate']
