"""Small synthetic cooperative scenes with ground truth, for tests and benchmarks of the fusion.

Not the project's scene synthesizer (that is copad_sim, driven by SUMO); this is a light,
deterministic stand-in so the fusion can be tested and timed without it. Agents follow a
unicycle model (some turning, some accelerating) around an intersection; the vehicle view sees
agents near the ego with occlusion blinking and small noise; the roadside view sees agents near
the roadside unit with larger noise, a calibration offset, pi-flipped headings on some tracks and
occasional id switches. Ground truth rows carry the id each view gave the agent at that row.
"""
from __future__ import annotations

import numpy as np

from copad_dataset.scene import (FUTURE_STEPS, HISTORY_STEPS, STEP_S, HDMap, LaneSegmentData, Scene,
                                 ViewTracks)

_CLASSES = (  # type, sub_type, probability, speed range [m/s], (l, w, h)
    ('VEHICLE', 'CAR', 0.62, (0.0, 14.0), (4.6, 1.9, 1.6)),
    ('VEHICLE', 'BUS', 0.05, (0.0, 10.0), (11.0, 2.6, 3.2)),
    ('VEHICLE', 'TRUCK', 0.05, (0.0, 10.0), (8.0, 2.5, 3.0)),
    ('PEDESTRIAN', 'PEDESTRIAN', 0.15, (0.3, 1.8), (0.6, 0.6, 1.7)),
    ('BICYCLE', 'CYCLIST', 0.10, (1.5, 6.0), (1.8, 0.7, 1.6)),
    ('UNKNOWN', 'UNKNOWN', 0.03, (0.0, 1.0), (1.0, 1.0, 1.0)),
)
#: Map-frame offset of the synthetic intersection (dataset-like magnitudes) [m].
ORIGIN = np.array([419800.0, 4730900.0])


def _view(t, ids, types, subs, tags, pos, size, heading, vel, valid) -> ViewTracks:
    a, s = np.nonzero(valid)
    n = len(a)
    return ViewTracks(
        timestamp=t[s], track_id=ids[a, s].astype('<U32'), obj_type=types[a], sub_type=subs[a],
        tag=tags[a], position=pos[a, s], size=size[a, s], heading=heading[a, s],
        velocity=vel[a, s], vic_tag=np.full(n, '', '<U24'), from_side=np.full(n, '', '<U8'),
        car_side_id=np.full(n, '', '<U32'), road_side_id=np.full(n, '', '<U32')).sorted()


def _visibility(rng, in_range, p_drop, p_back):
    """Markov on/off blinking (N, T) inside the sensor range."""
    n, t = in_range.shape
    on = np.ones((n, t), bool)
    state = rng.random(n) > 0.1
    u = rng.random((n, t))
    for k in range(t):
        state = np.where(state, u[:, k] > p_drop, u[:, k] < p_back)
        on[:, k] = state
    return on & in_range


