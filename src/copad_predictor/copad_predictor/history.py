"""The predictor's memory: the last 5 s of every fused agent on the 10 Hz grid (ROS-free).

Fixed-size numpy ring buffers, so memory is bounded by ``max_agents x steps`` whatever the input:

- a frame at stamp ``t`` goes to grid step ``k = round((t - t0) / step)``; its slot is ``k % steps``.
  Advancing from step ``k0`` to ``k1`` clears the slots of the skipped steps (at most ``steps`` of
  them, whatever ``k1 - k0``: memory and time never depend on the time span), so a gap in the
  stream becomes missing steps (``valid == False``), which is what the model's masks expect;
- a stamp earlier than the last one (bag loop, new scene) resets everything;
- a track that moved farther since its last step than any road user can (:data:`JUMP_SPEED_MPS`
  over the elapsed time, plus :data:`JUMP_MARGIN_M` for fusion noise) starts a new history
  under its id (an id reused for another object: its old past would be a teleport in the
  model's input); when more than half of the frame's known tracks jumped, the frame is a
  *scene jump* (a replay moved to another place with its stamps running on) and everything is
  reset, as for backwards stamps;
- an agent not seen for ``drop_after_s`` is forgotten and its slot reused;
- when all ``max_agents`` slots are taken, further new agents are refused and counted.

References: the 50-step, 0.1 s history of DAIR-V2X-Seq (``copad_dataset.scene``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from copad_dataset.scene import HISTORY_STEPS, STEP_S

#: [m/s] no road user moves faster: a track displaced more than this x the elapsed time (+ the
#: margin) since its last step is another object under a reused id (or another scene).
JUMP_SPEED_MPS = 70.0
#: [m] fusion noise allowance of the jump rule (a 0.1 s step: 7 m + 3 m = 10 m).
JUMP_MARGIN_M = 3.0


@dataclass
class HistorySnapshot:
    """Agents in the buffer, oldest step first (index ``steps - 1`` is the newest frame)."""

    stamp_ns: int                # stamp of the newest frame
    track_id: np.ndarray         # (N,) uint64
    type: np.ndarray             # (N,) uint8
    sub_type: np.ndarray         # (N,) uint8
    position: np.ndarray         # (N, T, 2) float64 world frame [m]
    heading: np.ndarray          # (N, T) [rad]
    velocity: np.ndarray         # (N, T, 2) [m/s]
    valid: np.ndarray            # (N, T) bool

    def __len__(self) -> int:
        return int(self.track_id.shape[0])

    def with_min_history(self, min_steps: int) -> 'HistorySnapshot':
        """Only agents with at least ``min_steps`` valid steps and seen in the newest frame."""
        keep = (self.valid.sum(axis=1) >= min_steps) & self.valid[:, -1]
        return HistorySnapshot(self.stamp_ns, self.track_id[keep], self.type[keep],
                               self.sub_type[keep], self.position[keep], self.heading[keep],
                               self.velocity[keep], self.valid[keep])


class AgentHistory:
    """Ring buffer of the last ``steps`` grid steps for up to ``max_agents`` agents."""

    def __init__(self, steps: int = HISTORY_STEPS, step_s: float = STEP_S, max_agents: int = 512,
                 drop_after_s: float = 2.0):
        self.steps, self.step_ns = int(steps), int(round(step_s * 1e9))
        self.max_agents = int(max_agents)
        self.drop_after_steps = max(1, int(round(drop_after_s / step_s)))
        a, t = self.max_agents, self.steps
        self._pos = np.zeros((a, t, 2))
        self._heading = np.zeros((a, t))
        self._vel = np.zeros((a, t, 2))
        self._valid = np.zeros((a, t), dtype=bool)
        self._id = np.zeros(a, dtype=np.uint64)
        self._type = np.zeros(a, dtype=np.uint8)
        self._sub_type = np.zeros(a, dtype=np.uint8)
        self._used = np.zeros(a, dtype=bool)
        self._last_step = np.zeros(a, dtype=np.int64)
        self._last_pos = np.zeros((a, 2))
        self._slot_of: dict[int, int] = {}
        self._origin_ns: int | None = None
        self._step: int | None = None
        self._stamp_ns = 0
        self.resets = 0
        self.refused_agents = 0
        self.restarted_tracks = 0    # tracks that jumped and started a new history
        self.last_reset_reason = ''

    def __len__(self) -> int:
        return len(self._slot_of)

    def reset(self) -> None:
        self._valid[:] = False
        self._used[:] = False
        self._slot_of.clear()
        self._origin_ns = None
        self._step = None

    def add_frame(self, stamp_ns: int, track_id, position, heading, velocity, obj_type,
                  sub_type) -> bool:
        """Store one frame (M agents). Returns False if the history was reset first (stamps
        went backwards, or a scene jump: ``last_reset_reason`` says which); the frame is then
        stored as the first of a new history."""
        went_back = self._step is not None and stamp_ns < self._stamp_ns - self.step_ns // 2
        reason = 'stamps went backwards' if went_back else ''
        ids = np.asarray(track_id, dtype=np.uint64)
        xy = np.asarray(position, dtype=np.float64)[:, :2]
        jumped = np.zeros(len(ids), bool)
        if not reason and self._step is not None and len(ids):
            jumped, known = self._jumps(stamp_ns, ids, xy)
            if known and jumped.sum() * 2 > known:
                reason = (f'scene jump: {int(jumped.sum())} of {known} known tracks moved more '
                          f'than {JUMP_SPEED_MPS:g} m/s allows')
        if reason:
            self.resets += 1
            self.last_reset_reason = reason
            self.reset()
            jumped = np.zeros(len(ids), bool)
        if self._origin_ns is None:
            self._origin_ns = int(stamp_ns)
        k = int(round((int(stamp_ns) - self._origin_ns) / self.step_ns))
        if self._step is not None and k > self._step:
            # Steps skipped since the last frame (and the new one) lose what they held. Only the
            # last ``steps`` of them have a slot: the work is bounded by the steps kept, never by
            # the time span (a jump of 5e7 s is 5e8 steps, of which 50 are cleared).
            first = max(self._step + 1, k - self.steps + 1)
            skipped = np.arange(first, k + 1) % self.steps
            self._valid[:, skipped] = False
        self._step = k if self._step is None else max(self._step, k)
        self._stamp_ns = int(stamp_ns)
        slot_t = k % self.steps

        slots = np.array([self._slot_for(int(i), k) for i in ids.tolist()], dtype=np.int64)
        ok = slots >= 0
        restart = slots[ok & jumped]
        self._valid[restart] = False                 # another object under a known id
        self.restarted_tracks += len(restart)
        s = slots[ok]
        self._pos[s, slot_t] = xy[ok]
        self._last_pos[s] = xy[ok]
        self._heading[s, slot_t] = np.asarray(heading, dtype=np.float64)[ok]
        self._vel[s, slot_t] = np.asarray(velocity, dtype=np.float64)[ok, :2]
        self._type[s] = np.asarray(obj_type, dtype=np.uint8)[ok]
        self._sub_type[s] = np.asarray(sub_type, dtype=np.uint8)[ok]
        self._valid[s, slot_t] = True
        self._last_step[s] = k
        self._forget_stale(k)
        return not reason

    def _jumps(self, stamp_ns: int, ids: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, int]:
        """(tracks of the frame that moved impossibly far since their last step, known tracks)."""
        slots = np.array([self._slot_of.get(int(i), -1) for i in ids.tolist()], dtype=np.int64)
        known = slots >= 0
        jumped = np.zeros(len(ids), bool)
        if known.any():
            k = int(round((int(stamp_ns) - self._origin_ns) / self.step_ns))
            s = slots[known]
            dt = np.maximum(k - self._last_step[s], 1) * (self.step_ns / 1e9)
            with np.errstate(invalid='ignore', over='ignore'):
                moved = np.hypot(*(xy[known] - self._last_pos[s]).T)
            jumped[known] = ~(moved <= JUMP_SPEED_MPS * dt + JUMP_MARGIN_M)
        return jumped, int(known.sum())

    def _slot_for(self, track_id: int, k: int) -> int:
        slot = self._slot_of.get(track_id)
        if slot is not None:
            return slot
        free = np.flatnonzero(~self._used)
        if free.size == 0:
            self._forget_stale(k)
            free = np.flatnonzero(~self._used)
            if free.size == 0:
                self.refused_agents += 1
                return -1
        slot = int(free[0])
        self._used[slot] = True
        self._valid[slot] = False
        self._id[slot] = track_id
        self._slot_of[track_id] = slot
        return slot

    def _forget_stale(self, k: int) -> None:
        stale = self._used & (k - self._last_step > self.drop_after_steps)
        for slot in np.flatnonzero(stale).tolist():
            del self._slot_of[int(self._id[slot])]
        self._used[stale] = False
        self._valid[stale] = False

    def snapshot(self) -> HistorySnapshot:
        """All agents held, steps ordered oldest -> newest (newest = the last frame's step)."""
        slots = np.flatnonzero(self._used)
        if self._step is None:
            order = np.arange(self.steps)
        else:
            order = (np.arange(self._step - self.steps + 1, self._step + 1)) % self.steps
        return HistorySnapshot(
            stamp_ns=self._stamp_ns, track_id=self._id[slots].copy(), type=self._type[slots].copy(),
            sub_type=self._sub_type[slots].copy(),
            position=self._pos[slots][:, order], heading=self._heading[slots][:, order],
            velocity=self._vel[slots][:, order], valid=self._valid[slots][:, order])


#: ``smooth_history`` values of :class:`copad_predictor.live.LivePredictor`.
SMOOTHERS = ('none', 'rts', 'rts_all', 'kf')


class CausalFilter:
    """Forward-only constant-velocity Kalman filter per fused track, applied to each frame
    before it goes into the history (``smooth_history='kf'``, issue 22 item 6).

    The fusion node's fused rows are per-frame estimates (track-to-track fusion, no temporal
    filter), so a target's last steps jitter (RMS second difference ~0.19 m on copad-sim
    against 0.01 m for the truth and the offline fusion), which the model, trained on the
    offline fusion's filtered and smoothed histories, reads as motion. This is the offline
    fusion's filter (:func:`copad_fusion.offline.kalman_fuse_pairs`: constant velocity,
    ``noise.process_accel_std``, the vehicle source's ``position_std`` / ``velocity_std``,
    initial velocity std ``noise.initial_velocity_std`` without velocity), run causally: a
    step's output never changes afterwards, so the streaming cache stays valid (no rebuild,
    unlike the window smoothers). A track starts again (its raw row, as the offline filter's
    first step) when it is new, after a gap of more than ``max_gap_s``, or when its row is
    farther from the prediction than a road user can move (the history's jump rule); stamps
    going back reset everything."""

    def __init__(self, fusion_config=None, *, step_s: float = STEP_S, max_gap_s: float = 1.0,
                 max_tracks: int = 4096):
        from copad_fusion.config import FusionConfig
        from copad_fusion.offline import cv_predict, cv_update
        self._predict, self._update = cv_predict, cv_update
        cfg = fusion_config or FusionConfig()
        src = cfg.noise.vehicle
        self.wp = 1.0 / src.position_std ** 2
        self.wv = 1.0 / src.velocity_std ** 2 if src.use_velocity else 0.0
        self.q = cfg.noise.process_accel_std ** 2
        self.v0 = cfg.noise.initial_velocity_std ** 2
        self.step_ns = int(round(step_s * 1e9))
        self.max_gap_ns = int(round(max_gap_s * 1e9))
        # Tracks remembered at most (the least recently seen go first): ids that change every
        # frame (a hostile or broken sender) cannot grow the state past this.
        self.max_tracks = max_tracks
        self.reset()

    def reset(self) -> None:
        self._state: dict[int, tuple] = {}     # id -> (stamp_ns, pos (2,), vel (2,), p11, p12, p22)
        self._stamp_ns: int | None = None

    def __len__(self) -> int:
        return len(self._state)

    def __call__(self, stamp_ns: int, track_id, position, velocity):
        """Filtered (position (M, 2), velocity (M, 2)) of one frame's rows (inputs unchanged)."""
        stamp_ns = int(stamp_ns)
        if self._stamp_ns is not None and stamp_ns < self._stamp_ns - self.step_ns // 2:
            self.reset()
        ids = [int(i) for i in np.asarray(track_id, np.uint64).tolist()]
        zp = np.asarray(position, np.float64)[:, :2]
        zv = np.asarray(velocity, np.float64)[:, :2]
        if self.wv == 0.0:
            zv = np.zeros_like(zv)
        m = len(ids)
        pos, vel = zp.copy(), zv.copy()
        p11 = np.full(m, 1.0 / self.wp)
        p12 = np.zeros(m)
        p22 = np.full(m, 1.0 / self.wv if self.wv > 0 else self.v0)
        old = [self._state.get(i) for i in ids]
        dt_ns = np.array([stamp_ns - o[0] if o is not None else -1 for o in old], np.int64)
        known = (dt_ns > 0) & (dt_ns <= self.max_gap_ns)
        if known.any():
            k = np.flatnonzero(known)
            dt = dt_ns[k] / 1e9
            op = np.stack([old[j][1] for j in k])
            ov = np.stack([old[j][2] for j in k])
            a0, b0, c0 = (np.array([old[j][n] for j in k]) for n in (3, 4, 5))
            # (2, n) states: the offline filter's predict and update (cv_predict / cv_update)
            pp, vt, a1, b1, c1 = self._predict(op.T, ov.T, a0, b0, c0, dt, self.q)
            moved = np.hypot(*(zp[k].T - pp))
            ok = moved <= JUMP_SPEED_MPS * dt + JUMP_MARGIN_M           # else: start again
            k = k[ok]
            pk, vk, p11[k], p12[k], p22[k] = self._update(
                pp[:, ok], vt[:, ok], a1[ok], b1[ok], c1[ok], zp[k].T, zv[k].T,
                self.wp, self.wv)
            pos[k], vel[k] = pk.T, vk.T
        for j, i in enumerate(ids):
            self._state[i] = (stamp_ns, pos[j], vel[j], p11[j], p12[j], p22[j])
        stale = [i for i, st in self._state.items() if stamp_ns - st[0] > self.max_gap_ns]
        for i in stale:
            del self._state[i]
        if len(self._state) > self.max_tracks:
            by_age = sorted(self._state, key=lambda i: self._state[i][0])
            for i in by_age[:len(self._state) - self.max_tracks]:
                del self._state[i]
        self._stamp_ns = stamp_ns if self._stamp_ns is None else max(self._stamp_ns, stamp_ns)
        return pos, vel


def smooth_window(snap: HistorySnapshot, fusion_config=None, *, keep_last: bool = True
                  ) -> HistorySnapshot:
    """The buffered window smoothed as the offline fusion smooths a fused track (issue 22): the
    constant-velocity Kalman filter of :func:`copad_fusion.offline.kalman_fuse_pairs` over each
    agent's buffered rows (position + velocity, the vehicle source's noise of
    ``fusion_config``, default :class:`copad_fusion.config.FusionConfig`), then its
    Rauch-Tung-Striebel pass :func:`copad_fusion.offline.smooth_pairs`, all agents in one
    batch. Steps without a row stay as they are (not valid). ``keep_last``: the newest step
    keeps the buffer's value (the fused state the fusion node published, from which the model
    predicts, as the offline smoother leaves the last step at its filter's state); else it is
    the filter's state over the buffered rows."""
    from copad_fusion.config import FusionConfig
    from copad_fusion.offline import kalman_fuse_pairs, smooth_pairs
    n, t = snap.valid.shape
    if n == 0 or t < 2:
        return snap
    cfg = fusion_config or FusionConfig()
    valid = snap.valid
    first = np.argmax(valid, axis=1)
    ref = snap.position[np.arange(n), first]                       # (N, 2) local origins
    z = np.concatenate([snap.position - ref[:, None], snap.velocity], axis=-1)   # (N, T, 4)
    z = np.where(valid[..., None], z, 0.0)
    xs, ps = kalman_fuse_pairs(z, valid, z, np.zeros_like(valid), cfg, STEP_S)
    sm = smooth_pairs(xs, ps, cfg, STEP_S)
    pos = np.where(valid[..., None], sm[..., :2] + ref[:, None], snap.position)
    vel = np.where(valid[..., None], sm[..., 2:], snap.velocity)
    if keep_last:
        pos[:, -1], vel[:, -1] = snap.position[:, -1], snap.velocity[:, -1]
    return replace(snap, position=pos, velocity=vel)
