"""copad-eval: minADE / minFDE / MR of a checkpoint (and of constant velocity) on one split.

    copad-eval --data DIR --checkpoint CKPT [--split val] [--truth vehicle-side|ground-truth]
               [--json OUT] [--markdown OUT] [--plot N --plot-dir D] [--reliability-plot PNG]
               [--max-scenes N]
               [--batch-size B] [--cache-dir D]

Metrics at K = 6, best mode by final displacement, miss at 2.0 m, on the TARGET_AGENT (official)
and on "all agents" (every track of the history with >= 2 observed steps and a complete true
future), per class (vehicles, pedestrians, cyclists, other) too; smoothness (mean absolute jerk
of the best mode vs the truth), stationary agents, and the calibration of the mode
probabilities (Brier score of the best mode, reliability table; a plot with ``--plot``).

The truth (``--truth``; default: the one the checkpoint was trained on, its ``target_source``):
``vehicle-side`` (the official benchmark: the vehicle-side future of the track's vehicle-side id)
or ``ground-truth`` (the ``copad-ground-truth/`` folder of the dataset: copad-sim's noise-free
future where copad-sim wrote the folder - its marker ``copad-ground-truth/copad-sim.json`` - and
"ground truth" otherwise; scenes without that file are dropped and counted, a folder without any
is a data error, exit 1). The run prints which truth it used and why. Every output names the
truth, the number of scenes, and per agent set the candidates, the targets scored and the
targets dropped with the reason (scored + dropped = candidates). Exit codes: 0 done, 1 a data
error (one line naming the file), 2 usage or missing input (copad_dataset.cliutil).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch

from .baseline import constant_velocity
from .config import CoPADConfig
from .data.batch import Batch, collate
from .history import SMOOTHERS
from .metrics import (CLASSES, LANE_CHECK_EVERY, MISS_THRESHOLD, OFF_LANE_M,
                      STATIONARY_THRESHOLD, AgentRecords, MetricAccumulator, class_of_type,
                      evaluation_masks)
from .predict import model_temperature, outputs_to_scene
from .vocab import AGENT_TYPES

GROUPS = ('target', 'all')
#: --truth value -> preprocessing ``target_source``.
TRUTH_SOURCES = {'vehicle-side': 'vehicle', 'ground-truth': 'ground_truth'}
#: --truth value -> label written in the outputs (``result['ground_truth']``).
TRUTH_LABELS = {'vehicle-side': 'vehicle-side future',
                'ground-truth': 'ground truth'}
#: The label of ``ground-truth`` in a folder copad-sim wrote (copad_dataset.layout.is_copad_sim).
SIM_TRUTH_LABEL = 'synthesizer noise-free truth'


def truth_label(truth: str, root=None) -> str:
    """The words for ``truth`` in the outputs: "ground truth" unless ``root`` is copad-sim's."""
    if truth == 'ground-truth' and root is not None:
        from copad_dataset.layout import is_copad_sim
        if is_copad_sim(root):
            return SIM_TRUTH_LABEL
    return TRUTH_LABELS[truth]


def resolve_truth(cfg: CoPADConfig, truth: str | None) -> tuple[str, str]:
    """(the --truth value to use, why): the one given, else the checkpoint's target_source."""
    if truth is not None:
        return truth, f'given by --truth (the checkpoint was trained on target_source='\
                      f'{cfg.target_source})'
    return truth_of_config(cfg), f'the checkpoint\'s target_source={cfg.target_source} ' \
                                 '(--truth overrides)'
METHOD_LABELS = {'model': 'CoPAD', 'constant_velocity': 'constant velocity'}

#: Drop reasons (keys of ``result['dropped'][group]``), in the order they are tested.
R_HISTORY = 'fewer than 2 observed history steps'
R_NO_VEH_ID = 'no vehicle-side id (roadside-only track)'
R_NO_VEH_FUTURE = 'no vehicle-side future (its vehicle-side track ends with the history)'
R_NO_TARGET = 'no future at all in the truth'
R_NO_GT = 'no ground-truth future (no true agent matched to the track, or it leaves)'
R_FINAL = 'final future step missing'
R_INCOMPLETE = 'incomplete future (a future step missing)'
R_NO_GT_FILE = 'no ground-truth file (copad-ground-truth/<split>/data/<scene>.csv)'

