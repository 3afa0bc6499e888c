"""Live inference for the node (ROS-free): a checkpoint or the constant-velocity fallback,
applied to an :class:`~copad_predictor.history.HistorySnapshot`."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from copad_predictor.baseline import constant_velocity

#: The checkpoint shipped with the package (see MODEL_CARD.md).
SHIPPED_CHECKPOINT = Path(__file__).resolve().parent / 'checkpoints' / 'copad_sim.pt'
FUTURE_STEPS = 50
NUM_MODES = 6


@dataclass
class ForecastResult:
    trajectories: np.ndarray        # (N, K, F, 2) float64 world frame
    probabilities: np.ndarray       # (N, K)
    scales: np.ndarray | None       # (N, K, F, 2) or None
    model: str                      # e.g. 'copad:copad_sim.pt' or 'constant_velocity'
    fallback_reason: str = ''       # set when the model failed on this frame


class Forecaster:
    """Predicts every agent of a snapshot; falls back to constant velocity, and says why."""

    def __init__(self, checkpoint: str | None = '', device: str = 'cpu', num_threads: int = 2):
        self.model = self.cfg = None
        self.problem = ''
        path = SHIPPED_CHECKPOINT if checkpoint in ('', None) else Path(checkpoint)
        if checkpoint == 'none':
            self.problem = 'no checkpoint configured'
        elif not path.exists():
            self.problem = f'checkpoint {path} not found'
        else:
            try:
                import torch

                from copad_predictor.checkpoint import load_model
                torch.set_num_threads(int(num_threads))
                self.model, self.cfg, _ = load_model(path, map_location=device)
                self.path = path
            except Exception as exc:  # noqa: BLE001 - any load failure -> fallback, reported
                self.problem = f'checkpoint {path} failed to load: {exc}'
                self.model = None
        self.name = f'copad:{path.name}' if self.model is not None else 'constant_velocity'

    @property
    def is_fallback(self) -> bool:
        return self.model is None

    def predict(self, snap, lanes, lights: dict) -> ForecastResult:
        n = len(snap)
        if n == 0:
            empty = np.zeros((0, NUM_MODES, FUTURE_STEPS, 2))
            return ForecastResult(empty, np.zeros((0, NUM_MODES)), None, self.name)
        if self.model is not None:
            try:
                return self._model_predict(snap, lanes, lights)
            except Exception as exc:  # noqa: BLE001
                reason = f'{type(exc).__name__}: {exc}'
                return self._cv(snap, reason)
        return self._cv(snap)

    def _cv(self, snap, reason: str = '') -> ForecastResult:
        traj, probs, _ = constant_velocity(snap.position, snap.valid, FUTURE_STEPS, NUM_MODES)
        return ForecastResult(traj, probs, None, 'constant_velocity', reason)

    def _model_predict(self, snap, lanes, lights) -> ForecastResult:
        from copad_predictor.data.features import build_inputs_from_histories
        from copad_predictor.predict import predict
        ids = [str(i) for i in snap.track_id.tolist()]
        origin = snap.position[:, -1][snap.valid[:, -1]].mean(axis=0)
        batch = build_inputs_from_histories(ids, snap.type.astype(np.int64), snap.position,
                                            snap.valid, snap.heading, lanes or [], lights, origin,
                                            self.cfg)
        pred = predict(self.model, batch)
        kept = batch.meta[0]['agent_ids']
        if kept != ids:
            raise RuntimeError(f'model input kept {len(kept)} of {len(ids)} agents')
        return ForecastResult(pred.trajectories, pred.probabilities, pred.scales, self.name)
