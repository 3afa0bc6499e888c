"""Sensor models of the two views: the automated vehicle (AV) and the roadside unit (RSU).

Both turn the noise-free truth of a scene window (:class:`Truth`, N agents x T steps) into what a
perception + tracking stack would report: which agents are detected at each step, under which track
id, with which noisy box and velocity.

Visibility
    An agent is a candidate when its centre is within the sensor's range. It is visible when at least
    one of five rays, from the sensor to the agent's centre and to its four corners, is not blocked
    by another agent's box (:func:`rays_blocked`, vectorised over rays x boxes).
    - AV: every other agent occludes (2-D boxes; the sensor sits at the AV's centre).
    - RSU: a pole at the junction centre; only tall vehicles (height > ``occluder_min_height_m``,
      i.e. trucks and buses) occlude, and in 2.5-D: a ray from the pole top to the target's top is
      blocked only where it passes through an occluder lower than the occluder's roof.
Detection
    A visible agent is missed at random with a probability growing from ``p_miss_near`` at 0 m to
    ``p_miss_far`` at full range (quadratically).
Track ids
    Numeric strings from a per-view range (AV: 100000-499999, RSU: 500000-999999), so ids of the
    two views never coincide. An agent keeps its id across short gaps; after a gap longer than
    ``id_gap_steps`` steps (0.5 s) it gets a new id, as a tracker that lost it would give.
Noise
    Position and heading noise are AR(1) in time per agent (correlation ``noise_corr`` per step, like
    the smooth errors of a tracker) with a standard deviation growing linearly with distance;
    velocity noise is white. Box sizes get a per-track relative error.
    RSU only: the heading is flipped by pi on a fraction ``p_flip`` of the rows, and its velocities
    are biased (scaled by ``vel_scale`` and rotated by ``vel_rot_rad``), the dataset's known quirks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .conventions import heading_velocity, wrap_angle


@dataclass(frozen=True)
class VehicleSensorConfig:
    """The AV's perception. Distances [m], angles [rad], speeds [m/s], probabilities per row."""

    range_m: float = 60.0
    pos_sigma_m: float = 0.05          # position noise std at 0 m (per axis)
    pos_sigma_per_m: float = 0.004     # ... plus this per metre of distance
    heading_sigma_rad: float = 0.02
    heading_sigma_per_m: float = 0.001
    vel_sigma: float = 0.15
    size_sigma_rel: float = 0.03
    p_miss_near: float = 0.01
    p_miss_far: float = 0.08
    noise_corr: float = 0.8
    id_gap_steps: int = 5
    self_pos_sigma_m: float = 0.02     # the AV's own localisation noise
    id_base: int = 100000
    id_span: int = 400000


@dataclass(frozen=True)
class RoadsideSensorConfig:
    """The RSU's perception (same units as :class:`VehicleSensorConfig`)."""

    range_m: float = 100.0
    pole_height_m: float = 6.0
    occluder_min_height_m: float = 2.5
    pos_sigma_m: float = 0.10
    pos_sigma_per_m: float = 0.003
    heading_sigma_rad: float = 0.03
    heading_sigma_per_m: float = 0.0005
    vel_sigma: float = 0.3
    size_sigma_rel: float = 0.05
    p_miss_near: float = 0.02
    p_miss_far: float = 0.10
    noise_corr: float = 0.8
    id_gap_steps: int = 5
    p_flip: float = 0.03
    vel_scale: float = 1.06
    vel_rot_rad: float = 0.04
    id_base: int = 500000
    id_span: int = 500000


@dataclass
class Truth:
    """Noise-free agents of one scene window (N agents, T steps); invalid entries are zeros."""

    agent_id: np.ndarray   # (N,) str, true (SUMO) ids
    vclass: np.ndarray     # (N,) str, SUMO vClass
    size: np.ndarray       # (N, 3) length, width, height [m]
    xy: np.ndarray         # (N, T, 2) box centre [m], dataset frame
    heading: np.ndarray    # (N, T) [rad]
    speed: np.ndarray      # (N, T) [m/s]
    valid: np.ndarray      # (N, T) bool

    @property
    def shape(self) -> tuple[int, int]:
        return self.valid.shape

    @property
    def velocity(self) -> np.ndarray:
        """(N, T, 2) true velocity [m/s]: speed along the heading."""
        return heading_velocity(self.speed, self.heading)