def make_scene(seed: int = 0, n_agents: int = 50, scene_id: str | None = None, *,
               vehicle_range: float = 55.0, roadside_range: float = 75.0,
               vehicle_pos_std: float = 0.15, roadside_pos_std: float = 0.35,
               roadside_offset=(0.4, -0.3), flip_prob: float = 0.25, id_switch_prob: float = 0.05,
               t0: float = 1626158000.0) -> Scene:
    """A 10 s scene (100 steps) with ``n_agents`` agents; agent 0 is the ego (tag AV)."""
    rng = np.random.default_rng(seed)
    T = HISTORY_STEPS + FUTURE_STEPS
    t = t0 + STEP_S * np.arange(T)
    probs = np.array([c[2] for c in _CLASSES])
    cls = rng.choice(len(_CLASSES), size=n_agents, p=probs / probs.sum())
    cls[0] = 0
    types = np.array([_CLASSES[c][0] for c in cls], dtype='<U24')
    subs = np.array([_CLASSES[c][1] for c in cls], dtype='<U24')
    lo = np.array([_CLASSES[c][3][0] for c in cls])
    hi = np.array([_CLASSES[c][3][1] for c in cls])
    speed0 = lo + (hi - lo) * rng.random(n_agents)
    lwh = np.array([_CLASSES[c][4] for c in cls]) * (0.9 + 0.2 * rng.random((n_agents, 1)))
    # Initial states: agents spread over the intersection area, ego near the centre.
    p0 = rng.uniform(-60.0, 60.0, size=(n_agents, 2))
    p0[0] = (-30.0, -3.0)
    yaw0 = rng.uniform(-np.pi, np.pi, n_agents)
    yaw0[0], speed0[0] = 0.0, 8.0
    yaw_rate = np.where(rng.random(n_agents) < 0.3, rng.uniform(-0.25, 0.25, n_agents), 0.0)
    accel = np.where(rng.random(n_agents) < 0.3, rng.uniform(-1.5, 1.5, n_agents), 0.0)
    pos = np.zeros((n_agents, T, 2))
    yaw = np.zeros((n_agents, T))
    spd = np.zeros((n_agents, T))
    p, y, v = p0.copy(), yaw0.copy(), speed0.copy()
    for k in range(T):
        pos[:, k], yaw[:, k], spd[:, k] = p, y, v
        p = p + STEP_S * v[:, None] * np.stack([np.cos(y), np.sin(y)], axis=1)
        y = y + STEP_S * yaw_rate
        v = np.clip(v + STEP_S * accel, 0.0, hi + 2.0)
    vel = spd[..., None] * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    pos_w = np.concatenate([pos + ORIGIN, np.full((n_agents, T, 1), 0.8)], axis=-1)
    size = np.broadcast_to(lwh[:, None, :], (n_agents, T, 3)).copy()
    heading = (yaw + np.pi) % (2 * np.pi) - np.pi

    # Visibility.
    d_ego = np.linalg.norm(pos - pos[0:1], axis=-1)
    vis_v = _visibility(rng, d_ego <= vehicle_range, 0.03, 0.3)
    vis_v[0] = True                                            # the ego is always in its own view
    d_rsu = np.linalg.norm(pos, axis=-1)
    vis_r = _visibility(rng, d_rsu <= roadside_range, 0.04, 0.3)
    # Tags: the ego and a target agent the vehicle sees at the last history step.
    tags = np.full(n_agents, 'OTHERS', dtype='<U24')
    tags[0] = 'AV'
    cand = np.flatnonzero(vis_v[:, HISTORY_STEPS - 1] & vis_v[:, HISTORY_STEPS:].any(axis=1))
    cand = cand[cand != 0]
    if cand.size:
        tags[cand[0]] = 'TARGET_AGENT'
    # Ids: unrelated integer ranges per view; roadside tracks sometimes switch id mid-scene.
    veh_ids = np.broadcast_to(rng.permutation(np.arange(1000, 1000 + 3 * n_agents))[:n_agents, None],
                              (n_agents, T)).astype(np.int64).copy()
    road_base = rng.permutation(np.arange(5000, 5000 + 3 * n_agents))[:n_agents]
    road_ids = np.broadcast_to(road_base[:, None], (n_agents, T)).astype(np.int64).copy()
    switch = rng.random(n_agents) < id_switch_prob
    at = rng.integers(5, T - 5, n_agents)
    road_ids[switch[:, None] & (np.arange(T)[None] >= at[:, None])] += 100000

    # Vehicle view: small noise.
    pv = pos_w.copy()
    pv[..., :2] += rng.normal(0.0, vehicle_pos_std, pv[..., :2].shape)
    pv[0, :, :2] = pos_w[0, :, :2]                              # the ego pose is localisation
    vv = vel + rng.normal(0.0, 0.3, vel.shape)
    hv = heading + rng.normal(0.0, 0.03, heading.shape)
    vehicle = _view(t, veh_ids, types, subs, tags, pv, size, hv, vv, vis_v)
    # Roadside view: larger noise, a calibration offset, flipped headings, noisier velocity.
    pr = pos_w.copy()
    pr[..., :2] += np.asarray(roadside_offset) + rng.normal(0.0, roadside_pos_std, pr[..., :2].shape)
    vr = vel + rng.normal(0.0, 0.8, vel.shape)
    flip = (rng.random(n_agents) < flip_prob)[:, None] & (rng.random((n_agents, T)) < 0.5)
    hr = (heading + rng.normal(0.0, 0.06, heading.shape) + np.pi * flip + np.pi) % (2 * np.pi) - np.pi
    sr = size * (1.0 + rng.normal(0.0, 0.05, size.shape))
    infrastructure = _view(t, road_ids, types, subs, np.full(n_agents, 'OTHERS', '<U24'), pr, sr,
                           hr, vr, vis_r)
    # Ground truth: every agent at every step, with its per-view ids.
    gt_ids = np.broadcast_to(np.arange(n_agents)[:, None], (n_agents, T))
    all_valid = np.ones((n_agents, T), bool)
    gt = _view(t, gt_ids, types, subs, tags, pos_w, size, heading, vel, all_valid)
    a = gt.track_id.astype(np.int64)
    s = np.rint((gt.timestamp - t0) / STEP_S).astype(np.int64)
    gt.car_side_id = np.where(vis_v[a, s], veh_ids[a, s].astype(str), '').astype('<U32')
    gt.road_side_id = np.where(vis_r[a, s], road_ids[a, s].astype(str), '').astype('<U32')
    gt.from_side = np.full(len(gt), 'gt', '<U8')

    # A simple cross-shaped lane map around the intersection (for map-bounds checks).
    lanes = {}
    for i, (a0, a1) in enumerate((((-100, -2), (100, -2)), ((100, 2), (-100, 2)),
                                 ((-2, 100), (-2, -100)), ((2, -100), (2, 100)))):
        lanes[str(i)] = LaneSegmentData(lane_id=str(i), centerline=np.array([a0, a1], float) + ORIGIN)
    sid = scene_id if scene_id is not None else str(10000 + seed)
    return Scene(scene_id=sid, split='val', intersect_id='yizhuang#4-1_po', vehicle=vehicle,
                 infrastructure=infrastructure, ground_truth=gt,
                 hd_map=HDMap(map_id='hdmap4', lanes=lanes),
                 origin=pos_w[0, HISTORY_STEPS - 1, :2].copy())