DEFINITIONS = {
    'target': 'TARGET_AGENT (official): the dataset\'s TARGET_AGENT track of the history, '
              'predicted (>= 2 observed history steps), with the final future step known in the '
              'truth (ADE over the known steps).',
    'all': 'all agents: every track observed in the 5 s history (after the fusion of the '
           'checkpoint\'s input mode) with >= 2 observed history steps and all 50 future steps '
           'known in the truth.',
    'candidates': 'target: the TARGET_AGENT tracks of the history; all: every track of the '
                  'history. scored + dropped = candidates.',
    'best_mode': 'the mode with the smallest final displacement; miss = its final error > '
                 f'{MISS_THRESHOLD} m.',
    'jerk': 'mean absolute jerk [m/s^3]: mean |third finite difference| / dt^3 over the 50 future '
            'points (dt = 0.1 s, windows of 4 consecutive known points), of the best mode and of '
            'the true future; ratio = best mode / truth.',
    'stationary': f'stationary agent: every known true future position within '
                  f'{STATIONARY_THRESHOLD} m of the first one (where it stands); medians of the '
                  'final displacement of the best mode and of the top-probability mode from there.',
    'brier': 'Brier score of the best mode: sum_k (p_k - [k = best])^2, mean over agents (uniform '
             'probabilities at K = 6: 0.833); reliability: over all (agent, mode) pairs, '
             'probability bin vs frequency of being the best mode; ECE over 10 bins. '
             'Brier-minFDE (Argoverse 2): minFDE + (1 - p_best)^2. ECE within 2 m '
             '(reliability_2m): over all (agent, mode) pairs, the event "this mode\'s endpoint is '
             f'within {MISS_THRESHOLD} m of the truth", 10 equal-width probability bins over '
             '[0, 1], sum of count / total x |frequency - mean probability|. Probabilities at the '
             'checkpoint\'s mode temperature (result "temperature").',
    'lane_following': f'share of the future points (every {LANE_CHECK_EVERY}th step) farther '
                      f'than {OFF_LANE_M} m from every lane centreline of the map the model sees '
                      '(its lane vectors, within map_radius, at most max_lane_vectors), for the '
                      'top-probability mode, all K modes, and the true future.',
    'classes': 'vehicles = VEHICLE, pedestrians = PEDESTRIAN, cyclists = BICYCLE, other = '
               'UNKNOWN / UNKNOWN_UNMOVABLE (the dataset\'s type strings).',
}


def filter_single_view_config(cfg: CoPADConfig) -> CoPADConfig:
    """``cfg`` with the fusion's ``offline.filter_unmatched`` on (see --filter-single-view); a
    checkpoint that does not fuse with the offline Kalman filter (fusion != 'kf') is refused."""
    from copad_dataset.cliutil import UsageError
    if cfg.fusion != 'kf':
        raise UsageError(f"--filter-single-view needs a checkpoint with fusion 'kf' (this one: "
                         f'{cfg.fusion!r})')
    fc = dict(cfg.fusion_config or {})
    fc['offline'] = {**dict(fc.get('offline') or {}), 'filter_unmatched': True}
    return cfg.replace(fusion_config=fc)


def truth_of_config(cfg: CoPADConfig) -> str:
    return 'vehicle-side' if cfg.target_source == 'vehicle' else 'ground-truth'


def eval_config(cfg: CoPADConfig, truth: str | None) -> CoPADConfig:
    """The checkpoint's config with the preprocessing's ``target_source`` set for ``truth``."""
    if truth is None:
        return cfg
    if truth not in TRUTH_SOURCES:
        raise ValueError(f'--truth must be one of {sorted(TRUTH_SOURCES)}, got {truth!r}')
    return cfg.with_overrides({'target_source': TRUTH_SOURCES[truth]})


def scenes_for_truth(root, split: str, scene_ids: list[str], truth: str):
    """(scene ids to evaluate, {dropped reason: count}). ``ground-truth`` keeps the scenes with a
    ground-truth file; raises FileNotFoundError naming the folder when there is none at all."""
    if truth != 'ground-truth':
        return list(scene_ids), {}
    from copad_dataset.layout import ground_truth_csv
    keep = [s for s in scene_ids if ground_truth_csv(root, split, s).is_file()]
    if scene_ids and not keep:
        folder = ground_truth_csv(root, split, 'x').parent
        raise FileNotFoundError(
            f'truth ground-truth: no scene with ground truth found in {folder} ({len(scene_ids)} '
            f'scene(s) of split {split!r}, none with a ground-truth file; the copad-ground-truth/ '
            'folder exists for scenes made by copad-sim); use --truth vehicle-side')
    dropped = len(scene_ids) - len(keep)
    return keep, ({R_NO_GT_FILE: dropped} if dropped else {})