@dataclass
class Observation:
    """One view's output for a scene window (same N x T grid as the truth)."""

    detected: np.ndarray   # (N, T) bool
    track_id: np.ndarray   # (N, T) str, '' where not detected
    xy: np.ndarray         # (N, T, 2) [m]
    heading: np.ndarray    # (N, T) [rad]
    velocity: np.ndarray   # (N, T, 2) [m/s]
    size: np.ndarray       # (N, T, 3) [m]


def box_corners(centre: np.ndarray, heading: np.ndarray, length: np.ndarray,
                width: np.ndarray) -> np.ndarray:
    """(..., 4, 2) corners of oriented boxes (centre (..., 2) [m], heading (...) [rad])."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = 0.5 * np.asarray(length), 0.5 * np.asarray(width)
    u = np.stack([c * hl, s * hl], axis=-1)
    v = np.stack([-s * hw, c * hw], axis=-1)
    centre = np.asarray(centre)
    return np.stack([centre + u + v, centre + u - v, centre - u - v, centre - u + v], axis=-2)


def rays_blocked(p0: np.ndarray, p1: np.ndarray, boxes: np.ndarray,
                 z0: np.ndarray | None = None, z1: np.ndarray | None = None,
                 box_top: np.ndarray | None = None) -> np.ndarray:
    """Which segments p0 -> p1 pass through which oriented boxes.

    Args:
        p0, p1: (S, 2) segment ends [m].
        boxes: (B, 5) centre x, centre y, heading [rad], length, width [m].
        z0, z1, box_top: optional heights [m] of the segment ends (S,) and box roofs (B,); with
            them a segment is blocked only where it runs lower than the roof (2.5-D).
    Returns:
        (S, B) bool. A segment that merely touches a box edge is not blocked.
    """
    p0 = np.asarray(p0, dtype=np.float64)[:, None, :]
    p1 = np.asarray(p1, dtype=np.float64)[:, None, :]
    boxes = np.asarray(boxes, dtype=np.float64)
    c, s = np.cos(boxes[:, 2]), np.sin(boxes[:, 2])
    half = 0.5 * boxes[:, 3:5]                                     # (B, 2)

    def local(p):  # into each box's frame: (S, B, 2)
        d = p - boxes[None, :, :2]
        return np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], axis=-1)

    a, b = local(p0), local(p1)
    d = b - a
    with np.errstate(divide='ignore', invalid='ignore'):
        t1 = (-half - a) / d
        t2 = (half - a) / d
    lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
    # Parallel to a slab: inside it for all t, or never.
    par = d == 0
    inside = np.abs(a) < half
    lo = np.where(par, np.where(inside, -np.inf, np.inf), lo)
    hi = np.where(par, np.where(inside, np.inf, -np.inf), hi)
    t_in = np.maximum(np.maximum(lo[..., 0], lo[..., 1]), 0.0)
    t_out = np.minimum(np.minimum(hi[..., 0], hi[..., 1]), 1.0)
    hit = t_in < t_out
    if box_top is not None:
        z0 = np.asarray(z0, dtype=np.float64)[:, None]
        dz = np.asarray(z1, dtype=np.float64)[:, None] - z0
        t_in_c, t_out_c = np.where(hit, t_in, 0.0), np.where(hit, t_out, 0.0)
        lowest = np.minimum(z0 + dz * t_in_c, z0 + dz * t_out_c)
        hit &= lowest < np.asarray(box_top, dtype=np.float64)[None, :]
    return hit


def visible(sensor_xy: np.ndarray, centre: np.ndarray, heading: np.ndarray, size: np.ndarray,
            occluder: np.ndarray, sensor_z: float | None = None) -> np.ndarray:
    """Line-of-sight visibility of N agents at one time step.

    Args:
        sensor_xy: (2,) sensor position [m].
        centre, heading, size: (N, 2), (N,), (N, 3) agent boxes.
        occluder: (N,) bool, which agents can block rays (an agent never blocks its own rays).
        sensor_z: sensor height above ground [m] for 2.5-D occlusion (rays end at the targets'
            tops, occluders block up to their heights); None for pure 2-D.
    Returns:
        (N,) bool: some ray to the centre or a corner is free.
    """
    n = len(centre)
    if n == 0:
        return np.zeros(0, bool)
    ends = np.concatenate([centre[:, None, :], box_corners(centre, heading, size[:, 0], size[:, 1])],
                          axis=1).reshape(-1, 2)                    # (5N, 2)
    occ = np.nonzero(occluder)[0]
    if len(occ) == 0:
        return np.ones(n, bool)
    boxes = np.column_stack([centre[occ], heading[occ], size[occ, 0], size[occ, 1]])
    start = np.broadcast_to(np.asarray(sensor_xy, dtype=np.float64), ends.shape)
    if sensor_z is None:
        hit = rays_blocked(start, ends, boxes)
    else:
        zt = np.repeat(size[:, 2], 5)
        hit = rays_blocked(start, ends, boxes, np.full(len(ends), sensor_z), zt, size[occ, 2])
    # An agent's own box does not block its rays.
    own = np.repeat(np.arange(n), 5)[:, None] == occ[None, :]
    blocked = (hit & ~own).any(axis=1).reshape(n, 5)
    return ~blocked.all(axis=1)


def assign_ids(detected: np.ndarray, gap_steps: int, first_id: int) -> np.ndarray:
    """(N, T) numeric-string track ids ('' where not detected).

    A new id starts at an agent's first detection and after every gap of more than ``gap_steps``
    undetected steps. Ids are handed out in order of track start (then agent index), from
    ``first_id`` upwards.
    """
    n, t = detected.shape
    starts = []  # (start step, agent, end step exclusive)
    for i in range(n):
        steps = np.nonzero(detected[i])[0]
        if not len(steps):
            continue
        brk = np.nonzero(np.diff(steps) > gap_steps + 1)[0]
        seg_start = np.concatenate([[steps[0]], steps[brk + 1]])
        seg_end = np.concatenate([steps[brk] + 1, [steps[-1] + 1]])
        starts += [(int(a), i, int(b)) for a, b in zip(seg_start, seg_end)]
    out = np.full((n, t), '', dtype='<U32')
    for k, (a, i, b) in enumerate(sorted(starts)):
        seg = np.arange(a, b)
        seg = seg[detected[i, a:b]]
        out[i, seg] = str(first_id + k)
    return out


def _ar1(rng: np.random.Generator, shape: tuple[int, ...], rho: float) -> np.ndarray:
    """Unit-variance AR(1) noise along axis 1 of ``shape`` (N, T, ...)."""
    white = rng.standard_normal(shape)
    out = np.empty(shape)
    out[:, 0] = white[:, 0]
    k = np.sqrt(1.0 - rho * rho)
    for t in range(1, shape[1]):
        out[:, t] = rho * out[:, t - 1] + k * white[:, t]
    return out


def _miss(rng, dist, range_m, p_near, p_far):
    p = p_near + (p_far - p_near) * np.clip(dist / range_m, 0.0, 1.0) ** 2
    return rng.random(dist.shape) < p


def _noisy(truth: Truth, detected: np.ndarray, ids: np.ndarray, dist: np.ndarray, cfg,
           rng: np.random.Generator) -> Observation:
    n, t = truth.shape
    pos_sd = cfg.pos_sigma_m + cfg.pos_sigma_per_m * dist
    head_sd = cfg.heading_sigma_rad + cfg.heading_sigma_per_m * dist
    xy = truth.xy + _ar1(rng, (n, t, 2), cfg.noise_corr) * pos_sd[..., None]
    heading = truth.heading + _ar1(rng, (n, t), cfg.noise_corr) * head_sd
    vel = truth.velocity + rng.standard_normal((n, t, 2)) * cfg.vel_sigma
    # One relative size error per track id.
    uniq, inv = np.unique(ids, return_inverse=True)
    scale = 1.0 + cfg.size_sigma_rel * rng.standard_normal((len(uniq), 3))
    size = truth.size[:, None, :] * scale[inv.reshape(n, t)]
    obs = Observation(detected=detected, track_id=ids, xy=xy, heading=wrap_angle(heading),
                      velocity=vel, size=size)
    for arr in (obs.xy, obs.heading, obs.velocity, obs.size):
        arr[~detected] = 0.0
    return obs


def observe_vehicle(truth: Truth, av: int, cfg: VehicleSensorConfig,
                    rng: np.random.Generator) -> Observation:
    """The AV's view: agent ``av`` is the ego (always 'detected', with small localisation noise);
    others as described in the module docstring."""
    n, t = truth.shape
    others = np.ones(n, bool)
    others[av] = False
    dist = np.linalg.norm(truth.xy - truth.xy[av][None], axis=-1)
    cand = truth.valid & others[:, None] & (dist <= cfg.range_m)
    los = np.zeros((n, t), bool)
    for k in range(t):
        present = truth.valid[:, k]
        idx = np.nonzero(present)[0]
        occl = others[idx]   # everyone but the AV occludes
        vis = visible(truth.xy[av, k], truth.xy[idx, k], truth.heading[idx, k], truth.size[idx],
                      occl)
        los[idx, k] = vis
    detected = cand & los & ~_miss(rng, dist, cfg.range_m, cfg.p_miss_near, cfg.p_miss_far)
    detected[av] = truth.valid[av]
    first = cfg.id_base + int(rng.integers(0, cfg.id_span // 2))
    ids = assign_ids(detected, cfg.id_gap_steps, first)
    obs = _noisy(truth, detected, ids, dist, cfg, rng)
    # The ego's own state comes from localisation, not perception: much smaller errors.
    obs.xy[av] = truth.xy[av] + rng.standard_normal((t, 2)) * cfg.self_pos_sigma_m
    obs.heading[av] = wrap_angle(truth.heading[av] + rng.standard_normal(t) * 0.005)
    obs.velocity[av] = truth.velocity[av] + rng.standard_normal((t, 2)) * 0.05
    obs.size[av] = truth.size[av]
    for arr in (obs.xy, obs.heading, obs.velocity, obs.size):
        arr[~detected] = 0.0
    return obs


def observe_roadside(truth: Truth, pole_xy: np.ndarray, cfg: RoadsideSensorConfig,
                     rng: np.random.Generator) -> Observation:
    """The RSU's view from a pole at ``pole_xy`` (2,) [m]; see the module docstring."""
    n, t = truth.shape
    dist = np.linalg.norm(truth.xy - np.asarray(pole_xy)[None, None], axis=-1)
    cand = truth.valid & (dist <= cfg.range_m)
    tall = truth.size[:, 2] > cfg.occluder_min_height_m
    los = np.zeros((n, t), bool)
    for k in range(t):
        idx = np.nonzero(truth.valid[:, k])[0]
        los[idx, k] = visible(pole_xy, truth.xy[idx, k], truth.heading[idx, k], truth.size[idx],
                              tall[idx], sensor_z=cfg.pole_height_m)
    detected = cand & los & ~_miss(rng, dist, cfg.range_m, cfg.p_miss_near, cfg.p_miss_far)
    first = cfg.id_base + int(rng.integers(0, cfg.id_span // 2))
    ids = assign_ids(detected, cfg.id_gap_steps, first)
    obs = _noisy(truth, detected, ids, dist, cfg, rng)
    flip = rng.random((n, t)) < cfg.p_flip
    obs.heading = np.where(flip & detected, wrap_angle(obs.heading + np.pi), obs.heading)
    c, s = np.cos(cfg.vel_rot_rad), np.sin(cfg.vel_rot_rad)
    v = obs.velocity * cfg.vel_scale
    obs.velocity = np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)
    obs.velocity[~detected] = 0.0
    return obs
