"""Scoring recorded prediction streams against the truth inside a bag (ROS-free).

Used by ``make demo``, ``copad_testing`` metric helpers and the latency/quality benchmarks.

Inputs are the numpy forms of recorded topics: the predictions of one or more methods (fused
ids), the fused tracks they were made from (whose provenance ``vehicle_track_id`` /
``roadside_track_id`` says which source tracks fed each fused id at that stamp), and the truth
frames: ``/v2x/ground_truth/tracks`` (``truth='ground-truth'``, default here: the synthesizer's
noise-free agents, each row carrying the id the agent had in each view) or
``/v2x/vehicle/tracks`` (``truth='vehicle-side'``: the official benchmark's vehicle-side
future). A predicted fused id is resolved to a truth agent through its vehicle-side id (the
latest one of that fused id in the scene), else (ground truth only) its roadside id; its future
is that agent's positions over the next 5 s, within the same scene.

Scenes: the bag metadata's scene table (``copad_bag.scenes``, :meth:`copad_bag.reader.Bag.scenes`:
stamp range per scene) where given; without it (other bags), scene boundaries are jumps in the
truth stamps (> 1.5 steps forward, or backward). Frames are assigned to scenes in their recorded
order, so scenes that overlap in time (consecutive windows of one recording) stay apart: a
stream moves to the next scene when its stamp leaves the current scene's range or goes back.

Evaluation frames: ``'official'`` = the last history step (step 49 from the scene start) of every
scene with a full 10 s, or ``'all'`` = every fused stamp. :func:`compare` scores several methods
on the SAME frames and agents: a frame some method has no prediction for (the node skipped it) is
left out for every method and counted, and so is an agent not predicted by every method. Every
candidate target is either scored or dropped with a reason (scored + dropped = candidates).
"""
from __future__ import annotations

import numpy as np

from copad_msgs_py.arrays import NO_TRACK, PredictionArrays, TrackArrays
from copad_msgs_py.codes import OBJECT_TYPES, TAG_TARGET_AGENT
from copad_predictor.metrics import (CLASSES, STATIONARY_THRESHOLD, AgentRecords,
                                     MetricAccumulator, class_of_type)

STEP_NS = 100_000_000
#: Stamps closer than this are the same step.
TOL_NS = STEP_NS // 4
FUTURE = 50
HISTORY = 50
GROUPS = ('target', 'all')
TRUTHS = ('ground-truth', 'vehicle-side')
TRUTH_LABELS = {'ground-truth': "synthesizer noise-free truth (/v2x/ground_truth/tracks)",
                'vehicle-side': 'vehicle-side future (/v2x/vehicle/tracks)'}

R_NO_FUSED = 'no fused frame at the stamp'
R_NOT_PREDICTED = 'not predicted by every method (e.g. fewer than 2 observed history steps)'
R_NO_TRACK = 'no fused track resolves to it'
R_NO_VEH_ID = 'no vehicle-side id (roadside-only track)'
R_NO_AGENT = 'not matched to a true agent'
R_FINAL = 'final future step missing'
R_INCOMPLETE = 'incomplete future (a future step missing)'

DEFINITIONS = {
    'frames': 'evaluation frames: official = step 49 of every scene with a full 10 s (scene '
              'start = the bag metadata\'s stamp_start_ns, else the first truth stamp); a frame '
              'is scored only where every compared method has a prediction at it (the others are '
              'left out for all methods and counted per method in skipped_by).',
    'target': 'TARGET_AGENT: the truth\'s TARGET_AGENT at an evaluation frame, scored through '
              'the first fused track that resolves to it, with the final future step known.',
    'all': 'all agents: every fused track of an evaluation frame, predicted by every method, '
           'resolved to a truth agent, with all 50 future steps known in the truth.',
    'stationary': f'stationary agent: every known true future position within '
                  f'{STATIONARY_THRESHOLD} m of the first one (where it stands).',
    'metrics': 'as copad-eval (copad_predictor.evaluate.DEFINITIONS): best mode by final '
               'displacement, miss at 2.0 m, jerk [m/s^3] by third differences at 10 Hz, Brier '
               'score of the best mode.',
}


def _rows(frames: list[TrackArrays]) -> dict[str, np.ndarray]:
    if not frames:
        return {k: np.zeros(0) for k in ('stamp', 'id', 'pos', 'tag', 'veh', 'road')}
    return {'stamp': np.concatenate([np.full(len(f), f.stamp_ns, np.int64) for f in frames]),
            'id': np.concatenate([f.id for f in frames]),
            'pos': np.concatenate([f.position[:, :2] for f in frames]),
            'tag': np.concatenate([f.tag for f in frames]),
            'veh': np.concatenate([f.vehicle_track_id for f in frames]),
            'road': np.concatenate([f.roadside_track_id for f in frames])}


