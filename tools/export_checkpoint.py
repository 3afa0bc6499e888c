#!/usr/bin/env python3
"""Export a checkpoint for shipping: safetensors weights (fp16) + JSON config, metrics kept,
the optimizer / scheduler state dropped. Usage: export_checkpoint.py SRC DST

SRC: any checkpoint copad_predictor reads (a training ``RUN/last.pt`` / ``best.pt`` written by
``copad-train``, read with ``torch.load(weights_only=True)``, or a shipping-format file). DST is
written in the shipping format (see ``copad_predictor.checkpoint``) whatever its name, then
loaded back into the network as a check. Nothing in SRC can run code while it is read.

``--set key=value ...`` writes a variant with the same weights and other config values, for the
settings that change no weight (e.g. ``smooth_basis=0``: the decoder without its B-spline
projection, an inference-time ablation row); a change that would need other weights is refused
by the load-back check."""
import argparse
import sys
from pathlib import Path

from copad_predictor.checkpoint import (CheckpointError, export_checkpoint, load_checkpoint,
                                        load_model)
from copad_predictor.config import ConfigMismatchError


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('checkpoint', type=Path, help='SRC')
    ap.add_argument('out', type=Path, help='DST')
    ap.add_argument('--fp32', action='store_true', help='keep the weights in float32')
    ap.add_argument('--set', nargs='*', default=[], metavar='KEY=VALUE',
                    help='config values of a same-weights variant, e.g. smooth_basis=0')
    args = ap.parse_args(argv)
    try:
        ckpt, _ = load_checkpoint(args.checkpoint)
        ckpt.setdefault('source', str(args.checkpoint))
        if args.set:
            from copad_predictor.config import CoPADConfig
            cfg = CoPADConfig.from_dict(ckpt['config']).with_overrides(args.set)
            ckpt['config'] = cfg.to_dict()
            ckpt['variant'] = ' '.join(args.set)
        export_checkpoint(ckpt, args.out, half=not args.fp32,
                          keep=('metrics', 'epoch', 'source', 'variant'))
        try:
            load_model(args.out)                # the exported file loads into the network
        except (CheckpointError, ConfigMismatchError):
            args.out.unlink()                   # never leave a file that does not load
            raise
    except (CheckpointError, ConfigMismatchError) as e:
        print(f'export_checkpoint: {e}', file=sys.stderr)
        return 2
    print(f'{args.out}: {args.out.stat().st_size / 1e6:.1f} MB')
    return 0


if __name__ == '__main__':
    sys.exit(main())
