"""Tiny synthetic scenes (in the project's Scene form) for tests, smoke runs and benchmarks.

Not a simulator (that is copad_sim): agents drive along the straight lanes of a grid-like
intersection with constant speed and a small constant yaw rate; the vehicle view sees them with
small noise and dropouts, the roadside view with larger noise, other ids and flipped headings.
Coordinates carry a realistic large offset so the float64 -> float32 path is exercised.
"""
from __future__ import annotations

import numpy as np

from copad_dataset.scene import (FUTURE_STEPS, HISTORY_STEPS, STEP_S, HDMap, LaneSegmentData,
                                 Scene, TrafficLights, ViewTracks)

WORLD_OFFSET = np.array([419800.0, 4730900.0])


def grid_map(extent: float = 100.0, spacing: float = 3.5, lanes_per_side: int = 2,
             piece: float = 40.0, map_id: str = 'hdmap4') -> HDMap:
    """Horizontal and vertical straight lanes (both directions) through the origin, cut into
    ``piece``-long lanes; pieces near the centre are intersection lanes."""
    lanes = {}
    offsets = [spacing * (k + 0.5) for k in range(lanes_per_side)]
    edges = np.arange(-extent, extent + 1e-6, piece)
    for axis in ('h', 'v'):
        for sign in (1, -1):
            for off in offsets:
                for a, b in zip(edges[:-1], edges[1:]):
                    s = np.linspace(a, b, 5) if sign > 0 else np.linspace(b, a, 5)
                    if axis == 'h':
                        pts = np.stack((s, np.full_like(s, -sign * off)), axis=1)
                    else:
                        pts = np.stack((np.full_like(s, sign * off), s), axis=1)
                    lid = f'{axis}{sign:+d}_{off:.1f}_{a:.0f}'
                    centre = 0.5 * (a + b)
                    lanes[lid] = LaneSegmentData(
                        lane_id=lid, centerline=pts + WORLD_OFFSET,
                        is_intersection=abs(centre) < 25, turn_direction='NONE',
                        has_traffic_control=abs(centre) < 45)
    return HDMap(map_id=map_id, lanes=lanes)


def _rows(ids, pos, heading, vel, valid, tags, types, ts, **extra) -> ViewTracks:
    n, t = valid.shape
    a, s = np.nonzero(valid)
    r = len(a)
    z = lambda dtype='<U32': np.full(r, '', dtype=dtype)  # noqa: E731
    pos3 = np.concatenate((pos[a, s], np.zeros((r, 1))), axis=1)
    vt = ViewTracks(
        timestamp=ts[s], track_id=np.asarray(ids)[a].astype('<U32'),
        obj_type=np.asarray(types)[a].astype('<U24'), sub_type=np.full(r, 'CAR', '<U24'),
        tag=np.asarray(tags)[a].astype('<U24'), position=pos3,
        size=np.tile([4.5, 1.8, 1.5], (r, 1)), heading=heading[a, s], velocity=vel[a, s],
        vic_tag=z('<U24'), from_side=z('<U8'), car_side_id=z(), road_side_id=z())
    for k, v in extra.items():
        setattr(vt, k, np.asarray(v)[a, s].astype("<U32"))
    return vt.sorted()


