"""Sensor models of the two views: the automated vehicle (AV) and the roadside unit (RSU).

Both turn the noise-free truth of a scene window (:class:`Truth`, N agents x T steps) into what a
perception + tracking stack would report: which agents are detected at each step, under which track
id, with which noisy box and velocity.

Visibility
    An agent is a candidate when its centre is within the sensor's range. It is visible when at
    least one of five rays, from the sensor to the agent's centre and to its four corners, is not
    blocked by another agent's box (:func:`rays_blocked`, vectorised over rays x boxes).
    - AV: every other agent occludes (2-D boxes; the sensor sits at the AV's centre).
    - RSU: a pole at the junction centre; only tall vehicles (height > ``occluder_min_height_m``,
      i.e. trucks and buses) occlude, and in 2.5-D: a ray from the pole top to the target's top is
      blocked only where it runs through an occluder's box below that occluder's roof.
Detection
    A visible agent is missed at random with a probability growing from ``p_miss_near`` at 0 m to
    ``p_miss_far`` at full range (quadratically); the scored agents' futures can be exempted.
Track ids
    Numeric strings from a per-view range (AV: 100000-499999, RSU: 500000-999999), so ids of the
    two views never coincide. An agent keeps its id across short gaps; after a gap longer than
    ``id_gap_steps`` steps (0.5 s) it gets a new id, as a tracker that lost it would give.
Noise
    Position and heading noise are AR(1) in time per agent (correlation ``noise_corr`` per step,
    like the smooth errors of a tracker) with a standard deviation growing linearly with distance;
    velocity noise is white. Box sizes get a per-track relative error.
    RSU only: the heading is flipped by pi on a fraction ``p_flip`` of the rows, and its velocities
    are biased (scaled by ``vel_scale`` and rotated by ``vel_rot_rad``), the dataset's known quirks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .conventions import heading_velocity, wrap_angle


#: Farther than a target's distance plus this, a box cannot block a ray to it [m]
#: (half the diagonal of the longest box, a 12 m bus).
OCCLUDER_REACH_M = 7.0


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
    #: (N, T, 2) velocity of the box centre [m/s] where the simulation recorded it (realistic
    #: profile); None: speed along the heading.
    vel: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.valid.shape

    @property
    def velocity(self) -> np.ndarray:
        """(N, T, 2) true velocity [m/s]: the centre's, else speed along the heading."""
        if self.vel is not None:
            return self.vel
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
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    boxes = np.asarray(boxes, dtype=np.float64)
    c, s = np.cos(boxes[:, 2])[None, :], np.sin(boxes[:, 2])[None, :]
    bx, by = boxes[None, :, 0], boxes[None, :, 1]
    hx, hy = 0.5 * boxes[None, :, 3], 0.5 * boxes[None, :, 4]
    # Segment ends in each box's frame, (S, B) per component.
    dx0, dy0 = p0[:, 0:1] - bx, p0[:, 1:2] - by
    dx1, dy1 = p1[:, 0:1] - bx, p1[:, 1:2] - by
    ax, ay = dx0 * c + dy0 * s, -dx0 * s + dy0 * c
    ex, ey = dx1 * c + dy1 * s - ax, -dx1 * s + dy1 * c - ay

    def slab(a, d, h):
        """Entry and exit parameters of the segment through |coordinate| < h."""
        with np.errstate(divide='ignore', invalid='ignore'):
            t1, t2 = (-h - a) / d, (h - a) / d
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        par = d == 0  # parallel to the slab: inside it for all t, or never
        if par.any():
            inside = np.abs(a) < h
            lo = np.where(par, np.where(inside, -np.inf, np.inf), lo)
            hi = np.where(par, np.where(inside, np.inf, -np.inf), hi)
        return lo, hi

    lox, hix = slab(ax, ex, hx)
    loy, hiy = slab(ay, ey, hy)
    t_in = np.maximum(np.maximum(lox, loy), 0.0)
    t_out = np.minimum(np.minimum(hix, hiy), 1.0)
    hit = t_in < t_out
    if box_top is not None:
        z0 = np.asarray(z0, dtype=np.float64)[:, None]
        dz = np.asarray(z1, dtype=np.float64)[:, None] - z0
        t_in_c, t_out_c = np.where(hit, t_in, 0.0), np.where(hit, t_out, 0.0)
        lowest = np.minimum(z0 + dz * t_in_c, z0 + dz * t_out_c)
        hit &= lowest < np.asarray(box_top, dtype=np.float64)[None, :]
    return hit