def scene_segments(stamps_ns: np.ndarray) -> list[np.ndarray]:
    """Sorted unique stamps split where they jump (> 1.5 steps forward)."""
    s = np.unique(np.asarray(stamps_ns, np.int64))
    if s.size == 0:
        return []
    cut = np.flatnonzero(np.diff(s) > 1.5 * STEP_NS) + 1
    return np.split(s, cut)


def scenes_from_jumps(stamps_in_order) -> list[dict]:
    """Fallback scene table of a stream without scene metadata: a new scene where the stamps (in
    their recorded order) jump forward by > 1.5 steps or go back."""
    out: list[dict] = []
    prev = None
    for s in (int(x) for x in stamps_in_order):
        if prev is None or s < prev or s - prev > 1.5 * STEP_NS:
            out.append({'scene_id': f'segment{len(out)}', 'stamp_start_ns': s, 'stamp_end_ns': s})
        out[-1]['stamp_end_ns'] = max(out[-1]['stamp_end_ns'], s)
        prev = s
    return out


def assign_scenes(stamps_in_order, scenes: list[dict]) -> list[int]:
    """Scene index of every stamp of a stream, in recorded order (-1: in no scene). A stream
    stays in its scene while the stamp is inside the scene's range and does not go back; else it
    moves to the next scene (in table order) whose range holds the stamp."""
    lo = [int(s['stamp_start_ns']) - TOL_NS for s in scenes]
    hi = [int(s['stamp_end_ns']) + TOL_NS for s in scenes]
    n = len(scenes)
    out, cur, prev = [], -1, None
    for s in (int(x) for x in stamps_in_order):
        if not (cur >= 0 and lo[cur] <= s <= hi[cur] and (prev is None or s >= prev)):
            nxt = next((j for j in range(cur + 1, n) if lo[j] <= s <= hi[j]), None)
            if nxt is None:
                nxt = next((j for j in range(0, max(cur, -1) + 1) if lo[j] <= s <= hi[j]), None)
            if nxt is None:
                out.append(-1)
                continue
            cur = nxt
        out.append(cur)
        prev = s
    return out


