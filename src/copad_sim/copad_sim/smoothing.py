"""Repairs of two SUMO artefacts that would make the ground truth physically implausible.

1. Position jumps. Vehicles that finish a continuous lane change inside a junction are re-attached
   to the parallel internal lane, whose polyline is parametrised slightly differently: the position
   jumps back or sideways by up to ~0.7 m in one step (a spike of ~70 m/s^2). Persons of the
   striping model jump between stripes (~0.7 m) and, after waiting on a walking area, are placed at
   the start of the crossing, up to ~6 m away. :func:`repair_jumps` detects steps whose displacement
   disagrees with SUMO's own speed and heading and spreads the offset over the preceding steps
   (at least 2 s for vehicles, 1 s for persons, longer for large offsets so that the added speed
   stays below ``ramp_speed``): a waiting person then walks to the crossing while waiting.
2. Heading kinks. SUMO's angle is the direction of the current polyline segment, so it jumps by a
   few degrees at every vertex; the box centre, half a length behind the front, then jumps sideways
   (0.3 m for a bus at a 3 degree kink). :func:`smooth_heading` averages the heading vector over a
   centred 0.5 s window before the centre is computed. SUMO's continuous lane change also starts
   and stops its sideways motion within one step (a lateral impulse of ~12 m/s^2):
   :func:`smooth_path` averages vehicle centres over the same 0.5 s window.
3. Persons move along polylines with abrupt turns at walking areas and their heading flickers while
   they wait. :func:`smooth_person` low-passes the path (centred 1 s moving average) and derives
   heading and speed from it, holding the heading while the person stands.

All functions work on ONE track: consecutive 0.1 s steps of one agent, arrays of length n.
"""
from __future__ import annotations

import numpy as np

#: A step whose displacement misses the expected one by more than this is a jump [m]
#: (0.25 m in 0.1 s: 2.5 m/s of disagreement; real motion stays far below).
JUMP_THRESHOLD_M = 0.25
#: Steps over which a jump's offset is spread (2 s).
RAMP_STEPS = 20
#: Largest speed a repair may add [m/s] (sets the ramp length of large jumps).
RAMP_SPEED = 1.0
#: Person jumps: threshold [m] and shortest ramp [steps].
PERSON_JUMP_THRESHOLD_M = 0.3
PERSON_RAMP_STEPS = 10
#: Heading-smoothing window for vehicles [steps] (0.5 s).
HEADING_WINDOW = 5
#: Largest turn rate of a person's heading [rad/s] (a brisk turn on the spot).
PERSON_MAX_TURN_RATE = 3.0
#: Moving-average window for persons [steps] (1 s).
PERSON_WINDOW = 11
#: Below this speed a person's heading is held [m/s].
PERSON_MIN_SPEED = 0.3


def repair_jumps(xy: np.ndarray, theta: np.ndarray, speed: np.ndarray, dt: float,
                 threshold: float = JUMP_THRESHOLD_M, ramp: int = RAMP_STEPS,
                 ramp_speed: float = RAMP_SPEED) -> np.ndarray:
    """Positions (n, 2) [m] with jumps spread over the steps before each jump.

    The expected displacement of step i -> i+1 is the mean speed [m/s] times ``dt`` [s] along the
    mean heading [rad]. Where the actual displacement differs by more than ``threshold`` [m], the
    rows before the jump are shifted by a linear ramp of that difference (0 at the ramp's start,
    all of it at the row before the jump), so the track joins the post-jump part smoothly. The ramp
    has ``max(ramp, |difference| / (ramp_speed * dt))`` steps; a track that starts within it is
    shifted as a whole.
    """
    xy = np.array(xy, dtype=np.float64, copy=True)
    n = len(xy)
    if n < 2:
        return xy
    mean_th = theta[:-1] + 0.5 * np.angle(np.exp(1j * (theta[1:] - theta[:-1])))
    expected = (0.5 * (speed[:-1] + speed[1:]) * dt)[:, None] * np.stack(
        [np.cos(mean_th), np.sin(mean_th)], axis=-1)
    for i in np.nonzero(np.hypot(*(np.diff(xy, axis=0) - expected).T) > threshold)[0]:
        # Recompute on the repaired track: an earlier repair may have moved row i.
        err = (xy[i + 1] - xy[i]) - expected[i]
        if np.hypot(*err) <= threshold:
            continue
        steps = max(ramp, int(np.ceil(np.hypot(*err) / (ramp_speed * dt))))
        lo = max(0, i - steps + 1)
        w = np.arange(1, i - lo + 2, dtype=np.float64) / (i - lo + 1)
        if lo == 0:
            w = np.ones(i + 1)  # the track starts within the ramp: shift all of it
        xy[lo:i + 1] += w[:, None] * err
    return xy


