"""Constant-velocity baseline in the model's output format.

The velocity comes from the last two observed history steps (their actual time gap); the
extrapolation starts at the last observed position and is evaluated at the future steps'
absolute times, so an agent last seen before the final history step is still placed correctly.
An agent seen once stands still. All K modes are equal; probabilities uniform; scale ones.
"""
from __future__ import annotations

import numpy as np


def constant_velocity(positions: np.ndarray, valid: np.ndarray, future_steps: int = 50,
                      num_modes: int = 6):
    """positions (N, T, 2), valid (N, T) -> trajectories (N, K, F, 2), probs (N, K),
    scales (N, K, F, 2). Same frame and dtype family as ``positions`` (float64 out)."""
    pos = np.asarray(positions, np.float64)
    valid = np.asarray(valid, bool)
    n, t, _ = pos.shape
    traj = np.zeros((n, num_modes, future_steps, 2))
    steps = np.arange(t)
    for i in range(n):
        obs = steps[valid[i]]
        if not len(obs):
            continue
        last = obs[-1]
        vel = np.zeros(2)
        if len(obs) >= 2:
            prev = obs[-2]
            vel = (pos[i, last] - pos[i, prev]) / (last - prev)
        ahead = (t - 1 - last) + np.arange(1, future_steps + 1)             # steps past `last`
        traj[i] = pos[i, last] + ahead[:, None] * vel
    probs = np.full((n, num_modes), 1.0 / num_modes)
    return traj, probs, np.ones_like(traj)
