"""Checkpoints: {config, state_dict, code_version, metrics, ...}; loading checks the fit.

A checkpoint is refused with :class:`~copad_predictor.config.ConfigMismatchError` naming the
field(s) when its stored config has fields this code does not know (or lacks fields it needs),
when it differs from an ``expected_config`` passed by the caller, when its model format differs
from the code's, or when its weights do not fit the network the config describes.
"""
from __future__ import annotations

import os
from pathlib import Path

import torch

from . import MODEL_FORMAT, __version__
from .config import ConfigMismatchError, CoPADConfig
from .model import CoPAD


def code_version() -> dict:
    return {'package': __version__, 'model_format': MODEL_FORMAT}


def save_checkpoint(path: str | Path, model: torch.nn.Module, cfg: CoPADConfig,
                    metrics: dict | None = None, **extra) -> Path:
    """Write atomically (temporary file + rename). ``extra``: optimizer state, epoch, ..."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = getattr(model, 'module', model)          # unwrap DDP
    data = {'config': cfg.to_dict(), 'state_dict': model.state_dict(),
            'code_version': code_version(), 'metrics': dict(metrics or {}), **extra}
    tmp = path.with_name(path.name + f'.tmp{os.getpid()}')
    torch.save(data, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | Path, map_location='cpu',
                    expected_config: CoPADConfig | None = None) -> tuple[dict, CoPADConfig]:
    """Read a checkpoint and its config; raises ConfigMismatchError (see module doc)."""
    ckpt = torch.load(path, map_location=map_location, weights_only=False)
    for key in ('config', 'state_dict', 'code_version'):
        if key not in ckpt:
            raise ConfigMismatchError(f'{path}: not a CoPAD checkpoint (no {key!r})', [key])
    fmt = ckpt['code_version'].get('model_format')
    if fmt != MODEL_FORMAT:
        raise ConfigMismatchError(
            f'{path}: model_format {fmt} does not match the code ({MODEL_FORMAT}); written by '
            f'copad_predictor {ckpt["code_version"].get("package")}', ['model_format'])
    try:
        cfg = CoPADConfig.from_dict(ckpt['config'], strict=True)
    except ConfigMismatchError as e:
        raise ConfigMismatchError(f'{path}: {e}', e.fields) from None
    if expected_config is not None:
        diff = cfg.diff(expected_config)
        if diff:
            detail = ', '.join(f'{k}: checkpoint={getattr(cfg, k)!r} expected='
                               f'{getattr(expected_config, k)!r}' for k in diff)
            raise ConfigMismatchError(f'{path}: config differs in {detail}', diff)
    return ckpt, cfg


def load_model(path: str | Path, map_location='cpu',
               expected_config: CoPADConfig | None = None) -> tuple[CoPAD, CoPADConfig, dict]:
    """(model in eval mode, its config, the raw checkpoint)."""
    ckpt, cfg = load_checkpoint(path, map_location, expected_config)
    model = CoPAD(cfg)
    try:
        result = model.load_state_dict(ckpt['state_dict'], strict=False)
    except RuntimeError as e:        # shape mismatches
        raise ConfigMismatchError(f'{path}: weights do not fit the network of its config: '
                                  f'{str(e).splitlines()[-1].strip()}', ['state_dict']) from None
    if result.missing_keys or result.unexpected_keys:
        names = sorted({k.split('.')[0] for k in result.missing_keys + result.unexpected_keys})
        raise ConfigMismatchError(
            f'{path}: weights do not fit the network of its config (modules: {", ".join(names)}; '
            f'missing {result.missing_keys[:5]}, unexpected {result.unexpected_keys[:5]})', names)
    model.to(map_location if isinstance(map_location, (str, torch.device)) else 'cpu')
    return model.eval(), cfg, ckpt
