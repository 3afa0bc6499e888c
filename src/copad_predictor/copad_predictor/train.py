"""copad-train: train CoPAD on the V2X-Seq-TFD layout.

    copad-train --data DIR --out RUN [--config YAML] [--set key=value ...] [--epochs N]
                [--seed S] [--max-train-scenes N] [--max-val-scenes N] [--resume]
                [--time-budget-min M] [--cache-dir D]

AdamW (lr 3e-4, weight decay 1e-4), cosine annealing over the epochs, gradient clipping. Every
epoch: ``RUN/last.pt`` (model + optimizer + scheduler + progress), ``RUN/best.pt`` (lowest val
minFDE on the TARGET_AGENT), one row of ``RUN/metrics.csv``; ``RUN/config.yaml`` holds the config.
``--resume`` continues from ``RUN/last.pt``, including a run stopped in the middle of an epoch by
``--time-budget-min`` (the rest of that epoch is trained with the same sample order).
``--init-from CKPT`` starts a new run (fresh optimizer and cosine schedule) from the weights of
another run's checkpoint of the same architecture (fine-tuning, a warm restart on more data).
``--freeze encoders global_interaction`` keeps those parts of the network as they are (no
gradient, dropout off, not in the optimizer): training only the head after a change of the head
costs the head's backward pass alone.

Distributed: run under ``torchrun --nproc_per_node P -m copad_predictor.train ...``; gloo on
CPU, NCCL on CUDA, a DistributedSampler per rank, validation sums all-reduced, only rank 0 writes.
"""
from __future__ import annotations

import argparse
import csv
import logging
import math
import os
import sys
import time
from pathlib import Path

import torch
import torch.distributed as dist
from copad_dataset.errors import LOGGER, RepairReport
from torch.utils.data import DataLoader, Sampler
from torch.utils.data.distributed import DistributedSampler

from .augment import drop_map_attributes
from .checkpoint import fit_matching_weights, fit_weights, load_checkpoint, save_checkpoint
from .config import ConfigMismatchError, CoPADConfig
from .data.batch import collate
from .evaluate import evaluate_model
from .loss import copad_loss
from .model import CoPAD, count_parameters

CSV_FIELDS = ('epoch', 'train_loss', 'train_reg', 'train_cls', 'train_anchor', 'lr',
              'val_minADE', 'val_minFDE', 'val_MR', 'val_all_minADE', 'val_all_minFDE',
              'val_all_MR', 'val_count', 'epoch_time_s', 'train_scenes_per_s', 'complete')


class SkipSampler(Sampler):
    """The indices of ``sampler`` without the first ``skip`` (to resume inside an epoch)."""

    def __init__(self, sampler, skip: int):
        self.sampler, self.skip = sampler, skip

    def __iter__(self):
        for i, idx in enumerate(self.sampler):
            if i >= self.skip:
                yield idx

    def __len__(self):
        return max(0, len(self.sampler) - self.skip)


def _dist_info():
    world = int(os.environ.get('WORLD_SIZE', '1'))
    rank = int(os.environ.get('RANK', '0'))
    local = int(os.environ.get('LOCAL_RANK', '0'))
    return world, rank, local


def setup_distributed():
    """(world, rank, device). Initialises the process group when WORLD_SIZE > 1."""
    world, rank, local = _dist_info()
    if torch.cuda.is_available():
        device = torch.device('cuda', local)
        torch.cuda.set_device(device)
    else:
        device = torch.device('cpu')
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend='nccl' if device.type == 'cuda' else 'gloo')
    return world, rank, device


_PREPARE: dict = {}


def _prepare_init(specs, verbose: bool = False) -> None:
    from .data.dataset import SceneDataset
    if not verbose:
        LOGGER.setLevel(logging.ERROR)        # summarised by the main process
    for name, (root, split, cfg, cache_dir, ids) in specs.items():
        _PREPARE[name] = SceneDataset(root, split, cfg, cache_dir=cache_dir, scene_ids=ids)


