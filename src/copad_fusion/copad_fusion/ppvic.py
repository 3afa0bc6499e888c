"""Re-implementation of the dataset's cooperative baseline fusion ("PP-VIC"), for comparison.

As described for V2X-Seq-TFD (see /work/shared/notes/dair-v2x-seq.md), over the history:

1. Per 0.1 s frame: bird's-eye-view IoU (:mod:`boxes`) between vehicle-side and roadside boxes
   of the same ``type``; linear assignment maximising IoU among pairs with IoU >= 0.3.
   The ego vehicle (tag AV) is instead paired with the nearest roadside track within 6 m.
2. Whole-sequence consistency: a pair is kept when it was matched in at least 3 frames and in at
   least 25 % of the frames where both tracks exist; a track left with several partners keeps
   the one matched most often (linear assignment on the counts).
3. Output: a matched pair is one track under the vehicle-side id; it keeps the vehicle-side rows,
   and at frames the vehicle did not see the object the roadside rows fill in (under the same id,
   as the official merge does). Unmatched vehicle tracks are kept, unmatched roadside tracks are
   appended (id prefixed, as in :func:`offline.roadside_output_ids`). No filtering: positions,
   headings (flips included) and velocities are copied as they are. The vehicle future is copied
   unchanged, as in :func:`offline.fuse_scene`.
"""
from __future__ import annotations

import numpy as np

from copad_dataset.scene import Scene, ViewTracks

from .association import solve
from .boxes import iou_matrix
from .config import FusionConfig
from .offline import FusionMatches, RowAssembler, roadside_output_ids


def _grids(scene: Scene, history_steps: int):
    ts_all = scene.timestamps()
    h = min(history_steps, len(ts_all))
    veh = scene.vehicle if scene.vehicle is not None else ViewTracks()
    inf = scene.infrastructure if scene.infrastructure is not None else ViewTracks()
    full_v = veh.to_grid(ts_all)
    gi = inf.to_grid(ts_all[:h])
    return ts_all, h, full_v, gi


def _pairs(full_v, gi, h, iou_threshold, min_frames, min_ratio, ego_radius):
    n, m = full_v.num_agents, gi.num_agents
    vv, vi = full_v.valid[:, :h], gi.valid
    counts = np.zeros((n, m), np.int64)
    if n == 0 or m == 0:
        return np.zeros((0, 2), np.int64), counts
    is_av = full_v.tag == 'AV'
    for s in range(h):
        a = np.flatnonzero(vv[:, s])
        b = np.flatnonzero(vi[:, s])
        if not len(a) or not len(b):
            continue
        ego = a[is_av[a]]
        if len(ego):                      # the ego: nearest roadside track within ego_radius
            e = ego[0]
            d = np.hypot(*(gi.position[b, s, :2] - full_v.position[e, s, :2]).T)
            j = int(np.argmin(d))
            if d[j] <= ego_radius:
                counts[e, b[j]] += 1
                b = np.delete(b, j)
            a = a[~is_av[a]]
        if not len(a) or not len(b):
            continue
        iou = iou_matrix(full_v.position[a, s], full_v.size[a, s], full_v.heading[a, s],
                         gi.position[b, s], gi.size[b, s], gi.heading[b, s])
        iou *= full_v.obj_type[a][:, None] == gi.obj_type[b][None, :]      # same class only
        ok = iou >= iou_threshold
        res = solve(1.0 - iou, ok)
        counts[a[res.matches[:, 0]], b[res.matches[:, 1]]] += 1
    overlap = vv.astype(np.int64) @ vi.T.astype(np.int64)                   # frames both exist
    keep = (counts >= min_frames) & (counts >= min_ratio * overlap) & (counts > 0)
    res = solve(-counts.astype(np.float64), keep)
    return res.matches, counts


