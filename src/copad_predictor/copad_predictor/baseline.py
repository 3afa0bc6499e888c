"""Constant-velocity baseline in the model's output format.

The velocity is a least-squares line fit of position over the last ``fit_steps`` observed
history steps (default 10 = 1 s; ``fit_steps=2`` is the plain two-point difference). Tracked
positions are noisy (tens of cm per step), and a two-point difference at 10 Hz turns that
into metres per second of velocity error; the fit makes the baseline a fair one. The
extrapolation starts at the last observed position and is evaluated at the future steps'
absolute times, so an agent last seen before the final history step is still placed correctly.
An agent seen once stands still. All K modes are equal; probabilities uniform; scale ones.
"""
from __future__ import annotations

import numpy as np


def constant_velocity(positions: np.ndarray, valid: np.ndarray, future_steps: int = 50,
                      num_modes: int = 6, fit_steps: int = 10):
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
        fit = obs[-max(2, fit_steps):]
        vel = np.zeros(2)
        if len(fit) >= 2:
            # slope of x(t), y(t) over the fitted steps [m / step]
            tc = fit - fit.mean()
            vel = (tc[:, None] * (pos[i, fit] - pos[i, fit].mean(axis=0))).sum(0) / (tc ** 2).sum()
        ahead = (t - 1 - last) + np.arange(1, future_steps + 1)             # steps past `last`
        traj[i] = pos[i, last] + ahead[:, None] * vel
    probs = np.full((n, num_modes), 1.0 / num_modes)
    return traj, probs, np.ones_like(traj)