def _prepare_one(job) -> tuple[bool, RepairReport]:
    name, i = job
    ds = _PREPARE[name]
    before = ds.stats['misses']
    ds.repairs = RepairReport(log=False)
    ds[i]
    return ds.stats['misses'] > before, ds.repairs


def prepare_cache(datasets, workers: int, verbose: bool = False) -> int:
    """Fill the preprocessing cache of ``datasets`` (SceneDatasets) with ``workers`` processes:
    each scene is read, fused and turned into a sample once (the cache writes are atomic); the
    workers' repairs are added to ``datasets[0].repairs`` (logged per file with ``verbose``).
    Returns the number of scenes preprocessed (the others were cached already)."""
    import multiprocessing as mp
    from tqdm import tqdm
    specs = {k: (ds.root, ds.split, ds.cfg, ds.cache.dir, ds.scene_ids)
             for k, ds in enumerate(datasets)}
    jobs = [(k, i) for k, ds in enumerate(datasets) for i in range(len(ds))]
    with mp.get_context('spawn').Pool(workers, initializer=_prepare_init,
                                      initargs=(specs, verbose)) as pool:
        done = list(tqdm(pool.imap_unordered(_prepare_one, jobs, chunksize=16), total=len(jobs),
                         desc='preparing cache', unit='scene', file=sys.stderr, mininterval=2.0,
                         disable=not sys.stderr.isatty()))
    for _, repairs in done:
        datasets[0].repairs.merge(repairs)
    return int(sum(miss for miss, _ in done))


def build_config(args, resume_ckpt: dict | None) -> CoPADConfig:
    cfg = CoPADConfig.load_yaml(args.config) if args.config else CoPADConfig()
    if args.set:
        cfg = cfg.with_overrides(args.set)
    if args.epochs is not None:
        cfg = cfg.replace(epochs=args.epochs)
    if resume_ckpt is not None:
        stored = CoPADConfig.from_dict(resume_ckpt['config'])
        asked = args.config or args.set
        if asked:
            diff = [k for k in stored.diff(cfg) if k != 'epochs']
            if diff:
                raise ConfigMismatchError(
                    '--resume with a config that differs from the run\'s in: ' + ', '.join(
                        f'{k} (run {getattr(stored, k)!r}, asked {getattr(cfg, k)!r})'
                        for k in diff), diff)
        cfg = stored.replace(epochs=cfg.epochs if args.epochs is not None else stored.epochs)
    return cfg