def ppvic_matches(scene: Scene, *, iou_threshold: float = 0.3, min_frames: int = 3,
                  min_ratio: float = 0.25, ego_radius: float = 6.0,
                  config: FusionConfig | None = None) -> FusionMatches:
    """The pairs PP-VIC keeps (vehicle-side ids, roadside ids; ``cost`` = -frames matched)."""
    cfg = config or FusionConfig()
    ts_all, h, full_v, gi = _grids(scene, cfg.offline.history_steps)
    pairs, counts = _pairs(full_v, gi, h, iou_threshold, min_frames, min_ratio, ego_radius)
    iv, ii = pairs[:, 0], pairs[:, 1]
    seen_v = np.flatnonzero(full_v.valid[:, :h].any(axis=1))
    seen_i = np.flatnonzero(gi.valid.any(axis=1))
    return FusionMatches(full_v.track_id[iv], gi.track_id[ii], -counts[iv, ii].astype(float),
                         full_v.track_id[np.setdiff1d(seen_v, iv)],
                         gi.track_id[np.setdiff1d(seen_i, ii)])


def ppvic_fuse(scene: Scene, *, iou_threshold: float = 0.3, min_frames: int = 3,
               min_ratio: float = 0.25, ego_radius: float = 6.0,
               config: FusionConfig | None = None) -> ViewTracks:
    """PP-VIC fused rows of one scene (see the module docstring)."""
    cfg = config or FusionConfig()
    ts_all, h, full_v, gi = _grids(scene, cfg.offline.history_steps)
    pairs, _ = _pairs(full_v, gi, h, iou_threshold, min_frames, min_ratio, ego_radius)
    iv, ii = pairs[:, 0], pairs[:, 1]
    ts = ts_all[:h]
    vv, vi = full_v.valid[:, :h], gi.valid
    out = RowAssembler()
    if len(iv):
        use_v = vv[iv]
        use_i = vi[ii] & ~use_v                                    # roadside fills the gaps
        k, s = np.nonzero(use_v | use_i)
        from_v = use_v[k, s]
        a, b = iv[k], ii[k]

        def pick(fv, fi):
            cond = from_v.reshape((-1,) + (1,) * (fv.ndim - 2))
            return np.where(cond, fv[a, s], fi[b, s])
        out.add(len(iv), k, ts[s], pick(full_v.position, gi.position), pick(full_v.size, gi.size),
                np.where(from_v, full_v.heading[a, s], gi.heading[b, s]),
                pick(full_v.velocity, gi.velocity), track_id=full_v.track_id[iv],
                obj_type=full_v.obj_type[iv], sub_type=full_v.sub_type[iv], tag=full_v.tag[iv],
                from_side='fused', car_side_id=full_v.track_id[iv], road_side_id=gi.track_id[ii])
    uv = np.setdiff1d(np.flatnonzero(vv.any(axis=1)), iv)
    if len(uv):
        k, s = np.nonzero(vv[uv])
        a = uv[k]
        out.add(len(uv), k, ts[s], full_v.position[a, s], full_v.size[a, s], full_v.heading[a, s],
                full_v.velocity[a, s], track_id=full_v.track_id[uv], obj_type=full_v.obj_type[uv],
                sub_type=full_v.sub_type[uv], tag=full_v.tag[uv], from_side='veh',
                car_side_id=full_v.track_id[uv], road_side_id='')
    ui = np.setdiff1d(np.flatnonzero(vi.any(axis=1)), ii)
    if len(ui):
        ids = roadside_output_ids(gi.track_id[ui], full_v.track_id, cfg.offline.roadside_id_prefix)
        k, s = np.nonzero(vi[ui])
        a = ui[k]
        out.add(len(ui), k, ts[s], gi.position[a, s], gi.size[a, s], gi.heading[a, s],
                gi.velocity[a, s], track_id=ids, obj_type=gi.obj_type[ui], sub_type=gi.sub_type[ui],
                tag='OTHERS', from_side='inf', car_side_id='', road_side_id=gi.track_id[ui])
    if cfg.offline.include_future:
        fut = full_v.valid[:, h:]
        f = np.flatnonzero(fut.any(axis=1))
        if len(f):
            k, s = np.nonzero(fut[f])
            a, s = f[k], s + h
            out.add(len(f), k, ts_all[s], full_v.position[a, s], full_v.size[a, s],
                    full_v.heading[a, s], full_v.velocity[a, s], track_id=full_v.track_id[f],
                    obj_type=full_v.obj_type[f], sub_type=full_v.sub_type[f], tag=full_v.tag[f],
                    from_side='veh', car_side_id=full_v.track_id[f], road_side_id='')
    return out.view()