def merged_history(batch: Batch, b: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, T, 2), (N, T) history of scene ``b`` over all views (the first view wins)."""
    pos = batch.agent_pos[b].cpu().numpy()              # (V, N, T, 2)
    val = batch.agent_valid[b].cpu().numpy()
    out_p, out_v = pos[0].copy(), val[0].copy()
    for v in range(1, pos.shape[0]):
        take = ~out_v & val[v]
        out_p[take] = pos[v][take]
        out_v |= val[v]
    return out_p, out_v


def drop_reasons(agent_mask, predict_mask, target_valid, is_target, truth: str,
                 has_vehicle_id=None) -> dict[str, dict[str, np.ndarray]]:
    """Per agent set, {reason: (N,) bool} of the candidates that are not scored (one reason per
    agent, the first that applies). ``has_vehicle_id`` (N,) bool or None (unknown)."""
    am, pm = np.asarray(agent_mask, bool), np.asarray(predict_mask, bool)
    tv = np.asarray(target_valid, bool)
    cand = {'target': am & np.asarray(is_target, bool), 'all': am}
    none_at_all = pm & ~tv.any(axis=1)
    if truth == 'vehicle-side' and has_vehicle_id is not None:
        hv = np.asarray(has_vehicle_id, bool)
        future = [(R_NO_VEH_ID, none_at_all & ~hv), (R_NO_VEH_FUTURE, none_at_all & hv)]
    else:
        future = [(R_NO_GT if truth == 'ground-truth' else R_NO_TARGET, none_at_all)]
    out = {}
    for g, c in cand.items():
        last = (R_FINAL, pm & tv.any(axis=1) & ~tv[:, -1]) if g == 'target' else \
            (R_INCOMPLETE, pm & tv.any(axis=1) & ~tv.all(axis=1))
        out[g] = {r: c & m for r, m in [(R_HISTORY, ~pm)] + future + [last]}
    return out


class Evaluator:
    """Accumulates model and constant-velocity metrics over batches, with the candidate / drop
    accounting and per-class records."""

    def __init__(self, cfg: CoPADConfig, baseline: bool = True, truth: str | None = None):
        self.cfg = cfg
        self.truth = truth or truth_of_config(cfg)
        self.methods = ['model'] + (['constant_velocity'] if baseline else [])
        self.acc = {m: {g: MetricAccumulator() for g in GROUPS} for m in self.methods}
        self.rec = {m: {g: AgentRecords() for g in GROUPS} for m in self.methods}
        self.num_scenes = 0
        self.scenes_without_target = 0
        self.candidates = {g: 0 for g in GROUPS}
        self.scored = {g: 0 for g in GROUPS}
        self.dropped = {g: {} for g in GROUPS}
        self.scenes_dropped: dict[str, int] = {}

    @torch.no_grad()
    def add(self, model: torch.nn.Module | None, batch: Batch, device='cpu',
            temperature: float | None = None):
        """Update with one batch; returns the model's scene-frame predictions (B,N,K,F,2) and
        mode probabilities (B,N,K) (None, None without a model). ``temperature``: the mode
        temperature (None = the model's own, ``mode_temperature`` from its checkpoint, 1.0
        without one)."""
        loc = probs = None
        if model is not None and 'model' in self.methods:
            dev = batch.to(device)
            t = model_temperature(model) if temperature is None else float(temperature)
            res = outputs_to_scene(model(dev), dev, temperature=t)
            loc = res['loc'].float().cpu().numpy()
            probs = res['probs'].float().cpu().numpy()
        tgt = batch.target.numpy()
        tv = batch.target_valid.numpy()
        lane_mid, lane_vec = batch.lane_pos.numpy(), batch.lane_vec.numpy()
        lane_ok = batch.lane_mask.numpy()
        types = batch.agent_type.numpy()
        for b in range(batch.num_scenes):
            am = batch.agent_mask[b].numpy()
            pm = (batch.predict_mask[b] & batch.agent_mask[b]).numpy()
            is_t = batch.is_target_agent[b].numpy()
            meta = batch.meta[b] if b < len(batch.meta) else {}
            ids, vs = meta.get('agent_ids'), meta.get('vehicle_side_ids')
            has_vid = None
            if ids is not None and vs is not None:
                has_vid = np.zeros(len(am), bool)
                has_vid[:len(ids)] = [bool(vs.get(str(a), '')) for a in ids]
            classes = np.array([class_of_type(AGENT_TYPES[int(t)] if 0 <= int(t) < len(AGENT_TYPES)
                                              else 'UNKNOWN') for t in types[b]])
            mid, vec = lane_mid[b][lane_ok[b]], lane_vec[b][lane_ok[b]]
            self.add_scene(
                agent_mask=am, predict_mask=pm, is_target=is_t, target=tgt[b],
                target_valid=tv[b], classes=classes,
                model=None if loc is None else (loc[b], probs[b]),
                history=merged_history(batch, b) if 'constant_velocity' in self.methods
                else None,
                lanes=(mid - 0.5 * vec, mid + 0.5 * vec), scene_id=meta.get('scene_id'),
                has_vehicle_id=has_vid)
        return loc, probs

    def add_scene(self, *, agent_mask, predict_mask, is_target, target, target_valid, classes,
                  model=None, history=None, lanes=None, scene_id=None,
                  has_vehicle_id=None, not_predicted_reason: str = R_HISTORY) -> None:
        """Update with one scene's N agents (any one frame: positions relative to one origin).

        agent_mask / predict_mask / is_target (N,) bool (predict_mask within agent_mask);
        target (N, F, 2), target_valid (N, F); classes (N,) class names; ``model``: (traj
        (N, K, F, 2), probs (N, K)) of the model or None; ``history``: (positions (N, T, 2),
        valid (N, T)) for the constant-velocity baseline (None: no baseline row for this scene);
        ``lanes``: (start (L, 2), end (L, 2)) centreline segments or None; ``has_vehicle_id``
        (N,) bool or None (the drop reasons of the vehicle-side truth); ``not_predicted_reason``:
        the drop reason of candidates outside ``predict_mask``."""
        am, pm = np.asarray(agent_mask, bool), np.asarray(predict_mask, bool)
        is_t = np.asarray(is_target, bool)
        tgt, tv = np.asarray(target), np.asarray(target_valid, bool)
        masks = evaluation_masks(tv, pm, is_t)
        reasons = drop_reasons(am, pm, tv, is_t, self.truth, has_vehicle_id)
        if not_predicted_reason != R_HISTORY:
            reasons = {g: {(not_predicted_reason if r == R_HISTORY else r): m
                           for r, m in d.items()} for g, d in reasons.items()}
        if not (am & is_t).any():
            self.scenes_without_target += 1
        for g in GROUPS:
            self.candidates[g] += int((am & (is_t if g == 'target' else True)).sum())
            self.scored[g] += int(masks[g].sum())
            for r, m in reasons[g].items():
                if m.any():
                    self.dropped[g][r] = self.dropped[g].get(r, 0) + int(m.sum())
        preds = {}
        if model is not None and 'model' in self.methods:
            preds['model'] = model
        if 'constant_velocity' in self.methods and history is not None:
            traj, cv_probs, _ = constant_velocity(history[0], history[1], self.cfg.future_steps,
                                                  self.cfg.num_modes)
            preds['constant_velocity'] = (traj, cv_probs)
        classes = np.asarray(classes)
        for name, (p, pr) in preds.items():
            for g in GROUPS:
                m = masks[g]
                if m.any():
                    self.acc[name][g].update(p[m], tgt[m], tv[m])
                    self.rec[name][g].update(p[m], tgt[m], tv[m], pr[m], classes[m],
                                             lanes, scene=scene_id)
        self.num_scenes += 1

    def all_reduce(self) -> None:
        """Combine the accumulators over a torch.distributed group."""
        import torch.distributed as dist
        if not (dist.is_available() and dist.is_initialized()):
            return
        flat = [self.acc[m][g] for m in self.methods for g in GROUPS]
        sums = torch.tensor(np.concatenate([a.sums for a in flat] + [[self.num_scenes]]),
                            dtype=torch.float64)
        if dist.get_backend() == 'nccl':
            sums = sums.cuda()
        dist.all_reduce(sums)
        sums = sums.cpu().numpy()
        for i, a in enumerate(flat):
            a.load_sums(sums[4 * i:4 * i + 4])
        self.num_scenes = int(round(sums[-1]))
        mine = {'rec': {m: {g: self.rec[m][g].state() for g in GROUPS} for m in self.methods},
                'candidates': self.candidates, 'scored': self.scored, 'dropped': self.dropped,
                'no_target': self.scenes_without_target}
        every = [None] * dist.get_world_size()
        dist.all_gather_object(every, mine)
        self.candidates = {g: sum(e['candidates'][g] for e in every) for g in GROUPS}
        self.scored = {g: sum(e['scored'][g] for e in every) for g in GROUPS}
        self.scenes_without_target = sum(e['no_target'] for e in every)
        dropped = {g: {} for g in GROUPS}
        for e in every:
            for g in GROUPS:
                for r, n in e['dropped'][g].items():
                    dropped[g][r] = dropped[g].get(r, 0) + n
        self.dropped = dropped
        for m in self.methods:
            for g in GROUPS:
                self.rec[m][g].load_state([p for e in every for p in e['rec'][m][g]])

    def result(self) -> dict:
        out = {m: {g: self.acc[m][g].result() for g in GROUPS} for m in self.methods}
        for m in self.methods:
            out[m]['details'] = {g: self.rec[m][g].result() for g in GROUPS}
            out[m]['per_class'] = {g: self.rec[m][g].per_class() for g in GROUPS}
            # [scene, minADE, minFDE] of every scored TARGET_AGENT: paired comparisons of two
            # runs on the same scenes (tools/eval_by_junction.py: the cooperative gain's interval)
            out[m]['per_target'] = self.rec[m]['target'].per_scene()
        out.update(
            num_scenes=self.num_scenes, truth=self.truth, ground_truth=TRUTH_LABELS[self.truth],
            scenes_dropped=dict(self.scenes_dropped),
            scenes_without_target_agent=self.scenes_without_target,
            candidates=dict(self.candidates), scored=dict(self.scored),
            dropped={g: dict(self.dropped[g]) for g in GROUPS}, definitions=DEFINITIONS)
        return out


def evaluate_model(model, loader, cfg: CoPADConfig, device='cpu', baseline: bool = True,
                   distributed: bool = False, progress: bool = False,
                   truth: str | None = None) -> dict:
    """Metrics of ``model`` on ``loader`` (whose dataset was built with :func:`eval_config` of the
    same ``truth``; None = the config's ``target_source``)."""
    ev = Evaluator(cfg, baseline, truth)
    was = model.training
    model.eval()
    it = loader
    if progress:
        from tqdm import tqdm
        it = tqdm(loader, desc='eval', leave=False, file=sys.stderr)
    for batch in it:
        ev.add(model, batch, device)
    model.train(was)
    if distributed:
        ev.all_reduce()
    return ev.result()


def _fmt(x, digits: int = 3) -> str:
    return 'n/a' if x is None or (isinstance(x, float) and math.isnan(x)) else f'{x:.{digits}f}'


def accounting_lines(result: dict) -> list[str]:
    """Plain-text lines: truth, scenes, candidates / scored / dropped with reasons."""
    why = f": {result['truth_reason']}" if result.get('truth_reason') else ''
    lines = [f"Truth: {result.get('ground_truth', '?')} (--truth {result.get('truth', '?')}{why}); "
             f"scenes: {result.get('num_scenes')}"
             + ''.join(f'; scenes dropped: {n} ({r})'
                       for r, n in result.get('scenes_dropped', {}).items())
             + (f"; scenes without a TARGET_AGENT track: {result['scenes_without_target_agent']}"
                if result.get('scenes_without_target_agent') else '') + '.']
    for g, label in (('target', 'TARGET_AGENT'), ('all', 'all agents')):
        if g not in result.get('candidates', {}):
            continue
        drops = result['dropped'][g]
        why = ', '.join(f'{n} {r}' for r, n in sorted(drops.items(), key=lambda x: -x[1]))
        lines.append(f"{label}: {result['candidates'][g]} candidates, {result['scored'][g]} "
                     f"scored, {sum(drops.values())} dropped" + (f' ({why})' if why else '') + '.')
    return lines


def markdown_table(result: dict, title: str = '') -> str:
    methods = [m for m in ('model', 'constant_velocity') if m in result]
    lines = [f'### {title}' if title else '', '']
    lines += [x + '  ' for x in accounting_lines(result)]
    lines += ['K = 6, best mode by final displacement, miss at 2.0 m. '
              + DEFINITIONS['all'][0].upper() + DEFINITIONS['all'][1:], '',
              '| Method | Agents | minADE | minFDE | MR | count |',
              '|---|---|---|---|---|---|']
    for m in methods:
        for g, label in (('target', 'TARGET_AGENT'), ('all', 'all agents (full future)')):
            r = result[m][g]
            lines.append(f"| {METHOD_LABELS.get(m, m)} | {label} | "
                         f"{_fmt(r['minADE'])} | {_fmt(r['minFDE'])} | {_fmt(r['MR'])} | "
                         f"{r['count']} |")
    cis = [(METHOD_LABELS.get(m, m), result[m]['details']['target']) for m in methods
           if 'details' in result[m] and 'minFDE_ci95' in result[m]['details']['target']]
    if cis:
        lines += ['', '95 % intervals, TARGET_AGENT (scenes resampled: bootstrap of the mean '
                  'minFDE; Wilson interval of MR): ' + '; '.join(
                      f"{name} minFDE [{_fmt(r['minFDE_ci95'][0], 2)}, "
                      f"{_fmt(r['minFDE_ci95'][1], 2)}] m, MR [{_fmt(r['MR_ci95'][0], 2)}, "
                      f"{_fmt(r['MR_ci95'][1], 2)}]" for name, r in cis) + '.']
    if any('per_class' in result[m] for m in methods):
        lines += ['', 'Per class:', '',
                  '| Method | Agents | class | minADE | minFDE | MR | count |',
                  '|---|---|---|---|---|---|---|']
        for m in methods:
            for g, label in (('target', 'TARGET_AGENT'), ('all', 'all agents')):
                for c in CLASSES:
                    r = result[m]['per_class'][g][c]
                    if r['count']:
                        lines.append(f"| {METHOD_LABELS.get(m, m)} | {label} | {c} | "
                                     f"{_fmt(r['minADE'])} | {_fmt(r['minFDE'])} | "
                                     f"{_fmt(r['MR'])} | {r['count']} |")
    if any('details' in result[m] for m in methods):
        lines += ['', f'Smoothness, stationary agents (true future within {STATIONARY_THRESHOLD} m '
                  'of where they stand) and calibration (see "definitions" in the JSON):', '',
                  '| Method | Agents | class | jerk best mode [m/s^3] | jerk truth | ratio | '
                  'stationary n | median best-mode FD [m] | median top-prob FD [m] | '
                  'Brier (best mode) | Brier-minFDE | ECE best mode | ECE within 2 m | '
                  'off lane: top mode / all modes / truth |',
                  '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
        for m in methods:
            for g, label in (('target', 'TARGET_AGENT'), ('all', 'all agents')):
                rows = [('all classes', result[m]['details'][g])]
                rows += [(c, result[m]['per_class'][g][c]) for c in CLASSES
                         if result[m]['per_class'][g][c]['count']]
                for c, r in rows:
                    rel = r.get('reliability') or {}
                    lines.append(
                        f"| {METHOD_LABELS.get(m, m)} | {label} | {c} | "
                        f"{_fmt(r['jerk_best_mode'], 2)} | {_fmt(r['jerk_true'], 2)} | "
                        f"{_fmt(r['jerk_ratio'], 2)} | {r['stationary_count']} | "
                        f"{_fmt(r['stationary_median_best_fd'], 2)} | "
                        f"{_fmt(r['stationary_median_top_fd'], 2)} | "
                        f"{_fmt(r['brier_best_mode'])} | {_fmt(r.get('brier_minFDE'), 2)} | "
                        f"{_fmt(rel.get('ece'))} | "
                        f"{_fmt((r.get('reliability_2m') or {}).get('ece'))} | "
                        f"{_fmt(r.get('offlane_top_mode'), 2)} / "
                        f"{_fmt(r.get('offlane_all_modes'), 2)} / "
                        f"{_fmt(r.get('offlane_true'), 2)} |")
    return '\n'.join(lines).lstrip() + '\n'


def _fit_and_write(ev: Evaluator, ckpt: dict, args) -> dict:
    """Fit the mode temperature on the model's records (all agents, scored at T = 1) and
    write ``args.fit_temperature``: the checkpoint with ``calibration`` metadata."""
    from .calibration import fit_temperature
    from .checkpoint import CALIBRATION_KEY, export_checkpoint
    r = ev.rec['model']['all'].records()
    fit = fit_temperature(r['probs'], best=r['best'].astype(int), mode_fde=r['mode_fde'],
                          objective=args.fit_objective)
    fit.update(fitted_on={'data': str(args.data), 'split': args.split,
                          'scenes': ev.num_scenes, 'histories': args.histories,
                          'truth': args.truth})
    out = dict(ckpt)
    out[CALIBRATION_KEY] = fit
    half = all(v.dtype == torch.float16 for v in out['state_dict'].values()
               if v.is_floating_point())
    export_checkpoint(out, args.fit_temperature, half=half)
    print(f"copad-eval: temperature {fit['temperature']:.4f} ({fit['objective']} "
          f"{fit['value_before']:.4f} -> {fit['value_after']:.4f} on {fit['agents']} agents); "
          f'wrote {args.fit_temperature}', file=sys.stderr)
    return fit


def _write_records(ev: Evaluator, path, temperature: float) -> None:
    """The model's per-agent records of both agent sets as one .npz (no pickle)."""
    out = {'temperature': np.float64(temperature)}
    for g in GROUPS:
        r = ev.rec['model'][g].records()
        for k in ('probs', 'mode_fde', 'best', 'ade', 'fde'):
            out[f'{g}_{k}'] = np.asarray(r[k], np.float64)
        out[f'{g}_scene'] = np.asarray(r['scene'], dtype=str)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **out)


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def write_json(path, result: dict) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(result, indent=2, default=_json_default))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='copad-eval', description=__doc__.split('\n\n')[0])
    ap.add_argument('--data', required=True, help='V2X-Seq-TFD root folder')
    ap.add_argument('--checkpoint', required=True)
    ap.add_argument('--split', default='val')
    ap.add_argument('--truth', choices=sorted(TRUTH_SOURCES), default=None,
                    help='the future to score against: vehicle-side (official) or ground-truth '
                         '(the copad-ground-truth/ folder, e.g. of copad-sim scenes); default: '
                         'the one the checkpoint was trained on (its target_source), printed')
    ap.add_argument('--json', help='write the metrics as JSON here')
    ap.add_argument('--markdown', help='write a markdown table here')
    ap.add_argument('--plot', type=int, default=0,
                    help='bird\'s-eye plots of the first N scenes and the reliability plot')
    ap.add_argument('--plot-dir', default='plots')
    ap.add_argument('--reliability-plot', help='reliability plot of the mode probabilities (PNG; '
                                               'default with --plot: PLOT_DIR/calibration/'
                                               'reliability.png)')
    ap.add_argument('--max-scenes', type=int)
    ap.add_argument('--batch-size', type=int, default=8)
    ap.add_argument('--cache-dir', help='preprocessing cache (default $COPAD_CACHE_DIR or '
                                        '~/.cache/copad_predictor/samples)')
    ap.add_argument('--no-cache', action='store_true')
    ap.add_argument('--threads', type=int, default=0, help='torch CPU threads (0 = default)')
    ap.add_argument('-v', '--verbose', action='store_true',
                    help='log every repair of the input files (default: one summary line)')
    ap.add_argument('--histories', choices=('offline', 'online'), default='offline',
                    help='offline (default): the offline fusion\'s histories (copad_fusion.offline, '
                         'what the model trains on), full forward in batches; online: the node '
                         'path, per scene the online fusion (the fusion node\'s core) over the '
                         'vehicle and roadside frames in the order the node receives them, then '
                         'the streaming predictor as the node runs it (copad_predictor.node_path)')
    ap.add_argument('--roadside-latency', type=float, default=None, metavar='S',
                    help='--histories online: V2X latency of the roadside frames [s] (default '
                         '0.1, the sample bag\'s; copad-bag convert --infra-latency)')
    ap.add_argument('--smooth-history', choices=SMOOTHERS, default=None,
                    help='--histories online: what the predictor node does to the fused rows '
                         '(default kf, the node\'s smooth_history default); rts / rts_all: smooth '
                         'the predictor\'s 5 s buffer with the offline '
                         'fusion\'s RTS smoother (copad_predictor.history.smooth_window; rts keeps '
                         'the newest step as fused), or kf: filter each fused frame causally '
                         '(history.CausalFilter, the offline fusion\'s forward filter, no cache '
                         'rebuild)')
    ap.add_argument('--filter-single-view', action='store_true',
                    help='offline histories of a kf checkpoint: tracks that only one view saw go '
                         'through the offline fusion\'s Kalman filter and RTS smoother as the '
                         'fused pairs do (copad_fusion offline.filter_unmatched), instead of raw: '
                         'a vehicle-only root (tools/variant_root.py --vehicle-only) then gets the '
                         'smoothing a fused target gets, for a fair cooperative gain')
    ap.add_argument('--temperature', type=float, default=None, metavar='T',
                    help='mode temperature (default: the checkpoint\'s, 1.0 without one)')
    ap.add_argument('--fit-temperature', metavar='OUT',
                    help='fit the mode temperature on these scenes (all agents, at T = 1) and '
                         'write the checkpoint with it to OUT (safetensors, same weights)')
    ap.add_argument('--fit-objective', choices=('nll', 'ece_2m'), default='nll',
                    help='--fit-temperature: NLL of the winning mode (default) or the endpoint ECE')
    ap.add_argument('--records', metavar='NPZ',
                    help='write the model\'s per-agent records (probabilities, final error of '
                         'every mode, best mode, minADE/minFDE, scene) of both agent sets here: '
                         'calibration at any temperature without re-running')
    args = ap.parse_args(argv)
    if args.histories != 'online' and (args.roadside_latency is not None
                                       or args.smooth_history is not None):
        ap.error('--roadside-latency and --smooth-history need --histories online')
    if args.filter_single_view and args.histories != 'offline':
        ap.error('--filter-single-view is for the offline histories (--histories offline)')
    args.smooth_history = args.smooth_history or 'kf'      # the predictor node's default
    if args.temperature is not None and not (0 < args.temperature <= 1000):
        ap.error(f'--temperature must be in (0, 1000], got {args.temperature}')
    if args.fit_temperature and args.temperature is not None:
        ap.error('--fit-temperature fits at T = 1: leave --temperature out')
    from copad_dataset import cliutil
    from copad_dataset.errors import repairs_summarised
    with repairs_summarised(args.verbose):   # a data error: one line naming the file, exit 1
        return cliutil.run_guarded('copad-eval', _evaluate_cli, args)