def train(args) -> dict:
    world, rank, device = setup_distributed()
    is_main = rank == 0
    out = Path(args.out)
    if args.init_matching and not args.init_from:
        raise SystemExit('copad-train: --init-matching needs --init-from CKPT')
    last = out / 'last.pt'
    resume_ckpt = None
    if args.resume and last.is_file():
        resume_ckpt, _ = load_checkpoint(last, map_location='cpu')
    cfg = build_config(args, resume_ckpt)
    init_sd = None
    if args.init_from and resume_ckpt is None:
        init_ckpt, init_cfg = load_checkpoint(args.init_from, map_location='cpu')
        init_sd = init_ckpt['state_dict']
        differs = init_cfg.diff(cfg)
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)

    from .data.dataset import SceneDataset, has_split, report_repairs
    cache = False if args.no_cache else args.cache_dir
    train_ds = SceneDataset(args.data, 'train', cfg, cache_dir=cache,
                            max_scenes=args.max_train_scenes)
    val_ds = SceneDataset(args.data, args.val_split, cfg, cache_dir=cache,
                          max_scenes=args.max_val_scenes) if has_split(args.data,
                                                                        args.val_split) else None
    if not len(train_ds):
        raise SystemExit(f'no training scenes under {args.data}')
    if args.prepare_workers and cache is not False and is_main:
        n = prepare_cache([d for d in (train_ds, val_ds) if d is not None], args.prepare_workers,
                          args.verbose)
        print(f'cache prepared: {n} scenes preprocessed, the rest were cached', file=sys.stderr)
        report_repairs([train_ds, val_ds], args.verbose)
    sampler = DistributedSampler(train_ds, num_replicas=world, rank=rank, shuffle=True,
                                 seed=args.seed, drop_last=False)

    model = CoPAD(cfg).to(device)
    if init_sd is not None and args.init_matching:
        parts = fit_matching_weights(model, init_sd, args.init_from)
        if is_main:
            fresh = sorted({k.rsplit('.', 1)[0] for k in parts['fresh']})
            dropped = sorted({k.rsplit('.', 1)[0] for k in parts['dropped']})
            print(f'initialised from {args.init_from}: {len(parts["copied"])} tensors copied '
                  f'(config differences: {", ".join(differs) or "none"}); fresh: '
                  f'{", ".join(fresh) or "none"}; not used: {", ".join(dropped) or "none"}',
                  file=sys.stderr)
    elif init_sd is not None:
        try:
            fit_weights(model, init_sd, args.init_from)
        except ConfigMismatchError as exc:
            raise ConfigMismatchError(
                f'--init-from: {exc} (this run\'s config differs in: '
                f'{", ".join(differs) or "nothing"})', differs) from None
        if is_main:
            print(f'initialised from {args.init_from} (config differences: '
                  f'{", ".join(differs) or "none"})', file=sys.stderr)
    frozen = freeze_parts(model, args.freeze)
    if resume_ckpt is not None and list(resume_ckpt.get('frozen', [])) != frozen:
        raise SystemExit(f'copad-train --resume: {last} was trained with --freeze '
                         f'{" ".join(resume_ckpt.get("frozen", [])) or "(nothing)"}; this run '
                         f'asks for {" ".join(frozen) or "(nothing)"}')
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=cfg.lr,
                            weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, cfg.epochs))
    start_epoch, skip_batches, best = 0, 0, math.inf
    if resume_ckpt is not None:
        model.load_state_dict(resume_ckpt['state_dict'])
        opt.load_state_dict(resume_ckpt['optimizer'])
        sched.load_state_dict(resume_ckpt['scheduler'])
        if sched.T_max != max(1, cfg.epochs):       # --epochs changed: same cosine, new length
            sched.T_max = max(1, cfg.epochs)
            for g, base_lr in zip(opt.param_groups, sched.base_lrs):
                g['lr'] = sched.eta_min + (base_lr - sched.eta_min) * 0.5 * (
                    1 + math.cos(math.pi * sched.last_epoch / sched.T_max))
        start_epoch = int(resume_ckpt['epoch'])
        skip_batches = int(resume_ckpt.get('step_in_epoch', 0))
        best = float(resume_ckpt.get('best_val_minFDE', math.inf))
    ddp = model
    if world > 1:
        ddp = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == 'cuda' else None)

    if is_main:
        out.mkdir(parents=True, exist_ok=True)
        cfg.save_yaml(out / 'config.yaml')
        print(f'CoPAD {count_parameters(model):,} parameters, fusion={cfg.fusion}, '
              f'{len(train_ds)} train / {len(val_ds) if val_ds else 0} val scenes, '
              f'{world} process(es) on {device}', file=sys.stderr)
    t_start = time.monotonic()
    budget = args.time_budget_min * 60.0 if args.time_budget_min is not None else None
    history = []
    stopped = False
    from tqdm import tqdm
    last_epoch = min(cfg.epochs, args.stop_after_epoch or cfg.epochs)
    for epoch in range(start_epoch, last_epoch):
        sampler.set_epoch(epoch)
        skip = skip_batches * cfg.batch_size if epoch == start_epoch else 0
        loader = DataLoader(train_ds, batch_size=cfg.batch_size, sampler=SkipSampler(sampler, skip),
                            collate_fn=collate, num_workers=cfg.num_workers)
        model.train()
        for name in frozen:                  # no dropout in the parts that do not learn
            getattr(model, name).eval()
        t_epoch = time.monotonic()
        sums = torch.zeros(5, dtype=torch.float64)           # loss, reg, cls, anchor, batches
        scenes = 0
        step = skip_batches if epoch == start_epoch else 0
        bar = tqdm(loader, desc=f'epoch {epoch + 1}/{cfg.epochs}',
                   disable=not (is_main and sys.stderr.isatty()),
                   file=sys.stderr, mininterval=1.0)
        for batch in bar:
            batch = batch.to(device)
            if cfg.map_attr_dropout:
                # draws by (seed, epoch, step, rank): the same after --resume
                gen = torch.Generator().manual_seed(
                    ((args.seed * 1000 + epoch) * 1_000_000 + step) * 64 + rank)
                drop_map_attributes(batch, cfg.map_attr_dropout, gen)
            res = copad_loss(ddp(batch), batch, cfg)
            opt.zero_grad(set_to_none=True)
            res['loss'].backward()
            if cfg.grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            sums += torch.tensor([float(res['loss'].detach()), float(res['reg']),
                                  float(res['cls']), float(res['anchor']), 1.0], dtype=torch.float64)
            scenes += batch.num_scenes
            step += 1
            bar.set_postfix(loss=f'{float(res["loss"].detach()):.3f}')
            over = budget is not None and time.monotonic() - t_start > budget
            if world > 1:
                flag = torch.tensor([1.0 if over else 0.0], device=device)
                dist.all_reduce(flag)
                over = bool(flag.item() > 0)
            if over:
                stopped = True
                break
        bar.close()
        if world > 1:
            s = sums.to(device)
            dist.all_reduce(s)
            sums = s.cpu()
            sc = torch.tensor([float(scenes)], device=device)
            dist.all_reduce(sc)
            scenes = int(sc.item())
        n_b = max(sums[4].item(), 1.0)
        row = {'epoch': epoch + 1, 'train_loss': sums[0].item() / n_b,
               'train_reg': sums[1].item() / n_b, 'train_cls': sums[2].item() / n_b,
               'train_anchor': sums[3].item() / n_b, 'lr': opt.param_groups[0]['lr'],
               'epoch_time_s': time.monotonic() - t_epoch,
               'train_scenes_per_s': scenes / max(time.monotonic() - t_epoch, 1e-9),
               'complete': not stopped}
        if stopped:
            if is_main:
                save_checkpoint(last, model, cfg, metrics=row, optimizer=opt.state_dict(),
                                scheduler=sched.state_dict(), epoch=epoch, step_in_epoch=step,
                                best_val_minFDE=best, seed=args.seed, frozen=frozen)
                _append_csv(out / 'metrics.csv', row)
                print(f'time budget reached: stopped in epoch {epoch + 1} after {step} steps; '
                      f'--resume continues', file=sys.stderr)
            history.append(row)
            break
        sched.step()
        if val_ds is not None and len(val_ds):
            val_sampler = list(range(rank, len(val_ds), world))
            vloader = DataLoader(val_ds, batch_size=cfg.batch_size, sampler=val_sampler,
                                 collate_fn=collate, num_workers=cfg.num_workers)
            m = evaluate_model(model, vloader, cfg, device, baseline=False,
                               distributed=world > 1)['model']
            row.update(val_minADE=m['target']['minADE'], val_minFDE=m['target']['minFDE'],
                       val_MR=m['target']['MR'], val_all_minADE=m['all']['minADE'],
                       val_all_minFDE=m['all']['minFDE'], val_all_MR=m['all']['MR'],
                       val_count=m['target']['count'])
        history.append(row)
        if is_main:
            score = row.get('val_minFDE', math.nan)
            score = row['train_loss'] if score is None or math.isnan(score) else score
            improved = score < best
            best = min(best, score)
            save_checkpoint(last, model, cfg, metrics=row, optimizer=opt.state_dict(),
                            scheduler=sched.state_dict(), epoch=epoch + 1, step_in_epoch=0,
                            best_val_minFDE=best, seed=args.seed, frozen=frozen)
            if improved:
                save_checkpoint(out / 'best.pt', model, cfg, metrics=row, epoch=epoch + 1)
            _append_csv(out / 'metrics.csv', row)
            print(' '.join(f'{k}={v:.4g}' if isinstance(v, float) else f'{k}={v}'
                           for k, v in row.items()), file=sys.stderr)
    if world > 1:
        dist.barrier()
    if is_main:
        report_repairs([train_ds, val_ds], args.verbose)
    return {'history': history, 'config': cfg, 'stopped': stopped, 'out': str(out)}


