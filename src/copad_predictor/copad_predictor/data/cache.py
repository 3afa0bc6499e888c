"""On-disk cache of preprocessed samples (one ``torch.save`` file per scene).

The key of a scene hashes: the preprocessing-relevant config fields (``PREPROCESS_FIELDS``), the
path / size / mtime of every input file of the scene (its view CSVs, traffic lights, ground truth
and the map files), and the size / mtime of the source files that produce samples (this
package's ``data`` modules and ``copad_fusion``), so editing data, config or code invalidates it.
Files are written atomically, so several processes (DDP ranks, loader workers) may share a cache.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import torch

from ..config import CoPADConfig

#: Bump when the sample format changes.
PREPROCESS_VERSION = 1
#: Config fields that change the samples.
PREPROCESS_FIELDS = ('history_steps', 'future_steps', 'fusion', 'map_radius', 'lane_vector_length',
                     'max_lane_vectors', 'light_color_index', 'frame_heading',
                     'min_motion_for_heading', 'target_source', 'view_alignment', 'proximity_gate',
                     'fusion_config')


def default_cache_dir() -> Path:
    return Path(os.environ.get('COPAD_CACHE_DIR',
                               Path.home() / '.cache' / 'copad_predictor' / 'samples'))


def scene_input_files(root, split: str, scene_id: str) -> list[Path]:
    """Every file that may feed the scene (existing ones), in a fixed order."""
    from copad_dataset import layout
    files = [layout.view_csv(root, v, split, scene_id)
             for v in ('vehicle', 'infrastructure', 'cooperative')]
    files += [layout.traffic_light_csv(root, split, scene_id),
              layout.ground_truth_csv(root, split, scene_id)]
    files += sorted((Path(root) / 'maps').glob('*.json'))
    return [p for p in files if p.is_file()]


def _stat(paths) -> list:
    out = []
    for p in paths:
        st = Path(p).stat()
        out.append([str(p), st.st_size, st.st_mtime_ns])
    return out


_CODE_STAMP: list | None = None


def code_stamp() -> list:
    """Size/mtime of the modules that produce samples (computed once per process)."""
    global _CODE_STAMP
    if _CODE_STAMP is None:
        here = Path(__file__).resolve().parent
        files = sorted(here.glob('*.py'))
        files.append(here.parent / 'vocab.py')
        try:
            import copad_fusion
            files += sorted(Path(copad_fusion.__file__).resolve().parent.glob('*.py'))
        except ImportError:
            pass
        _CODE_STAMP = [[p.name, *s[1:]] for p, s in zip(files, _stat(files))]
    return _CODE_STAMP


def cache_key(root, split: str, scene_id: str, cfg: CoPADConfig) -> str:
    fields = {k: getattr(cfg, k) for k in PREPROCESS_FIELDS}
    payload = [PREPROCESS_VERSION, fields, str(Path(root).resolve()), split, scene_id,
               _stat(scene_input_files(root, split, scene_id)), code_stamp()]
    return hashlib.sha1(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


class SampleCache:
    """get(key) -> sample or None; put(key, sample)."""

    def __init__(self, directory: str | Path):
        self.dir = Path(directory)

    def path(self, key: str, name: str = '') -> Path:
        return self.dir / key[:2] / f'{name + "-" if name else ""}{key}.pt'

    def get(self, key: str, name: str = ''):
        p = self.path(key, name)
        if not p.is_file():
            return None
        try:
            return torch.load(p, map_location='cpu', weights_only=True)
        except Exception:          # a truncated / foreign file: recompute
            return None

    def put(self, key: str, sample: dict, name: str = '') -> Path:
        p = self.path(key, name)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + f'.tmp{os.getpid()}')
        torch.save(sample, tmp)
        os.replace(tmp, p)
        return p
