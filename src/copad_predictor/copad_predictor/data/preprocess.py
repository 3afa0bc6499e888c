"""Scene -> sample for each fusion mode of Table II.

Time grid: the scene's 10 Hz grid (``Scene.timestamps()``, as ``copad_fusion`` and
``copad_dataset.reader.scene_origin`` use); the first ``history_steps`` steps are the history, the
next ``future_steps`` the future.

Agents per fusion mode:
- 'none': the vehicle view's tracks seen in the history (one view).
- 'kf':   the tracks of ``copad_fusion.offline.fuse_scene`` (history rows; ids = vehicle-side id
          for matched / vehicle-only tracks, 'inf-<id>' for roadside-only), one view.
- 'ia'/'ic': two views per agent, the vehicle and the roadside history, aligned either by the
          fusion's matching (``view_alignment='fusion'``: ``copad_fusion.offline.fusion_matches``)
          or by a ground-truth-free proximity assignment (``'proximity'``: Hungarian on the mean
          distance over the steps both tracks are observed, gated by ``proximity_gate``).
          Agents = all vehicle tracks + the unmatched roadside tracks ('inf-<id>'); an agent's
          slot in a view it was not seen in stays unobserved.

Targets: ``target_source='vehicle'`` (official): the vehicle-side future of the track's
vehicle-side id (roadside-only agents get no target); ``'ground_truth'``: the noise-free truth of
synthesized scenes (``Scene.ground_truth``) of the true agent behind the track (found through the
truth's car_side_id / road_side_id columns).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from copad_dataset.scene import STEP_S, AgentGrid, Scene, ViewTracks

from ..config import CoPADConfig
from .features import assemble_sample, cached_lane_vectors

ROADSIDE_PREFIX = 'inf-'


def scene_grid(scene: Scene, cfg: CoPADConfig) -> tuple[np.ndarray, np.ndarray]:
    """(history timestamps (T,), future timestamps (F,)) on the scene's 10 Hz grid."""
    ts = scene.timestamps()
    if not len(ts):
        raise ValueError(f'scene {scene.scene_id!r} has no rows')
    t0 = ts[0]
    steps = np.arange(cfg.history_steps + cfg.future_steps)
    grid = t0 + STEP_S * steps
    return grid[:cfg.history_steps], grid[cfg.history_steps:]


def _grid(view: ViewTracks | None, ts: np.ndarray) -> AgentGrid:
    return (view if view is not None else ViewTracks()).to_grid(ts)


def _index(ids) -> dict[str, int]:
    return {str(a): i for i, a in enumerate(ids)}


def lights_at(scene: Scene, t: float, color_index: int = 0) -> dict[str, str]:
    """{lane_id: colour} of the latest traffic-light row at or before ``t`` (+ half a step)."""
    tl = scene.traffic_lights
    if tl is None or not len(tl):
        return {}
    ok = tl.timestamp <= t + 0.5 * STEP_S
    out: dict[str, str] = {}
    order = np.argsort(tl.timestamp[ok], kind='stable')
    lane_ids, colors = tl.lane_id[ok][order], tl.color[ok][order]
    for lid, col in zip(lane_ids, colors):   # later rows overwrite earlier ones
        if str(lid):
            out[str(lid)] = str(col[color_index]).upper()
    return out


def lights_per_step(scene: Scene, ts: np.ndarray, color_index: int = 0) -> list[dict[str, str]]:
    """:func:`lights_at` at every timestamp of ``ts`` (one pass over the rows)."""
    tl = scene.traffic_lights
    if tl is None or not len(tl):
        return [{} for _ in ts]
    order = np.argsort(tl.timestamp, kind='stable')
    stamps, lane_ids, colors = tl.timestamp[order], tl.lane_id[order], tl.color[order]
    out, state, i = [], {}, 0
    for t in ts:
        while i < len(stamps) and stamps[i] <= t + 0.5 * STEP_S:
            if str(lane_ids[i]):
                state[str(lane_ids[i])] = str(colors[i][color_index]).upper()
            i += 1
        out.append(dict(state))
    return out