def _line_pad(x: np.ndarray, half: int) -> np.ndarray:
    """``x`` (n, d) extended by ``half`` rows at each end along the least-squares line through its
    first / last ``2 * half + 1`` rows."""
    m = min(len(x), 2 * half + 1)
    t = np.arange(m, dtype=np.float64)
    out = [x]
    for seg, ext, where in ((x[:m], -np.arange(half, 0, -1.0), 0),
                            (x[-m:], m - 1 + np.arange(1.0, half + 1), 1)):
        coef = np.polyfit(t, seg.reshape(m, -1), 1) if m > 1 else \
            np.stack([np.zeros(seg.reshape(m, -1).shape[1]), seg.reshape(m, -1)[0]])
        pad = (ext[:, None] * coef[0] + coef[1]).reshape(-1, *x.shape[1:])
        out.insert(0 if where == 0 else len(out), pad)
    return np.concatenate(out)


def _moving_average(x: np.ndarray, window: int, pad_ends: bool = False) -> np.ndarray:
    """Centred moving average along axis 0; the window shrinks symmetrically at the ends, or with
    ``pad_ends`` the track is extended along a fitted line so the ends are smoothed as much as
    the middle (a shrinking window passes SUMO's jitter at a track's first and last steps
    through)."""
    if pad_ends and len(x) >= 3:
        half = window // 2
        return _moving_average(_line_pad(x, half), window)[half:half + len(x)]
    n = len(x)
    half = window // 2
    c = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(x, axis=0)])
    idx = np.arange(n)
    h = np.minimum(np.minimum(idx, n - 1 - idx), half)
    return (c[idx + h + 1] - c[idx - h]) / (2 * h + 1)[:, None]


def smooth_heading(theta: np.ndarray, window: int = HEADING_WINDOW) -> np.ndarray:
    """Heading (n,) [rad] averaged as unit vectors over a centred window (shrinking at the ends)."""
    theta = np.asarray(theta, dtype=np.float64)
    if len(theta) < 3:
        return theta.copy()
    u = _moving_average(np.stack([np.cos(theta), np.sin(theta)], axis=-1), window)
    return np.arctan2(u[:, 1], u[:, 0])


def smooth_path(xy: np.ndarray, window: int = HEADING_WINDOW,
                pad_ends: bool = False) -> np.ndarray:
    """Positions (n, 2) [m] averaged over a centred window (shrinking at the ends).

    A centred average keeps straight constant-acceleration motion unbiased; in a turn of radius R it
    cuts the corner by ~(v * window * dt)^2 / (24 R), a few cm at urban speeds.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if len(xy) < 3:
        return xy.copy()
    return _moving_average(xy, window, pad_ends)


def rate_limit_heading(theta: np.ndarray, max_rate: float, dt: float) -> np.ndarray:
    """Heading (n,) [rad] that follows ``theta`` turning at most ``max_rate`` [rad/s]."""
    out = np.empty(len(theta))
    if not len(theta):
        return out
    out[0] = theta[0]
    lim = max_rate * dt
    for k in range(1, len(theta)):
        d = np.angle(np.exp(1j * (theta[k] - out[k - 1])))
        out[k] = out[k - 1] + min(max(d, -lim), lim)
    return np.angle(np.exp(1j * out))


def smooth_person(xy: np.ndarray, theta: np.ndarray, dt: float, window: int = PERSON_WINDOW,
                  pad_ends: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions (n, 2) [m], heading (n,) [rad], speed (n,) [m/s]) of a smoothed person track.

    The heading is the direction of the smoothed velocity, held while the person is slower than
    :data:`PERSON_MIN_SPEED` and turning at most :data:`PERSON_MAX_TURN_RATE`. ``theta`` (SUMO's,
    converted) only seeds it where the person never moves.
    """
    xy = np.asarray(xy, dtype=np.float64)
    n = len(xy)
    if n < 3:
        return xy.copy(), np.asarray(theta, dtype=np.float64).copy(), np.zeros(n)
    s = _moving_average(xy, window, pad_ends)
    v = np.gradient(s, dt, axis=0)
    speed = np.hypot(*v.T)
    moving = speed >= PERSON_MIN_SPEED
    heading = np.arctan2(v[:, 1], v[:, 0])
    if not moving.any():
        return s, np.full(n, float(theta[0])), speed
    # Hold the last moving heading while standing (forward fill, then back fill the start).
    last = np.where(moving, np.arange(n), -1)
    last = np.maximum.accumulate(last)
    first = int(np.argmax(moving))
    last[last < 0] = first
    return s, rate_limit_heading(heading[last], PERSON_MAX_TURN_RATE, dt), speed
