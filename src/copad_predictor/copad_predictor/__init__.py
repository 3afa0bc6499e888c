"""CoPAD trajectory prediction: PyTorch model, training/evaluation tools and the copad_predictor node.

Public entry points (no ROS here; the node lives in ``copad_predictor.node``):

- :class:`copad_predictor.config.CoPADConfig` - the one config object.
- :class:`copad_predictor.model.CoPAD` - the network; :func:`copad_predictor.loss.copad_loss`.
- :mod:`copad_predictor.data` - Scene -> tensors, dataset, collate, in-memory inputs for the node.
- :func:`copad_predictor.predict.predict` - batch -> world-frame trajectories.
- :mod:`copad_predictor.metrics`, :mod:`copad_predictor.baseline`, :mod:`copad_predictor.checkpoint`.
"""

__version__ = '0.1.0'
#: Bumped whenever the network's structure or the meaning of a config field changes.
MODEL_FORMAT = 2   # 2: step-centric (cacheable) encoder, per-step lights, smooth decoder