def _fusion_config(cfg: CoPADConfig):
    from copad_fusion.config import FusionConfig
    return FusionConfig.from_dict(cfg.fusion_config or None)


def proximity_alignment(gv: AgentGrid, gi: AgentGrid, gate: float):
    """Ground-truth-free pairs (vehicle index, roadside index): Hungarian assignment on the mean
    distance over the steps both are observed (pairs never observed together are infeasible)."""
    if not gv.num_agents or not gi.num_agents:
        return np.zeros((0, 2), np.int64)
    both = gv.valid[:, None, :] & gi.valid[None, :, :]                       # (Nv, Ni, T)
    d = np.linalg.norm(gv.position[:, None, :, :2] - gi.position[None, :, :, :2], axis=-1)
    cnt = both.sum(-1)
    mean = np.where(cnt > 0, (d * both).sum(-1) / np.maximum(cnt, 1), np.inf)
    feasible = mean <= gate
    cost = np.where(feasible, mean, 1e6)
    r, c = linear_sum_assignment(cost)
    ok = feasible[r, c]
    return np.stack((r[ok], c[ok]), axis=1).astype(np.int64)


def _targets(scene: Scene, cfg: CoPADConfig, fut_ts, vehicle_ids: list[str],
             roadside_ids: list[str]):
    """(target (N,F,2) world, valid (N,F)) for agents given by their vehicle-side id ('' if none)
    and roadside id ('' if none)."""
    n, f = len(vehicle_ids), len(fut_ts)
    target = np.zeros((n, f, 2))
    valid = np.zeros((n, f), bool)
    if cfg.target_source == 'vehicle':
        g = _grid(scene.vehicle, fut_ts)
        idx = _index(g.track_id)
        for a, vid in enumerate(vehicle_ids):
            j = idx.get(vid) if vid else None
            if j is not None:
                target[a], valid[a] = g.position[j, :, :2], g.valid[j]
        return target, valid
    gt = scene.ground_truth
    if gt is None or not len(gt):
        raise ValueError(f"scene {scene.scene_id!r}: target_source='ground_truth' but the scene "
                         'has no ground truth (synthesized scenes only)')
    car_to_true = {str(c): str(t) for c, t in zip(gt.car_side_id, gt.track_id) if str(c)}
    road_to_true = {str(r): str(t) for r, t in zip(gt.road_side_id, gt.track_id) if str(r)}
    g = _grid(gt, fut_ts)
    idx = _index(g.track_id)
    for a, (vid, rid) in enumerate(zip(vehicle_ids, roadside_ids)):
        true = car_to_true.get(vid) if vid else None
        if true is None and rid:
            true = road_to_true.get(rid)
        j = idx.get(true) if true is not None else None
        if j is not None:
            target[a], valid[a] = g.position[j, :, :2], g.valid[j]
    return target, valid


