"""Frame-by-frame prediction of a fused track stream (ROS-free): what the node runs per frame,
and what offline tools replay over a recorded stream (one implementation for both).

:class:`LivePredictor` sanitises each fused frame (non-finite fields, duplicate ids, the
per-frame cap), keeps the 5 s :class:`~copad_predictor.history.AgentHistory`, and predicts the
newest frame with a :class:`~copad_predictor.inference.Forecaster`; output modes are ordered by
decreasing probability and the probabilities renormalised in float32 so they sum to 1.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from copad_msgs_py.arrays import PredictionArrays, TrackArrays
from copad_predictor.history import AgentHistory
from copad_predictor.inference import Forecaster

STEP_NS = 100_000_000


@dataclass
class FrameReport:
    accepted: bool          # the frame went into the history
    dropped_tracks: int     # tracks removed by sanitising
    reset: bool             # stamps went backwards: history reset first
    problem: str = ''


class LivePredictor:
    def __init__(self, forecaster: Forecaster, *, max_agents: int = 256, drop_after_s: float = 5.0,
                 min_history_steps: int = 2, frame_id: str = 'map'):
        self.forecaster = forecaster
        self.history = AgentHistory(max_agents=max_agents, drop_after_s=drop_after_s)
        self.max_agents = max_agents
        self.min_history_steps = min_history_steps
        self.frame_id = frame_id

    def add_frame(self, a: TrackArrays) -> FrameReport:
        """Sanitise and store one fused frame."""
        finite = (np.isfinite(a.position[:, :2]).all(1) & np.isfinite(a.heading)
                  & np.isfinite(a.velocity[:, :2]).all(1))
        _, first = np.unique(a.id, return_index=True)
        unique = np.zeros(len(a), bool)
        unique[first] = True
        keep = np.flatnonzero(finite & unique)[:self.max_agents]
        dropped = len(a) - len(keep)
        problem = (f'dropped {dropped} of {len(a)} fused tracks (non-finite, duplicate id or over '
                   f'max_agents={self.max_agents})') if dropped else ''
        k = a.take(keep)
        went_forward = self.history.add_frame(k.stamp_ns, k.id, k.position, k.heading, k.velocity,
                                              k.type, k.sub_type)
        return FrameReport(True, dropped, not went_forward, problem)

    def predict(self, lanes=None, lights: dict | None = None, snapshot=None):
        """Predict the agents of the newest frame (or of ``snapshot``).

        Returns (PredictionArrays, fallback_reason)."""
        if snapshot is None:
            # The model sees every buffered agent (those no longer in the newest frame were
            # neighbours at their steps) and predicts the active ones.
            full = self.history.snapshot()
            active = self.active_mask(full)
            snap = full.with_min_history(self.min_history_steps)
            result = self.forecaster.predict(full, lanes, lights or {}, active=active)
        else:
            snap = snapshot
            result = self.forecaster.predict(snap, lanes, lights or {})
        order = np.argsort(-result.probabilities, axis=1, kind='stable')
        probs = np.take_along_axis(result.probabilities, order, 1).astype(np.float32)
        if len(probs):
            probs = probs / probs.sum(axis=1, keepdims=True)
        traj = np.take_along_axis(result.trajectories, order[:, :, None, None], 1)
        scales = (np.take_along_axis(result.scales, order[:, :, None, None], 1)
                  if result.scales is not None else None)
        out = PredictionArrays(stamp_ns=snap.stamp_ns, frame_id=self.frame_id,
                               time_step_ns=STEP_NS, model=result.model, track_id=snap.track_id,
                               type=snap.type, sub_type=snap.sub_type, probability=probs,
                               positions=traj, scales=scales)
        return out, result.fallback_reason

    def snapshot(self):
        return self.history.snapshot().with_min_history(self.min_history_steps)

    def active_mask(self, full) -> np.ndarray:
        """The agents of ``full`` that get a prediction (the rule of ``with_min_history``)."""
        return (full.valid.sum(axis=1) >= self.min_history_steps) & full.valid[:, -1]


def replay(frames: list[TrackArrays], forecaster: Forecaster, lanes=None, **kwargs
           ) -> list[PredictionArrays]:
    """Predict every frame of a recorded fused stream, as the node would (no skipping)."""
    live = LivePredictor(forecaster, **kwargs)
    out = []
    for frame in frames:
        live.add_frame(frame)
        out.append(live.predict(lanes)[0])
    return out
