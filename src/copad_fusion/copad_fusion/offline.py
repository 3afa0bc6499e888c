"""The paper's early fusion of one scene (CoPAD, sec. III-B): Hungarian matching + Kalman filter.

    T_matched   = H(T_V, T_I)                 (Hungarian algorithm on a distance cost)
    T_unmatched = T_V u T_I - T_matched
    T_fusion    = K(T_matched) u T_unmatched   (Kalman filter over each matched pair)

Steps of :func:`fuse_scene`:

1. History = the first ``offline.history_steps`` (50) steps of the scene's 10 Hz grid; the future
   is not fused (the model's targets are the vehicle-side future, copied unchanged when
   ``offline.include_future``).
2. Both views are put on the grid; roadside headings are un-flipped (:func:`angles.unflip_grid`).
3. Matching ONCE per scene on two anchor steps (:func:`_pair_costs`). ``anchor_mode='scene'``
   (default, the paper): the first and the last history step. For a pair, the cost is the mean of
   the association costs (:mod:`association`: distance + heading term mod pi) over the anchors
   where BOTH tracks exist (a track seen at only one anchor uses that one); a pair is feasible
   when the classes are compatible and every such anchor is inside the gates. A pair that
   coexists at neither anchor falls back to its own first and last common step (else short tracks
   in the middle of the history are never matched and come out twice). ``'scene_strict'``: no
   fall-back. ``'overlap'``: always the first and last common step.
4. ``offline.stitch``: further rounds attach to a matched pair a vehicle (or roadside) track that
   is disjoint in time from the pair's vehicle (roadside) tracks and compatible with its other
   side -- a source tracker's id switch (:func:`_groups`).
5. Each fused track is Kalman-filtered over the history (constant velocity,
   :func:`kalman_fuse_pairs`): at every step the vehicle and the roadside measurement, where
   present, are both applied with their own R, so a gap in one view is filled by the other. Rows
   are written at every step where either view saw the object.
6. Unmatched tracks of both views are kept unchanged (roadside headings un-flipped); with
   ``offline.filter_unmatched`` their x, y, v_x, v_y go through the same filter (and smoother)
   with their one view's measurements (:func:`_filter_single`), z / size / heading unchanged.

Output rows (a :class:`ViewTracks` in the cooperative-view layout):
- ``track_id``: the vehicle-side id for matched and vehicle-only tracks; roadside-only tracks get
  ``offline.roadside_id_prefix + id`` (prefix repeated until no vehicle id collides);
- ``from_side``: 'fused' (matched), 'veh' (vehicle-only, and all future rows), 'inf';
- ``car_side_id`` / ``road_side_id``: the source track id that contributed to that row ('' where
  a side did not);
- ``obj_type``, ``sub_type``, ``tag``: from the vehicle side ('OTHERS' for roadside-only tracks);
- fused rows: x, y, v_x, v_y from the filter; z, size, heading from the vehicle where it saw the
  object at that step, else from the roadside (its heading aligned mod pi with the nearest
  vehicle-side heading).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from copad_dataset.scene import STEP_S, AgentGrid, Scene, ViewTracks

from .angles import align_mod_pi, heading_diff_mod_pi, unflip_grid
from .association import class_compatible, gated_cost, heading_usable, solve, type_codes
from .config import FusionConfig


@dataclass
class FusionMatches:
    """Matched pairs of one scene (ids as in the views) and the unmatched ids of each view."""

    vehicle_ids: np.ndarray       # (K,) str
    roadside_ids: np.ndarray      # (K,) str
    cost: np.ndarray              # (K,) association cost of each pair
    unmatched_vehicle: np.ndarray  # (.,) str
    unmatched_roadside: np.ndarray  # (.,) str


def history_timestamps(scene: Scene, steps: int) -> np.ndarray:
    """The first ``steps`` timestamps of the scene grid (10 Hz)."""
    return scene.timestamps()[:steps]


def _slice(grid: AgentGrid, agents, steps: slice) -> AgentGrid:
    """Sub-grid of some agents over some steps."""
    return AgentGrid(timestamps=grid.timestamps[steps], track_id=grid.track_id[agents],
                     obj_type=grid.obj_type[agents], sub_type=grid.sub_type[agents],
                     tag=grid.tag[agents], position=grid.position[agents, steps],
                     size=grid.size[agents, steps], heading=grid.heading[agents, steps],
                     velocity=grid.velocity[agents, steps], valid=grid.valid[agents, steps])


def _prepare(scene: Scene, cfg: FusionConfig):
    """History grids of both views (agents seen in the history only) and the vehicle future grid.

    Rows off the 10 Hz grid (by > 1 ms) are ignored (ViewTracks.to_grid).
    """
    ts_all = scene.timestamps()
    h = min(cfg.offline.history_steps, len(ts_all))
    ts = ts_all[:h]
    full_v = (scene.vehicle if scene.vehicle is not None else ViewTracks()).to_grid(ts_all)
    seen_v = np.flatnonzero(full_v.valid[:, :h].any(axis=1))
    gv = _slice(full_v, seen_v, slice(0, h))
    fut = _slice(full_v, np.flatnonzero(full_v.valid[:, h:].any(axis=1)), slice(h, None))
    # to_grid ignores rows past the last history step.
    gi = (scene.infrastructure if scene.infrastructure is not None else ViewTracks()).to_grid(ts)
    gi = _slice(gi, np.flatnonzero(gi.valid.any(axis=1)), slice(None))
    gi.heading = unflip_grid(gi.heading, gi.velocity, gi.valid, cfg.online.min_speed_for_unflip)
    return ts, gv, gi, fut


def _at_anchors(gv: AgentGrid, gi: AgentGrid, mode: str):
    """Function (array_v (N, T, ...), array_i (M, T, ...)) -> values at each pair's two anchors,
    broadcastable to (N, M, 2, ...)."""
    n, m, t = gv.num_agents, gi.num_agents, len(gv.timestamps)
    if mode == 'scene':
        anchors = np.array([0, t - 1])
        return lambda av, ai: (av[:, None, anchors], ai[None, :, anchors])
    common = gv.valid[:, None, :] & gi.valid[None, :, :]          # (N, M, T)
    sa = np.stack([np.argmax(common, axis=2),
                   t - 1 - np.argmax(common[:, :, ::-1], axis=2)], axis=2)   # (N, M, 2)
    ii = np.arange(n)[:, None, None]
    jj = np.arange(m)[None, :, None]
    return lambda av, ai: (av[ii, sa], ai[jj, sa])


def _pair_costs(gv: AgentGrid, gi: AgentGrid, cfg: FusionConfig, mode: str):
    """Anchor cost (N, M) (infeasible cells = cost.infeasible), feasibility (N, M), and the
    'overlap' cost and feasibility when they were computed on the way (else None, None).

    mode 'scene': the scene's first/last history step; a pair that coexists at neither falls back
    to its own first/last common step. 'scene_strict': no fall-back. 'overlap': common steps.
    """
    if mode == 'overlap':
        cost, feas, _ = _anchor_costs(gv, gi, cfg, 'overlap')
        return cost, feas, cost, feas
    cost, feas, never = _anchor_costs(gv, gi, cfg, 'scene')
    if mode == 'scene' and never.any():
        cost_o, feas_o, _ = _anchor_costs(gv, gi, cfg, 'overlap')
        return np.where(never, cost_o, cost), np.where(never, feas_o, feas), cost_o, feas_o
    return cost, feas, None, None


def _anchor_costs(gv: AgentGrid, gi: AgentGrid, cfg: FusionConfig, mode: str):
    """(cost, feasible, no_common_anchor), all (N, M), for anchors 'scene' or 'overlap'."""
    n, m = gv.num_agents, gi.num_agents
    if n == 0 or m == 0 or len(gv.timestamps) == 0:
        return np.zeros((n, m)), np.zeros((n, m), bool), np.zeros((n, m), bool)
    at = _at_anchors(gv, gi, mode)
    vv, vi = at(gv.valid, gi.valid)
    both = vv & vi                                                # (N, M, 2)
    pv, pi = at(gv.position[..., :2], gi.position[..., :2])
    dp = pv - pi                                                  # (N, M, 2, 2)
    eucl = np.sqrt(dp[..., 0] ** 2 + dp[..., 1] ** 2)             # (N, M, 2) [m]
    mahal = None
    if cfg.cost.metric == 'mahalanobis':                          # no covariances in the data:
        s2 = cfg.noise.vehicle.position_std ** 2 + cfg.noise.roadside.position_std ** 2
        mahal = eucl / np.sqrt(s2)                                # S = (s_v^2 + s_i^2) I
    hv, hi = at(gv.heading, gi.heading)
    dh = heading_diff_mod_pi(hv, hi)                              # (N, M, 2) [rad]
    tv, ti = type_codes(gv.obj_type), type_codes(gi.obj_type)
    use = heading_usable(tv, ti)[..., None]
    if cfg.gate.heading_min_speed > 0:
        sv = np.linalg.norm(gv.velocity, axis=-1) >= cfg.gate.heading_min_speed
        si = np.linalg.norm(gi.velocity, axis=-1) >= cfg.gate.heading_min_speed
        fv, fi = at(sv, si)
        use = use & fv & fi
    compat = class_compatible(tv, ti)[..., None]
    cost_a, feas_a = gated_cost(eucl, compat, dh=dh, use_heading=use, mahal=mahal, config=cfg)
    n_both = both.sum(axis=2)
    feasible = (n_both > 0) & np.all(feas_a | ~both, axis=2)
    cost = np.where(feasible, (np.where(both, cost_a, 0.0)).sum(axis=2) / np.maximum(n_both, 1),
                    cfg.cost.infeasible)
    return cost, feasible, n_both == 0


def _groups(gv: AgentGrid, gi: AgentGrid, cfg: FusionConfig):
    """Matching -> fused tracks: vehicle index (F,), roadside source per step (F, T) (-1: none),
    the matched (vehicle, roadside, cost) triples, and the unmatched indices of both views.

    1. One-to-one Hungarian on the anchor cost (``offline.anchor_mode``).
    2. ``offline.stitch``: repeated rounds (at most 3) of a second Hungarian that adds to a
       matched pair (a) another vehicle track disjoint in time from the pair's vehicle tracks
       and compatible with its roadside track, or (b) another roadside track disjoint in time
       from its roadside tracks and compatible with its vehicle track (cost with anchors on the
       tracks' common steps). This absorbs a source tracker's id switch, which would otherwise
       leave a duplicate of the fused track. In (a) the roadside rows are split by time between
       the vehicle tracks (each step goes to the vehicle track whose span is nearest).
    """
    n, m, t = gv.num_agents, gi.num_agents, len(gv.timestamps)
    cost, feas, cost_o, feas_o = _pair_costs(gv, gi, cfg, cfg.offline.anchor_mode)
    first = solve(cost, feas)
    prim_v, prim_r = first.matches[:, 0], first.matches[:, 1]        # one group per pair
    k = len(prim_v)
    extra_v, extra_r = [], []                                        # (group, track) additions
    triples = [(int(a), int(b), float(cost[a, b])) for a, b in first.matches]
    free_v = np.ones(n, bool)
    free_v[prim_v] = False
    free_r = np.ones(m, bool)
    free_r[prim_r] = False
    if cfg.offline.stitch and k and (free_v.any() or free_r.any()):
        if cost_o is None:
            cost_o, feas_o, _ = _anchor_costs(gv, gi, cfg, 'overlap')
        vv = gv.valid.astype(np.int64)
        vi = gi.valid.astype(np.int64)
        busy_v = vv[prim_v].copy()                                   # (K, T) steps taken
        busy_r = vi[prim_r].copy()
        for _ in range(3):
            added = False
            u = np.flatnonzero(free_v)                               # (a) extra vehicle tracks
            if len(u):
                f = feas_o[u][:, prim_r] & ((vv[u] @ busy_v.T) == 0)
                res = solve(np.where(f, cost_o[u][:, prim_r], cfg.cost.infeasible), f)
                for a, g in res.matches:
                    extra_v.append((int(g), int(u[a])))
                    triples.append((int(u[a]), int(prim_r[g]), float(cost_o[u[a], prim_r[g]])))
                    free_v[u[a]] = False
                    busy_v[g] |= vv[u[a]]
                    added = True
            u = np.flatnonzero(free_r)                               # (b) extra roadside tracks
            if len(u):
                f = feas_o[prim_v][:, u].T & ((vi[u] @ busy_r.T) == 0)
                res = solve(np.where(f, cost_o[prim_v][:, u].T, cfg.cost.infeasible), f)
                for a, g in res.matches:
                    extra_r.append((int(g), int(u[a])))
                    triples.append((int(prim_v[g]), int(u[a]), float(cost_o[prim_v[g], u[a]])))
                    free_r[u[a]] = False
                    busy_r[g] |= vi[u[a]]
                    added = True
            if not added:
                break
    # Roadside source per step of each group (its roadside tracks are disjoint in time).
    rs = np.where(gi.valid[prim_r], prim_r[:, None], -1)             # (K, T)
    for g, r in extra_r:
        rs[g] = np.where(gi.valid[r], r, rs[g])
    veh_idx, road_src = [prim_v.astype(np.int64)], [rs]
    if extra_v:                      # split the roadside steps between the group's vehicle tracks
        steps = np.arange(t)
        members: dict = {}
        for g, v in extra_v:
            members.setdefault(g, [int(prim_v[g])]).append(v)
        for g, vs in members.items():
            spans = [(np.argmax(gv.valid[v]), t - 1 - np.argmax(gv.valid[v][::-1])) for v in vs]
            dist = np.stack([np.maximum(np.maximum(a - steps, 0), steps - b) for a, b in spans])
            owner = np.argmin(dist, axis=0)                          # (T,) nearest span
            group_rs = rs[g].copy()
            rs[g] = np.where(owner == 0, group_rs, -1)               # the primary keeps its part
            veh_idx.append(np.array(vs[1:], np.int64))
            road_src.append(np.stack([np.where(owner == j, group_rs, -1)
                                      for j in range(1, len(vs))]))
    veh_idx = np.concatenate(veh_idx)
    road_src = np.concatenate(road_src) if k else np.zeros((0, t), np.int64)
    return veh_idx, road_src, triples, np.flatnonzero(free_v), np.flatnonzero(free_r)


def fusion_matches(scene: Scene, config: FusionConfig | None = None) -> FusionMatches:
    """The vehicle/roadside pairs :func:`fuse_scene` fuses (ids as in the views; with
    ``offline.stitch`` a track may appear in several pairs, disjoint in time)."""
    cfg = config or FusionConfig()
    _, gv, gi, _ = _prepare(scene, cfg)
    _, _, triples, uv, ui = _groups(gv, gi, cfg)
    a = np.array([x[0] for x in triples], np.int64)
    b = np.array([x[1] for x in triples], np.int64)
    c = np.array([x[2] for x in triples], np.float64)
    return FusionMatches(gv.track_id[a], gi.track_id[b], c, gv.track_id[uv], gi.track_id[ui])


def cv_predict(pos, vel, p11, p12, p22, dt, q):
    """Constant-velocity prediction over ``dt`` [s] (a scalar, or one per track broadcasting
    like ``p11``) of states ``pos``, ``vel`` with the per-axis covariance [[p11, p12], [p12,
    p22]]; white acceleration of variance ``q``: Q = q [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]."""
    pos = pos + dt * vel
    p11 = p11 + (2.0 * dt) * p12 + (dt * dt) * p22 + 0.25 * dt ** 4 * q
    p12 = p12 + dt * p22 + 0.5 * dt ** 3 * q
    p22 = p22 + dt ** 2 * q
    return pos, vel, p11, p12, p22


def cv_update(pos, vel, p11, p12, p22, zp, zv, wp, wv):
    """Update with a position and a velocity measurement ``zp``, ``zv`` of information weights
    ``wp``, ``wv`` (1 / sigma^2, 0 = not measured): with PW = [[a, b], [c, d]] and e = ad - bc,
    the gain is K = (PW + e I) / (1 + a + d + e) (see :func:`kalman_fuse_pairs`); returns the
    updated pos, vel, p11, p12, p22."""
    a, b, c, d = p11 * wp, p12 * wv, p12 * wp, p22 * wv                     # P W
    e = a * d - b * c
    den = 1.0 / (1.0 + a + d + e)
    g11, g12, g21, g22 = (a + e) * den, b * den, c * den, (d + e) * den      # gain K
    rp, rv = zp - pos, zv - vel                                              # innovations
    return (pos + g11 * rp + g12 * rv, vel + g21 * rp + g22 * rv,
            p11 - g11 * p11 - g12 * p12, p12 - g11 * p12 - g12 * p22, p22 - g21 * p12 - g22 * p22)


def kalman_fuse_pairs(zv, mv, zi, mi, cfg: FusionConfig, dt: float = STEP_S):
    """Filter K pairs over T steps with both sources' measurements (constant velocity).

    zv, zi (K, T, 4) [x, y, vx, vy] (local frame); mv, mi (K, T) bool (source measured).
    Returns x (K, T, 4), the filtered state after each step's update (meaningful from each pair's
    first measurement on), and the per-axis covariance P2 (K, T, 2, 2) over [p, v].

    Structure used (all exact for this model):

    - F, Q and the per-source R (diagonal, equal for both axes: the dataset carries no
      covariances) are the same for the x and the y axis, and so is the initial P; the 4x4
      covariance stays block-diagonal with one 2x2 block P2 shared by [x, vx] and [y, vy]. The
      filter runs on that block, with the state as a (2, 2) array [[x, y], [vx, vy]].
    - The two sources' measurements of one step are independent, so their sequential updates
      equal one update with the information-weighted combination: per component c (position,
      velocity) w_c = w_c,veh + w_c,inf (w = 1/sigma^2, 0 where a source did not measure) and
      z_c = (w_c,veh z_c,veh + w_c,inf z_c,inf) / w_c.
    - With W = diag(w_p, w_v), the gain is K = P W (I + P W)^-1 (= P (P + W^-1)^-1, valid for
      w = 0, i.e. no measurement), written out for 2x2: with PW = [[a, b], [c, d]] and
      e = ad - bc, K = (PW + e I) / (1 + a + d + e). Then x <- x + K (z - x), P <- (I - K) P.
    - A pair starts at its first measurement: x = the combined measurement, P = W^-1 (velocity
      std ``noise.initial_velocity_std`` when neither source gives velocity).
    """
    k, t = mv.shape
    nv, ni = cfg.noise.vehicle, cfg.noise.roadside
    fv, fi = mv.astype(np.float64), mi.astype(np.float64)
    w = np.zeros((k, t, 2))                                                 # [w_p, w_v]
    num = np.zeros((k, t, 2, 2))                                            # sum w z, [p|v, axis]
    for f, src, z in ((fv, nv, zv), (fi, ni, zi)):
        wp = f / src.position_std ** 2
        wv = f / src.velocity_std ** 2 if src.use_velocity else np.zeros_like(f)
        w[..., 0] += wp
        w[..., 1] += wv
        num[..., 0, :] += wp[..., None] * z[..., :2]
        num[..., 1, :] += wv[..., None] * z[..., 2:]
    wsafe = np.where(w > 0, w, 1.0)
    zc = num / wsafe[..., None]                                             # (K, T, 2, 2)
    measured = mv | mi
    first = np.argmax(measured, axis=1)                                     # (K,)
    init = np.zeros((k, t), bool)
    init[np.arange(k), first] = measured[np.arange(k), first]
    p0 = np.zeros((k, t, 2, 2))
    p0[..., 0, 0] = 1.0 / wsafe[..., 0]
    p0[..., 1, 1] = np.where(w[..., 1] > 0, 1.0 / wsafe[..., 1], cfg.noise.initial_velocity_std ** 2)
    zc[..., 1, :] *= (w[..., 1] > 0)[..., None]                           # no velocity info -> 0
    w = np.where(init[..., None], 0.0, w)                                  # the init step: no update
    # Flat arrays, (K,) for the shared 2x2 covariance and (2, K) = (x|y axis, pair) for the state,
    # keep each step to ~45 cheap element-wise operations.
    q = cfg.noise.process_accel_std ** 2
    wp_all, wv_all = w[..., 0].T.copy(), w[..., 1].T.copy()                # (T, K)
    zp_all = np.ascontiguousarray(zc[:, :, 0, :].transpose(1, 2, 0))       # (T, 2, K) position
    zv_all = np.ascontiguousarray(zc[:, :, 1, :].transpose(1, 2, 0))       # (T, 2, K) velocity
    has = measured.any(axis=1)
    starts = {int(u): np.flatnonzero(has & (first == u)) for u in np.unique(first[has])}
    pos, vel = np.zeros((2, k)), np.zeros((2, k))
    p11, p12, p22 = np.ones(k), np.zeros(k), np.ones(k)
    xs_t = np.zeros((t, 4, k))                                              # x y vx vy
    ps_t = np.zeros((t, 3, k))                                              # p11 p12 p22
    for s in range(t):
        if s:                                                               # predict
            pos, vel, p11, p12, p22 = cv_predict(pos, vel, p11, p12, p22, dt, q)
        r = starts.get(s)
        if r is not None:                                                   # tracks starting
            pos[:, r], vel[:, r] = zp_all[s][:, r], zv_all[s][:, r]
            p11[r], p12[r], p22[r] = p0[r, s, 0, 0], 0.0, p0[r, s, 1, 1]
        pos, vel, p11, p12, p22 = cv_update(pos, vel, p11, p12, p22, zp_all[s], zv_all[s],
                                            wp_all[s], wv_all[s])
        xs_t[s, :2], xs_t[s, 2:] = pos, vel
        ps_t[s] = (p11, p12, p22)
    xs = xs_t.transpose(2, 0, 1)                                             # (K, T, 4)
    Ps = np.zeros((k, t, 2, 2))
    Ps[..., 0, 0], Ps[..., 0, 1], Ps[..., 1, 1] = ps_t[:, 0].T, ps_t[:, 1].T, ps_t[:, 2].T
    Ps[..., 1, 0] = Ps[..., 0, 1]
    return xs, Ps


def smooth_pairs(xs, Ps, cfg: FusionConfig, dt: float = STEP_S):
    """Rauch-Tung-Striebel smoothing of :func:`kalman_fuse_pairs` output over the history.

    xs (K, T, 4) filtered states, Ps (K, T, 2, 2) their shared per-axis covariance [p, v].
    Returns the smoothed states (K, T, 4): every step uses the measurements of the whole history
    (the filter alone uses only the past ones, so at a step only one view saw it lags behind a
    turn and can come out worse than that view's raw row). The last step is unchanged (= the
    filtered state), so the state at the end of the history, from which the model predicts, is
    the same. Steps before a pair's first measurement are meaningless as in the filter.
    """
    k, t = xs.shape[:2]
    if t < 2 or k == 0:
        return xs.copy()
    q = cfg.noise.process_accel_std ** 2
    qa, qb, qc = 0.25 * dt ** 4 * q, 0.5 * dt ** 3 * q, dt ** 2 * q
    out = xs.copy()
    for s in range(t - 2, -1, -1):
        a, b, c = Ps[:, s, 0, 0], Ps[:, s, 0, 1], Ps[:, s, 1, 1]
        # predicted covariance F P F^T + Q and the gain C = P F^T (F P F^T + Q)^-1
        pa = a + 2.0 * dt * b + dt * dt * c + qa
        pb = b + dt * c + qb
        pc = c + qc
        det = np.maximum(pa * pc - pb * pb, 1e-300)
        m11, m12, m21, m22 = a + dt * b, b, b + dt * c, c          # P F^T
        c11 = (m11 * pc - m12 * pb) / det
        c12 = (-m11 * pb + m12 * pa) / det
        c21 = (m21 * pc - m22 * pb) / det
        c22 = (-m21 * pb + m22 * pa) / det
        pos, vel = xs[:, s, :2], xs[:, s, 2:]
        dp = out[:, s + 1, :2] - (pos + dt * vel)
        dv = out[:, s + 1, 2:] - vel
        out[:, s, :2] = pos + c11[:, None] * dp + c12[:, None] * dv
        out[:, s, 2:] = vel + c21[:, None] * dp + c22[:, None] * dv
    return out


def _fill_nearest(values, valid):
    """Per row, replace invalid entries by the nearest earlier valid one (else the next one)."""
    k, t = valid.shape
    steps = np.broadcast_to(np.arange(t), (k, t))
    last = np.maximum.accumulate(np.where(valid, steps, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(valid, steps, t)[:, ::-1], axis=1)[:, ::-1]
    idx = np.where(last >= 0, last, np.minimum(nxt, t - 1))
    return np.take_along_axis(values, idx, axis=1)


class RowAssembler:
    """Collects output rows as (per-track string table, per-row numeric arrays) and materialises
    the per-row string columns once, already sorted (unicode arrays are costly to copy).
    String columns may also be given per row (``rows={'road_side_id': array}``)."""

    _TABLE = (('track_id', '<U32'), ('obj_type', '<U24'), ('sub_type', '<U24'), ('tag', '<U24'),
              ('from_side', '<U8'), ('car_side_id', '<U32'), ('road_side_id', '<U32'))

    def __init__(self):
        self.tables, self.rows, self.row_cols, self.n_tracks = [], [], [], 0

    def add(self, n_tracks, track_index, timestamp, position, size, heading, velocity, *,
            rows=None, **table):
        if len(track_index) == 0:
            return
        rows = rows or {}
        self.tables.append({k: np.broadcast_to(np.asarray(table.get(k, ''), dtype=d), (n_tracks,))
                            for k, d in self._TABLE})
        self.rows.append((track_index + self.n_tracks, timestamp, position, size, heading, velocity))
        self.row_cols.append(rows)
        self.n_tracks += n_tracks

    def view(self) -> ViewTracks:
        if not self.rows:
            return ViewTracks()
        table = {k: np.concatenate([t[k] for t in self.tables]).astype(d) for k, d in self._TABLE}
        tidx, stamp, pos, size, heading, vel = (np.concatenate(c) for c in zip(*self.rows))
        _, id_rank = np.unique(table['track_id'], return_inverse=True)   # string order of ids
        order = np.lexsort((id_rank[tidx], np.rint(stamp / 1e-3).astype(np.int64)))
        t = tidx[order]
        cols = {k: table[k][t] for k, _ in self._TABLE}
        for k, d in self._TABLE:
            if any(k in rc for rc in self.row_cols):
                per_row = np.concatenate([np.asarray(rc[k], d) if k in rc else table[k][r[0]]
                                          for rc, r in zip(self.row_cols, self.rows)])
                cols[k] = per_row[order]
        return ViewTracks(timestamp=stamp[order], position=pos[order], size=size[order],
                          heading=heading[order], velocity=vel[order],
                          vic_tag=np.full(len(t), '', '<U24'), **cols)


def roadside_output_ids(roadside_ids, vehicle_ids, prefix: str = 'inf-') -> np.ndarray:
    """``prefix + id`` for roadside-only tracks, the prefix repeated until no vehicle id collides."""
    roadside_ids = np.asarray(roadside_ids).astype(str)
    vehicle_ids = np.asarray(vehicle_ids).astype(str)
    p = prefix or 'inf-'
    while True:
        out = np.char.add(p, roadside_ids)
        if not np.isin(out, vehicle_ids).any():
            return out.astype('<U32')
        p = p + prefix


def _filter_single(g: AgentGrid, idx, k, s, origin, cfg: FusionConfig, side: str):
    """Rows (k, s) of the unmatched tracks ``idx`` of one view: (position (R, 3), velocity (R, 2)),
    raw, or with ``offline.filter_unmatched`` x, y and the velocity from :func:`kalman_fuse_pairs`
    (+ :func:`smooth_pairs` when ``offline.smooth``) fed with this view's measurements only."""
    a = idx[k]
    if not cfg.offline.filter_unmatched:
        return g.position[a, s], g.velocity[a, s]
    m = g.valid[idx]
    z = np.concatenate([g.position[idx, :, :2] - origin, g.velocity[idx]], axis=-1)
    none, zero = np.zeros_like(m), np.zeros_like(z)
    zv, mv, zi, mi = (z, m, zero, none) if side == 'vehicle' else (zero, none, z, m)
    xs, Ps = kalman_fuse_pairs(zv, mv, zi, mi, cfg, STEP_S)
    if cfg.offline.smooth:
        xs = smooth_pairs(xs, Ps, cfg, STEP_S)
    pos = np.concatenate([xs[k, s, :2] + origin, g.position[a, s, 2:3]], axis=1)
    return pos, xs[k, s, 2:]