def scene_to_sample(scene: Scene, cfg: CoPADConfig) -> dict:
    """One scene -> one sample (dict of tensors + meta) for ``cfg.fusion``."""
    hist_ts, fut_ts = scene_grid(scene, cfg)
    t_last = hist_ts[-1]
    origin = np.asarray(scene.origin, np.float64)[:2]
    lights = lights_per_step(scene, hist_ts, cfg.light_color_index)
    lane_vectors = cached_lane_vectors(scene.hd_map, cfg.lane_vector_length)
    meta = {'scene_id': scene.scene_id, 'split': scene.split, 'city': scene.city,
            'intersect_id': scene.intersect_id, 'fusion': cfg.fusion,
            'target_source': cfg.target_source}

    if cfg.fusion in ('none', 'kf'):
        if cfg.fusion == 'none':
            g = _grid(scene.vehicle, hist_ts)
            veh_ids = [str(a) for a in g.track_id]
            road_ids = [''] * g.num_agents
        else:
            from copad_fusion.offline import fuse_scene
            fused = fuse_scene(scene, _fusion_config(cfg))
            fused = fused.take(fused.timestamp <= t_last + 1e-3)
            g = fused.to_grid(hist_ts)
            # Provenance is per row (the source that contributed at that step), so a fused track
            # can start on roadside-only rows: take each track's latest non-empty source id.
            car, road = {}, {}
            for tid, c, r in zip(fused.track_id, fused.car_side_id, fused.road_side_id):
                if str(c):
                    car[str(tid)] = str(c)
                if str(r):
                    road[str(tid)] = str(r)
            veh_ids = [car.get(str(a), '') for a in g.track_id]
            road_ids = [road.get(str(a), '') for a in g.track_id]
        ids = [str(a) for a in g.track_id]
        views = ([g.position[..., :2]], [g.valid], [g.heading])
        types, tags = g.obj_type, g.tag
    else:
        gv, gi = _grid(scene.vehicle, hist_ts), _grid(scene.infrastructure, hist_ts)
        if cfg.view_alignment == 'fusion':
            from copad_fusion.offline import fusion_matches
            fm = fusion_matches(scene, _fusion_config(cfg))
            iv, ii = _index(gv.track_id), _index(gi.track_id)
            pairs = np.array([(iv[str(a)], ii[str(b)]) for a, b in
                              zip(fm.vehicle_ids, fm.roadside_ids)
                              if str(a) in iv and str(b) in ii], np.int64).reshape(-1, 2)
        else:
            pairs = proximity_alignment(gv, gi, cfg.proximity_gate)
        nv = gv.num_agents
        road_of = {int(a): int(b) for a, b in pairs}
        matched_road = set(road_of.values())
        extra = [j for j in range(gi.num_agents) if j not in matched_road]
        n = nv + len(extra)
        t = len(hist_ts)
        pos = np.zeros((2, n, t, 2))
        val = np.zeros((2, n, t), bool)
        hdg = np.zeros((2, n, t))
        pos[0, :nv], val[0, :nv], hdg[0, :nv] = gv.position[..., :2], gv.valid, gv.heading
        rows = [road_of.get(a, -1) for a in range(nv)] + extra
        for a, j in enumerate(rows):
            if j >= 0:
                pos[1, a], val[1, a], hdg[1, a] = gi.position[j, :, :2], gi.valid[j], gi.heading[j]
        ids = [str(x) for x in gv.track_id] + [ROADSIDE_PREFIX + str(gi.track_id[j]) for j in extra]
        veh_ids = [str(x) for x in gv.track_id] + [''] * len(extra)
        road_ids = [str(gi.track_id[j]) if j >= 0 else '' for j in rows]
        views = (list(pos), list(val), list(hdg))
        types = np.concatenate((gv.obj_type, gi.obj_type[extra])) if n else np.zeros(0, '<U24')
        tags = np.concatenate((gv.tag, np.full(len(extra), 'OTHERS'))) if n else np.zeros(0, '<U24')

    target, tvalid = _targets(scene, cfg, fut_ts, veh_ids, road_ids)
    # For the evaluation's drop reasons (copad-eval): each agent's source-side ids ('' = none).
    meta['vehicle_side_ids'] = dict(zip(ids, veh_ids))
    meta['roadside_ids'] = dict(zip(ids, road_ids))
    return assemble_sample(
        agent_ids=ids, agent_types=list(types), view_pos=views[0], view_valid=views[1],
        view_heading=views[2], origin=origin, cfg=cfg, lights=lights, lane_vectors=lane_vectors,
        target=target, target_valid=tvalid, is_target=np.asarray(tags) == 'TARGET_AGENT',
        is_av=np.asarray(tags) == 'AV', meta=meta)