class GroundTruth:
    """Index over recorded truth frames (ground truth, or the vehicle view with
    ``kind='vehicle-side'``) per scene: future lookup and view-id resolution.

    ``scenes``: the bag's scene table (``Bag.scenes()``); None or [] = from stamp jumps.
    Frames must be in their recorded (bag) order when scenes overlap in time.
    """

    def __init__(self, gt_frames: list[TrackArrays], scenes: list[dict] | None = None, *,
                 kind: str = 'ground-truth'):
        if kind not in TRUTHS:
            raise ValueError(f'truth must be one of {TRUTHS}, got {kind!r}')
        self.kind = kind
        stamps = [int(f.stamp_ns) for f in gt_frames]
        self.scene_source = ('bag metadata (copad_bag.scenes)' if scenes
                             else 'stamp jumps (no scene metadata)')
        self.scenes = list(scenes) if scenes else scenes_from_jumps(stamps)
        sc = assign_scenes(stamps, self.scenes)
        self._pos, self._tag, self._type = {}, {}, {}
        self._by_veh, self._by_road = {}, {}
        self._targets: dict[tuple[int, int], list[int]] = {}
        self._ids: list[set] = [set() for _ in self.scenes]
        st: list[set] = [set() for _ in self.scenes]
        for k, f in zip(sc, gt_frames):
            if k < 0:
                continue
            t = int(f.stamp_ns)
            st[k].add(t)
            for i, p, g, ty, v, d in zip(f.id.tolist(), f.position[:, :2], f.tag.tolist(),
                                         f.type.tolist(), f.vehicle_track_id.tolist(),
                                         f.roadside_track_id.tolist()):
                key = (k, t, int(i))
                self._pos[key], self._tag[key], self._type[key] = p, int(g), int(ty)
                self._ids[k].add(int(i))
                if int(g) == TAG_TARGET_AGENT:
                    self._targets.setdefault((k, t), []).append(int(i))
                if kind == 'ground-truth':
                    if v != int(NO_TRACK):
                        self._by_veh[(k, t, int(v))] = int(i)
                    if d != int(NO_TRACK):
                        self._by_road[(k, t, int(d))] = int(i)
        self._stamps = [np.array(sorted(s), np.int64) for s in st]
        #: per scene, the sorted truth stamps (compatible with the former stamp segments)
        self.segments = self._stamps
        self._scenes_of: dict[int, list[int]] = {}
        for k, s in enumerate(self._stamps):
            for t in s.tolist():
                self._scenes_of.setdefault(t, []).append(k)

    @property
    def num_scenes(self) -> int:
        return len(self.scenes)

    def snap(self, scene: int, stamp: int) -> int | None:
        """The truth stamp of ``scene`` within TOL_NS of ``stamp`` (None if none)."""
        s = self._stamps[scene] if 0 <= scene < len(self._stamps) else np.zeros(0, np.int64)
        if not s.size:
            return None
        j = int(np.searchsorted(s, stamp))
        best = min((c for c in (j - 1, j) if 0 <= c < s.size), key=lambda c: abs(s[c] - stamp))
        return int(s[best]) if abs(int(s[best]) - stamp) <= TOL_NS else None

    def scene_at(self, stamp: int) -> int | None:
        ks = self._scenes_of.get(int(stamp))
        if ks:
            return ks[0]
        for k in range(len(self._stamps)):
            if self.snap(k, int(stamp)) is not None:
                return k
        return None

    def official(self) -> list[tuple[int, int]]:
        """(scene, stamp) of the last history step of every complete (10 s) scene."""
        out = []
        for k, s in enumerate(self._stamps):
            if not s.size:
                continue
            start = int(self.scenes[k].get('stamp_start_ns', s[0])) if self.scene_source.startswith(
                'bag') else int(s[0])
            t49 = self.snap(k, start + (HISTORY - 1) * STEP_NS)
            if t49 is None or self.snap(k, t49 + FUTURE * STEP_NS) is None:
                continue
            out.append((k, t49))
        return out

    def official_stamps(self) -> list[int]:
        """The last history step of every complete (100-step) scene."""
        return [t for _, t in self.official()]

    def _scene(self, stamp: int, scene: int | None) -> int | None:
        return self.scene_at(stamp) if scene is None else scene

    def resolve(self, stamp: int, vehicle_id: int, roadside_id: int,
                scene: int | None = None) -> int | None:
        """The truth agent behind a fused track's source ids at ``stamp`` (None if none)."""
        k = self._scene(stamp, scene)
        if k is None:
            return None
        t = self.snap(k, int(stamp))
        if self.kind == 'vehicle-side':
            return int(vehicle_id) if (vehicle_id != int(NO_TRACK)
                                       and int(vehicle_id) in self._ids[k]) else None
        if t is None:
            return None
        if vehicle_id != int(NO_TRACK) and (k, t, int(vehicle_id)) in self._by_veh:
            return self._by_veh[(k, t, int(vehicle_id))]
        if roadside_id != int(NO_TRACK) and (k, t, int(roadside_id)) in self._by_road:
            return self._by_road[(k, t, int(roadside_id))]
        return None

    def future(self, stamp: int, agent: int, scene: int | None = None):
        """(positions (F, 2), valid (F,)) of ``agent`` after ``stamp``, within its scene."""
        pos = np.zeros((FUTURE, 2))
        valid = np.zeros(FUTURE, bool)
        k = self._scene(stamp, scene)
        if k is None:
            return pos, valid
        for i in range(FUTURE):
            t = self.snap(k, int(stamp) + (i + 1) * STEP_NS)
            p = None if t is None else self._pos.get((k, t, int(agent)))
            if p is not None:
                pos[i], valid[i] = p, True
        return pos, valid

    def _at(self, table, stamp, agent, scene):
        k = self._scene(stamp, scene)
        t = None if k is None else self.snap(k, int(stamp))
        return None if t is None else table.get((k, t, int(agent)))

    def is_target(self, stamp: int, agent: int, scene: int | None = None) -> bool:
        return self._at(self._tag, stamp, agent, scene) == TAG_TARGET_AGENT

    def agent_class(self, stamp: int, agent: int, scene: int | None = None) -> str:
        code = self._at(self._type, stamp, agent, scene)
        if code is None:             # vehicle-side: the agent may be unseen at the stamp itself
            k = self._scene(stamp, scene)
            code = next((self._type[(k, t, int(agent))] for t in self._stamps[k].tolist()
                         if (k, t, int(agent)) in self._type), None) if k is not None else None
        name = OBJECT_TYPES[code] if code is not None and 0 <= code < len(OBJECT_TYPES) else ''
        return class_of_type(name)

    def targets_at(self, scene: int, stamp: int) -> list[int]:
        """The TARGET_AGENT ids of the truth at ``stamp`` of ``scene``."""
        t = self.snap(scene, int(stamp))
        if t is None:
            return []
        return sorted(set(self._targets.get((scene, t), [])))