def freeze_parts(model: CoPAD, names: list[str]) -> list[str]:
    """Take the named top-level parts of ``model`` out of training (``requires_grad`` off);
    returns the names, sorted, for the checkpoint. Unknown or absent parts are refused."""
    parts = {n for n, _ in model.named_children()}         # absent parts (None) are not children
    unknown = sorted(set(names) - parts)
    if unknown:
        raise SystemExit(f'copad-train --freeze: no part named {", ".join(unknown)} in this '
                         f'model (its parts: {", ".join(sorted(parts))})')
    for name in names:
        getattr(model, name).requires_grad_(False)
    if not any(p.requires_grad for p in model.parameters()):
        raise SystemExit('copad-train --freeze: nothing left to train')
    return sorted(set(names))


def _append_csv(path: Path, row: dict) -> None:
    new = not path.is_file()
    with open(path, 'a', newline='') as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction='ignore')
        if new:
            w.writeheader()
        w.writerow(row)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='copad-train', description=__doc__.split('\n\n')[0])
    ap.add_argument('--data', required=True, help='V2X-Seq-TFD root folder')
    ap.add_argument('--out', required=True, help='run folder')
    ap.add_argument('--config', help='YAML with config fields (any subset)')
    ap.add_argument('--set', nargs='*', default=[], metavar='KEY=VALUE',
                    help='config overrides, e.g. --set fusion=none pta=false')
    ap.add_argument('--epochs', type=int, help='overrides the config (paper: 64)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--max-train-scenes', type=int)
    ap.add_argument('--max-val-scenes', type=int)
    ap.add_argument('--val-split', default='val')
    ap.add_argument('--resume', action='store_true', help='continue from RUN/last.pt')
    ap.add_argument('--stop-after-epoch', type=int, metavar='E',
                    help='stop after epoch E of the schedule (which still spans --epochs); '
                         '--resume continues')
    ap.add_argument('--init-from', metavar='CKPT',
                    help='start from these weights (same architecture), new optimizer and '
                         'schedule; ignored when --resume finds RUN/last.pt')
    ap.add_argument('--init-matching', action='store_true',
                    help='with --init-from: the architecture may differ; copy every weight whose '
                         'name and shape fit, the rest starts fresh (both listed on stderr)')
    ap.add_argument('--freeze', nargs='+', default=[], metavar='PART',
                    help='top-level parts of the network kept as they are, e.g. --freeze '
                         'encoders global_interaction (train the head only)')
    ap.add_argument('--time-budget-min', type=float, help='stop (with a checkpoint) after M min')
    ap.add_argument('--cache-dir', help='preprocessing cache (default $COPAD_CACHE_DIR or '
                                        '~/.cache/copad_predictor/samples)')
    ap.add_argument('--no-cache', action='store_true')
    ap.add_argument('--prepare-workers', type=int, default=0, metavar='P',
                    help='fill the preprocessing cache with P processes before training '
                         '(default 0: each scene is preprocessed when epoch 1 first reads it)')
    ap.add_argument('-v', '--verbose', action='store_true',
                    help='log every repair of the input files (default: one summary line)')
    ap.add_argument('--threads', type=int, default=0, help='torch CPU threads (0 = default)')
    return ap


def main(argv=None) -> int:
    from copad_dataset import cliutil
    from copad_dataset.errors import repairs_summarised
    args = parser().parse_args(argv)

    def checked(a):
        cliutil.list_split(a.data, 'train')        # missing input: exit 2, before any work
        for opt in ('config', 'init_from'):
            if getattr(a, opt, None):
                cliutil.require_path(getattr(a, opt), '--' + opt.replace('_', '-'), 'file')
        train(a)

    try:
        with repairs_summarised(args.verbose):   # a data error: one line naming the file, exit 1
            return cliutil.run_guarded('copad-train', checked, args)
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()


if __name__ == '__main__':
    sys.exit(main())
