"""Heading arithmetic: wrapping, differences modulo pi, and un-flipping pi-ambiguous headings.

Roadside trackers of DAIR-V2X-Seq sometimes report a box heading flipped by pi (the box is
symmetric). Comparisons between sources therefore use the difference modulo pi, and roadside
headings are un-flipped before output: a heading is turned by pi when it points against the
direction of motion (speed >= ``min_speed``) or, for slow steps, against the track's previous
(already corrected) heading.
"""
from __future__ import annotations

import numpy as np


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def heading_diff_mod_pi(a, b):
    """|a - b| modulo pi, in [0, pi/2] (broadcasting). A box flipped by pi has difference 0."""
    d = np.abs((np.asarray(a) - np.asarray(b)) % np.pi)
    return np.minimum(d, np.pi - d)


def align_mod_pi(heading, reference):
    """``heading`` or ``heading + pi``, whichever is closer to ``reference``; result in [-pi, pi)."""
    heading = np.asarray(heading, dtype=np.float64)
    flip = np.abs(wrap_angle(heading - reference)) > np.pi / 2
    return wrap_angle(heading + np.pi * flip)


def unflip_headings(heading, velocity, min_speed: float = 1.0):
    """Per-row un-flip against the velocity direction (rows slower than ``min_speed`` unchanged).

    heading (M,) [rad], velocity (M, 2) [m/s] -> (M,) headings in [-pi, pi).
    """
    heading = np.asarray(heading, dtype=np.float64)
    velocity = np.asarray(velocity, dtype=np.float64)
    fast = np.hypot(velocity[..., 0], velocity[..., 1]) >= min_speed
    course = np.arctan2(velocity[..., 1], velocity[..., 0])
    out = np.where(fast, align_mod_pi(heading, course), wrap_angle(heading))
    return out


def unflip_grid(heading, velocity, valid, min_speed: float = 1.0):
    """Un-flip headings of N tracks on a T-step grid, vectorised over tracks and steps.

    heading (N, T), velocity (N, T, 2), valid (N, T) bool -> (N, T) corrected headings.
    Fast steps (speed >= min_speed) are aligned with the velocity direction. Slow steps are aligned
    with the heading of the nearest earlier fast step (else the nearest later one); a track with no
    fast step at all is made self-consistent with its first valid heading.
    """
    heading = np.asarray(heading, dtype=np.float64)
    n, t = heading.shape
    fast_h = unflip_headings(heading, velocity, min_speed)
    speed = np.hypot(velocity[..., 0], velocity[..., 1])
    fast = valid & (speed >= min_speed)
    steps = np.broadcast_to(np.arange(t), (n, t))
    # Index of the last fast step <= t (forward fill) and of the next fast step >= t (backward fill).
    last = np.maximum.accumulate(np.where(fast, steps, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(fast, steps, t)[:, ::-1], axis=1)[:, ::-1]
    first_valid = np.argmax(valid, axis=1)                                 # (N,)
    ref_idx = np.where(last >= 0, last, np.where(nxt < t, nxt, first_valid[:, None]))
    ref = np.take_along_axis(np.where(fast, fast_h, heading), ref_idx, axis=1)
    out = np.where(fast, fast_h, align_mod_pi(heading, ref))
    return np.where(valid, out, heading)