def _keyed(stamps_in_order, items, gt: GroundTruth) -> dict:
    """{(scene, truth stamp): item} of a stream (the first item per key wins)."""
    out = {}
    for k, s, it in zip(assign_scenes(stamps_in_order, gt.scenes), stamps_in_order, items):
        if k < 0:
            continue
        t = gt.snap(k, int(s))
        key = (k, t if t is not None else int(s))
        out.setdefault(key, it)
    return out


def _provenance(fused_frames: list[TrackArrays], gt: GroundTruth) -> dict:
    """{(scene, stamp): (frame, {fused id: (vehicle id, roadside id)})}: the ids at that stamp,
    or where a side is NO_TRACK, the latest id of that side for the fused id in the scene."""
    out = {}
    last: dict[tuple[int, int], list[int]] = {}
    stamps = [int(f.stamp_ns) for f in fused_frames]
    for k, s, f in zip(assign_scenes(stamps, gt.scenes), stamps, fused_frames):
        if k < 0:
            continue
        prov = {}
        for i, v, r in zip(f.id.tolist(), f.vehicle_track_id.tolist(),
                           f.roadside_track_id.tolist()):
            mem = last.setdefault((k, int(i)), [int(NO_TRACK), int(NO_TRACK)])
            if v != int(NO_TRACK):
                mem[0] = int(v)
            if r != int(NO_TRACK):
                mem[1] = int(r)
            prov[int(i)] = (int(v) if v != int(NO_TRACK) else mem[0],
                            int(r) if r != int(NO_TRACK) else mem[1])
        t = gt.snap(k, s)
        out.setdefault((k, t if t is not None else s), (f, prov))
    return out