def _evaluate_cli(args) -> int:
    from copad_dataset.layout import list_scenes

    from .checkpoint import load_model
    from .data.dataset import SceneDataset, report_repairs
    if args.threads:
        torch.set_num_threads(args.threads)
    from copad_dataset import cliutil
    cliutil.require_path(args.checkpoint, '--checkpoint', 'file')
    cliutil.list_split(args.data, args.split)                  # missing input: exit 2
    device = 'cuda' if torch.cuda.is_available() else 'cpu'
    model, cfg, ckpt = load_model(args.checkpoint, map_location=device)
    args.truth, why = resolve_truth(cfg, args.truth)
    print(f'copad-eval: truth {args.truth} ({truth_label(args.truth, args.data)}): {why}',
          file=sys.stderr)
    if args.temperature is not None or args.fit_temperature:
        model.mode_temperature = 1.0 if args.fit_temperature else float(args.temperature)
    cfg = eval_config(cfg, args.truth)
    if args.filter_single_view:
        cfg = filter_single_view_config(cfg)
    ids = list_scenes(args.data, args.split)
    ids = ids[:args.max_scenes] if args.max_scenes else ids
    try:
        ids, scenes_dropped = scenes_for_truth(args.data, args.split, ids, args.truth)
    except FileNotFoundError as e:      # missing truth in a folder that was read: a data error
        raise cliutil.DataError(str(e)) from None
    ds = SceneDataset(args.data, args.split, cfg,
                      cache_dir=False if args.no_cache else args.cache_dir, scene_ids=ids)
    loader = torch.utils.data.DataLoader(ds, batch_size=args.batch_size, shuffle=False,
                                         collate_fn=collate, num_workers=0)
    ev = Evaluator(cfg, truth=args.truth)
    ev.scenes_dropped = scenes_dropped
    plotted = 0
    from tqdm import tqdm
    if args.histories == 'online':
        from .inference import Forecaster
        from .node_path import DEFAULT_ROADSIDE_LATENCY_S, run_scene, score_scene
        from .data.preprocess import _fusion_config
        latency = (DEFAULT_ROADSIDE_LATENCY_S if args.roadside_latency is None
                   else args.roadside_latency)
        fcfg = _fusion_config(cfg)
        for sid in tqdm(ids, desc='eval (node path)', file=sys.stderr, mininterval=1.0,
                        disable=not cliutil.progress_wanted()):
            scene = ds.load_scene(sid)
            fc = Forecaster.from_model(model, cfg, streaming=cfg.num_views == 1,
                                       max_agents=256)
            res = run_scene(scene, fc, fusion_config=fcfg, latency_s=latency,
                            history_steps=cfg.history_steps,
                            light_color_index=cfg.light_color_index,
                            live_kwargs={'smooth_history': args.smooth_history,
                                         'fusion_config': fcfg})
            score_scene(ev, scene, res, cfg)
        loader = []
    for batch in tqdm(loader, desc='eval', file=sys.stderr, mininterval=1.0,
                      disable=not cliutil.progress_wanted()):
        loc, probs = ev.add(model, batch, device)
        if plotted < args.plot:
            from .plotting import plot_scene
            for b in range(batch.num_scenes):
                if plotted >= args.plot:
                    break
                sid = batch.meta[b].get('scene_id', f'scene{plotted}')
                plot_scene(batch, b, loc[b], probs[b], Path(args.plot_dir) / f'{sid}.png')
                plotted += 1
    result = ev.result()
    result.update(ground_truth=truth_label(args.truth, args.data), truth_reason=why)
    from .predict import model_temperature
    result.update(checkpoint=str(args.checkpoint), split=args.split, fusion=cfg.fusion,
                  epoch=ckpt.get('epoch'), histories=args.histories,
                  temperature=model_temperature(model))
    if args.filter_single_view:
        result.update(filter_single_view=True)
    if args.histories == 'online':
        result.update(roadside_latency_s=latency, smooth_history=args.smooth_history)
    if args.fit_temperature:
        result['temperature_fit'] = _fit_and_write(ev, ckpt, args)
    if args.records:
        _write_records(ev, args.records, result['temperature'])
    rel_png = args.reliability_plot or (
        Path(args.plot_dir) / 'calibration' / 'reliability.png' if args.plot else None)
    if rel_png:
        from .plotting import plot_reliability
        curves = {METHOD_LABELS[m]: result[m]['details']['all']['reliability']
                  for m in ev.methods}
        png = plot_reliability(curves, rel_png,
                               title=f'mode probabilities, all agents ({result["ground_truth"]})')
        result['reliability_plot'] = str(png)
        curves = {METHOD_LABELS[m]: result[m]['details']['all']['reliability_2m']
                  for m in ev.methods}
        png = plot_reliability(curves, Path(rel_png).with_name(Path(rel_png).stem + '_2m.png'),
                               title=f'mode endpoint within 2 m, all agents '
                                     f'({result["ground_truth"]}, T = {result["temperature"]:.3g})',
                               event='within')
        result['reliability_2m_plot'] = str(png)
    table = markdown_table(result, f'{Path(args.checkpoint).name} on {args.split}')
    print(table)
    report_repairs([ds], args.verbose)
    if args.json:
        write_json(args.json, result)
    if args.markdown:
        Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
        Path(args.markdown).write_text(table)
    return 0


if __name__ == '__main__':
    sys.exit(main())