def visible(sensor_xy: np.ndarray, centre: np.ndarray, heading: np.ndarray, size: np.ndarray,
            occluder: np.ndarray, sensor_z: float | None = None,
            target: np.ndarray | None = None) -> np.ndarray:
    """Line-of-sight visibility of N agents at one time step.

    Args:
        sensor_xy: (2,) sensor position [m].
        centre, heading, size: (N, 2), (N,), (N, 3) agent boxes.
        occluder: (N,) bool, which agents can block rays (an agent never blocks its own rays).
        sensor_z: sensor height above ground [m] for 2.5-D occlusion (rays end at the targets'
            tops, occluders block up to their heights); None for pure 2-D.
        target: (N,) bool, the agents to test (default all); the others come out False.
    Returns:
        (N,) bool: some ray to the centre or a corner is free.
    """
    n = len(centre)
    tgt = np.arange(n) if target is None else np.nonzero(target)[0]
    out = np.zeros(n, bool)
    if not len(tgt):
        return out
    occ = np.nonzero(occluder)[0]
    if not len(occ):
        out[tgt] = True
        return out
    ends = np.concatenate([centre[tgt, None, :],
                           box_corners(centre[tgt], heading[tgt], size[tgt, 0], size[tgt, 1])],
                          axis=1).reshape(-1, 2)                    # (5M, 2)
    boxes = np.column_stack([centre[occ], heading[occ], size[occ, 0], size[occ, 1]])
    start = np.broadcast_to(np.asarray(sensor_xy, dtype=np.float64), ends.shape)
    if sensor_z is None:
        hit = rays_blocked(start, ends, boxes)
    else:
        zt = np.repeat(size[tgt, 2], 5)
        hit = rays_blocked(start, ends, boxes, np.full(len(ends), sensor_z), zt, size[occ, 2])
    # An agent's own box does not block its rays.
    hit &= np.repeat(tgt, 5)[:, None] != occ[None, :]
    out[tgt] = ~hit.any(axis=1).reshape(len(tgt), 5).all(axis=1)
    return out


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


def vehicle_visibility(truth: Truth, av: int, cfg: VehicleSensorConfig
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(distance to the AV (N, T) [m], in range and in line of sight (N, T) bool) of every agent
    but the AV itself (False for it)."""
    n, t = truth.shape
    others = np.ones(n, bool)
    others[av] = False
    dist = np.linalg.norm(truth.xy - truth.xy[av][None], axis=-1)
    cand = truth.valid & others[:, None] & (dist <= cfg.range_m)
    # Only boxes nearer than the farthest target (plus a box's reach) can block: skip the rest.
    near = truth.valid & others[:, None] & (dist <= cfg.range_m + OCCLUDER_REACH_M)
    los = np.zeros((n, t), bool)
    for k in range(t):
        idx = np.nonzero(near[:, k])[0]
        # Everyone but the AV occludes; the sensor sits at the AV's centre.
        los[idx, k] = visible(truth.xy[av, k], truth.xy[idx, k], truth.heading[idx, k],
                              truth.size[idx], np.ones(len(idx), bool), target=cand[idx, k])
    return dist, cand & los


def observe_vehicle(truth: Truth, av: int, cfg: VehicleSensorConfig, rng: np.random.Generator,
                    seen: tuple[np.ndarray, np.ndarray] | None = None,
                    no_miss: np.ndarray | None = None) -> Observation:
    """The AV's view: agent ``av`` is the ego (always 'detected', with small localisation noise);
    others as described in the module docstring.

    Args:
        seen: the result of :func:`vehicle_visibility`, when already computed.
        no_miss: (N, T) bool, cells exempt from random missed detections (the dataset guarantees
            its scored agents a complete future; visibility still applies).
    """
    n, t = truth.shape
    dist, vis = seen if seen is not None else vehicle_visibility(truth, av, cfg)
    miss = _miss(rng, dist, cfg.range_m, cfg.p_miss_near, cfg.p_miss_far)
    if no_miss is not None:
        miss &= ~no_miss
    detected = vis & ~miss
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
    near = truth.valid & (dist <= cfg.range_m + OCCLUDER_REACH_M)
    los = np.zeros((n, t), bool)
    for k in range(t):
        idx = np.nonzero(near[:, k])[0]
        los[idx, k] = visible(pole_xy, truth.xy[idx, k], truth.heading[idx, k], truth.size[idx],
                              tall[idx], sensor_z=cfg.pole_height_m, target=cand[idx, k])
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