def compare(methods: dict[str, list[PredictionArrays]], fused_frames: list[TrackArrays],
            truth_frames: list[TrackArrays], *, truth: str = 'ground-truth',
            scenes: list[dict] | None = None, stamps: str = 'official') -> dict:
    """Score several recorded/replayed prediction streams on the same frames and agents.

    ``truth_frames``: the ground-truth frames (``truth='ground-truth'``) or the vehicle frames
    (``'vehicle-side'``) of the played bag, in bag order; ``scenes``: ``Bag.scenes()``.
    Returns the accounting (scenes, evaluation frames, candidates / scored / dropped per agent
    set) and ``methods[name]`` = {'target', 'all': minADE/minFDE/MR/count; 'details',
    'per_class': copad-eval's extended metrics}.
    """
    if stamps not in ('official', 'all'):
        raise ValueError(f"stamps must be 'official' or 'all', got {stamps!r}")
    gt = GroundTruth(truth_frames, scenes, kind=truth)
    names = list(methods)
    fused = _provenance(fused_frames, gt)
    preds = {m: _keyed([p.stamp_ns for p in methods[m]], methods[m], gt) for m in names}
    wanted = gt.official() if stamps == 'official' else sorted(fused)
    frames = {'wanted': len(wanted), 'no_fused_frame': 0, 'left_out': 0,
              'skipped_by': {m: 0 for m in names}, 'scored': 0}
    acc = {m: {g: MetricAccumulator() for g in GROUPS} for m in names}
    rec = {m: {g: AgentRecords() for g in GROUPS} for m in names}
    cand = {g: 0 for g in GROUPS}
    dropped: dict[str, dict[str, int]] = {g: {} for g in GROUPS}

    def drop(g, reason):
        dropped[g][reason] = dropped[g].get(reason, 0) + 1

    def score(g, k, t, agent, rows, fut, valid):
        cls = gt.agent_class(t, agent, k)
        for m in names:
            p, n = rows[m]
            acc[m][g].update(p.positions[n][None], fut[None], valid[None])
            rec[m][g].update(p.positions[n][None], fut[None], valid[None],
                             np.asarray(p.probability[n], np.float64)[None], [cls])

    for key in wanted:
        if key not in fused:
            frames['no_fused_frame'] += 1
            continue
        missing = [m for m in names if key not in preds[m]]
        if missing:
            frames['left_out'] += 1
            for m in missing:
                frames['skipped_by'][m] += 1
            continue
        frames['scored'] += 1
        k, t = key
        f, prov = fused[key]
        index = {m: {int(i): n for n, i in enumerate(preds[m][key].track_id.tolist())}
                 for m in names}
        resolved = {}                                    # agent -> first fused id predicted by all
        for fid in f.id.tolist():
            fid = int(fid)
            cand['all'] += 1
            if not all(fid in index[m] for m in names):
                drop('all', R_NOT_PREDICTED)
                continue
            agent = gt.resolve(t, *prov[fid], scene=k)
            if agent is None:
                drop('all', R_NO_VEH_ID if truth == 'vehicle-side' else R_NO_AGENT)
                continue
            resolved.setdefault(agent, fid)
            fut, valid = gt.future(t, agent, k)
            if not valid.all():
                drop('all', R_INCOMPLETE)
                continue
            score('all', k, t, agent, {m: (preds[m][key], index[m][fid]) for m in names},
                  fut, valid)
        resolved_any = {}
        for fid in f.id.tolist():
            a = gt.resolve(t, *prov[int(fid)], scene=k)
            if a is not None:
                resolved_any.setdefault(a, int(fid))
        for agent in gt.targets_at(k, t):
            cand['target'] += 1
            if agent not in resolved_any:
                drop('target', R_NO_TRACK)
                continue
            if agent not in resolved:
                drop('target', R_NOT_PREDICTED)
                continue
            fut, valid = gt.future(t, agent, k)
            if not valid[-1]:
                drop('target', R_FINAL)
                continue
            fid = resolved[agent]
            score('target', k, t, agent, {m: (preds[m][key], index[m][fid]) for m in names},
                  fut, valid)
    out_methods = {}
    for m in names:
        out_methods[m] = {g: acc[m][g].result() for g in GROUPS}
        out_methods[m]['details'] = {g: rec[m][g].result() for g in GROUPS}
        out_methods[m]['per_class'] = {g: rec[m][g].per_class() for g in GROUPS}
    scored = {g: (out_methods[names[0]][g]['count'] if names else 0) for g in GROUPS}
    return {'truth': truth, 'ground_truth': TRUTH_LABELS[truth], 'stamps': stamps,
            'scene_source': gt.scene_source, 'scenes': gt.num_scenes,
            'frames': frames['scored'], 'evaluation_frames': frames, 'candidates': cand,
            'scored': scored, 'dropped': dropped, 'definitions': DEFINITIONS,
            'methods': out_methods}


def evaluate(predictions: list[PredictionArrays], fused_frames: list[TrackArrays],
             gt_frames: list[TrackArrays], *, stamps: str = 'official',
             scenes: list[dict] | None = None, truth: str = 'ground-truth') -> dict:
    """One stream: {'target', 'all': minADE/minFDE/MR/count, 'frames': n, 'details',
    'per_class', and the accounting of :func:`compare`}."""
    res = compare({'model': predictions}, fused_frames, gt_frames, truth=truth, scenes=scenes,
                  stamps=stamps)
    m = res.pop('methods')['model']
    res.update(m)
    return res


def accounting_lines(res: dict) -> list[str]:
    """Plain-text lines: truth, scenes, frames, candidates / scored / dropped with reasons."""
    fr = res['evaluation_frames']
    skipped = ', '.join(f'{m}: {n}' for m, n in fr['skipped_by'].items() if n)
    lines = [f"Truth: {res['ground_truth']}; scenes: {res['scenes']} (from {res['scene_source']});"
             f" evaluation frames ({res['stamps']}): {fr['wanted']} wanted, {fr['scored']} "
             f"scored, {fr['no_fused_frame']} without a fused frame, {fr['left_out']} left out "
             'for every method because a method had no prediction there'
             + (f' ({skipped})' if skipped else '') + '.']
    for g, label in (('target', 'TARGET_AGENT'), ('all', 'all agents')):
        d = res['dropped'][g]
        why = ', '.join(f'{n} {r}' for r, n in sorted(d.items(), key=lambda x: -x[1]))
        lines.append(f"{label}: {res['candidates'][g]} candidates, {res['scored'][g]} scored, "
                     f"{sum(d.values())} dropped" + (f' ({why})' if why else '') + '.')
    return lines


__all__ = ['CLASSES', 'GroundTruth', 'assign_scenes', 'compare', 'evaluate', 'scene_segments',
           'scenes_from_jumps', 'accounting_lines']