def fuse_scene(scene: Scene, config: FusionConfig | None = None) -> ViewTracks:
    """Fused rows of one scene (history fused, vehicle future copied); see the module docstring."""
    cfg = config or FusionConfig()
    ts, gv, gi, fut = _prepare(scene, cfg)
    iv, road_src, _, uv, ui = _groups(gv, gi, cfg)
    origin = np.asarray(scene.origin, dtype=np.float64)[:2]
    out = RowAssembler()

    # --- matched pairs: Kalman fusion over the history
    if len(iv):
        t = len(ts)
        mv = gv.valid[iv]                                            # (K, T)
        mi = road_src >= 0
        rj = np.where(mi, road_src, 0)                               # roadside agent per step
        st = np.broadcast_to(np.arange(t), rj.shape)
        zv = np.concatenate([gv.position[iv, :, :2] - origin, gv.velocity[iv]], axis=-1)
        zi = np.concatenate([gi.position[rj, st, :2] - origin, gi.velocity[rj, st]], axis=-1)
        xs, Ps = kalman_fuse_pairs(zv, mv, zi, mi, cfg, STEP_S)
        if cfg.offline.smooth:
            xs = smooth_pairs(xs, Ps, cfg, STEP_S)
        ref_heading = _fill_nearest(gv.heading[iv], mv)
        heading = np.where(mv, gv.heading[iv], align_mod_pi(gi.heading[rj, st], ref_heading))
        z = np.where(mv, gv.position[iv, :, 2], gi.position[rj, st, 2])
        size = np.where(mv[..., None], gv.size[iv], gi.size[rj, st])
        k, s = np.nonzero(mv | mi)
        pos = np.concatenate([xs[k, s, :2] + origin, z[k, s, None]], axis=1)
        car = np.where(mv[k, s], gv.track_id[iv][k], '')
        road = np.where(mi[k, s], gi.track_id[rj[k, s]], '')
        out.add(len(iv), k, ts[s], pos, size[k, s], heading[k, s], xs[k, s, 2:],
                track_id=gv.track_id[iv], obj_type=gv.obj_type[iv], sub_type=gv.sub_type[iv],
                tag=gv.tag[iv], from_side='fused',
                rows={'car_side_id': car, 'road_side_id': road})

    # --- vehicle-only tracks: unchanged (or filtered alone, offline.filter_unmatched)
    if len(uv):
        k, s = np.nonzero(gv.valid[uv])
        a = uv[k]
        pos, vel = _filter_single(gv, uv, k, s, origin, cfg, 'vehicle')
        out.add(len(uv), k, ts[s], pos, gv.size[a, s], gv.heading[a, s],
                vel, track_id=gv.track_id[uv], obj_type=gv.obj_type[uv],
                sub_type=gv.sub_type[uv], tag=gv.tag[uv], from_side='veh',
                car_side_id=gv.track_id[uv], road_side_id='')

    # --- roadside-only tracks: unchanged but for the un-flipped heading and a prefixed id
    if len(ui):
        out_ids = roadside_output_ids(gi.track_id[ui], gv.track_id, cfg.offline.roadside_id_prefix)
        k, s = np.nonzero(gi.valid[ui])
        a = ui[k]
        pos, vel = _filter_single(gi, ui, k, s, origin, cfg, 'roadside')
        out.add(len(ui), k, ts[s], pos, gi.size[a, s], gi.heading[a, s],
                vel, track_id=out_ids, obj_type=gi.obj_type[ui],
                sub_type=gi.sub_type[ui], tag='OTHERS', from_side='inf', car_side_id='',
                road_side_id=gi.track_id[ui])

    # --- the vehicle-side future, unchanged (the prediction targets)
    if cfg.offline.include_future and fut.num_agents:
        k, s = np.nonzero(fut.valid)
        out.add(fut.num_agents, k, fut.timestamps[s], fut.position[k, s], fut.size[k, s],
                fut.heading[k, s], fut.velocity[k, s], track_id=fut.track_id,
                obj_type=fut.obj_type, sub_type=fut.sub_type, tag=fut.tag, from_side='veh',
                car_side_id=fut.track_id, road_side_id='')
    return out.view()