def make_scene(num_agents: int = 6, seed: int = 0, scene_id: str = 's0', split: str = 'train',
               roadside: bool = True, with_map: bool = True, with_lights: bool = True,
               dropout: float = 0.05, noise: float = 0.05, roadside_noise: float = 0.3,
               t0: float = 1_600_000_000.0) -> Scene:
    """A scene of ``num_agents`` agents (agent 0 = AV, agent 1 = TARGET_AGENT)."""
    rng = np.random.default_rng(seed)
    steps = HISTORY_STEPS + FUTURE_STEPS
    ts = t0 + STEP_S * np.arange(steps)
    tt = STEP_S * (np.arange(steps) - (HISTORY_STEPS - 1))          # 0 at the last history step
    n = num_agents
    # Start on a lane of the grid map, drive along it with a small yaw rate.
    axis = rng.integers(0, 2, n)
    sign = rng.choice([-1, 1], n)
    off = rng.choice([1.75, 5.25], n)
    along = rng.uniform(-30, 30, n)
    speed = rng.uniform(2.0, 12.0, n)
    yaw_rate = rng.normal(0.0, 0.05, n)
    axis[0], sign[0], off[0], along[0], speed[0], yaw_rate[0] = 0, 1, 1.75, 0.0, 8.0, 0.0
    h0 = np.where(axis == 0, np.where(sign > 0, 0.0, np.pi), np.where(sign > 0, np.pi / 2,
                                                                      -np.pi / 2))
    heading = h0[:, None] + yaw_rate[:, None] * tt[None]
    # Integrate velocity from the position at tt = 0.
    p0 = np.where(axis[:, None] == 0, np.stack((along * sign, -sign * off), 1),
                  np.stack((sign * off, along * sign), 1))
    dx = np.cumsum(speed[:, None] * np.cos(heading) * STEP_S, axis=1)
    dy = np.cumsum(speed[:, None] * np.sin(heading) * STEP_S, axis=1)
    i0 = HISTORY_STEPS - 1
    pos = np.stack((dx - dx[:, i0:i0 + 1], dy - dy[:, i0:i0 + 1]), -1) + p0[:, None] + WORLD_OFFSET
    vel = np.stack((speed[:, None] * np.cos(heading), speed[:, None] * np.sin(heading)), -1)

    tags = np.array(['AV', 'TARGET_AGENT'] + ['OTHERS'] * max(0, n - 2))[:n]
    types = np.array(['VEHICLE'] * n)
    ids = np.array([str(100 + i) for i in range(n)])
    # Vehicle view: noise + dropouts, AV and target always seen.
    vvalid = rng.random((n, steps)) > dropout
    vvalid[:2] = True
    vpos = pos + rng.normal(0, noise, pos.shape)
    vehicle = _rows(ids, vpos, heading, vel, vvalid, tags, types, ts)
    scene = Scene(scene_id=scene_id, split=split, intersect_id='yizhuang#4-1_po', vehicle=vehicle)
    car_side = np.where(vvalid, ids[:, None], '')
    road_side = np.full((n, steps), '', dtype='<U32')
    if roadside:
        rvalid = rng.random((n, steps)) > 2 * dropout
        rvalid[0] = rng.random(steps) > 0.5
        rids = np.array([str(900 + i) for i in range(n)])
        flip = np.where(rng.random((n, steps)) < 0.2, np.pi, 0.0)
        rpos = pos + rng.normal(0, roadside_noise, pos.shape)
        scene.infrastructure = _rows(rids, rpos, heading + flip, vel, rvalid,
                                     ['OTHERS'] * n, types, ts)
        road_side = np.where(rvalid, rids[:, None], '')
    truth_ids = np.array([f'true{i}' for i in range(n)])
    scene.ground_truth = _rows(truth_ids, pos, heading, vel, np.ones((n, steps), bool), tags,
                               types, ts, car_side_id=car_side, road_side_id=road_side)
    if with_map:
        scene.hd_map = grid_map()
    if with_lights and with_map:
        lane_ids = [k for k, v in scene.hd_map.lanes.items() if v.has_traffic_control][:4]
        k = len(lane_ids)
        hist = ts[:HISTORY_STEPS:10]
        r = len(hist) * k
        colours = np.array(['GREEN', 'RED', 'YELLOW', 'RED'])[:k]
        scene.traffic_lights = TrafficLights(
            timestamp=np.repeat(hist, k), position=np.tile(WORLD_OFFSET, (r, 1)),
            direction=np.zeros(r), lane_id=np.tile(lane_ids, len(hist)).astype('<U32'),
            color=np.stack([np.tile(colours, len(hist))] * 3, axis=1).astype('<U12'),
            remain=np.full((r, 3), 5.0))
    scene.origin = vpos[0, i0].copy()        # as copad_dataset.reader.scene_origin
    return scene
