"""Starting the suite's processes inside an isolated run (see :mod:`copad_testing.plugin`).

Every function returns the :class:`~copad_testing.isolation.ManagedProcess`; the isolation's
process group ends it (by its id) when the test ends, or call ``isolation.processes.stop(p)``.
"""
from __future__ import annotations

from pathlib import Path


def _param_args(params: dict | None, params_file: str | Path | None, remap: dict | None,
                extra: tuple | list) -> list[str]:
    args = ['--ros-args']
    if params_file:
        args += ['--params-file', str(params_file)]
    for k, v in (params or {}).items():
        v = str(v).lower() if isinstance(v, bool) else v
        args += ['-p', f'{k}:={v}']
    for src, dst in (remap or {}).items():
        args += ['-r', f'{src}:={dst}']
    return args + list(extra)


def start_fusion(isolation, params: dict | None = None, *, params_file=None, remap=None,
                 extra_args=(), name: str = 'fusion'):
    """copad-fusion-node with ``params`` (``{'gate.max_distance': 4.0}``) and/or a params file."""
    return isolation.processes.start(name, ['copad-fusion-node',
                                            *_param_args(params, params_file, remap, extra_args)])


def start_predictor(isolation, params: dict | None = None, *, params_file=None, remap=None,
                    extra_args=(), name: str = 'predictor'):
    """copad-predictor-node (``params={'checkpoint': 'none'}`` for constant velocity)."""
    return isolation.processes.start(name, ['copad-predictor-node',
                                            *_param_args(params, params_file, remap, extra_args)])


def sample_bag() -> Path:
    """The bag committed with the suite (a few synthesized scenes)."""
    import copad_bag
    pkg = Path(copad_bag.__file__).resolve().parent
    candidates = [pkg.parent / 'sample']
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory('copad_bag')) / 'sample')
    except Exception:  # noqa: BLE001 - no ament index outside a ROS install
        pass
    for c in candidates:
        for meta in sorted(c.glob('*/metadata.yaml')):
            return meta.parent
    raise FileNotFoundError(f'no sample bag found in {", ".join(map(str, candidates))}')


def play_bag(isolation, bag: str | Path | None = None, *, rate: float = 1.0, loop: bool = False,
             clock: bool = False, topics: list[str] | None = None, wait_for_subscribers: int = 0,
             delay: float = 0.0, start: float = 0.0, duration: float | None = None,
             name: str = 'play'):
    """``copad-bag play`` of ``bag`` (default: the committed sample); ``start``/``duration``
    in bag seconds select a part of it."""
    argv = ['copad-bag', 'play', str(bag or sample_bag()), '--rate', str(rate)]
    if start:
        argv += ['--start', str(start)]
    if duration:
        argv += ['--duration', str(duration)]
    if loop:
        argv.append('--loop')
    if clock:
        argv.append('--clock')
    if topics:
        argv += ['--topics', *topics]
    if wait_for_subscribers:
        argv += ['--wait-for-subscribers', str(wait_for_subscribers)]
    if delay:
        argv += ['--delay', str(delay)]
    return isolation.processes.start(name, argv)
