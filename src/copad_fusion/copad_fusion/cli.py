"""``copad-fuse``: offline fusion of a whole dataset split (the paper's early fusion).

    copad-fuse DATASET -o OUT [--split val] [--workers N] [--config fusion.yaml]

Every scene of DATASET/<split> is read (copad_dataset.reader.read_scene), fused
(:func:`copad_fusion.offline.fuse_scene`) and written to OUT in the V2X-Seq-TFD layout
(copad_dataset.writer.write_scene): cooperative-trajectories = the fused rows; the vehicle and
infrastructure views, traffic lights, map and (synthesized data) ground truth are copied.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from .config import FusionConfig

_CFG: FusionConfig | None = None


def _init(cfg_dict):
    global _CFG
    _CFG = FusionConfig.from_dict(cfg_dict)


def _fuse_one(job) -> tuple[str, int]:
    root, out, split, scene_id = job
    from copad_dataset.reader import read_scene
    from copad_dataset.writer import write_scene

    from .offline import fuse_scene
    scene = read_scene(root, split, scene_id)
    scene.cooperative = fuse_scene(scene, _CFG)
    write_scene(out, scene)
    return scene_id, len(scene.cooperative)


def fuse_main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog='copad-fuse',
        description='Fuse vehicle-side and roadside trajectories of every scene (Hungarian '
                    'matching on the first/last history step + Kalman filter) and write the '
                    'result in the V2X-Seq-TFD layout (cooperative-trajectories = fused rows).')
    p.add_argument('dataset', help='input root in the V2X-Seq-TFD layout')
    p.add_argument('-o', '--output', required=True, help='output root (created)')
    p.add_argument('--split', default='val', help='split to fuse (default: val)')
    p.add_argument('--workers', type=int, default=1, help='processes (default: 1)')
    p.add_argument('--config', default=None,
                   help='fusion parameters (ROS 2 params YAML, as copad_fusion/config/fusion.yaml)')
    p.add_argument('--max-scenes', type=int, default=None, help='fuse only the first N scenes')
    a = p.parse_args(argv)
    from copad_dataset.layout import list_scenes
    cfg = FusionConfig.from_yaml(a.config) if a.config else FusionConfig()
    if Path(a.output).resolve() == Path(a.dataset).resolve():
        p.error('the output root must differ from the input root')
    scenes = list_scenes(a.dataset, a.split)
    if a.max_scenes is not None:
        scenes = scenes[:a.max_scenes]
    jobs = [(a.dataset, a.output, a.split, sid) for sid in scenes]
    rows = 0
    if a.workers > 1:
        import multiprocessing as mp
        with mp.get_context('spawn').Pool(a.workers, initializer=_init,
                                          initargs=(cfg.to_dict(),)) as pool:
            for _, n in tqdm(pool.imap_unordered(_fuse_one, jobs, chunksize=8), total=len(jobs),
                             desc='fuse', unit='scene'):
                rows += n
    else:
        _init(cfg.to_dict())
        for job in tqdm(jobs, desc='fuse', unit='scene'):
            rows += _fuse_one(job)[1]
    print(f'fused {len(jobs)} scenes ({rows} rows) of {a.split!r} into {a.output}')
    return 0


if __name__ == '__main__':
    sys.exit(fuse_main())
