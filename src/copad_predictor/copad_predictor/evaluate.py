"""copad-eval: minADE / minFDE / MR of a checkpoint (and of constant velocity) on one split.

    copad-eval --data DIR --checkpoint CKPT [--split val] [--json OUT] [--markdown OUT]
               [--plot N --plot-dir D] [--max-scenes N] [--batch-size B] [--cache-dir D]

Metrics at K = 6, best mode by final displacement, miss at 2.0 m, on the TARGET_AGENT (official)
and on all predicted agents with a full future. The ground truth is the one the checkpoint was
trained with (``target_source``: vehicle-side future, or the synthesizer's noise-free truth),
and is named in the outputs.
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
from .metrics import MetricAccumulator, evaluation_masks
from .predict import outputs_to_scene

GROUPS = ('target', 'all')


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


class Evaluator:
    """Accumulates model and constant-velocity metrics over batches."""

    def __init__(self, cfg: CoPADConfig, baseline: bool = True):
        self.cfg = cfg
        self.methods = ['model'] + (['constant_velocity'] if baseline else [])
        self.acc = {m: {g: MetricAccumulator() for g in GROUPS} for m in self.methods}
        self.num_scenes = 0

    @torch.no_grad()
    def add(self, model: torch.nn.Module | None, batch: Batch, device='cpu'):
        """Update with one batch; returns the model's scene-frame predictions (B,N,K,F,2) and
        mode probabilities (B,N,K) (None, None without a model)."""
        loc = probs = None
        if model is not None and 'model' in self.methods:
            dev = batch.to(device)
            res = outputs_to_scene(model(dev), dev)
            loc = res['loc'].float().cpu().numpy()
            probs = res['probs'].float().cpu().numpy()
        tgt = batch.target.numpy()
        tv = batch.target_valid.numpy()
        for b in range(batch.num_scenes):
            masks = evaluation_masks(tv[b], (batch.predict_mask[b] & batch.agent_mask[b]).numpy(),
                                     batch.is_target_agent[b].numpy())
            preds = {}
            if loc is not None:
                preds['model'] = loc[b]
            if 'constant_velocity' in self.methods:
                hp, hv = merged_history(batch, b)
                preds['constant_velocity'] = constant_velocity(
                    hp, hv, self.cfg.future_steps, self.cfg.num_modes)[0]
            for name, p in preds.items():
                for g in GROUPS:
                    m = masks[g]
                    if m.any():
                        self.acc[name][g].update(p[m], tgt[b][m], tv[b][m])
        self.num_scenes += batch.num_scenes
        return loc, probs

    def all_reduce(self) -> None:
        """Sum the accumulators over a torch.distributed group."""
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

    def result(self) -> dict:
        out = {m: {g: self.acc[m][g].result() for g in GROUPS} for m in self.methods}
        out['num_scenes'] = self.num_scenes
        out['ground_truth'] = ('vehicle-side future' if self.cfg.target_source == 'vehicle'
                               else 'synthesizer noise-free truth')
        return out


def evaluate_model(model, loader, cfg: CoPADConfig, device='cpu', baseline: bool = True,
                   distributed: bool = False, progress: bool = False) -> dict:
    ev = Evaluator(cfg, baseline)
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


def _fmt(x) -> str:
    return 'n/a' if x is None or (isinstance(x, float) and math.isnan(x)) else f'{x:.3f}'


def markdown_table(result: dict, title: str = '') -> str:
    lines = [f'### {title}' if title else '', '',
             f"Ground truth: {result.get('ground_truth', '?')}; scenes: {result.get('num_scenes')}; "
             'K = 6, best mode by final displacement, miss at 2.0 m.', '',
             '| Method | Agents | minADE | minFDE | MR | count |',
             '|---|---|---|---|---|---|']
    for m in ('model', 'constant_velocity'):
        if m not in result:
            continue
        for g, label in (('target', 'TARGET_AGENT'), ('all', 'all agents (full future)')):
            r = result[m][g]
            lines.append(f"| {'CoPAD' if m == 'model' else 'constant velocity'} | {label} | "
                         f"{_fmt(r['minADE'])} | {_fmt(r['minFDE'])} | {_fmt(r['MR'])} | "
                         f"{r['count']} |")
    return '\n'.join(lines).lstrip() + '\n'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='copad-eval', description=__doc__.split('\n\n')[0])
    ap.add_argument('--data', required=True, help='V2X-Seq-TFD root folder')
    ap.add_argument('--checkpoint', required=True)
    ap.add_argument('--split', default='val')
    ap.add_argument('--json', help='write the metrics as JSON here')
    ap.add_argument('--markdown', help='write a markdown table here')
    ap.add_argument('--plot', type=int, default=0, help='bird\'s-eye plots of the first N scenes')
    ap.add_argument('--plot-dir', default='plots')
    ap.add_argument('--max-scenes', type=int)
    ap.add_argument('--batch-size', type=int, default=8)
    ap.add_argument('--cache-dir', help='preprocessing cache (default $COPAD_CACHE_DIR or '
                                        '~/.cache/copad_predictor/samples)')
    ap.add_argument('--no-cache', action='store_true')
    ap.add_argument('--threads', type=int, default=0, help='torch CPU threads (0 = default)')
    args = ap.parse_args(argv)

    from .checkpoint import load_model
    from .data.dataset import SceneDataset
    if args.threads:
        torch.set_num_threads(args.threads)
    device = 'cuda' if torch.cuda.is_available() else 'cpu'
    model, cfg, ckpt = load_model(args.checkpoint, map_location=device)
    ds = SceneDataset(args.data, args.split, cfg,
                      cache_dir=False if args.no_cache else args.cache_dir,
                      max_scenes=args.max_scenes)
    loader = torch.utils.data.DataLoader(ds, batch_size=args.batch_size, shuffle=False,
                                         collate_fn=collate, num_workers=0)
    ev = Evaluator(cfg)
    plotted = 0
    from tqdm import tqdm
    for batch in tqdm(loader, desc='eval', file=sys.stderr, mininterval=1.0):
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
    result.update(checkpoint=str(args.checkpoint), split=args.split, fusion=cfg.fusion,
                  epoch=ckpt.get('epoch'))
    table = markdown_table(result, f'{Path(args.checkpoint).name} on {args.split}')
    print(table)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))
    if args.markdown:
        Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
        Path(args.markdown).write_text(table)
    return 0


if __name__ == '__main__':
    sys.exit(main())
