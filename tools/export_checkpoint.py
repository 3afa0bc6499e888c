#!/usr/bin/env python3
"""Export a training checkpoint for shipping: weights in fp16, config and metrics kept, the
optimizer / scheduler state dropped. Usage: export_checkpoint.py RUN/last.pt OUT.pt"""
import argparse
import sys
from pathlib import Path

import torch

from copad_predictor.checkpoint import load_checkpoint, load_model


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('checkpoint', type=Path)
    ap.add_argument('out', type=Path)
    args = ap.parse_args(argv)
    ckpt, _ = load_checkpoint(args.checkpoint)
    shipped = {k: v for k, v in ckpt.items() if k in ('config', 'code_version', 'metrics', 'epoch')}
    shipped['state_dict'] = {k: (v.half() if v.is_floating_point() else v)
                             for k, v in ckpt['state_dict'].items()}
    shipped['source'] = str(args.checkpoint)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix('.tmp')
    torch.save(shipped, tmp)
    tmp.replace(args.out)
    load_model(args.out)                    # the exported file loads into the network
    print(f'{args.out}: {args.out.stat().st_size / 1e6:.1f} MB')
    return 0


if __name__ == '__main__':
    sys.exit(main())