def make_view(track_ids, steps, positions, *, t0: float = 1626158000.0, obj_type='VEHICLE',
              sub_type='CAR', tag='OTHERS', size=(4.5, 1.9, 1.6), heading=0.0,
              velocity=(0.0, 0.0), z: float = 0.8) -> ViewTracks:
    """A view from per-row arrays (hand-made test scenes): track_ids (R,), steps (R,) grid step
    indices, positions (R, 2) [m]; the other fields broadcast per row (scalars or (R, ...))."""
    ids = np.asarray(track_ids).astype(str).astype('<U32')
    r = len(ids)
    steps = np.asarray(steps, dtype=np.int64)
    pos = np.asarray(positions, dtype=np.float64).reshape(r, 2)

    def b(v, shape, dtype):
        return np.broadcast_to(np.asarray(v, dtype=dtype), shape).copy()
    return ViewTracks(
        timestamp=t0 + STEP_S * steps, track_id=ids, obj_type=b(obj_type, (r,), '<U24'),
        sub_type=b(sub_type, (r,), '<U24'), tag=b(tag, (r,), '<U24'),
        position=np.concatenate([pos, np.full((r, 1), z)], axis=1), size=b(size, (r, 3), float),
        heading=b(heading, (r,), float), velocity=b(velocity, (r, 2), float),
        vic_tag=np.full(r, '', '<U24'), from_side=np.full(r, '', '<U8'),
        car_side_id=np.full(r, '', '<U32'), road_side_id=np.full(r, '', '<U32')).sorted()
